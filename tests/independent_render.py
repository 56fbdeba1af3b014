"""A sortie rendered by code that shares nothing with ``analyzer.simulate``: a guard against tuning to our simulator.

Its own pinhole camera (square pixels, principal point at the centre, HFOV given), its own camera frame (built
from DJI gimbal yaw/pitch: yaw clockwise from north, pitch -90 looks straight down), its own ground texture,
warm objects as soft-edged ellipses of a given contrast over the local ground level, and a DJI bracket-format SRT
(``[latitude] [longitude] [rel_alt abs_alt] [gb_yaw gb_pitch gb_roll]``) as current aircraft write it. The
camera flies a straight line at constant height and heading; persons stand or lie still near the line.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from geographiclib.geodesic import Geodesic

WIDTH, HEIGHT = 640, 512


@dataclass(frozen=True)
class WarmObject:
    along_m: float  # along the flight line from its start
    across_m: float  # to the right of the flight line
    length_m: float  # extent along the object's own axis
    width_m: float
    contrast: float  # 8-bit levels above the ground
    heading_deg: float = 0.0
    is_person: bool = True


@dataclass(frozen=True)
class Sortie:
    hfov_deg: float = 40.0
    height_m: float = 50.0
    speed_mps: float = 6.0
    heading_deg: float = 30.0  # flight and gimbal yaw, clockwise from north
    gimbal_pitch_deg: float = -90.0
    duration_s: float = 10.0
    fps: float = 15.0
    start_along_m: float = -15.0
    lat0_deg: float = 46.5
    lon0_deg: float = 7.5
    noise_sigma: float = 2.0
    seed: int = 0
    objects: tuple[WarmObject, ...] = field(default_factory=tuple)


def default_objects(contrast: float) -> tuple[WarmObject, ...]:
    """Four persons (standing and lying) near the line and two sun-warmed rocks much cooler than them."""
    return (
        WarmObject(10.0, -5.0, 0.5, 0.4, contrast),
        WarmObject(20.0, 4.0, 1.75, 0.5, contrast, heading_deg=70.0),
        WarmObject(32.0, -2.0, 0.5, 0.4, contrast * 0.9),
        WarmObject(42.0, 6.0, 1.7, 0.45, contrast, heading_deg=-20.0),
        WarmObject(15.0, 7.0, 1.0, 0.7, 0.3 * contrast, is_person=False),
        WarmObject(37.0, -7.0, 1.4, 0.9, 0.3 * contrast, is_person=False),
    )


def _camera_axes(yaw_deg: float, pitch_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ENU unit vectors of the optical axis, the image's right and the image's down direction."""
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    forward = np.array([math.sin(yaw) * math.cos(pitch), math.cos(yaw) * math.cos(pitch), math.sin(pitch)])
    right = np.array([math.cos(yaw), -math.sin(yaw), 0.0])
    down = np.cross(forward, right)
    return forward, right, down


def _ground_level(east: np.ndarray, north: np.ndarray) -> np.ndarray:
    """Low-texture ground: smooth undulations of a few levels around 95."""
    return (
        95.0
        + 7.0 * np.sin(east / 6.3) * np.cos(north / 8.7)
        + 3.0 * np.sin((east - 2.0 * north) / 3.3)
        + 2.0 * np.cos(north / 1.9 + east / 4.1)
    )


def _offset(lat0: float, lon0: float, east_m: float, north_m: float) -> tuple[float, float]:
    g = Geodesic.WGS84.Direct(lat0, lon0, math.degrees(math.atan2(east_m, north_m)), math.hypot(east_m, north_m))
    return float(g["lat2"]), float(g["lon2"])


def _srt_time(ms: int) -> str:
    return f"{ms // 3_600_000:02d}:{ms // 60_000 % 60:02d}:{ms // 1000 % 60:02d},{ms % 1000:03d}"


def render(sortie: Sortie, folder: Path, stem: str = "flight") -> list[dict[str, float]]:
    """Write ``stem.mp4`` and ``stem.SRT`` into ``folder``; return the persons' WGS84 positions."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(sortie.seed)
    h = math.radians(sortie.heading_deg)
    along_dir = np.array([math.sin(h), math.cos(h)])
    across_dir = np.array([math.cos(h), -math.sin(h)])
    forward, right, down = _camera_axes(sortie.heading_deg, sortie.gimbal_pitch_deg)
    focal = (WIDTH / 2) / math.tan(math.radians(sortie.hfov_deg) / 2)
    u, v = np.meshgrid(np.arange(WIDTH) + 0.5, np.arange(HEIGHT) + 0.5)
    rays = forward + ((u - WIDTH / 2) / focal)[..., None] * right + ((v - HEIGHT / 2) / focal)[..., None] * down
    scale = np.where(rays[..., 2] < -1e-6, sortie.height_m / -np.minimum(rays[..., 2], -1e-6), np.nan)
    objects = [
        (o, o.along_m * along_dir + o.across_m * across_dir, math.radians(o.heading_deg)) for o in sortie.objects
    ]
    writer = cv2.VideoWriter(
        str(folder / f"{stem}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), sortie.fps, (WIDTH, HEIGHT), isColor=False
    )
    cues = []
    n_frames = int(round(sortie.duration_s * sortie.fps))
    for i in range(n_frames):
        t = i / sortie.fps
        cam = (sortie.start_along_m + sortie.speed_mps * t) * along_dir
        east = cam[0] + scale * rays[..., 0]
        north = cam[1] + scale * rays[..., 1]
        image = _ground_level(east, north)
        for o, centre, oh in objects:
            reach = o.length_m  # beyond this the soft edge adds nothing visible
            near = (np.abs(east - centre[0]) < reach) & (np.abs(north - centre[1]) < reach)
            if not near.any():
                continue
            de, dn = east[near] - centre[0], north[near] - centre[1]
            a = (de * math.sin(oh) + dn * math.cos(oh)) / (o.length_m / 2)  # along the object's axis
            b = (de * math.cos(oh) - dn * math.sin(oh)) / (o.width_m / 2)
            r = np.sqrt(a * a + b * b)
            image[near] += o.contrast / (1.0 + np.exp(np.minimum((r - 1.0) / 0.12, 50.0)))
        image = image + rng.normal(0.0, sortie.noise_sigma, image.shape)
        writer.write(np.clip(np.nan_to_num(image, nan=0.0), 0, 255).astype(np.uint8))
        lat, lon = _offset(sortie.lat0_deg, sortie.lon0_deg, float(cam[0]), float(cam[1]))
        t0, t1 = int(round(1000 * t)), int(round(1000 * (i + 1) / sortie.fps))
        cues.append(
            f"{i + 1}\n{_srt_time(t0)} --> {_srt_time(t1)}\n"
            f'<font size="28">FrameCnt: {i + 1}, DiffTime: {t1 - t0}ms\n'
            f"2024-05-01 10:00:{int(t):02d}.{int(1000 * (t % 1)):03d}\n"
            f"[iso: 100] [fnum: 1.0] [ev: 0] [focal_len: 13.00] [latitude: {lat:.7f}] [longitude: {lon:.7f}] "
            f"[rel_alt: {sortie.height_m:.3f} abs_alt: {sortie.height_m + 480.0:.3f}] "
            f"[gb_yaw: {sortie.heading_deg:.1f} gb_pitch: {sortie.gimbal_pitch_deg:.1f} gb_roll: 0.0] </font>\n"
        )
    writer.release()
    (folder / f"{stem}.SRT").write_text("\n".join(cues))
    persons = []
    for o, centre, _ in objects:
        if o.is_person:
            lat, lon = _offset(sortie.lat0_deg, sortie.lon0_deg, float(centre[0]), float(centre[1]))
            persons.append({"lat_deg": lat, "lon_deg": lon})
    (folder / "persons.json").write_text(json.dumps(persons))
    return persons

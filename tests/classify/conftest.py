"""Synthetic tracks tables for the classifier tests: a nadir camera 50 m up, boxes sized from metres."""

from __future__ import annotations

import numpy as np
import pandas as pd

FX = 1125.0  # the dji-h20t preset
CAMERA_UP_M = 50.0
PLANE_UP_M = 0.5
PAD_PX = 2.0
FPS = 30.0


def scripted_track(
    track_id: int,
    path_en: np.ndarray,
    length_m: float,
    width_m: float,
    heading_deg: np.ndarray | float = 0.0,
    contrast: float = 75.0,
    score: float = 0.85,
    seed: int = 0,
    jitter_m: float = 0.1,
    video: str = "sortie",
) -> pd.DataFrame:
    """tracks.parquet rows of one confirmed track following ``path_en`` ``(K, 2)`` (one row per frame at 30 fps)
    seen from straight above, the object's long axis along ``heading_deg`` (clockwise from north); positions carry
    ``jitter_m`` of white geolocation noise, boxes the detector's 2 px margin."""
    rng = np.random.default_rng(seed)
    k = len(path_en)
    heading = np.radians(np.broadcast_to(np.asarray(heading_deg, np.float64), (k,)))
    range_m = CAMERA_UP_M - PLANE_UP_M
    # An ellipse's axis-aligned box: half extents sqrt(a^2 sin^2 + b^2 cos^2) across, ... along.
    a, b = length_m / 2, width_m / 2
    half_x = np.sqrt((a * np.sin(heading)) ** 2 + (b * np.cos(heading)) ** 2) * FX / range_m + PAD_PX
    half_y = np.sqrt((a * np.cos(heading)) ** 2 + (b * np.sin(heading)) ** 2) * FX / range_m + PAD_PX
    cx = 320.0 + path_en[:, 0] * FX / range_m
    cy = 256.0 - path_en[:, 1] * FX / range_m
    ground = path_en + rng.normal(0.0, jitter_m, (k, 2))
    return pd.DataFrame(
        {
            "video": video,
            "frame": np.arange(k, dtype=np.int64),
            "t_ns": (np.arange(k) * 1e9 / FPS).astype(np.int64),
            "track_id": np.int64(track_id),
            "x1": cx - half_x,
            "y1": cy - half_y,
            "x2": cx + half_x,
            "y2": cy + half_y,
            "score": np.float32(score),
            "class_id": np.int16(0),
            "confirmed": True,
            "matched": True,
            "det_index": np.int32(track_id - 1),
            "contrast": np.float32(contrast),
            "east_m": ground[:, 0],
            "north_m": ground[:, 1],
            "lat_deg": 46.5,
            "lon_deg": 8.0,
        }
    )


def camera_above(n_frames: int, video: str = "sortie") -> dict[str, pd.DataFrame]:
    frames = pd.Index(np.arange(n_frames), name="frame")
    return {video: pd.DataFrame({"east_m": 0.0, "north_m": 0.0, "up_m": CAMERA_UP_M}, index=frames)}


def wandering_path(seconds: float, speed_mps: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A grazing walk: slow, random turns, stops (the simulator's deer model) -> (positions, heading_deg)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * FPS)
    pos, h, speed = np.zeros(2), rng.uniform(0, 2 * np.pi), speed_mps
    out, heading = np.empty((n, 2)), np.empty(n)
    for i in range(n):
        out[i], heading[i] = pos, np.degrees(h)
        h += rng.normal(0.0, 0.05 * np.sqrt(10 / FPS) * 3)
        speed = float(np.clip(speed + rng.normal(0.0, 0.03 / np.sqrt(3)), 0.0, 2 * speed_mps))
        pos = pos + speed / FPS * np.array([np.sin(h), np.cos(h)])
    return out, heading

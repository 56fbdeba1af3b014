"""``mission-analyzer locate``: one pixel of a DJI still, or of a mission's frame, -> where on the ground it is.

**Stills** (``locate STILL --pixel U V``, :func:`locate_still`):

The still's XMP pose (``drone-dji:`` GPS position, absolute and relative altitude, absolute gimbal angles) gives
the camera; the ray through the pixel meets flat ground at ``ground_msl_m`` (metres above sea level), or, when
not given, the laser range-finder fix's height (``LRFTargetAbsAlt``) where the still has one, else the take-off
height (``AbsoluteAltitude - RelativeAltitude``). Out: lat, lon, the ground height used, slant range and ground
sample distance; for stills with an LRF fix (``LRFTargetLat/Lon/AbsAlt``), the distance from our ground point to
the fix (horizontal and 3-D).

**A frame of a mission** (``locate RUN_OR_MISSION --time T --pixel U V [--video NAME]``,
:func:`locate_in_mission`): a run output folder (its run.json names the inputs, resolved pipeline and camera)
or a mission as ``run`` takes it; the frame nearest the time goes through the pipeline's own preparation
(:func:`analyzer.pipeline.prepare_video`), so the pose, time offset, smoothing, lens and DEM are the run's.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.config import PipelineConfig
from analyzer.errors import InputError, TelemetryError, UsageError
from analyzer.geo.camera import CameraView, rotation_enu_from_cam
from analyzer.geo.local import LocalFrame, geodesic_distance_m
from analyzer.mission import Sortie
from analyzer.records import POSE_FIELDS, CameraPose

LRF_KEYS = ("lrftargetlat", "lrftargetlon", "lrftargetabsalt")
NEEDED = ("lat_deg", "lon_deg", "gimbal_pitch_deg", "gimbal_yaw_deg")
NS = 1_000_000_000


def _lrf_fix(path: Path) -> tuple[float, float, float] | None:
    from analyzer.sources.stills import read_xmp

    props = read_xmp(path.read_bytes(), str(path))
    if not all(k in props for k in LRF_KEYS):
        return None
    try:
        fix = tuple(float(props[k]) for k in LRF_KEYS)
    except ValueError:
        raise InputError(path, "XMP LRFTarget*: not a number") from None
    return fix if all(math.isfinite(v) for v in fix) and (fix[0], fix[1]) != (0.0, 0.0) else None  # type: ignore


def locate_still(
    path: Path, pixel: tuple[float, float], camera_spec: str, ground_msl_m: float | None = None
) -> dict[str, Any]:
    """The ground point under ``pixel`` (u, v) of the still at ``path`` (see the module docstring)."""
    import cv2

    from analyzer.cameras import resolve_camera
    from analyzer.sources.stills import read_still_meta

    meta = read_still_meta(path)
    missing = [k for k in NEEDED if k not in meta.values]
    if missing:
        raise InputError(path, f"the XMP has no {', '.join(missing)}: not a DJI still with a pose")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(path, "cannot decode the image")
    height, width = image.shape[:2]
    u, v = pixel
    if not (0 <= u <= width and 0 <= v <= height):
        raise InputError(path, f"pixel ({u:g}, {v:g}) is outside the {width}x{height} image")
    values = meta.values
    lrf = _lrf_fix(path)
    takeoff_msl = values.get("alt_msl_m", math.nan) - values.get("alt_rel_m", math.nan)
    if ground_msl_m is not None:
        ground, ground_from = ground_msl_m, "given"
    elif lrf is not None:
        ground, ground_from = lrf[2], "the LRF fix's height"
    elif math.isfinite(takeoff_msl):
        ground, ground_from = takeoff_msl, "the take-off height (AbsoluteAltitude - RelativeAltitude)"
    else:
        raise InputError(path, "no absolute altitude in the XMP: give --ground-msl")
    if math.isfinite(values.get("alt_msl_m", math.nan)):
        height_m = values["alt_msl_m"] - ground
    else:  # no absolute altitude: the ground is taken to be at take-off height
        height_m = values.get("alt_rel_m", math.nan) - (ground - takeoff_msl if math.isfinite(takeoff_msl) else 0)
    pose = CameraPose(t_ns=0, **{name: float(values.get(name, math.nan)) for name in POSE_FIELDS})
    intrinsics = resolve_camera(camera_spec, width, height)
    view = CameraView(intrinsics, rotation_enu_from_cam(pose), np.array([0.0, 0.0, height_m]))
    local = LocalFrame(values["lat_deg"], values["lon_deg"])
    point = view.pixels_to_ground_enu(np.array([[u, v]], np.float64))[0]
    if not np.isfinite(point).all():
        raise InputError(path, f"pixel ({u:g}, {v:g}) looks at or above the horizon: no ground point")
    lat, lon, _ = local.to_wgs84(point[0], point[1])[0]
    out: dict[str, Any] = {
        "image": str(path),
        "pixel": [u, v],
        "camera": intrinsics.name,
        "lat_deg": round(float(lat), 8),
        "lon_deg": round(float(lon), 8),
        "ground_msl_m": round(float(ground), 3),
        "ground_from": ground_from,
        "camera_height_over_ground_m": round(float(height_m), 3),
        "slant_range_m": round(float(np.linalg.norm(point - view.center_enu)), 3),
        "gsd_m": round(float(view.ground_sample_distance_m(np.array([[u, v]]))[0]), 4),
        "lrf": None,
    }
    if lrf is not None:
        horizontal = geodesic_distance_m(float(lat), float(lon), lrf[0], lrf[1])
        out["lrf"] = {
            "lat_deg": lrf[0],
            "lon_deg": lrf[1],
            "abs_alt_m": lrf[2],
            "horizontal_distance_m": round(horizontal, 3),
            "distance_3d_m": round(math.hypot(horizontal, float(ground) - lrf[2]), 3),
        }
    return out


# --- a pixel of a mission's frame: ``locate RUN_OR_MISSION --time T --pixel U V [--video NAME]`` -----------------


@dataclass(frozen=True)
class MissionTarget:
    """What :func:`locate_in_mission` needs: the sorties, the resolved pipeline and the camera per sortie."""

    sorties: tuple[Sortie, ...]
    cfg: PipelineConfig
    camera_specs: tuple[str | None, ...]  # per sortie; None = the pipeline's [camera] preset
    source: str  # the run.json or the mission path, for messages and the output


def _run_target(run_json: Path) -> MissionTarget:
    """The sorties, pipeline and cameras a run folder's run.json records (the inputs lists the videos first)."""
    try:
        doc = json.loads(run_json.read_text(encoding="utf-8"))
        resolved = doc["pipeline"]["resolved"]
        videos = doc["videos"]
        inputs = [Path(item["path"]) for item in doc["inputs"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(run_json, f"not a readable run.json ({type(exc).__name__}: {exc})") from None
    sorties, specs = [], []
    for video_doc, path in zip(videos, inputs, strict=False):
        log_name = video_doc.get("log")
        log = None if log_name in (None, str(path)) else Path(log_name)
        for needed in (path, log):
            if needed is not None and not needed.exists():
                raise InputError(run_json, f"the run's input {needed} is not there any more")
        sorties.append(Sortie(path, log))
        specs.append((video_doc.get("camera") or {}).get("spec"))
    if not sorties:
        raise InputError(run_json, "lists no video")
    pipeline = doc["pipeline"]
    cfg = PipelineConfig(name=str(pipeline.get("name", "")), source=str(pipeline.get("source", "")), tables=resolved)
    return MissionTarget(tuple(sorties), cfg, tuple(specs), str(run_json))


def mission_target(
    path: Path, pipeline: str | None = None, camera_spec: str | None = None, time_offset_s: float | None = None
) -> MissionTarget:
    """A run output folder (its run.json) or a mission as ``run`` takes it (with its pipeline and camera)."""
    run_json = path / "run.json"
    if path.is_dir() and run_json.is_file():
        if pipeline is not None or camera_spec is not None or time_offset_s is not None:
            raise UsageError(
                f"{path}: a run folder carries its pipeline, camera and time offset; give the mission instead"
            )
        return _run_target(run_json)
    from analyzer.config import load_pipeline
    from analyzer.mission import discover_sorties

    overrides = {"telemetry": {"time_offset_s": time_offset_s}} if time_offset_s is not None else None
    sorties = discover_sorties(path)
    return MissionTarget(tuple(sorties), load_pipeline(pipeline, overrides), (camera_spec,) * len(sorties), str(path))


def _pick_sortie(target: MissionTarget, video: str | None) -> int:
    names = [s.name for s in target.sorties]
    if video is None:
        if len(names) > 1:
            raise UsageError(f"{target.source}: {len(names)} videos ({', '.join(names)}); say which with --video")
        return 0
    for k, sortie in enumerate(target.sorties):
        if video in (sortie.name, sortie.video.name, str(sortie.video)):
            return k
    raise InputError(target.source, f"no video named {video!r}; its videos: {', '.join(names)}")


def _frame_at(prep: Any, video: Path, time_s: float) -> int:
    """The frame nearest ``time_s`` (video seconds); InputError when the time is outside the video."""
    times = prep.frame_times_ns
    half = (float(np.median(np.diff(times))) / 2 if len(times) > 1 else 0.0) / NS
    first, last = times[0] / NS, times[-1] / NS
    if not (math.isfinite(time_s) and first - half <= time_s <= last + half):
        raise InputError(video, f"time {time_s:g} s is outside the video ({first:.3f}-{last:.3f} s)")
    return int(np.argmin(np.abs(times - round(time_s * NS))))


def _pose_doc(prep: Any, i: int) -> dict[str, Any]:
    pose = prep.poses.row(i)
    out = {name: round(getattr(pose, name), 7 if name in ("lat_deg", "lon_deg") else 4) for name in POSE_FIELDS}
    out = {k: (v if math.isfinite(v) else None) for k, v in out.items()}
    east, north, up = (round(float(x), 3) for x in prep.camera_enu[i])
    return out | {"gimbal_frame": pose.gimbal_frame, "camera_east_m": east, "camera_north_m": north, "camera_up_m": up}


def locate_in_mission(
    target: MissionTarget, time_s: float, pixel: tuple[float, float], video: str | None = None
) -> dict[str, Any]:
    """The ground point under ``pixel`` (u, v) of the frame at ``time_s`` of one video of ``target``, through
    the pipeline's own preparation (:func:`analyzer.pipeline.prepare_video`: log loading, time offset, yaw
    bias, smoothing, camera model, DEM), as a JSON-ready dict."""
    from analyzer.pipeline import mission_frame, prepare_video
    from analyzer.sources import open_source

    k = _pick_sortie(target, video)
    sortie, cfg = target.sorties[k], target.cfg
    local = mission_frame(target.sorties[0], cfg)
    with open_source(sortie.video, cfg.params("source")) as source:
        prep = prepare_video(sortie, source, cfg, target.camera_specs[k], local)
    i = _frame_at(prep, sortie.video, time_s)
    u, v = pixel
    width, height = prep.intrinsics.width, prep.intrinsics.height
    if not (0 <= u <= width and 0 <= v <= height):
        raise InputError(sortie.video, f"pixel ({u:g}, {v:g}) is outside the {width}x{height} frame")
    view = prep.views[i]
    t_frame = prep.frame_times_ns[i] / NS
    if view is None or not prep.covered[i]:
        raise TelemetryError(prep.log_name, f"no pose at {t_frame:.3f} s (frame {i}): outside the log or in a gap")
    point = view.pixels_to_ground_enu(np.array([[u, v]], np.float64))[0]
    if not np.isfinite(point).all():
        raise InputError(
            sortie.video, f"pixel ({u:g}, {v:g}) at {t_frame:.3f} s meets no ground (horizon or off the DEM)"
        )
    lat, lon, _ = local.to_wgs84(point[0], point[1])[0]
    both = np.isfinite(prep.poses.alt_msl_m) & np.isfinite(prep.poses.alt_rel_m)
    takeoff = float(np.median(prep.poses.alt_msl_m[both] - prep.poses.alt_rel_m[both])) if both.any() else None
    return {
        "source": target.source,
        "video": str(sortie.video),
        "log": prep.log_name,
        "pipeline": cfg.name,
        "camera": prep.intrinsics.name,
        "time_s": time_s,
        "frame": i,
        "frame_time_s": round(float(t_frame), 6),
        "pixel": [u, v],
        "lat_deg": round(float(lat), 8),
        "lon_deg": round(float(lon), 8),
        "ground_up_m": round(float(point[2]), 3),
        "ground_msl_m": None if takeoff is None else round(takeoff + float(point[2]), 3),
        "ground_from": "the DEM" if view.terrain is not None else "flat ground at geolocate.ground_elevation_m",
        "slant_range_m": round(float(np.linalg.norm(point - view.center_enu)), 3),
        "gsd_m": round(float(view.ground_sample_distance_m(np.array([[u, v]]))[0]), 4),
        "pose": _pose_doc(prep, i),
        "time_offset_s": cfg.params("telemetry").time_offset_s,
        "assumptions": list(prep.geo_notes),
    }

"""The sortie pipeline: source -> telemetry -> preprocess -> detect -> track (with CMC) -> geolocate -> rank -> write.

:func:`run_mission` is the whole job of ``mission-analyzer run``. Frames stream through the per-frame stages one at
a time (memory stays flat as a video grows); per-frame rows go to Parquet writers that flush in row groups; the
mission-level stages (re-identification, rules, ranking, clips, reports) read the tracks back once all videos are
done. Everything is written into a temporary directory that is renamed into place only when the run succeeded.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from analyzer.config import PipelineConfig
from analyzer.detect.base import FrameContext
from analyzer.errors import TelemetryError
from analyzer.geo.camera import CameraView, rotation_enu_from_cam
from analyzer.geo.geolocate import GeolocationParams
from analyzer.geo.local import LocalFrame
from analyzer.mission import Sortie
from analyzer.records import Intrinsics, PoseFlag, PoseSeries

log = logging.getLogger(__name__)

STAGES = ("decode", "preprocess", "detect", "track", "geolocate", "write")


@dataclass
class StageClock:
    """Accumulated wall time per stage, for run.json and the benchmarks."""

    seconds: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))
    frames: int = 0

    def add(self, stage: str, dt: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + dt

    def report(self) -> dict[str, Any]:
        return {
            stage: {
                "seconds": round(s, 4),
                "frames_per_s": round(self.frames / s, 1) if s > 0 else None,
            }
            for stage, s in self.seconds.items()
        } | {"frames": self.frames}


@dataclass
class VideoResult:
    """What the mission-level stages need from one analysed video."""

    name: str
    sortie: Sortie
    frame_times_ns: np.ndarray
    camera_enu: pd.DataFrame  # index frame; east_m, north_m, up_m
    intrinsics: Intrinsics
    stats: dict[str, Any]
    flight_path_latlon: np.ndarray  # (N, 2) lat, lon of the camera


def mission_origin(poses: PoseSeries) -> tuple[float, float]:
    """The take-off point: the log's HOME where stated, else its first valid fix."""
    if np.isfinite(poses.home_lat_deg) and np.isfinite(poses.home_lon_deg):
        return float(poses.home_lat_deg), float(poses.home_lon_deg)
    ok = np.isfinite(poses.lat_deg) & np.isfinite(poses.lon_deg)
    if not ok.any():
        raise TelemetryError(poses.source, "no valid GNSS position in the log")
    i = int(np.argmax(ok))
    return float(poses.lat_deg[i]), float(poses.lon_deg[i])


def covered_frames(poses: PoseSeries) -> np.ndarray:
    """Frames the log covers. A log that does not cover the video was refused before interpolation
    (``coverage_check``) unless ``telemetry.coverage = "skip"``, which analyses only these."""
    return (poses.flags & int(PoseFlag.OUTSIDE_LOG)) == 0


def camera_views(
    poses: PoseSeries, camera_enu: np.ndarray, intrinsics: Intrinsics, ground_up_m: float
) -> list[CameraView | None]:
    """The camera at every frame (None where the pose is unknown)."""
    views: list[CameraView | None] = []
    for i in range(len(poses)):
        pose = poses.row(i)
        if pose.valid and np.isfinite(camera_enu[i]).all():
            views.append(CameraView(intrinsics, rotation_enu_from_cam(pose), camera_enu[i], ground_up_m))
        else:
            views.append(None)
    return views


def _timed(iterable: Iterable[Any], clock: StageClock, stage: str) -> Iterator[Any]:
    it = iter(iterable)
    while True:
        t0 = time.perf_counter()
        try:
            item = next(it)
        except StopIteration:
            return
        clock.add(stage, time.perf_counter() - t0)
        yield item


def analyze_video(
    sortie: Sortie,
    cfg: PipelineConfig,
    camera_spec: str | None,
    writers: Any,
    local: LocalFrame | None,
    clock: StageClock,
    frame_hook: Callable[[FrameContext, Any], None] | None = None,
    progress: bool = False,
) -> tuple[VideoResult, LocalFrame]:
    """Run the per-frame stages over one video, streaming rows to ``writers``."""
    from analyzer.cameras import resolve_camera
    from analyzer.detect.registry import build_detector
    from analyzer.preprocess import build_preprocessor
    from analyzer.sources import open_source
    from analyzer.telemetry import load_flight_log
    from analyzer.telemetry.interpolate import coverage_check, poses_at
    from analyzer.track import build_tracker
    from analyzer.track.feed import detector_params, reported

    telemetry_cfg = cfg.table("telemetry")
    coverage_policy = str(telemetry_cfg.pop("coverage", "error"))
    geo = GeolocationParams.from_table(cfg.table("geolocate"))
    source_cfg = cfg.table("source")
    frame_stride = int(cfg.table("pipeline").get("frame_stride", 1))
    name = sortie.name

    with open_source(sortie.video, source_cfg) as source:
        frame_times = np.asarray(source.frame_times_ns(), np.int64)
        if len(frame_times) == 0:
            from analyzer.errors import VideoError

            raise VideoError(sortie.video, "no frames")
        if sortie.log is not None:
            flight_log = load_flight_log(sortie.log, telemetry_cfg)
            log_name = str(sortie.log)
        elif getattr(source, "embedded_poses", None) is not None:
            from analyzer.telemetry.validate import check_values

            flight_log = check_values(source.embedded_poses)  # the checks load_flight_log applies to a log file
            log_name = str(sortie.video)
        else:
            raise TelemetryError(sortie.video, "no flight log given and the source carries no poses")
        if coverage_policy != "skip":  # its message names the log's own sample times and the hold separately
            coverage_check(flight_log, int(frame_times[0]), int(frame_times[-1]), telemetry_cfg, "error")
        poses = poses_at(flight_log, frame_times, telemetry_cfg)
        covered = covered_frames(poses)
        if local is None:
            local = LocalFrame(*mission_origin(flight_log))
        camera_enu = local.to_enu(poses.lat_deg, poses.lon_deg, poses.alt_rel_m)
        camera_spec_used = camera_spec or str(cfg.table("camera").get("preset", "hfov=40.6"))
        intrinsics = getattr(source, "intrinsics", None) or resolve_camera(
            camera_spec_used, source.width, source.height
        )
        views = camera_views(poses, camera_enu, intrinsics, geo.ground_elevation_m)

        preprocess = build_preprocessor(cfg.table("preprocess"))
        tracker = build_tracker(cfg.table("track"))
        # ByteTrack/boosting see detections below [detect] score_threshold; the run reports only those above it
        detect_table, report_threshold = detector_params(cfg.table("detect"), tracker.config)
        detector = build_detector(detect_table)
        temperature_c = getattr(source, "temperature_c", None)
        frame_idx = np.arange(len(frame_times))
        writers.telemetry.write_series(name, frame_idx, poses, camera_enu)

        frames = _timed(source, clock, "decode")
        if progress:
            from tqdm import tqdm

            frames = tqdm(frames, total=len(frame_times), unit="frame", desc=name, leave=False)
        n_done = 0
        skipped = 0
        pc = time.perf_counter
        for frame in frames:
            i = frame.index
            if i >= len(views) or not covered[i]:
                skipped += 1
                continue
            if i % frame_stride:
                continue
            view = views[i]
            t0 = pc()
            image8 = preprocess(frame.image)
            t1 = pc()
            ctx = FrameContext(
                index=i,
                t_ns=int(frame_times[i]),
                image8=image8,
                raw=frame.image,
                view=view,
                temperature_c=temperature_c,
            )
            dets = detector.detect(ctx)
            t2 = pc()
            states = tracker.update(dets, ctx)
            if report_threshold is not None:
                dets, states = reported(dets, states, report_threshold)
            t3 = pc()
            if view is not None and len(dets):
                det_ground = view.pixels_to_ground(dets.centers_px, geo.target_height_m)
            else:
                det_ground = None
            if view is not None and len(states):
                centers = (states.xyxy[:, :2] + states.xyxy[:, 2:]) * 0.5
                track_ground = view.pixels_to_ground(centers, geo.target_height_m)
                track_latlon = local.to_wgs84(track_ground[:, 0], track_ground[:, 1])[:, :2]
            else:
                track_ground = track_latlon = None
            t4 = pc()
            writers.detections.write(name, i, ctx.t_ns, dets, det_ground)
            writers.tracks.write(name, i, ctx.t_ns, states, track_ground, track_latlon)
            if frame_hook is not None:
                frame_hook(ctx, states)
            t5 = pc()
            clock.add("preprocess", t1 - t0)
            clock.add("detect", t2 - t1)
            clock.add("track", t3 - t2)
            clock.add("geolocate", t4 - t3)
            clock.add("write", t5 - t4)
            n_done += 1
        clock.frames += n_done

    flags = poses.flags
    stats = {
        "video": name,
        "frames": int(len(frame_times)),
        "frames_analysed": n_done,
        "frames_skipped_uncovered": int(skipped),
        "frame_stride": frame_stride,
        "duration_s": float((frame_times[-1] - frame_times[0]) / 1e9) if len(frame_times) > 1 else 0.0,
        "fps": float(source.fps) if source.fps else None,
        "camera": {
            "spec": camera_spec_used,
            "width": intrinsics.width,
            "height": intrinsics.height,
            "fx": intrinsics.fx,
            "fy": intrinsics.fy,
            "hfov_deg": round(intrinsics.hfov_deg, 3),
        },
        "log": log_name,
        "log_format": flight_log.format,
        "pose_flags": {
            flag.name.lower(): int(((flags & int(flag)) != 0).sum()) for flag in PoseFlag if flag.value
        },
        "assumptions": _assumptions(poses),
    }
    if n_done == 0:
        raise TelemetryError(log_name, "no frame of the video has a pose; nothing was analysed")
    cam_df = pd.DataFrame(
        camera_enu, columns=["east_m", "north_m", "up_m"], index=pd.Index(frame_idx, name="frame")
    )
    path = np.column_stack([poses.lat_deg, poses.lon_deg])
    result = VideoResult(
        name, sortie, frame_times, cam_df, intrinsics, stats, path[np.isfinite(path).all(axis=1)]
    )
    return result, local


def _assumptions(poses: PoseSeries) -> list[str]:
    notes = []
    if ((poses.flags & int(PoseFlag.GIMBAL_ASSUMED)) != 0).any():
        notes.append("the log has no gimbal angles: the pipeline's telemetry.gimbal_default was assumed")
    if ((poses.flags & int(PoseFlag.AIRCRAFT_ATTITUDE_ASSUMED)) != 0).any():
        notes.append("the log has no aircraft attitude: level flight was assumed")
    if ((poses.flags & int(PoseFlag.GNSS_GAP)) != 0).any():
        notes.append("GNSS gaps longer than telemetry.max_gap_s: those frames are not geolocated")
    return notes

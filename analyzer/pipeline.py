"""The per-video unit: source -> telemetry -> preprocess -> detect -> track (with CMC) -> geolocate -> write.

:func:`analyze_sortie` is one video of a mission, called alike by the serial loop and the parallel workers
(:func:`analyzer.run.run_mission` picks the map). Frames stream through the per-frame stages one at
a time (memory stays flat as a video grows); per-frame rows go to Parquet writers that flush in row groups; the
mission-level stages (re-identification, rules, ranking, clips, reports) read the tracks back once all videos are
done. Everything is written into a temporary directory that is renamed into place only when the run succeeded.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analyzer.config import PipelineConfig
from analyzer.detect.base import FrameContext
from analyzer.errors import TelemetryError
from analyzer.geo.camera import CameraView, rotation_enu_from_cam
from analyzer.geo.geolocate import GeolocationParams
from analyzer.geo.local import LocalFrame
from analyzer.geo.uncertainty import view_columns
from analyzer.mission import Sortie
from analyzer.records import Intrinsics, PoseFlag, PoseSeries
from analyzer.telemetry.params import TelemetryParams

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
    poses: PoseSeries, camera_enu: np.ndarray, intrinsics: Intrinsics, ground_up_m: float, terrain: Any = None
) -> list[CameraView | None]:
    """The camera at every frame (None where the pose is unknown); rays meet ``terrain`` where given."""
    views: list[CameraView | None] = []
    for i in range(len(poses)):
        pose = poses.row(i)
        if pose.valid and np.isfinite(camera_enu[i]).all():
            views.append(CameraView(intrinsics, rotation_enu_from_cam(pose), camera_enu[i], ground_up_m, terrain))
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


def reid_collector(cfg: PipelineConfig) -> Any:
    """A fresh appearance collector for one video, or None when ``[reid]`` is off."""
    params = cfg.params("reid")
    if not params.enabled:
        return None
    from analyzer.reid import build_collector

    return build_collector(params, "reid")


def flight_log_of(sortie: Sortie, source: Any, telemetry_cfg: TelemetryParams) -> tuple[PoseSeries, str]:
    """The sortie's flight log (its file, else the poses ``source`` carries) and the name to report it by."""
    if sortie.log is not None:
        from analyzer.telemetry import load_flight_log

        return load_flight_log(sortie.log, telemetry_cfg), str(sortie.log)
    from analyzer.telemetry import embedded_flight_log

    # the same [telemetry] parameters and checks as a log file; keys that cannot apply are refused
    return embedded_flight_log(source, telemetry_cfg, sortie.video), str(sortie.video)


def mission_frame(sortie: Sortie, cfg: PipelineConfig) -> LocalFrame:
    """The mission's local metric frame: about the take-off point of its first sortie's log."""
    telemetry_cfg = cfg.params("telemetry")
    if sortie.log is not None:
        return LocalFrame(*mission_origin(flight_log_of(sortie, None, telemetry_cfg)[0]))
    from analyzer.sources import open_source

    with open_source(sortie.video, cfg.params("source")) as source:
        return LocalFrame(*mission_origin(flight_log_of(sortie, source, telemetry_cfg)[0]))


@dataclass(frozen=True)
class PreparedVideo:
    """One video's frame times, poses and camera, before any frame is analysed."""

    name: str
    frame_times_ns: np.ndarray
    poses: PoseSeries
    covered: np.ndarray  # (N,) bool: frames the log covers
    camera_enu: np.ndarray  # (N, 3)
    intrinsics: Intrinsics
    views: list[CameraView | None]
    camera_spec: str
    log_name: str
    log_format: str
    fps: float | None
    temperature_c: Any
    geo_notes: tuple[str, ...] = ()  # what geolocation assumed (the DEM, the take-off height), for run.json
    telemetry: dict[str, Any] = field(default_factory=dict)  # run.json's per-video telemetry faults report


def prepare_video(
    sortie: Sortie,
    source: Any,
    cfg: PipelineConfig,
    camera_spec: str | None,
    local: LocalFrame,
    flight_log: tuple[PoseSeries, str] | None = None,
) -> PreparedVideo:
    """Frame times, the flight log interpolated at them, the camera at every frame. ``flight_log``: the
    sortie's log as :func:`flight_log_of` gives it, where the caller has parsed it already (the run's mission
    frame): parsed per run, never cached across runs (a run's parse warnings are its own)."""
    from analyzer.cameras import resolve_camera
    from analyzer.telemetry.interpolate import coverage_check, poses_at

    telemetry_cfg: TelemetryParams = cfg.params("telemetry")
    geo: GeolocationParams = cfg.params("geolocate")
    frame_times = np.asarray(source.frame_times_ns(), np.int64)
    if len(frame_times) == 0:
        from analyzer.errors import VideoError

        raise VideoError(sortie.video, "no frames")
    flight_log, log_name = flight_log if flight_log is not None else flight_log_of(sortie, source, telemetry_cfg)
    if telemetry_cfg.coverage != "skip":  # its message names the log's own sample times and the hold separately
        coverage_check(flight_log, int(frame_times[0]), int(frame_times[-1]), telemetry_cfg, "error")
    spec = camera_spec or cfg.params("camera").preset
    intrinsics = getattr(source, "intrinsics", None) or resolve_camera(spec, source.width, source.height)
    from analyzer.telemetry.checks import telemetry_report

    flight_log, report, fault_notes = telemetry_report(flight_log, source, frame_times, telemetry_cfg, intrinsics)
    poses = poses_at(flight_log, frame_times, telemetry_cfg)
    camera_enu = local.to_enu(poses.lat_deg, poses.lon_deg, poses.alt_rel_m)
    from analyzer.geo.terrain import check_footprints, mission_terrain

    terrain, geo_notes = mission_terrain(geo, poses, flight_log.format, local, camera_enu)
    geo_notes += fault_notes  # reported in run.json assumptions
    views = camera_views(poses, camera_enu, intrinsics, geo.ground_elevation_m, terrain)
    if terrain is not None:
        check_footprints(views, frame_times, terrain)
    return PreparedVideo(
        name=sortie.name,
        frame_times_ns=frame_times,
        poses=poses,
        covered=covered_frames(poses),
        camera_enu=camera_enu,
        intrinsics=intrinsics,
        views=views,
        camera_spec=spec,
        log_name=log_name,
        log_format=flight_log.format,
        fps=float(source.fps) if source.fps else None,
        temperature_c=getattr(source, "temperature_c", None),
        geo_notes=tuple(geo_notes),
        telemetry=report,
    )


@dataclass(frozen=True)
class VideoStages:
    """The per-frame stages of one video (a fresh tracker per video)."""

    preprocess: Callable[[np.ndarray], np.ndarray]
    detector: Any
    tracker: Any
    report_threshold: float | None  # ByteTrack/boosting see detections below it; the run reports those above
    target_height_m: float
    frame_stride: int


def build_stages(cfg: PipelineConfig, video_fps: float | None = None) -> VideoStages:
    from analyzer.detect.registry import build_detector
    from analyzer.preprocess import build_preprocessor
    from analyzer.track import build_tracker
    from analyzer.track.feed import detector_params

    tracker = build_tracker(cfg.params("track"))
    detect, report_threshold = detector_params(cfg.params("detect"), tracker.config)
    return VideoStages(
        preprocess=build_preprocessor(cfg.params("preprocess")),
        detector=build_detector(detect),
        tracker=tracker,
        report_threshold=report_threshold,
        target_height_m=cfg.params("geolocate").target_height_m,
        frame_stride=cfg.params("pipeline").stride_for(video_fps),
    )


def _analyse_frame(
    frame: Any,
    prep: PreparedVideo,
    stages: VideoStages,
    writers: Any,
    local: LocalFrame,
    clock: StageClock,
    frame_hook: Callable[[FrameContext, Any], None] | None,
) -> None:
    """Preprocess, detect, track, geolocate and write one frame."""
    from analyzer.track.feed import reported

    pc = time.perf_counter
    i = frame.index
    view = prep.views[i]
    t0 = pc()
    image8 = stages.preprocess(frame.image)
    t1 = pc()
    ctx = FrameContext(
        index=i,
        t_ns=int(prep.frame_times_ns[i]),
        image8=image8,
        raw=frame.image,
        view=view,
        temperature_c=prep.temperature_c,
    )
    dets = stages.detector.detect(ctx)
    t2 = pc()
    states = stages.tracker.update(dets, ctx)
    if stages.report_threshold is not None:
        dets, states = reported(dets, states, stages.report_threshold)
    t3 = pc()
    det_ground = track_ground = track_latlon = None
    if view is not None and len(dets):
        det_ground = view.pixels_to_ground(dets.centers_px, stages.target_height_m)
    if view is not None and len(states):
        centers = (states.xyxy[:, :2] + states.xyxy[:, 2:]) * 0.5
        track_ground = view.pixels_to_ground(centers, stages.target_height_m)
        track_latlon = local.to_wgs84(track_ground[:, 0], track_ground[:, 1])[:, :2]
    t4 = pc()
    writers.detections.write(prep.name, i, ctx.t_ns, dets, det_ground)
    writers.tracks.write(prep.name, i, ctx.t_ns, states, track_ground, track_latlon)
    if frame_hook is not None:
        frame_hook(ctx, states)
    t5 = pc()
    clock.add("preprocess", t1 - t0)
    clock.add("detect", t2 - t1)
    clock.add("track", t3 - t2)
    clock.add("geolocate", t4 - t3)
    clock.add("write", t5 - t4)


def run_frames(
    source: Any,
    prep: PreparedVideo,
    stages: VideoStages,
    writers: Any,
    local: LocalFrame,
    clock: StageClock,
    frame_hook: Callable[[FrameContext, Any], None] | None = None,
    progress: bool = False,
) -> tuple[int, int]:
    """The frame loop; returns (frames analysed, frames skipped for want of a pose). Frames left out by the
    stride or for want of a pose are not converted at all (``source.frames``); nothing downstream reads them."""
    n_views, covered, stride = len(prep.views), prep.covered, stages.frame_stride
    uncovered = 0

    def keep(i: int) -> bool:
        nonlocal uncovered
        if i >= n_views or not covered[i]:
            uncovered += 1
            return False
        return i % stride == 0

    frames = _timed(source.frames(keep), clock, "decode")
    if progress:
        from tqdm import tqdm

        total = int(np.count_nonzero(covered[::stride]))
        frames = tqdm(frames, total=total, unit="frame", desc=prep.name, leave=False)
    n_done = 0
    for frame in frames:
        _analyse_frame(frame, prep, stages, writers, local, clock, frame_hook)
        n_done += 1
    clock.frames += n_done
    return n_done, uncovered


def video_stats(prep: PreparedVideo, frame_stride: int, n_done: int, skipped: int) -> dict[str, Any]:
    """run.json's entry for one video."""
    frame_times, flags, intrinsics = prep.frame_times_ns, prep.poses.flags, prep.intrinsics
    return {
        "video": prep.name,
        "frames": int(len(frame_times)),
        "frames_analysed": n_done,
        "frames_skipped_uncovered": int(skipped),
        "frame_stride": frame_stride,
        "duration_s": float((frame_times[-1] - frame_times[0]) / 1e9) if len(frame_times) > 1 else 0.0,
        "fps": prep.fps,
        "camera": {
            "spec": prep.camera_spec,
            "width": intrinsics.width,
            "height": intrinsics.height,
            "fx": intrinsics.fx,
            "fy": intrinsics.fy,
            "hfov_deg": round(intrinsics.hfov_deg, 3),
        },
        "log": prep.log_name,
        "log_format": prep.log_format,
        "pose_flags": {
            flag.name.lower(): int(((flags & int(flag)) != 0).sum()) for flag in PoseFlag if flag.value
        },
        "assumptions": _assumptions(prep.poses) + list(prep.geo_notes),
        "telemetry": prep.telemetry,
    }


def analyze_video(
    sortie: Sortie,
    cfg: PipelineConfig,
    camera_spec: str | None,
    writers: Any,
    local: LocalFrame,
    clock: StageClock,
    frame_hook: Callable[[FrameContext, Any], None] | None = None,
    progress: bool = False,
    flight_log: tuple[PoseSeries, str] | None = None,
) -> VideoResult:
    """Run the per-frame stages over one video, streaming rows to ``writers``: prepare -> build stages ->
    frame loop -> stats."""
    from analyzer.sources import open_source

    with open_source(sortie.video, cfg.params("source")) as source:
        prep = prepare_video(sortie, source, cfg, camera_spec, local, flight_log)
        stages = build_stages(cfg, prep.fps)
        writers.telemetry.write_series(prep.name, np.arange(len(prep.frame_times_ns)), prep.poses, prep.camera_enu)
        n_done, skipped = run_frames(source, prep, stages, writers, local, clock, frame_hook, progress)
    stats = video_stats(prep, stages.frame_stride, n_done, skipped)
    if n_done == 0:
        raise TelemetryError(prep.log_name, "no frame of the video has a pose; nothing was analysed")
    frame_idx = np.arange(len(prep.frame_times_ns))
    cam_df = pd.DataFrame(
        prep.camera_enu, columns=["east_m", "north_m", "up_m"], index=pd.Index(frame_idx, name="frame")
    ).assign(**view_columns(prep.views))  # the camera's rotation and intrinsics: the uncertainty ellipses
    path = np.column_stack([prep.poses.lat_deg, prep.poses.lon_deg])
    return VideoResult(
        prep.name, sortie, prep.frame_times_ns, cam_df, prep.intrinsics, stats, path[np.isfinite(path).all(axis=1)]
    )


@dataclass(frozen=True)
class VideoPart:
    """What analysing one video of a mission hands back: its result, stage times and re-ID descriptors."""

    result: VideoResult
    clock: StageClock
    descriptors: dict[tuple[str, int], np.ndarray] | None


def analyze_sortie(
    sortie: Sortie,
    cfg: PipelineConfig,
    camera_spec: str | None,
    local: LocalFrame,
    part_dir: Path,
    progress: bool = False,
    flight_log: tuple[PoseSeries, str] | None = None,
) -> VideoPart:
    """The per-video unit of a mission, the same for the serial loop and the parallel workers: one video into
    its own part tables under ``part_dir`` (:func:`analyzer.report.sink.part_tables`), with its own collector.
    ``flight_log``: its log, already parsed by the caller (:func:`prepare_video`)."""
    from analyzer.report.sink import part_tables

    clock = StageClock()
    collector = reid_collector(cfg)
    hook = None if collector is None else (lambda ctx, st: collector.add(sortie.name, ctx, st))
    with part_tables(part_dir) as writers:
        result = analyze_video(
            sortie, cfg, camera_spec, writers, local, clock, frame_hook=hook, progress=progress, flight_log=flight_log
        )
    return VideoPart(result, clock, collector.descriptors() if collector is not None else None)


def _assumptions(poses: PoseSeries) -> list[str]:
    notes = []
    if ((poses.flags & int(PoseFlag.GIMBAL_ASSUMED)) != 0).any():
        notes.append("the log has no gimbal angles: the pipeline's telemetry.gimbal_default was assumed")
    if ((poses.flags & int(PoseFlag.AIRCRAFT_ATTITUDE_ASSUMED)) != 0).any():
        notes.append("the log has no aircraft attitude: level flight was assumed")
    if ((poses.flags & int(PoseFlag.GNSS_GAP)) != 0).any():
        notes.append("GNSS gaps longer than telemetry.max_gap_s: those frames are not geolocated")
    return notes

"""The videos of a mission analysed in parallel with Dask (``mission-analyzer run --workers N``).

Each video is one ``dask.delayed`` task running :func:`analyzer.pipeline.analyze_video` exactly as the sequential
loop does, into Parquet files of its own under ``<tmp>/.parts/``; when all are done the parts are concatenated
in the mission's video order into the run's ``detections``/``tracks``/``telemetry.parquet`` (row group by row
group: memory stays flat), so the tables, and everything computed from them once all videos are done
(re-identification across videos, rules, ranking, clips), are those of the sequential run.

The videos share one local metric frame, the first video's take-off point, which the sequential loop takes from
the first log it reads; here it is read before the tasks start. A worker's log records (warnings for run.json)
are sent back and re-logged in the calling process; its stage times are added up (``stage_timings`` then sum the
workers' time, like the sequential run's).

The scheduler is Dask's ``threads``, picked by measurement (benchmarks/bench_workers.py, which runs both against
the sequential run, interleaved): on the 2-core development machine, shared and loaded while measured, 2 x 60 s
sorties ran at 0.74-1.60x (median 1.11x) the sequential speed with threads and 0.75-1.40x (median 0.91x) with
processes, which also cost each worker its import of the package (~1 CPU-s) and ~220 MB. Decoding and most of
the detector run in OpenCV without the GIL; about half of the per-frame time is Python holding it (tracker,
records, writers), so on a machine with many idle cores ``processes`` (``scheduler=``) would scale further than
threads, which cap near 2x. A script calling it with ``processes`` needs the usual
``if __name__ == "__main__":`` guard: Dask spawns its worker processes.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.config import PipelineConfig
from analyzer.geo.local import LocalFrame
from analyzer.mission import Sortie
from analyzer.pipeline import StageClock, VideoResult

log = logging.getLogger(__name__)

SCHEDULERS = ("processes", "threads")
DEFAULT_SCHEDULER = "threads"
PARTS_DIR = ".parts"
TABLES = ("detections", "tracks", "telemetry")


@dataclass
class VideoPart:
    """What one task hands back: the video's result, its stage times, re-ID descriptors and log records."""

    result: VideoResult
    clock: StageClock
    descriptors: dict[tuple[str, int], np.ndarray] | None
    records: list[tuple[str, int, str]] = field(default_factory=list)  # (logger, level, message)


class CollectedDescriptors:
    """The re-identification descriptors of every video, behind the collector's ``descriptors()``."""

    def __init__(self, parts: list[dict[tuple[str, int], np.ndarray]]) -> None:
        merged: dict[tuple[str, int], np.ndarray] = {}
        for part in parts:
            merged.update(part)
        self._descriptors = dict(sorted(merged.items()))

    def descriptors(self) -> dict[tuple[str, int], np.ndarray]:
        return dict(self._descriptors)


def mission_frame(sortie: Sortie, cfg: PipelineConfig) -> LocalFrame:
    """The local frame :func:`analyze_video` would set up from the mission's first sortie."""
    from analyzer.errors import TelemetryError
    from analyzer.pipeline import mission_origin

    telemetry_cfg = cfg.table("telemetry")
    telemetry_cfg.pop("coverage", None)  # analyze_video's own key, not the log reader's
    if sortie.log is not None:
        from analyzer.telemetry import load_flight_log

        return LocalFrame(*mission_origin(load_flight_log(sortie.log, telemetry_cfg)))
    from analyzer.sources import open_source

    with open_source(sortie.video, cfg.table("source")) as source:
        poses = getattr(source, "embedded_poses", None)
    if poses is None:
        raise TelemetryError(sortie.video, "no flight log given and the source carries no poses")
    return LocalFrame(*mission_origin(poses))


class _RecordCollector(logging.Handler):
    def __init__(self, level: int) -> None:
        super().__init__(level)
        self.records: list[tuple[str, int, str]] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append((record.name, record.levelno, record.getMessage()))


def analyze_part(
    sortie: Sortie,
    cfg: PipelineConfig,
    camera_spec: str | None,
    local: LocalFrame,
    part_dir: Path,
    reid: bool,
    log_level: int | None,
) -> VideoPart:
    """One video into ``part_dir``; ``log_level`` None: leave logging alone (threads share the caller's)."""
    from analyzer.pipeline import analyze_video
    from analyzer.report.tables import DetectionTableWriter, TelemetryTableWriter, TrackTableWriter
    from analyzer.run import TableWriters, _build_reid_collector

    handler = None
    package_logger = logging.getLogger("analyzer")
    if log_level is not None:  # a worker process: its records go back to the caller
        handler = _RecordCollector(log_level)
        package_logger.handlers[:] = [handler]
        package_logger.setLevel(log_level)
        package_logger.propagate = False
    try:
        clock = StageClock()
        collector = _build_reid_collector(cfg) if reid else None
        hook = None if collector is None else (lambda ctx, st: collector.add(sortie.name, ctx, st))
        part_dir.mkdir(parents=True, exist_ok=True)
        with (
            DetectionTableWriter(part_dir / "detections.parquet") as det_w,
            TrackTableWriter(part_dir / "tracks.parquet") as trk_w,
            TelemetryTableWriter(part_dir / "telemetry.parquet") as tel_w,
        ):
            result, _ = analyze_video(
                sortie, cfg, camera_spec, TableWriters(det_w, trk_w, tel_w), local, clock, frame_hook=hook
            )
        descriptors = collector.descriptors() if collector is not None else None
        return VideoPart(result, clock, descriptors, handler.records if handler is not None else [])
    finally:
        if handler is not None:
            package_logger.removeHandler(handler)


def analyze_in_parallel(
    sorties: list[Sortie],
    cfg: PipelineConfig,
    camera_spec: str | None,
    tmp: Path,
    clock: StageClock,
    reid: bool,
    workers: int,
    scheduler: str = DEFAULT_SCHEDULER,
    progress: bool = False,
) -> tuple[list[VideoResult], LocalFrame, CollectedDescriptors | None]:
    """Analyse ``sorties`` with ``workers`` Dask workers and write the three tables under ``tmp``.

    Returns the per-video results in ``sorties`` order, the mission's local frame and, with ``reid``, the
    descriptors of all videos. ``clock`` receives the summed stage times. A video's error is raised as is
    (the first failing video in Dask's order of completion). ``progress``: a bar of the videos done."""
    if scheduler not in SCHEDULERS:
        raise ValueError(f"scheduler must be one of {SCHEDULERS}, got {scheduler!r}")
    import dask

    local = mission_frame(sorties[0], cfg)
    parts_root = tmp / PARTS_DIR
    level = logging.getLogger("analyzer").getEffectiveLevel() if scheduler == "processes" else None
    tasks = [
        dask.delayed(analyze_part, pure=False)(
            s, cfg, camera_spec, local, parts_root / f"{k:04d}", reid, level
        )
        for k, s in enumerate(sorties)
    ]
    log.info("analysing %d videos with %d %s workers", len(tasks), workers, scheduler)
    with _videos_done_bar(progress, [t.key for t in tasks]):
        parts: list[VideoPart] = list(
            dask.compute(*tasks, scheduler=scheduler, num_workers=min(workers, len(tasks)))
        )
    for part in parts:
        for name, levelno, message in part.records:
            logging.getLogger(name).log(levelno, "%s", message)
        for stage, seconds in part.clock.seconds.items():
            clock.add(stage, seconds)
        clock.frames += part.clock.frames
    for table in TABLES:
        sources = [parts_root / f"{k:04d}" / f"{table}.parquet" for k in range(len(sorties))]
        concat_parquet(sources, tmp / f"{table}.parquet")
    _remove_parts(parts_root, len(sorties))
    collected = CollectedDescriptors([p.descriptors or {} for p in parts]) if reid else None
    return [p.result for p in parts], local, collected


@contextlib.contextmanager
def _videos_done_bar(show: bool, keys: list[Any]) -> Iterator[None]:
    """A tqdm bar (stderr) advanced as each video's task finishes; the workers show none of their own."""
    if not show:
        yield
        return
    from dask.callbacks import Callback
    from tqdm import tqdm

    wanted = set(keys)
    with tqdm(total=len(keys), unit="video", desc="videos", leave=False) as bar:

        def done(key: Any, *_: Any) -> None:
            if key in wanted:
                bar.update(1)

        with Callback(posttask=done):
            yield


def concat_parquet(sources: list[Path], dest: Path) -> None:
    """``sources`` (one schema) into ``dest``, row group by row group, in order."""
    import pyarrow.parquet as pq

    from analyzer.report.tables import PARQUET_COMPRESSION

    schema = pq.read_schema(sources[0])
    with pq.ParquetWriter(dest, schema, compression=PARQUET_COMPRESSION) as writer:
        for path in sources:
            source = pq.ParquetFile(path)
            for i in range(source.num_row_groups):
                writer.write_table(source.read_row_group(i))


def _remove_parts(parts_root: Path, n: int) -> None:
    for k in range(n):
        part = parts_root / f"{k:04d}"
        for table in TABLES:
            (part / f"{table}.parquet").unlink(missing_ok=True)
        part.rmdir()
    parts_root.rmdir()

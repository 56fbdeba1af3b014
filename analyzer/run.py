"""``mission-analyzer run``: every sortie of a mission through the pipeline, then the mission-level stages.

Output directory (written atomically, see :class:`analyzer.report.atomic.OutputDir`)::

    candidates.geojson  candidates.csv  events.geojson  detections.parquet  tracks.parquet  telemetry.parquet
    reid.parquet (with [reid] on)   clips/rank-NN.mp4   thumbs/rank-NN.png   run.json
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd

from analyzer import __version__
from analyzer.config import PipelineConfig, params_from_table
from analyzer.geo.geolocate import GeolocationParams
from analyzer.geo.local import LocalFrame
from analyzer.mission import Sortie
from analyzer.pipeline import StageClock, VideoResult, analyze_video
from analyzer.rank import FAINT_CLASS_ID, RankParams, build_candidates, faint_tracks, summarize_tracks
from analyzer.records import Candidate

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OutputParams:
    """``[output]`` table."""

    clips: bool = True
    thumbnails: bool = True
    max_clips: int = 20
    clip_max_s: float = 60.0
    validate: bool = True


@dataclass
class TableWriters:
    detections: Any
    tracks: Any
    telemetry: Any


class _WarningCollector(logging.Handler):
    """Keeps the package's warnings of one run for run.json (output to the terminal is the CLI's business)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        if message not in self.messages:
            self.messages.append(message)


@contextmanager
def _collect_warnings() -> Iterator[list[str]]:
    handler = _WarningCollector()
    package_logger = logging.getLogger("analyzer")
    package_logger.addHandler(handler)
    try:
        yield handler.messages
    finally:
        package_logger.removeHandler(handler)


def run_mission(
    sorties: list[Sortie],
    out_dir: Path,
    cfg: PipelineConfig,
    *,
    camera_spec: str | None = None,
    force: bool = False,
    progress: bool = False,
    argv: list[str] | None = None,
    workers: int = 1,
) -> dict[str, Any]:
    """Analyse every sortie and write the run directory; returns the run.json document.

    ``workers`` > 1 analyses that many videos at once (:mod:`analyzer.parallel`; same outputs)."""
    from analyzer.report.atomic import OutputDir
    from analyzer.report.tables import DetectionTableWriter, TelemetryTableWriter, TrackTableWriter

    started = datetime.now(UTC)
    t_start = time.perf_counter()
    output = params_from_table(OutputParams, cfg.table("output"), "output")
    rank_params = RankParams.from_table(cfg.table("rank"))
    geo = GeolocationParams.from_table(cfg.table("geolocate"))
    clock = StageClock()
    mission_clock: dict[str, float] = {}
    with _collect_warnings() as warnings, OutputDir(out_dir, force=force) as tmp:
        local: LocalFrame | None = None
        results: list[VideoResult] = []
        collector = _build_reid_collector(cfg)
        names: set[str] = set()
        for sortie in sorties:
            if sortie.name in names:
                from analyzer.errors import InputError

                raise InputError(sortie.video, f"two sorties named {sortie.name!r}; rename one")
            names.add(sortie.name)
        if workers > 1 and len(sorties) > 1:
            from analyzer.parallel import analyze_in_parallel

            results, local, collected = analyze_in_parallel(
                sorties, cfg, camera_spec, tmp, clock, collector is not None, workers, progress=progress
            )
            collector = collected if collector is not None else None  # the same descriptors() as a collector's
        else:
            with (
                DetectionTableWriter(tmp / "detections.parquet") as det_w,
                TrackTableWriter(tmp / "tracks.parquet") as trk_w,
                TelemetryTableWriter(tmp / "telemetry.parquet") as tel_w,
            ):
                writers = TableWriters(det_w, trk_w, tel_w)
                for sortie in sorties:
                    hook = (
                        None if collector is None else (lambda ctx, st, n=sortie.name: collector.add(n, ctx, st))
                    )
                    result, local = analyze_video(
                        sortie, cfg, camera_spec, writers, local, clock, frame_hook=hook, progress=progress
                    )
                    results.append(result)
        assert local is not None

        t0 = time.perf_counter()
        observations = pd.read_parquet(tmp / "tracks.parquet")
        camera_enu = {r.name: r.camera_enu for r in results}
        frame_times = {r.name: r.frame_times_ns for r in results}
        summaries = summarize_tracks(observations, camera_enu, geo)
        mission_clock["summarize"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        person_ids = _relink(cfg, observations, collector)
        if collector is not None:  # what the relink compared, for evaluate's retrieval scores
            from analyzer.reid.store import write_descriptors

            write_descriptors(tmp / "reid.parquet", collector.descriptors())
        mission_clock["reid"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        observations, summaries, classified = _classify(cfg, tmp, observations, summaries, results, local, person_ids)
        observations, summaries, faint = _demote_faint(tmp, observations, summaries, rank_params, classified, local)
        mission_clock["classify"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        events, factors = _run_rules(cfg, observations, person_ids)
        mission_clock["rules"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        candidates = build_candidates(
            summaries, observations, camera_enu, frame_times, local, rank_params, factors, person_ids
        )
        mission_clock["rank"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        candidates = _write_media(tmp, candidates, results, observations, output, cfg.table("source"))
        mission_clock["clips"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        _write_reports(tmp, candidates, results, events)
        mission_clock["reports"] = time.perf_counter() - t0

        run_doc = _run_document(
            argv,
            cfg,
            sorties,
            results,
            clock,
            mission_clock,
            started,
            time.perf_counter() - t_start,
            candidates,
            local,
        )
        run_doc["warnings"] = list(warnings)
        if person_ids is not None:
            ids = person_ids[["video", "track_id", "fragment_id", "person_id"]]
            run_doc["reid"] = {"persons": int(ids["person_id"].nunique()), "tracks": ids.to_dict("records")}
        if collector is not None:
            run_doc["outputs"] = sorted([*run_doc["outputs"], "reid.parquet"])
        if classified is not None:
            run_doc["classify"] = classified.summary()
        if faint is not None:
            run_doc["faint"] = faint
        if classified is not None or faint is not None:
            run_doc["outputs"] = sorted([*run_doc["outputs"], "others.csv", "others.geojson"])
        from analyzer.report.runinfo import write_run_json

        write_run_json(tmp / "run.json", run_doc)
        if output.validate:
            from analyzer.report.validate import RUN_MAX_ROWS, validate_output_dir

            problems = validate_output_dir(tmp, max_rows=RUN_MAX_ROWS)
            if problems:
                from analyzer.errors import OutputError

                raise OutputError(out_dir, "output failed schema validation: " + "; ".join(problems[:3]))
    return run_doc


def _build_reid_collector(cfg: PipelineConfig) -> Any:
    table = cfg.table("reid")
    if not table or not table.get("enabled", False):
        return None
    from analyzer.reid import build_collector

    return build_collector(table, "reid")


def _relink(cfg: PipelineConfig, observations: pd.DataFrame, collector: Any) -> pd.DataFrame | None:
    """Person ids per (video, track_id) from re-identification, or None when ``[reid]`` is off."""
    if collector is None or observations.empty:
        return None
    from analyzer.reid import RelinkParams, relink

    params = RelinkParams.from_config(cfg.table("reid").get("relink", {}), "reid.relink")
    return relink(observations, collector.descriptors(), params)


def _classify(
    cfg: PipelineConfig,
    tmp: Path,
    observations: pd.DataFrame,
    summaries: pd.DataFrame,
    results: list[VideoResult],
    local: LocalFrame,
    person_ids: pd.DataFrame | None,
) -> tuple[pd.DataFrame, pd.DataFrame, Any]:
    """``[classify]``: tracks that look like animals get another class id (both tables) and go to others.*."""
    from analyzer.classify import run_stage

    geo = GeolocationParams.from_table(cfg.table("geolocate"))
    classified = run_stage(
        cfg.table("classify"),
        cfg.table("detect"),
        observations,
        {r.name: r.camera_enu for r in results},
        {r.name: (r.intrinsics.fx, r.intrinsics.fy) for r in results},
        geo.ground_elevation_m + geo.target_height_m,
        base_dir=Path(cfg.source).parent,
        person_ids=person_ids,
    )
    if classified is None:
        return observations, summaries, None
    from analyzer.classify.others import apply_to_run

    observations, summaries = apply_to_run(tmp, classified, observations, summaries, local)
    return observations, summaries, classified


def _demote_faint(
    tmp: Path,
    observations: pd.DataFrame,
    summaries: pd.DataFrame,
    rank_params: RankParams,
    classified: Any,
    local: LocalFrame,
) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, Any] | None]:
    """``[rank] min_relative_evidence``: persistent tracks much fainter than the sortie's strong evidence get
    ``FAINT_CLASS_ID`` (both tables) and go to ``others.*`` (label "faint") next to what the classifier demoted."""
    if rank_params.min_relative_evidence <= 0:
        return observations, summaries, None
    from analyzer.classify.others import faint_rows, other_rows, relabel_tracks, write_others

    faint = faint_tracks(summaries, rank_params)
    relabel_tracks(tmp, observations, faint, FAINT_CLASS_ID)
    keys = pd.MultiIndex.from_frame(faint[["video", "track_id"]])

    def demoted(table: pd.DataFrame) -> pd.DataFrame:
        hit = pd.MultiIndex.from_frame(table[["video", "track_id"]]).isin(keys)
        return table.assign(class_id=table["class_id"].where(~hit, FAINT_CLASS_ID))

    observations, summaries = demoted(observations), demoted(summaries)
    rows = faint_rows(faint, local)
    if classified is not None:
        rows = sorted(other_rows(classified, summaries, local) + rows, key=lambda r: (r["t_start_s"], r["video"]))
    write_others(tmp, rows)
    return (
        observations,
        summaries,
        {
            "class_id": FAINT_CLASS_ID,
            "min_relative_evidence": rank_params.min_relative_evidence,
            "reference_quantile": rank_params.reference_quantile,
            "tracks": [
                {"video": str(r.video), "track_id": int(r.track_id), "relative_evidence": round(r.relative_evidence, 4)}
                for r in faint.itertuples()
            ],
        },
    )


def _run_rules(
    cfg: PipelineConfig, observations: pd.DataFrame, person_ids: pd.DataFrame | None
) -> tuple[list[Any], dict[tuple[str, int], float]]:
    tables = cfg.rules
    if not tables:
        return [], {}
    from analyzer.rules import evaluate_rules, parse_rules, rank_factors

    rules = parse_rules(tables, "rules", base_dir=Path(cfg.source).parent)
    events = evaluate_rules(observations, rules, person_ids=person_ids)
    return events, rank_factors(events)


def _write_media(
    tmp: Path,
    candidates: list[Candidate],
    results: list[VideoResult],
    observations: pd.DataFrame,
    output: OutputParams,
    cfg_source: dict[str, Any],
) -> list[Candidate]:
    if not candidates or not (output.clips or output.thumbnails):
        return candidates
    from dataclasses import replace

    from analyzer.report.clips import render_video_media

    by_name = {r.name: r for r in results}
    media: dict[int, tuple[str, str]] = {}  # rank -> (clip, thumbnail)
    for name in dict.fromkeys(c.video for c in candidates if c.rank <= output.max_clips):
        r = by_name[name]
        mine = [c for c in candidates if c.video == name and c.rank <= output.max_clips]
        done = render_video_media(  # one read of the video for all of its clips
            tmp,
            r.sortie.video,
            mine,
            observations[observations["video"] == name],
            clips=output.clips,
            thumbnails=output.thumbnails,
            max_frames=int(output.clip_max_s * (r.stats.get("fps") or 30.0)),
            pad_s=0.0,  # the candidate's span is already padded by the rank stage
            source_params=cfg_source,
        )
        media.update((c.rank, (m.clip or "", m.thumbnail or "")) for c, m in zip(mine, done, strict=True))
    return [replace(c, clip=media[c.rank][0], thumbnail=media[c.rank][1]) if c.rank in media else c for c in candidates]


def _write_reports(
    tmp: Path, candidates: list[Candidate], results: list[VideoResult], events: list[Any]
) -> None:
    from analyzer.report.geojson import write_candidates_geojson, write_feature_collection
    from analyzer.report.tables import write_candidates_csv

    paths = {r.name: r.flight_path_latlon for r in results}
    write_candidates_geojson(tmp / "candidates.geojson", candidates, paths)
    write_candidates_csv(tmp / "candidates.csv", candidates)
    features = []
    if events:
        from analyzer.rules import events_to_features

        features = events_to_features(events)
    write_feature_collection(tmp / "events.geojson", features, name="events")


def _run_document(
    argv: list[str] | None,
    cfg: PipelineConfig,
    sorties: list[Sortie],
    results: list[VideoResult],
    clock: StageClock,
    mission_clock: dict[str, float],
    started: datetime,
    elapsed_s: float,
    candidates: list[Candidate],
    local: LocalFrame,
) -> dict[str, Any]:
    from analyzer.report.runinfo import describe_inputs

    files = [s.video for s in sorties] + [s.log for s in sorties if s.log is not None]
    return {
        "tool": "mission-analyzer",
        "version": __version__,
        "started_utc": started.isoformat(timespec="seconds"),
        "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "elapsed_s": round(elapsed_s, 3),
        "command": list(argv) if argv is not None else sys.argv,
        "pipeline": {"name": cfg.name, "source": cfg.source, "resolved": cfg.to_dict()},
        "inputs": describe_inputs(files),
        "origin": {"lat_deg": local.origin_lat_deg, "lon_deg": local.origin_lon_deg},
        "videos": [r.stats for r in results],
        "stage_timings": clock.report(),
        "mission_timings_s": {k: round(v, 4) for k, v in mission_clock.items()},
        "candidates": len(candidates),
        "outputs": sorted(
            [
                "candidates.geojson",
                "candidates.csv",
                "events.geojson",
                "detections.parquet",
                "tracks.parquet",
                "telemetry.parquet",
                "run.json",
            ]
            + [c.clip for c in candidates if c.clip]
            + [c.thumbnail for c in candidates if c.thumbnail]
        ),
    }


def candidate_dict(c: Candidate) -> dict[str, Any]:
    return asdict(c)

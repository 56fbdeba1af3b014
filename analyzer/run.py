"""``mission-analyzer run``: every sortie of a mission through the pipeline, then the mission-level stages.

Output directory (written atomically, see :class:`analyzer.report.atomic.OutputDir`)::

    candidates.geojson  candidates.csv  events.geojson  detections.parquet  tracks.parquet  telemetry.parquet
    coverage.geojson  candidates.kml  candidates.gpx  report.html
    reid.parquet (with [reid] on)   clips/rank-NN.mp4   thumbs/rank-NN.png   run.json
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd

from analyzer import __version__
from analyzer.config import PipelineConfig
from analyzer.geo.local import LocalFrame
from analyzer.mission import Sortie
from analyzer.pipeline import (
    StageClock,
    VideoPart,
    VideoResult,
    analyze_sortie,
    flight_log_of,
    mission_frame,
    mission_origin,
)
from analyzer.rank import FAINT_CLASS_ID, RankParams, build_candidates, faint_tracks, summarize_tracks
from analyzer.records import Candidate, PoseSeries
from analyzer.report.output_params import OutputParams
from analyzer.report.sink import ClassOverride, RunSink

log = logging.getLogger(__name__)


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
    area: Path | None = None,
) -> dict[str, Any]:
    """Analyse every sortie and write the run directory; returns the run.json document.

    ``area``: a search-area GeoJSON polygon; coverage.geojson then holds its gaps (:mod:`analyzer.report.coverage`).

    ``workers`` > 1 analyses that many videos at once (:mod:`analyzer.parallel`; the same per-video unit)."""
    from analyzer.report.atomic import OutputDir

    started = datetime.now(UTC)
    t_start = time.perf_counter()
    output: OutputParams = cfg.params("output")
    _check_names(sorties)
    with _collect_warnings() as warnings, OutputDir(out_dir, force=force) as tmp:
        sink = RunSink(tmp)
        local, first_log = _mission_frame(sorties[0], cfg)
        clock = StageClock()
        parts = _analyse_videos(sorties, cfg, camera_spec, local, sink, workers, progress, first_log)
        for part in parts:
            for stage, seconds in part.clock.seconds.items():
                clock.add(stage, seconds)
            clock.frames += part.clock.frames
        results = [p.result for p in parts]
        descriptors = None
        if all(p.descriptors is not None for p in parts):
            from analyzer.reid.collector import CollectedDescriptors

            descriptors = CollectedDescriptors([p.descriptors or {} for p in parts]).descriptors()
        mission = _mission_stages(cfg, sink, results, descriptors, local, output)
        from analyzer.report.field import write_field_outputs, write_report_page

        coverage = write_field_outputs(sink, cfg, mission.candidates, results, local, mission.timings, area)
        elapsed_s = time.perf_counter() - t_start
        run_doc = _run_document(
            argv, cfg, sorties, results, clock, mission.timings, started, elapsed_s, mission.candidates, local
        )
        run_doc["warnings"] = list(warnings)
        run_doc.update(mission.sections)
        write_report_page(sink, cfg, run_doc, coverage)  # before run.json, which hashes it
        sink.write_run_json(run_doc)
        if output.validate:
            from analyzer.report.validate import RUN_MAX_ROWS, validate_output_dir

            problems = validate_output_dir(tmp, max_rows=RUN_MAX_ROWS)
            if problems:
                from analyzer.errors import OutputError

                raise OutputError(out_dir, "output failed schema validation: " + "; ".join(problems[:3]))
    return run_doc


def _mission_frame(sortie: Sortie, cfg: PipelineConfig) -> tuple[LocalFrame, tuple[PoseSeries, str] | None]:
    """The mission's local frame, and the first sortie's log file as parsed for it (handed to that video's
    preparation instead of a second parse; None for a log the video carries)."""
    if sortie.log is None:
        return mission_frame(sortie, cfg), None
    first_log = flight_log_of(sortie, None, cfg.params("telemetry"))
    return LocalFrame(*mission_origin(first_log[0])), first_log


def _check_names(sorties: list[Sortie]) -> None:
    names: set[str] = set()
    for sortie in sorties:
        if sortie.name in names:
            from analyzer.errors import InputError

            raise InputError(sortie.video, f"two sorties named {sortie.name!r}; rename one")
        names.add(sortie.name)


def _analyse_videos(
    sorties: list[Sortie],
    cfg: PipelineConfig,
    camera_spec: str | None,
    local: LocalFrame,
    sink: RunSink,
    workers: int,
    progress: bool,
    first_log: tuple[PoseSeries, str] | None = None,
) -> list[VideoPart]:
    """:func:`analyze_sortie` of every sortie, in order: a plain loop, or Dask's map with ``workers`` > 1.
    ``first_log``: the first sortie's parsed log (the plain loop uses it; the workers parse their own)."""
    if workers > 1 and len(sorties) > 1:
        from analyzer.parallel import analyze_in_parallel

        tasks = [(s, cfg, camera_spec, local, sink.part_dir(k)) for k, s in enumerate(sorties)]
        return analyze_in_parallel(tasks, workers, progress=progress)
    return [
        analyze_sortie(
            s, cfg, camera_spec, local, sink.part_dir(k), progress=progress, flight_log=first_log if k == 0 else None
        )
        for k, s in enumerate(sorties)
    ]


@dataclass(frozen=True)
class MissionResult:
    """What the mission-level stages give the run document."""

    candidates: list[Candidate]
    timings: dict[str, float]
    sections: dict[str, Any]  # run.json's reid / classify / faint sections, where those stages ran


def _mission_stages(
    cfg: PipelineConfig,
    sink: RunSink,
    results: list[VideoResult],
    descriptors: dict[tuple[str, int], Any] | None,
    local: LocalFrame,
    output: OutputParams,
) -> MissionResult:
    """Summaries, re-identification, class overrides, the tables (written once), rules, ranking, media, reports."""
    rank_params = cfg.params("rank")
    timings: dict[str, float] = {}
    sections: dict[str, Any] = {}
    t0 = time.perf_counter()
    observations = sink.read_tracks(len(results))
    camera_enu = {r.name: r.camera_enu for r in results}
    summaries = summarize_tracks(observations, camera_enu, cfg.params("geolocate"))
    timings["summarize"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    person_ids = _relink(cfg, observations, descriptors)
    if descriptors is not None:  # what the relink compared, for evaluate's retrieval scores
        sink.write_reid(descriptors)
    if person_ids is not None:
        ids = person_ids[["video", "track_id", "fragment_id", "person_id"]]
        sections["reid"] = {"persons": int(ids["person_id"].nunique()), "tracks": ids.to_dict("records")}
    timings["reid"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    observations, summaries, overrides = _override_classes(
        cfg, sink, observations, summaries, results, local, person_ids, sections
    )
    timings["classify"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    sink.write_tables(len(results), overrides)  # once, with the final class ids
    timings["tables"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    events, factors = _run_rules(cfg, observations, person_ids)
    timings["rules"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    frame_times = {r.name: r.frame_times_ns for r in results}
    candidates = build_candidates(
        summaries, observations, camera_enu, frame_times, local, rank_params, factors, person_ids
    )
    timings["rank"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    candidates = _write_media(sink, candidates, results, observations, output, cfg.params("source"))
    timings["clips"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    _write_reports(sink, candidates, results, events, local)
    timings["reports"] = time.perf_counter() - t0
    return MissionResult(candidates, timings, sections)


def _relink(
    cfg: PipelineConfig, observations: pd.DataFrame, descriptors: dict[tuple[str, int], Any] | None
) -> pd.DataFrame | None:
    """Person ids per (video, track_id) from re-identification, or None when ``[reid]`` is off."""
    if descriptors is None or observations.empty:
        return None
    from analyzer.reid import relink

    return relink(observations, descriptors, cfg.params("reid").relink)


def _override_classes(
    cfg: PipelineConfig,
    sink: RunSink,
    observations: pd.DataFrame,
    summaries: pd.DataFrame,
    results: list[VideoResult],
    local: LocalFrame,
    person_ids: pd.DataFrame | None,
    sections: dict[str, Any],
) -> tuple[pd.DataFrame, pd.DataFrame, list[ClassOverride]]:
    """The classifier's and the evidence gate's class ids, applied in memory; ``others.*`` written once.
    Returns the relabelled observations and summaries and the overrides for the Parquet tables."""
    rank_params = cfg.params("rank")
    overrides: list[ClassOverride] = []
    rows: list[dict[str, Any]] = []
    classified = _classify(cfg, observations, results, person_ids)
    if classified is not None:
        from analyzer.classify import demote
        from analyzer.classify.features import KEY_COLUMNS
        from analyzer.classify.others import other_rows

        demoted = classified.demoted[list(KEY_COLUMNS)]
        overrides.append(ClassOverride.of_tracks(observations, demoted, classified.class_id))
        observations, summaries = demote(observations, classified), demote(summaries, classified)
        rows = other_rows(classified, summaries, local)
        sections["classify"] = classified.summary()
    if rank_params.min_relative_evidence > 0:
        faint = faint_tracks(summaries, rank_params)
        overrides.append(ClassOverride.of_tracks(observations, faint, FAINT_CLASS_ID))
        observations, summaries = _demoted(observations, faint), _demoted(summaries, faint)
        from analyzer.classify.others import faint_rows, other_rows

        rows = faint_rows(faint, local)
        if classified is not None:  # the classifier's rows again: the summaries now carry the faint class too
            rows = sorted(other_rows(classified, summaries, local) + rows, key=lambda r: (r["t_start_s"], r["video"]))
        sections["faint"] = _faint_section(faint, rank_params)
    if classified is not None or rank_params.min_relative_evidence > 0:
        sink.write_others(rows)
    return observations, summaries, overrides


def _classify(
    cfg: PipelineConfig, observations: pd.DataFrame, results: list[VideoResult], person_ids: pd.DataFrame | None
) -> Any:
    """``[classify]``: which tracks look like animals (None when the stage is off)."""
    from analyzer.classify import run_stage

    geo = cfg.params("geolocate")
    return run_stage(
        cfg.params("classify"),
        cfg.params("detect"),
        observations,
        {r.name: r.camera_enu for r in results},
        {r.name: (r.intrinsics.fx, r.intrinsics.fy) for r in results},
        geo.ground_elevation_m + geo.target_height_m,
        base_dir=Path(cfg.source).parent,
        person_ids=person_ids,
    )


def _demoted(table: pd.DataFrame, faint: pd.DataFrame) -> pd.DataFrame:
    """``table`` with the ``faint`` tracks' class id ``FAINT_CLASS_ID``."""
    keys = pd.MultiIndex.from_frame(faint[["video", "track_id"]])
    hit = pd.MultiIndex.from_frame(table[["video", "track_id"]]).isin(keys)
    return table.assign(class_id=table["class_id"].where(~hit, FAINT_CLASS_ID))


def _faint_section(faint: pd.DataFrame, rank_params: RankParams) -> dict[str, Any]:
    """run.json's ``faint``: ``[rank] min_relative_evidence``'s persistent tracks much fainter than the sortie's
    strong evidence, given ``FAINT_CLASS_ID`` and listed in ``others.*`` (label "faint")."""
    return {
        "class_id": FAINT_CLASS_ID,
        "min_relative_evidence": rank_params.min_relative_evidence,
        "reference_quantile": rank_params.reference_quantile,
        "tracks": [
            {"video": str(r.video), "track_id": int(r.track_id), "relative_evidence": round(r.relative_evidence, 4)}
            for r in faint.itertuples()
        ],
    }


def _run_rules(
    cfg: PipelineConfig, observations: pd.DataFrame, person_ids: pd.DataFrame | None
) -> tuple[list[Any], dict[tuple[str, int], float]]:
    rules = list(cfg.params("rules"))  # parsed (zones loaded) when the pipeline loaded
    if not rules:
        return [], {}
    from analyzer.rules import evaluate_rules, rank_factors

    events = evaluate_rules(observations, rules, person_ids=person_ids)
    return events, rank_factors(events)


def _write_media(
    sink: RunSink,
    candidates: list[Candidate],
    results: list[VideoResult],
    observations: pd.DataFrame,
    output: OutputParams,
    cfg_source: dict[str, Any],
) -> list[Candidate]:
    if not candidates or not (output.clips or output.thumbnails):
        return candidates
    from dataclasses import replace

    from analyzer.report.clips import clip_frame_step, render_video_media

    by_name = {r.name: r for r in results}
    media: dict[int, tuple[str, str]] = {}  # rank -> (clip, thumbnail)
    for name in dict.fromkeys(c.video for c in candidates if c.rank <= output.max_clips):
        r = by_name[name]
        mine = [c for c in candidates if c.video == name and c.rank <= output.max_clips]
        done = render_video_media(  # one read of the video for all of its clips
            sink.root,
            r.sortie.video,
            mine,
            observations[observations["video"] == name],
            clips=output.clips,
            thumbnails=output.thumbnails,
            max_frames=int(output.clip_max_s * (r.stats.get("fps") or 30.0)),
            pad_s=0.0,  # the candidate's span is already padded by the rank stage
            source_params=cfg_source,
            frame_step=clip_frame_step(output.clip_fps, r.stats.get("fps") or 0.0),
        )
        for m in done:
            for written in (m.clip, m.thumbnail):
                if written:
                    sink.record(written)
        media.update((c.rank, (m.clip or "", m.thumbnail or "")) for c, m in zip(mine, done, strict=True))
    return [replace(c, clip=media[c.rank][0], thumbnail=media[c.rank][1]) if c.rank in media else c for c in candidates]


def _write_reports(
    sink: RunSink, candidates: list[Candidate], results: list[VideoResult], events: list[Any], local: LocalFrame
) -> None:
    sink.write_candidates(candidates, {r.name: r.flight_path_latlon for r in results}, local)
    features = []
    if events:
        from analyzer.rules import events_to_features

        features = events_to_features(events)
    sink.write_features("events", features)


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
    }

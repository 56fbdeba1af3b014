"""``mission-analyzer study``: trackers and camera-motion compensation across frame rates and pose noise.

It lives in the simulator's subpackage (the product never imports the simulator; the CLI reaches this
module lazily). Both studies run the whole pipeline on simulated sorties with ground truth and score each run with
:func:`analyzer.evaluation.sortie.evaluate_run` (P/R/F1 at IoU 0.2 of the confirmed tracks' boxes, HOTA):

* ``framerate``: one sortie, analysed at the effective frame rates asked for (``pipeline.frame_stride``: every Nth
  frame, the tracker stepping by the real time between them), for every tracker x CMC combination;
* ``pose-noise``: one sortie per GNSS sigma (and per attitude sigma), same scene and flight (same seed), every
  tracker x CMC combination at the native frame rate, or at the rate given with ``--fps``.

Each is run on every seed of ``--seeds`` (one simulated scene and flight per seed); a cell of the table is the
mean over the seeds with the sample standard deviation beside it (``<metric>_sd``), the per-seed rows are kept
in ``study-seeds.csv``.

The published trends to look for: CMC matters more at low frame rates; pose-based CMC degrades gracefully with
pose noise. The table is printed and written as ``study.csv`` / ``study.json`` in the study folder.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pandas as pd

from analyzer.errors import UsageError

log = logging.getLogger(__name__)

DEFAULT_FPS = (1.0, 3.0, 5.0, 10.0, 15.0)
DEFAULT_GNSS_SIGMAS_M = (0.1, 0.2, 0.3, 0.5)
DEFAULT_ATTITUDE_SIGMAS_DEG = (0.35, 1.0)
DEFAULT_TRACKERS = ("sort", "bytetrack")
DEFAULT_CMC = ("none", "pose-translation", "pose-homography", "fused")
NO_MEDIA = {"clips": False, "thumbnails": False, "validate": False}


@dataclass(frozen=True)
class StudyPlan:
    kind: str  # "framerate" | "pose-noise"
    out: Path
    seeds: tuple[int, ...] = (7,)  # one simulated scene and flight per seed; cells report mean and spread
    duration_s: float = 60.0
    fps_values: tuple[float, ...] = DEFAULT_FPS
    gnss_sigmas_m: tuple[float, ...] = DEFAULT_GNSS_SIGMAS_M
    attitude_sigmas_deg: tuple[float, ...] = DEFAULT_ATTITUDE_SIGMAS_DEG
    trackers: tuple[str, ...] = DEFAULT_TRACKERS
    cmc_modes: tuple[str, ...] = DEFAULT_CMC
    pipeline: str | None = None


def _mission(folder: Path, params: Any) -> Path:
    from analyzer.simulate import simulate_mission

    if not (folder / "mission.json").is_file():
        simulate_mission(folder, params, force=True)
    return folder


def _score(mission: Path, run_dir: Path, cfg_overrides: dict[str, dict[str, Any]], pipeline: str | None) -> dict:
    from analyzer.config import load_pipeline
    from analyzer.evaluation.sortie import evaluate_run
    from analyzer.mission import Sortie
    from analyzer.run import run_mission

    cfg = load_pipeline(pipeline, cfg_overrides)
    run_mission([Sortie(mission / "sortie.mp4", mission / "sortie.SRT")], run_dir, cfg, force=True)
    m = evaluate_run(run_dir, mission / "truth")
    t, k = m["tracked_detection"], m["tracking"] or {}
    return {
        "precision": t["precision"],
        "recall": t["recall"],
        "f1": t["f1"],
        "hota": k.get("hota"),
        "idf1": k.get("idf1"),
        "idsw": k.get("idsw"),
        "persons_found": m["persons_found"],
        "persons_total": m["persons_total"],
        "false_candidates_per_min": m["candidates"]["false_per_flight_minute"],
    }


METRICS = ("precision", "recall", "f1", "hota", "idf1", "idsw", "persons_found", "false_candidates_per_min")


def _overrides(base: dict[str, Any], tracker: str, cmc: str, stride: int) -> dict[str, dict[str, Any]]:
    return {
        "track": {**base, "algorithm": tracker, "cmc": cmc},
        # the study sets the frame rate itself: a pipeline's own analysis_fps (sar-default's 10) is cleared
        "pipeline": {"name": "study", "frame_stride": stride, "analysis_fps": 0.0},
        "output": dict(NO_MEDIA),
    }


def _cells(plan: StudyPlan, native_fps: float) -> list[tuple[dict[str, Any], dict[str, float], int, str]]:
    """Every configuration of the plan: (the table's key columns, simulation changes, frame stride, the name of
    its mission folder)."""
    cells = []
    if plan.kind == "framerate":
        for fps in plan.fps_values:
            stride = max(1, round(native_fps / fps))
            cells += [
                ({"fps": native_fps / stride, "tracker": tracker, "cmc": cmc}, {}, stride, "mission")
                for tracker in plan.trackers
                for cmc in plan.cmc_modes
            ]
    elif plan.kind == "pose-noise":
        # At the native rate consecutive poses barely differ and CMC hardly matters; study pose noise at the
        # lowest rate asked for (``--fps``), where motion compensation carries the tracker.
        stride = max(1, round(native_fps / min(plan.fps_values))) if plan.fps_values != DEFAULT_FPS else 1
        noises = [(g, plan.attitude_sigmas_deg[0]) for g in plan.gnss_sigmas_m]
        noises += [(plan.gnss_sigmas_m[0], a) for a in plan.attitude_sigmas_deg[1:]]
        for gnss, attitude in noises:
            # sigma applies to both parts of the simulated GNSS error: the slowly varying one and the white one
            # (the white part is what differs between consecutive frames, so it is what pose-based CMC feels).
            noise = {
                "gnss_sigma_m": gnss,
                "gnss_white_sigma_m": gnss,
                "attitude_sigma_deg": attitude,
                "attitude_white_sigma_deg": attitude / 3.5,
            }
            key = {"gnss_sigma_m": gnss, "attitude_sigma_deg": attitude, "fps": native_fps / stride}
            cells += [
                ({**key, "tracker": tracker, "cmc": cmc}, noise, stride, f"mission-gnss{gnss:g}w-att{attitude:g}")
                for tracker in plan.trackers
                for cmc in plan.cmc_modes
            ]
    else:
        raise UsageError(f"unknown study {plan.kind!r}; one of framerate, pose-noise")
    return cells


def summarize(per_seed: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """One row per configuration: ``seeds`` (how many), each metric's mean over the seeds and ``<metric>_sd``,
    its sample standard deviation (empty with one seed)."""
    grouped = per_seed.groupby(keys, sort=False)
    mean = grouped[list(METRICS)].mean()
    sd = grouped[list(METRICS)].std(ddof=1).add_suffix("_sd")
    columns = [c for m in METRICS for c in (m, f"{m}_sd")]
    table = pd.concat([grouped.size().rename("seeds"), mean, sd], axis=1)[["seeds", *columns]]
    return table.reset_index()


def run_study(plan: StudyPlan) -> pd.DataFrame:
    """Run every configuration of the plan on every seed; returns the per-configuration table (mean and spread
    over the seeds), written to the study folder as ``study.csv`` / ``study.json`` with the per-seed rows in
    ``study-seeds.csv``."""
    from analyzer.config import load_pipeline
    from analyzer.simulate import SimulationParams

    if not plan.seeds:
        raise UsageError("a study needs at least one seed")
    plan.out.mkdir(parents=True, exist_ok=True)
    base_track = load_pipeline(plan.pipeline).table("track")
    cells = _cells(plan, SimulationParams().fps)
    rows: list[dict[str, Any]] = []
    for seed in plan.seeds:
        base = SimulationParams(seed=seed, duration_s=plan.duration_s)
        for key, noise, stride, folder in cells:
            label = "-".join(f"{v:g}" if isinstance(v, float) else str(v) for v in key.values())
            mission = _mission(plan.out / f"s{seed}" / folder, replace(base, **noise))
            run_dir = plan.out / "runs" / f"s{seed}-{label}-stride{stride}"
            overrides = _overrides(base_track, key["tracker"], key["cmc"], stride)
            rows.append({"seed": seed, **key, **_score(mission, run_dir, overrides, plan.pipeline)})
            log.info("%s", rows[-1])
    per_seed = pd.DataFrame(rows)
    per_seed.to_csv(plan.out / "study-seeds.csv", index=False)
    table = summarize(per_seed, list(cells[0][0]))
    table.to_csv(plan.out / "study.csv", index=False)
    records = json.loads(table.to_json(orient="records"))
    (plan.out / "study.json").write_text(json.dumps(records, indent=2) + "\n")
    return table


def format_study(table: pd.DataFrame) -> str:
    return table.to_string(index=False, float_format=lambda v: f"{v:.3f}", na_rep="-")

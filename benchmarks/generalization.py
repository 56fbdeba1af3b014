"""Generalization benchmark: every shipped pipeline on a grid of simulated sorties it was not tuned on.

The grid crosses flight altitude, camera view (near-nadir / oblique), ground texture and warm clutter, plus
the altitudes and views by day (persons of HIT-UAV's day contrast, about half the night's); each
cell is rendered twice, with a *fit* seed and a *test* seed (different scene, flight start, HFOV draw and
sensor noise). The fit sorties are the only ones any threshold, weight or gate of a shipped pipeline may be
chosen on (``tools/fit_decisions.py`` reads their runs); the test sorties are reported as they come out.

Per sortie (``mission-analyzer evaluate``, match radius 5 m): persons found among the persons in view for at
least ``--min-visible-s`` seconds, false candidates per flight minute, duplicates (a person reported twice) and
the median geolocation error. Per split and pipeline the totals: recall over all eligible persons pooled,
false candidates per flight minute pooled over all flight time.

    .venv/bin/python benchmarks/generalization.py --out out/generalization            # both splits, all pipelines
    .venv/bin/python benchmarks/generalization.py --out out/gen --split test --pipelines sar-default
    .venv/bin/python benchmarks/generalization.py --out out/gen --list                   # the grid, nothing run

Missions are rendered once into ``OUT/missions/`` and reused; runs go to ``OUT/runs/<pipeline>/``; the per-sortie
rows to ``OUT/<split>-sorties.csv`` and the summary to ``OUT/summary.json`` / ``OUT/summary.md``.
Wall time on the 2-core development machine: ~25 s per sortie to render, 8-25 s per sortie and pipeline to run.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

log = logging.getLogger("generalization")

MATCH_RADIUS_M = 5.0
MIN_VISIBLE_S = 2.0
DURATION_S = 30.0
PIPELINES = ("sar-default", "sar-learned", "sar-cascade")
FIT_SEED_BASE, TEST_SEED_BASE = 1000, 2000
HFOV_CHOICES_DEG = (30.0, 40.0, 50.0, 60.0)

# Each factor's levels -> changes to SimulationParams. A level the simulator cannot render is a KeyError here.
ALTITUDES_M = (35.0, 50.0, 70.0, 100.0)
VIEWS = {
    "nadir": {"gimbal_pitch_min_deg": -90.0, "gimbal_pitch_max_deg": -80.0},
    "oblique": {"gimbal_pitch_min_deg": -70.0, "gimbal_pitch_max_deg": -45.0},
}
GROUNDS = {
    "meadow": {"ground_texture": "meadow", "ground_texture_gain": 1.0, "n_paths": 2},
    # median texture ~6-7 levels at person scale: HIT-UAV's 4.5-5.9, a little rougher
    "textured": {"ground_texture": "measured", "ground_texture_gain": 1.25, "n_paths": 4},
}
CLUTTER = {
    "sparse": {"n_rocks": 15, "n_animals": 1, "n_canopy": 4, "clutter_warmth": 0.5},
    "dense": {"n_rocks": 60, "n_animals": 3, "n_canopy": 10, "clutter_warmth": 1.1},
}
# Every sortie, whatever its cell: persons at HIT-UAV's measured contrast over their local ground (not the demo's
# "always the hottest"), and a sensor that misbehaves as real ones do. Flat ground (terrain is issue 11's study).
REALISM = {
    "person_contrast": "measured",
    "noise_sigma_levels": 2.0,
    "agc_jump_rate_hz": 0.05,
    "motion_blur_px": 1.0,
    "nuc_drift_levels": 3.0,
}
# (ground, clutter) pairs crossed with altitude x view: 4 x 2 x 3 = 24 cells per split
GROUND_CLUTTER = (("meadow", "sparse"), ("textured", "sparse"), ("textured", "dense"))
# ... then the same altitude x view on textured, sparse ground by day (cells 24-31): persons and ground texture
# drawn from HIT-UAV's day frames (person contrast median 50 levels against 89 over all frames; rougher ground).
# The first 24 draw from all frames (70 % night). Added after the first 24 were fitted on; their seeds unchanged.
DAY_GROUND_CLUTTER = ("textured", "sparse")
# Textured ground varies around the persons as much as HIT-UAV's does (local SNR, docs/simulator.md) since
# 2026-12-22 (session 13); every figure before came from sorties without it (``--surround-texture-gain 0``).
SURROUND_TEXTURE_GAIN = 1.0


@dataclass(frozen=True)
class Cell:
    altitude_m: float
    view: str
    ground: str
    clutter: str
    daylight: str = "all"  # SimulationParams.daylight: which HIT-UAV frames persons and texture are drawn from

    @property
    def name(self) -> str:
        light = "" if self.daylight == "all" else f"-{self.daylight}"
        return f"a{self.altitude_m:g}-{self.view}-{self.ground}-{self.clutter}{light}"


def grid() -> list[Cell]:
    """32 cells: altitude x view x (ground, clutter) over all frames' statistics, then altitude x view by day."""
    cells = [Cell(a, v, g, c) for a, v, (g, c) in itertools.product(ALTITUDES_M, VIEWS, GROUND_CLUTTER)]
    cells += [Cell(a, v, *DAY_GROUND_CLUTTER, daylight="day") for a, v in itertools.product(ALTITUDES_M, VIEWS)]
    return cells


def seed_of(split: str, index: int) -> int:
    return (FIT_SEED_BASE if split == "fit" else TEST_SEED_BASE) + index


def simulation_params(
    cell: Cell, split: str, index: int, duration_s: float, surround: float = SURROUND_TEXTURE_GAIN
) -> Any:
    """The sortie of ``cell`` in ``split``: the cell's factors, and the seed's own HFOV and scene; textured
    ground with ``surround`` x HIT-UAV's variability around persons (``SimulationParams.surround_texture_gain``)."""
    from analyzer.simulate import SimulationParams

    seed = seed_of(split, index)
    hfov = HFOV_CHOICES_DEG[(index + seed // 1000) % len(HFOV_CHOICES_DEG)]  # fit and test differ per cell
    changes: dict[str, Any] = {
        "seed": seed,
        "duration_s": duration_s,
        "altitude_m": cell.altitude_m,
        "hfov_deg": hfov,
        **REALISM,
        **VIEWS[cell.view],
        **GROUNDS[cell.ground],
        **CLUTTER[cell.clutter],
        "daylight": cell.daylight,
    }
    if cell.ground == "textured":
        changes["surround_texture_gain"] = surround
    if cell.view == "oblique" and hfov > 50:  # keep the top image row off the horizon (simulator's limit)
        changes["gimbal_pitch_max_deg"] = -55.0
    return SimulationParams().replace(**changes)


def render(mission_dir: Path, params: Any) -> Path:
    from analyzer.simulate import simulate_mission

    if not (mission_dir / "mission.json").is_file():
        simulate_mission(mission_dir, params, force=True)
    return mission_dir


def eligible_persons(truth_dir: Path, fps: float, min_visible_s: float) -> set[int]:
    from analyzer.evaluation.sortie import persons_in_view

    persons = persons_in_view(pd.read_csv(truth_dir / "persons.csv"), fps, min_visible_s)
    return set(persons["person_id"].astype(int))


def score_sortie(mission: Path, pipeline: str, run_dir: Path, min_visible_s: float) -> dict[str, Any]:
    """Run ``pipeline`` on one mission (no clips) and score it against the truth."""
    from analyzer.config import load_pipeline
    from analyzer.evaluation.sortie import evaluate_run
    from analyzer.mission import Sortie
    from analyzer.run import run_mission

    manifest = json.loads((mission / "mission.json").read_text())
    if not (run_dir / "metrics.json").is_file():
        cfg = load_pipeline(pipeline, {"output": {"clips": False, "thumbnails": False, "validate": False}})
        # the camera a user would give: the sortie's HFOV (an SRT does not carry it), no lens model
        camera = f"hfov={manifest['camera']['hfov_deg']:.6f}"
        run_mission([Sortie(mission / "sortie.mp4", mission / "sortie.SRT")], run_dir, cfg, camera_spec=camera,
                    force=True)
        evaluate_run(run_dir, mission / "truth", match_radius_m=MATCH_RADIUS_M)
    m = json.loads((run_dir / "metrics.json").read_text())
    wanted = eligible_persons(mission / "truth", float(manifest["fps"]), min_visible_s)
    found = [p for p in m["persons"] if p["person_id"] in wanted and p["found"]]
    errors = [p["error_m"] for p in found if p["error_m"] is not None]
    c = m["candidates"]
    return {
        "persons_eligible": len(wanted),
        "persons_found": len(found),
        "false_candidates": c["false"],
        "duplicates": c["duplicate"],
        "flight_minutes": c["flight_minutes"],
        "median_error_m": float(pd.Series(errors).median()) if errors else math.nan,
        "errors_m": errors,
    }


def summarize(rows: pd.DataFrame) -> dict[str, Any]:
    """Pooled figures of one split x pipeline."""
    eligible = int(rows["persons_eligible"].sum())
    minutes = float(rows["flight_minutes"].sum())
    errors = [e for es in rows["errors_m"] for e in es]
    return {
        "sorties": len(rows),
        "persons_eligible": eligible,
        "persons_found": int(rows["persons_found"].sum()),
        "recall": round(rows["persons_found"].sum() / eligible, 4) if eligible else None,
        "false_per_flight_minute": round(rows["false_candidates"].sum() / minutes, 3) if minutes else None,
        "duplicates": int(rows["duplicates"].sum()),
        "median_error_m": round(float(pd.Series(errors).median()), 3) if errors else None,
        "p90_error_m": round(float(pd.Series(errors).quantile(0.9)), 3) if errors else None,
    }


def run_split(args: argparse.Namespace, split: str, pipelines: list[str]) -> pd.DataFrame:
    rows = []
    for index, cell in enumerate(grid()):
        if args.cells and index not in args.cells:
            continue
        params = simulation_params(cell, split, index, args.duration, args.surround_texture_gain)
        mission = render(args.out / "missions" / split / cell.name, params)
        for pipeline in pipelines:
            tag = Path(pipeline).stem
            run_dir = args.out / "runs" / tag / split / cell.name
            row = {"split": split, "pipeline": tag, "cell": cell.name, "seed": params.seed,
                   "altitude_m": cell.altitude_m, "view": cell.view, "ground": cell.ground,
                   "clutter": cell.clutter, "daylight": cell.daylight, "hfov_deg": params.hfov_deg,
                   **score_sortie(mission, pipeline, run_dir, args.min_visible_s)}
            log.info("%s %s %s: %d/%d found, %d false, %d dup", split, tag, cell.name, row["persons_found"],
                     row["persons_eligible"], row["false_candidates"], row["duplicates"])
            rows.append(row)
    table = pd.DataFrame(rows)
    table.drop(columns=["errors_m"]).to_csv(args.out / f"{split}-sorties.csv", index=False)
    return table


def markdown(summary: dict[str, dict[str, dict[str, Any]]]) -> str:
    lines = ["| split | pipeline | sorties | persons found | recall | false / flight min | duplicates | "
             "median error m | p90 error m |", "|---|---|---|---|---|---|---|---|---|"]
    for split, by_pipeline in summary.items():
        for pipeline, s in by_pipeline.items():
            lines.append(
                f"| {split} | {pipeline} | {s['sorties']} | {s['persons_found']}/{s['persons_eligible']} | "
                f"{s['recall']} | {s['false_per_flight_minute']} | {s['duplicates']} | {s['median_error_m']} | "
                f"{s['p90_error_m']} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--split", choices=("fit", "test", "both"), default="both")
    ap.add_argument("--pipelines", nargs="+", default=list(PIPELINES), help="names or TOML paths")
    ap.add_argument("--duration", type=float, default=DURATION_S, help="seconds per sortie")
    ap.add_argument("--min-visible-s", type=float, default=MIN_VISIBLE_S)
    ap.add_argument(
        "--surround-texture-gain", type=float, default=SURROUND_TEXTURE_GAIN,
        help="textured ground's variability around persons, x HIT-UAV's (0: the sorties before 2026-12-22 s13)",
    )
    ap.add_argument("--cells", type=int, nargs="*", default=[], help="only these cell indices (0..31; --list)")
    ap.add_argument("--list", action="store_true", help="print the grid and exit")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("analyzer").setLevel(logging.ERROR)
    if args.list:
        for split in ("fit", "test"):
            for i, cell in enumerate(grid()):
                p = simulation_params(cell, split, i, args.duration, args.surround_texture_gain)
                print(i, split, cell.name, "seed", p.seed, "hfov", p.hfov_deg)
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    splits = ["fit", "test"] if args.split == "both" else [args.split]
    summary: dict[str, dict[str, dict[str, Any]]] = {}
    for split in splits:
        table = run_split(args, split, args.pipelines)
        summary[split] = {p: summarize(g) for p, g in table.groupby("pipeline", sort=False)}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (args.out / "summary.md").write_text(markdown(summary))
    print(markdown(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""SORT vs ByteTrack vs BoostTrack on simulated sorties: ``python benchmarks/compare_trackers.py --out DIR``.

Each seed is one simulated sortie (``--duration`` s, 30 frames/s); each tracker variant runs ``sar-default`` with
only its ``[track]`` keys changed (no clips), and ``evaluate`` scores it. Writes ``DIR/trackers-per-seed.csv`` and
prints the per-seed rows and the mean over the seeds. The variants that use weak detections (ByteTrack, DLO/DUO)
are fed the detector's output down to ``[track] detection_floor`` (:mod:`analyzer.track.feed`); the detections
scored as "detector" stay those of ``[detect] score_threshold``.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import pandas as pd

from analyzer.config import load_pipeline
from analyzer.evaluation.sortie import evaluate_run
from analyzer.mission import Sortie
from analyzer.run import run_mission
from analyzer.simulate import SimulationParams, simulate_mission

BOOST = {"boost_dlo": True, "boost_duo": True}
HIGH_06 = {"algorithm": "bytetrack", "high_score": 0.6, "new_track_score": 0.6}
VARIANTS = {
    "sort": {},  # sar-default's tracker
    "sort+boost": dict(BOOST),
    "bytetrack": {"algorithm": "bytetrack"},  # high_score 0.5, low = min_score, new tracks 0.6
    "bytetrack+boost": {"algorithm": "bytetrack", **BOOST},
    # weak persons (score ~0.2) can still start tracks; only 0.1-0.2 goes to the second stage
    "bytetrack-high0.2": {"algorithm": "bytetrack", "high_score": 0.2, "new_track_score": 0.2},
    # with --detect-score-threshold 0.6: the first stage gets exactly what is reported (SORT's detections)
    "bytetrack-high0.6": HIGH_06,
    "bytetrack-high0.6+boost": {**HIGH_06, **BOOST},
    "sort-min0.6+boost": {"min_score": 0.6, **BOOST},  # SORT's own stage keeps the reported detections
}
DEFAULT_VARIANTS = ("sort", "sort+boost", "bytetrack", "bytetrack+boost")


def score(run_dir: Path, mission: Path) -> dict[str, float]:
    m = evaluate_run(run_dir, mission / "truth")
    t, k, a = m["tracked_detection"], m["tracking"], m.get("tracking_after_reid") or {}
    return {
        "P": t["precision"],
        "R": t["recall"],
        "F1": t["f1"],
        "HOTA": k["hota"],
        "IDF1": k["idf1"],
        "IDSW": k["idsw"],
        "track_ids": k["num_pred_ids"],
        "HOTA_person": a.get("hota"),
        "IDF1_person": a.get("idf1"),
        "persons_found": m["persons_found"],
        "false_candidates": m["candidates"]["false"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[7, 11, 13, 17])
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--detect-score-threshold", type=float, default=None, help="[detect] score_threshold for all")
    ap.add_argument("--track-min-score", type=float, default=None, help="[track] min_score for all variants")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    rows = []
    for seed in args.seeds:
        mission = args.out / f"mission-s{seed}"
        if not (mission / "mission.json").is_file():
            simulate_mission(mission, SimulationParams(seed=seed, duration_s=args.duration), force=True)
        for name in args.variants:
            track = {} if args.track_min_score is None else {"min_score": args.track_min_score}
            overrides = {"track": {**track, **VARIANTS[name]}, "output": {"clips": False, "thumbnails": False}}
            if args.detect_score_threshold is not None:
                overrides["detect"] = {"score_threshold": args.detect_score_threshold}
            run_dir = args.out / "runs" / f"{name}-s{seed}"
            sortie = Sortie(mission / "sortie.mp4", mission / "sortie.SRT")
            run_mission([sortie], run_dir, load_pipeline(None, overrides), force=True)
            rows.append({"tracker": name, "seed": seed, **score(run_dir, mission)})
    table = pd.DataFrame(rows)
    table.to_csv(args.out / "trackers-per-seed.csv", index=False)
    print(table.to_string(index=False))
    mean = table.drop(columns="seed").groupby("tracker", sort=False).mean()
    print(mean.round(4).to_string())


if __name__ == "__main__":
    main()

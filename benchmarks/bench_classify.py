"""The object classifier's effect on whole sorties: each mission analysed with ``[classify]`` off and on (the same
code and pipeline otherwise), both runs scored by ``mission-analyzer evaluate``; per-frame cost of the stage.

    python benchmarks/bench_classify.py --work /tmp/bench-classify --demo 7 11 --mixed 140 141 142 \\
        --out docs/measurements/classify-sorties.json

``--demo N``: the demo mission's parameters (90 s, 7 persons, 3 deer, 30 rocks) with seed N; ``--mixed N``: the
fit tool's mixed-clutter 60 s missions (``tools/fit_object_classifier.py mission_params``) — seeds never fitted on.
Also counts the false-positive person detections per truth kind (on animals, on rocks, elsewhere).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

from fit_object_classifier import _truth_boxes, mission_params  # noqa: E402

from analyzer.boxes import box_iou  # noqa: E402
from analyzer.config import load_pipeline  # noqa: E402
from analyzer.evaluation.sortie import CONFIDENCE_THRESHOLD, PERSON_CLASS_ID, evaluate_run  # noqa: E402
from analyzer.mission import discover_sorties  # noqa: E402
from analyzer.run import run_mission  # noqa: E402
from analyzer.simulate import SimulationParams, simulate_mission  # noqa: E402


def false_positives_by_kind(run_dir: Path, truth: Path) -> dict[str, int]:
    """Person detections (score >= 0.2) matching no person at IoU 0.2, by the clutter they overlap (IoU >= 0.1)."""
    dets = pd.read_parquet(run_dir / "detections.parquet")
    dets = dets[(dets["class_id"] == PERSON_CLASS_ID) & (dets["score"] >= CONFIDENCE_THRESHOLD)]
    boxes = _truth_boxes(truth)
    by_frame = {f: g for f, g in boxes.groupby("frame")}
    counts = {"animal": 0, "rock": 0, "elsewhere": 0}
    cols = ["x1", "y1", "x2", "y2"]
    for frame, g in dets.groupby("frame"):
        t = by_frame.get(frame)
        if t is None:
            counts["elsewhere"] += len(g)
            continue
        persons, clutter = t[t["kind"] == "person"], t[t["kind"] != "person"]
        on_person = (box_iou(g[cols], persons[cols]) >= 0.2).any(axis=1) if len(persons) else np.zeros(len(g), bool)
        iou = box_iou(g[cols], clutter[cols])
        for k in np.flatnonzero(~on_person):
            if iou.shape[1] and iou[k].max() >= 0.1:
                counts[str(clutter["kind"].iloc[int(iou[k].argmax())])] += 1
            else:
                counts["elsewhere"] += 1
    return counts


def summary(metrics: dict[str, Any], run: dict[str, Any], fp: dict[str, int]) -> dict[str, Any]:
    det, trk, cand = metrics["detection"], metrics["tracked_detection"], metrics["candidates"]
    classify = run.get("classify")
    frames = run["stage_timings"]["frames"]
    seconds = run["mission_timings_s"].get("classify")
    return {
        "detector_p_r_f1": [det["precision"], det["recall"], det["f1"]],
        "tracks_p_r_f1": [trk["precision"], trk["recall"], trk["f1"]],
        "persons_found": f"{metrics['persons_found']}/{metrics['persons_total']}",
        "candidates": {k: cand[k] for k in ("total", "true", "duplicate", "false", "false_per_flight_minute")},
        "hota": metrics["tracking"].get("hota"),
        "false_positive_person_detections": fp,
        "demoted": None if classify is None else classify["demoted_by_label"],
        "classify_ms_per_frame": None if seconds is None else round(1000 * seconds / frames, 3),
    }


def one(work: Path, name: str, params: SimulationParams) -> dict[str, Any]:
    mission = simulate_mission(work / f"mission-{name}", params, force=True)
    out: dict[str, Any] = {"seed": params.seed, "duration_s": params.duration_s}
    for label, enabled in (("classify_off", False), ("classify_on", True)):
        cfg = load_pipeline(None, overrides={"classify": {"enabled": enabled}, "output": {"clips": False}})
        run_dir = work / f"run-{name}-{label}"
        run = run_mission(discover_sorties(mission.video), run_dir, cfg, force=True, argv=[])
        metrics = evaluate_run(run_dir, mission.truth_dir)
        out[label] = summary(metrics, run, false_positives_by_kind(run_dir, mission.truth_dir))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--demo", type=int, nargs="*", default=[7, 11], help="seeds of the demo mission")
    ap.add_argument("--mixed", type=int, nargs="*", default=[], help="seeds of the fit tool's mixed missions")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    results = {}
    for seed in args.demo:
        results[f"demo-{seed}"] = one(args.work, f"demo-{seed}", SimulationParams(seed=seed))
        print(json.dumps({f"demo-{seed}": results[f"demo-{seed}"]}), flush=True)
    for seed in args.mixed:
        results[f"mixed-{seed}"] = one(args.work, f"mixed-{seed}", mission_params(seed, 60.0))
        print(json.dumps({f"mixed-{seed}": results[f"mixed-{seed}"]}), flush=True)
    if args.out:
        args.out.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

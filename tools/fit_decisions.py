"""Choose the track-level decision thresholds on the generalization benchmark's *fit* runs, and only there.

    python tools/fit_decisions.py --runs out/generalization/runs/hs-nogate/fit \
        --missions out/generalization/missions/fit [--max-false-per-min 1.0]

The runs must have been made with the decisions off (``[rank] min_relative_evidence = 0``, ``min_score = 0``;
``[classify] enabled = false``), so every persistent place is a candidate. Each candidate is labelled against
the truth as the benchmark does (persons in view >= 2 s, Hungarian assignment within 5 m; a second candidate on a
found person is a duplicate, the rest are false). Then each gate is swept over a grid, alone:

* ``min_score``: the candidate's score (the rank stage's evidence score, absolute);
* ``min_mean_confidence``: the mean detector score of the candidate's tracks (absolute);
* ``min_relative_evidence``: mean confidence over the sortie's 90th percentile (``--reference-quantile``; relative
  to the sortie's strongest places, as the rank stage's gate of that name; approximated here at the candidate level).

For each value: persons found (pooled over the fit sorties), false candidates per flight minute (pooled), and
duplicates. The chosen value is the one of most utility, ``persons found - false_cost x false candidates`` with
``--false-cost`` (default 0.1: a ground team checking ten false places costs as much as one missed person; state
yours). A hard bound (``--max-false-per-min``) alone picks absurd points where warm clutter is as warm as the
persons (on the fit set: 3 of 51 persons within 1 false/min), so it is only reported beside the choice.
Prints a table and the choice; ``--json`` writes both. Beside them, the quality of the ranked list itself (average
precision of the candidate order, persons in the first 10), which no gate changes: it compares detectors'
evidence as a ranking.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

MATCH_RADIUS_M = 5.0
MIN_VISIBLE_S = 2.0
REFERENCE_QUANTILE = 0.9
GRIDS = {
    "min_score": np.round(np.arange(0.0, 0.96, 0.05), 2),
    "min_mean_confidence": np.round(np.arange(0.0, 0.96, 0.05), 2),
    "min_relative_evidence": np.round(np.arange(0.0, 1.01, 0.05), 2),
}


def labelled_candidates(
    run_dir: Path, mission: Path, reference_quantile: float = REFERENCE_QUANTILE
) -> tuple[pd.DataFrame, int, float]:
    """The run's candidates with ``dist`` (metres to each person in view, as ``evaluate`` places a walker) and
    ``relative_evidence``; the number of persons in view and the flight minutes."""
    from analyzer.evaluation.sortie import persons_in_view, truth_position
    from analyzer.geo.local import geodesic_distance_m

    manifest = json.loads((mission / "mission.json").read_text())
    persons = persons_in_view(pd.read_csv(mission / "truth" / "persons.csv"), float(manifest["fps"]), MIN_VISIBLE_S)
    tracks_path = mission / "truth" / "persons_track.csv"
    tracks = {} if not tracks_path.is_file() else dict(iter(pd.read_csv(tracks_path).groupby("person_id")))
    cands = pd.read_csv(run_dir / "candidates.csv")
    dist = np.full((len(cands), len(persons)), np.inf)
    for i, c in enumerate(cands.itertuples()):
        for j, p in enumerate(persons.itertuples()):
            lat, lon = truth_position(p, tracks.get(p.person_id), c.t_start_s, c.t_end_s)
            dist[i, j] = geodesic_distance_m(c.lat_deg, c.lon_deg, lat, lon)
    cands["dist"] = [list(row) for row in dist] if len(persons) else [[] for _ in range(len(cands))]
    q = cands["mean_confidence"].quantile(reference_quantile) if len(cands) else 1.0
    cands["relative_evidence"] = cands["mean_confidence"] / max(float(q), 1e-9)
    minutes = float(manifest["duration_s"]) / 60.0
    return cands, len(persons), minutes


def outcome(cands: pd.DataFrame, n_persons: int) -> tuple[int, int, int]:
    """(found, duplicates, false) of the candidates that pass a gate."""
    if cands.empty:
        return 0, 0, 0
    dist = np.array(cands["dist"].tolist(), float).reshape(len(cands), n_persons)
    if n_persons == 0:
        return 0, 0, len(cands)
    gated = np.where(dist <= MATCH_RADIUS_M, dist, 1e9)
    rows, cols = linear_sum_assignment(gated)
    found = int((gated[rows, cols] < 1e9).sum())
    near = int((dist <= MATCH_RADIUS_M).any(axis=1).sum())
    return found, near - found, len(cands) - near


def sweep(sorties: list[tuple[pd.DataFrame, int, float]]) -> pd.DataFrame:
    rows = []
    minutes = sum(m for _, _, m in sorties)
    persons = sum(n for _, n, _ in sorties)
    for gate, grid in GRIDS.items():
        column = {"min_score": "score", "min_mean_confidence": "mean_confidence"}.get(gate, "relative_evidence")
        for value in grid:
            found = dup = false = 0
            for cands, n, _ in sorties:
                f, d, x = outcome(cands[cands[column] >= value], n)
                found, dup, false = found + f, dup + d, false + x
            rows.append({"gate": gate, "value": float(value), "persons_found": found, "persons": persons,
                         "recall": round(found / persons, 4) if persons else None, "duplicates": dup,
                         "false_per_min": round(false / minutes, 3)})
    return pd.DataFrame(rows)


def ranked_list_quality(sorties: list[tuple[pd.DataFrame, int, float]], top: int = 10) -> dict:
    """How well the candidate *order* serves a ground team reading the list from the top, with no gate: per
    sortie, candidates in rank order, each a hit when it lies within 5 m of a person not yet found (nearest
    first); average precision over the persons in view (misses count as 0) and the persons found in the first
    ``top``, pooled over the sorties (AP: mean over sorties)."""
    aps, in_top, persons = [], 0, 0
    for cands, n, _ in sorties:
        persons += n
        if n == 0:
            continue
        ordered = cands.sort_values("rank")
        found: set[int] = set()
        precisions = []
        for k, dist in enumerate(ordered["dist"], start=1):
            d = np.asarray(dist, float)
            d[list(found)] = np.inf
            if len(d) and d.min() <= MATCH_RADIUS_M:
                found.add(int(d.argmin()))
                precisions.append(len(found) / k)
                in_top += int(k <= top)
        aps.append(sum(precisions) / n)
    return {"mean_ap": round(float(np.mean(aps)), 4) if aps else None, f"found_in_top_{top}": in_top,
            "persons": persons}


def choose(table: pd.DataFrame, max_false_per_min: float, false_cost: float, minutes: float) -> dict:
    """The value of most utility (persons found - ``false_cost`` x false candidates); beside it, for reference,
    the most persons any value finds within ``max_false_per_min``."""
    utility = table["persons_found"] - false_cost * table["false_per_min"] * minutes
    ranked = table.assign(utility=utility.round(3)).sort_values(["utility", "false_per_min"], ascending=[False, True])
    best = ranked.iloc[0].to_dict()
    within = table[table["false_per_min"] <= max_false_per_min]
    best["most_found_within_false_bound"] = int(within["persons_found"].max()) if len(within) else 0
    best["rule"] = f"most persons found - {false_cost:g} x false candidates"
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=Path, required=True, help="folder of fit runs, one per cell")
    ap.add_argument("--missions", type=Path, required=True, help="folder of the fit missions, same cell names")
    ap.add_argument("--max-false-per-min", type=float, default=1.0)
    ap.add_argument("--false-cost", type=float, default=0.1, help="missed persons one false candidate costs")
    ap.add_argument("--reference-quantile", type=float, default=REFERENCE_QUANTILE,
                    help="the relative gate's reference, as [rank] reference_quantile (sar-default: 0.75)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    if "test" in args.runs.parts or "test" in args.missions.parts:
        raise SystemExit("decisions are chosen on the fit split only")
    sorties = [labelled_candidates(run, args.missions / run.name, args.reference_quantile)
               for run in sorted(args.runs.iterdir()) if (run / "candidates.csv").is_file()]
    table = sweep(sorties)
    best = choose(table, args.max_false_per_min, args.false_cost, sum(m for _, _, m in sorties))
    print(table.to_string(index=False))
    ranking = ranked_list_quality(sorties)
    print(f"\n{len(sorties)} fit sorties; chosen: {best}\nranked list, no gate: {ranking}")
    if args.json:
        out = {"sweep": table.to_dict("records"), "chosen": best, "ranking": ranking}
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Where the persons a pipeline missed were lost: never tracked, tracked but placed elsewhere, or beside a candidate.

    python tools/missed_persons.py --runs RUNS --missions MISSIONS [--min-visible-s 2] [--track-radius 3]

RUNS: one run folder per sortie (``benchmarks/generalization.py``'s ``OUT/runs/<pipeline>/<split>``, each evaluated:
``metrics.json``); MISSIONS: the rendered sorties of the same names (``OUT/missions/<split>``). For each person in
view >= ``--min-visible-s`` that the run did not find: its matched track observations within ``--track-radius`` m of
the person's truth position (a person who walks is judged at the position ``persons.csv`` gives), how many of them
were confirmed, their mean score, which candidate holds those tracks and how far that candidate lies from the person,
and the nearest candidate. The summary counts the three ways of losing a person. A study aid: nothing is chosen here.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]
from generalization import MATCH_RADIUS_M, MIN_VISIBLE_S, eligible_persons  # noqa: E402

from analyzer.geo.local import LocalFrame  # noqa: E402


def metres_from(local: LocalFrame, lat: pd.Series, lon: pd.Series) -> np.ndarray:
    """Distances (m, on the ground) of the points ``(lat, lon)`` from ``local``'s origin."""
    enu = local.to_enu(np.asarray(lat, np.float64), np.asarray(lon, np.float64)).reshape(-1, 3)
    return np.hypot(enu[:, 0], enu[:, 1])


def missed_in_sortie(run: Path, mission: Path, min_visible_s: float, radius_m: float) -> list[dict]:
    manifest = json.loads((mission / "mission.json").read_text())
    wanted = eligible_persons(mission / "truth", float(manifest["fps"]), min_visible_s)
    metrics = json.loads((run / "metrics.json").read_text())
    persons = pd.read_csv(mission / "truth" / "persons.csv").set_index("person_id")
    obs = pd.read_parquet(run / "tracks.parquet")
    obs = obs[obs["matched"] & obs["lat_deg"].notna()]
    cands = pd.read_csv(run / "candidates.csv")
    rows = []
    for p in metrics["persons"]:
        if p["person_id"] not in wanted or p["found"]:
            continue
        truth = persons.loc[p["person_id"]]
        at_person = LocalFrame(float(truth["lat_deg"]), float(truth["lon_deg"]))
        near = obs[metres_from(at_person, obs["lat_deg"], obs["lon_deg"]) <= radius_m]
        cand_m = metres_from(at_person, cands["lat_deg"], cands["lon_deg"])
        holds = [i for i, ids in enumerate(cands["track_ids"].astype(str))
                 if set(near["track_id"].astype(str)) & set(ids.split(";"))]  # fmt: skip
        rows.append({
            "sortie": run.name, "person_id": p["person_id"], "posture": truth["posture"],
            "under_canopy": int(truth["under_canopy"]), "near_obs": len(near),
            "confirmed_obs": int(near["confirmed"].sum()),
            "mean_score": round(float(near["score"].mean()), 3) if len(near) else None,
            "holding_candidate_m": round(float(cand_m[holds].min()), 1) if holds else None,
            "nearest_candidate_m": round(float(cand_m.min()), 1) if len(cands) else None,
        })  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=Path, nargs="+", required=True, help="folders of run folders (one per sortie)")
    ap.add_argument("--missions", type=Path, nargs="+", required=True, help="folders of the sorties, same order")
    ap.add_argument("--min-visible-s", type=float, default=MIN_VISIBLE_S)
    ap.add_argument("--track-radius", type=float, default=3.0)
    args = ap.parse_args(argv)
    rows = []
    for runs, missions in zip(args.runs, args.missions, strict=True):
        for run in sorted(p for p in runs.iterdir() if (p / "metrics.json").is_file()):
            rows += missed_in_sortie(run, missions / run.name, args.min_visible_s, args.track_radius)
    table = pd.DataFrame(rows)
    if table.empty:
        print("no person missed")
        return 0
    with pd.option_context("display.width", 200, "display.max_rows", None):
        print(table.to_string(index=False))
    untracked = table["near_obs"] == 0
    elsewhere = ~untracked & table["holding_candidate_m"].fillna(np.inf).gt(MATCH_RADIUS_M)
    print(f"{len(table)} missed: {int(untracked.sum())} with no matched track within {args.track_radius:g} m; "
          f"{int(elsewhere.sum())} tracked but in no candidate within {MATCH_RADIUS_M:g} m "
          f"({int(table['holding_candidate_m'].notna()[elsewhere].sum())} of them merged into a candidate farther "
          "off); "
          f"{int((~untracked & ~elsewhere).sum())} in a candidate within {MATCH_RADIUS_M:g} m that the "
          "assignment gave to another person")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

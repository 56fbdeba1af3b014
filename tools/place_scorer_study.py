"""Could a learned rule over a place's features beat the relative evidence gate? (a study; nothing ships from it)

    python tools/place_scorer_study.py --runs FIT_RUNS --missions FIT_MISSIONS [--reference-quantile 0.75]

FIT_RUNS: the generalization benchmark's fit runs made with the gate off (``[rank] min_relative_evidence = 0``),
one folder per cell, as ``tools/fit_decisions.py`` takes them. Each candidate place gets features from its tracks'
detections (score statistics, the share of frames with model evidence, contrast, frames, viewpoints, its box in
metres from the camera's range, size variation, ground speed) and a label (within 5 m of a person in view >= 2 s).
Prints each feature's AUC, then leave-one-sortie-out results: a logistic regression on ``--features`` (all by
default) with its threshold chosen on the other sorties by utility (persons found - 0.1 x false candidates),
against the relative gate with its threshold chosen the same way. docs/generalization.md reports one run.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_decisions import labelled_candidates, outcome  # noqa: E402

FEATURES = ("mean_s", "max_s", "p25_s", "p75_s", "std_s", "frac_model", "frac_strong", "contrast", "log_n",
            "n_view", "long_m", "short_m", "size_cv", "speed", "rel_mean", "rank_mean", "n_tracks")  # fmt: skip
FALSE_COST = 0.1
MODEL_EVIDENCE = 0.3  # the hybrid scores a hot spot without model evidence at most w x 1 = 0.3


def place_features(run: Path, cands: pd.DataFrame) -> pd.DataFrame:
    tracks = pd.read_parquet(run / "tracks.parquet")
    tracks = tracks[tracks.matched]
    camera = pd.read_parquet(run / "telemetry.parquet")[["video", "frame", "east_m", "north_m", "up_m"]]
    camera = camera.rename(columns={"east_m": "ce", "north_m": "cn", "up_m": "cu"})
    fx = json.loads((run / "run.json").read_text())["videos"][0]["camera"]["fx"]
    t = tracks.merge(camera, on=["video", "frame"], how="left")
    metres_per_px = np.sqrt((t.ce - t.east_m) ** 2 + (t.cn - t.north_m) ** 2 + t.cu**2) / fx
    t = t.assign(w_m=(t.x2 - t.x1) * metres_per_px, h_m=(t.y2 - t.y1) * metres_per_px)
    by_track = dict(iter(t.groupby("track_id")))
    rows = []
    for c in cands.itertuples():
        ids = [int(x) for x in str(c.track_ids).split(";")]
        d = pd.concat([by_track[i] for i in ids if i in by_track])
        s = d.score.to_numpy()
        big, small = np.maximum(d.w_m, d.h_m).to_numpy(), np.minimum(d.w_m, d.h_m).to_numpy()
        seconds = max((d.t_ns.max() - d.t_ns.min()) / 1e9, 0.1)
        rows.append({
            "mean_s": s.mean(), "max_s": s.max(), "p25_s": np.quantile(s, 0.25), "p75_s": np.quantile(s, 0.75),
            "std_s": s.std(), "frac_model": (s > MODEL_EVIDENCE + 1e-6).mean(), "frac_strong": (s >= 0.5).mean(),
            "contrast": np.log1p(max(c.mean_contrast, 0.0)), "log_n": np.log(len(d)), "n_view": c.n_viewpoints,
            "long_m": np.median(big), "short_m": np.median(small), "size_cv": np.std(big) / max(np.mean(big), 1e-6),
            "speed": np.hypot(d.east_m.iloc[-1] - d.east_m.iloc[0], d.north_m.iloc[-1] - d.north_m.iloc[0]) / seconds,
            "n_tracks": len(ids),
        })  # fmt: skip
    return pd.DataFrame(rows, index=cands.index)


def load(runs: Path, missions: Path, quantile: float) -> list[tuple[pd.DataFrame, int, float]]:
    out = []
    for run in sorted(runs.iterdir()):
        if not (run / "candidates.csv").is_file():
            continue
        cands, n, minutes = labelled_candidates(run, missions / run.name, quantile)
        if cands.empty:
            continue
        cands = pd.concat([cands, place_features(run, cands)], axis=1)
        cands["person"] = [len(d) > 0 and min(d) <= 5.0 for d in cands["dist"]]
        cands["rel_mean"] = cands.mean_s / max(float(cands.mean_s.quantile(quantile)), 1e-9)
        cands["rank_mean"] = cands.mean_s.rank(pct=True)
        out.append((cands, n, minutes))
    return out


def auc(x: np.ndarray, y: np.ndarray) -> float:
    r = pd.Series(x).rank().to_numpy()
    n1, n0 = int(y.sum()), int(len(y) - y.sum())
    return float((r[y].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def fit_logistic(x: np.ndarray, y: np.ndarray, l2: float = 1.0, steps: int = 50) -> np.ndarray:
    """Newton steps on the L2-penalised log-likelihood (intercept unpenalised); ``x`` has a leading 1 column."""
    w = np.zeros(x.shape[1])
    penalty = l2 * np.r_[0.0, np.ones(x.shape[1] - 1)]
    for _ in range(steps):
        p = 1 / (1 + np.exp(-x @ w))
        w -= np.linalg.solve((x * (p * (1 - p))[:, None]).T @ x + np.diag(penalty), x.T @ (p - y) + penalty * w)
    return w


def utility(sorties, column: str, threshold: float) -> tuple[float, int, int]:
    found = false = 0
    for cands, n, _ in sorties:
        f, _, x = outcome(cands[cands[column] >= threshold], n)
        found, false = found + f, false + x
    return found - FALSE_COST * false, found, false


def leave_one_out(sorties, features: list[str] | None) -> tuple[int, int]:
    """Persons found and false candidates, each sortie gated by a rule chosen on the others."""
    found = false = 0
    for k, held in enumerate(sorties):
        train = [s for i, s in enumerate(sorties) if i != k]
        if features is None:
            column, grid, scored, test = "rel_mean", np.linspace(0, 1.2, 49), train, [held]
        else:
            table = pd.concat([c for c, _, _ in train])
            x = table[features].to_numpy(float)
            mu, sd = x.mean(0), x.std(0) + 1e-9
            w = fit_logistic(np.c_[np.ones(len(x)), (x - mu) / sd], table.person.to_numpy(float))

            def score(c: pd.DataFrame, w=w, mu=mu, sd=sd) -> pd.DataFrame:
                z = np.c_[np.ones(len(c)), (c[features].to_numpy(float) - mu) / sd] @ w
                return c.assign(p=1 / (1 + np.exp(-z)))

            column, grid = "p", np.linspace(0, 1, 41)
            scored, test = [(score(c), n, m) for c, n, m in train], [(score(held[0]), held[1], held[2])]
        best = max(grid, key=lambda t: utility(scored, column, t)[0])
        _, f, x = utility(test, column, best)
        found, false = found + f, false + x
    return found, false


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=Path, required=True)
    ap.add_argument("--missions", type=Path, required=True)
    ap.add_argument("--reference-quantile", type=float, default=0.75)
    ap.add_argument("--features", nargs="+", default=list(FEATURES), choices=FEATURES)
    args = ap.parse_args(argv)
    if "test" in args.runs.parts or "test" in args.missions.parts:
        raise SystemExit("studies are run on the fit split only")
    sorties = load(args.runs, args.missions, args.reference_quantile)
    table = pd.concat([c for c, _, _ in sorties])
    y = table.person.to_numpy()
    print(f"{len(sorties)} sorties, {len(table)} places, {int(y.sum())} near a person")
    for f in FEATURES:
        print(f"  {f:12s} AUC {auc(table[f].to_numpy(), y):.3f}")
    minutes = sum(m for _, _, m in sorties)
    for label, features in (("relative gate", None), ("logistic, " + ", ".join(args.features), args.features)):
        f, x = leave_one_out(sorties, features)
        print(f"{label}: {f} found, {x} false ({x / minutes:.1f}/min), utility {f - FALSE_COST * x:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

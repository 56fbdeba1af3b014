"""Calibration of the 95 % ellipses: how often a person's true position is inside its track's and its place's.

Geometry only, as in ``benchmarks/geolocation_terrain.py`` (its sortie set-up: the simulator's own flight, hilly
terrain, persons and log errors, seeded as ``simulate_mission`` seeds them). Each static person's body point is
projected through the *true* camera at ``--rate`` Hz, jittered by ``--pixel-sigma`` px, and located through the
*logged* pose on the truth DEM. A person's frames split into passes (tracks) where they are out of view for more
than ``--pass-gap`` s; each track is fused (median) and gets its ellipse from the shipped model
(:func:`analyzer.geo.uncertainty.observation_covariance_parts`, the budget set to the simulated errors); the
person's tracks are then one place (:func:`analyzer.rank.place_estimate`, as the rank stage merges them).

Two disjoint seed sets: FIT (seeds 1..N) to find which error term is off, TEST (seeds 1001..1000+N), reported
once. The located frames are cached per seed (``--cache``), so a change of the covariance model re-evaluates in
seconds.

    .venv/bin/python benchmarks/geolocation_calibration.py --set fit --seeds 40
    .venv/bin/python benchmarks/geolocation_calibration.py --set test --seeds 40
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from analyzer.geo.geolocate import GeolocationParams, fuse_positions
from analyzer.geo.uncertainty import (
    SHARED_COLUMNS,
    ErrorBudget,
    Ellipse95,
    inside_95,
    observation_covariance_parts,
    view_columns,
)
from analyzer.rank import place_estimate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from geolocation_terrain import _measured_views, add_sortie_arguments, hilly_sortie  # noqa: E402

SET_FIRST_SEED = {"fit": 1, "test": 1001}
MIN_TRACK_FRAMES = 5  # as [rank] min_located_frames


def collect(seed: int, args: argparse.Namespace, tmp: Path) -> dict[str, np.ndarray]:
    """Every static person's located frames of one sortie: flat arrays with a ``person`` column."""
    hs = hilly_sortie(seed, args, tmp)
    params, intrinsics, local, scene, t_s, truth, meas, cams, grid = (
        hs.params, hs.intrinsics, hs.local, hs.scene, hs.t_s, hs.truth, hs.meas, hs.cams, hs.grid)
    views = _measured_views(meas, local, intrinsics, grid)
    view_cols = np.column_stack(list(view_columns(views).values()))
    rng = np.random.default_rng(1000 + seed)
    static = [p for p in scene.persons if not p.moving]
    ids = np.array([p.object_id for p in static])
    en = np.array([p.track_en[0] for p in static]).reshape(-1, 2)
    body = np.column_stack([en, scene.terrain.up_m(en[:, 0], en[:, 1]) + args.target_height])
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("person", "frame", "px", "ground", "truth")}
    for i in range(len(t_s)):  # all persons of a frame at once
        px = truth.camera_view(i, intrinsics).world_to_pixels(body)
        seen = np.isfinite(px).all(axis=1) & (px[:, 0] >= 0) & (px[:, 0] < intrinsics.width)
        seen &= (px[:, 1] >= 0) & (px[:, 1] < intrinsics.height)
        if not seen.any():
            continue
        jittered = px[seen] + rng.normal(0.0, args.pixel_sigma, (int(seen.sum()), 2))
        out["person"].append(ids[seen])
        out["frame"].append(np.full(int(seen.sum()), i))
        out["px"].append(jittered)
        out["ground"].append(views[i].pixels_to_ground(jittered, args.target_height))
        out["truth"].append(en[seen])
    arrays = {k: np.concatenate(v) for k, v in out.items()}
    order = np.lexsort((arrays["frame"], arrays["person"]))
    arrays = {k: v[order] for k, v in arrays.items()}
    frame = arrays["frame"]
    return {
        "person": arrays["person"],
        "t_ns": np.round(t_s[frame] * 1e9).astype(np.int64),
        "cams": cams[frame],
        "view_cols": view_cols[frame],
        "px": arrays["px"],
        "ground": arrays["ground"],
        "truth": arrays["truth"],
        "gnss_correlation_s": np.array(params.gnss_correlation_s),
        "attitude_correlation_s": np.array(params.attitude_correlation_s),
        "alt_sigma_m": np.array(params.alt_sigma_m),
    }


def cached(seed: int, args: argparse.Namespace, tmp: Path) -> dict[str, np.ndarray]:
    key = f"seed{seed}-r{args.relief:g}-a{args.altitude:g}-g{args.gnss:g}-t{args.attitude:g}-hz{args.rate:g}.npz"
    path = args.cache / key
    if not path.is_file():
        args.cache.mkdir(parents=True, exist_ok=True)
        np.savez(path, **collect(seed, args, tmp))
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _passes(t_ns: np.ndarray, gap_s: float) -> np.ndarray:
    """Pass label of each (time-sorted) frame: a new pass after more than ``gap_s`` out of view."""
    return np.concatenate([[0], np.cumsum(np.diff(t_ns) > gap_s * 1e9)])


def evaluate(data: dict[str, np.ndarray], args: argparse.Namespace, seed: int) -> list[dict]:
    """Per person: its place's (and each of its tracks') error and whether truth is inside the ellipse."""
    budget = ErrorBudget(
        gnss_sigma_m=args.gnss,
        gnss_vertical_sigma_m=float(data["alt_sigma_m"]),
        attitude_sigma_deg=args.attitude,
        lens_sigma_px=0.0,  # the simulated lens is the model's: the pixel jitter is per-frame noise (the scatter)
        gnss_correlation_s=float(data["gnss_correlation_s"]) if args.averaging else 0.0,
        attitude_correlation_s=float(data["attitude_correlation_s"]) if args.averaging else 0.0,
    )
    geo = GeolocationParams(gnss_sigma_m=args.gnss, attitude_sigma_deg=args.attitude)
    rows = []
    for person in np.unique(data["person"]):
        sel = (data["person"] == person) & np.isfinite(data["ground"]).all(axis=1)
        t, truth = data["t_ns"][sel], data["truth"][sel][0]
        tracks = []
        for label in np.unique(passes := _passes(t, args.pass_gap)):
            k = passes == label
            if k.sum() < MIN_TRACK_FRAMES:
                continue
            cams, ground = data["cams"][sel][k], data["ground"][sel][k]
            shared, indep = observation_covariance_parts(
                cams, data["view_cols"][sel][k], data["px"][sel][k], ground, t[k], budget, geo.independent_look_s
            )
            fused = fuse_positions(ground, cams, t[k], geo)
            cov = shared.sum(axis=0) + indep
            tracks.append(
                {"video": "sortie.mp4", "t_start_ns": int(t[k].min()), "t_end_ns": int(t[k].max())}
                | {"east_m": fused.east_m, "north_m": fused.north_m, "isotropic_95_m": fused.uncertainty_95_m}
                | {"cov_ee_m2": cov[0, 0], "cov_en_m2": cov[0, 1], "cov_nn_m2": cov[1, 1]}
                | dict(zip(SHARED_COLUMNS, shared[:, [0, 0, 1], [0, 1, 1]].ravel(), strict=True))
                | {"gnss_correlation_s": budget.gnss_correlation_s}
                | {"attitude_correlation_s": budget.attitude_correlation_s}
            )
        if not tracks:
            continue
        members = pd.DataFrame(tracks)
        track_xy = members[["east_m", "north_m"]].to_numpy()
        track_inside = [
            bool(inside_95(xy - truth, np.array([[r.cov_ee_m2, r.cov_en_m2], [r.cov_en_m2, r.cov_nn_m2]]))[0])
            for xy, r in zip(track_xy, members.itertuples(), strict=True)
        ]
        center, cov = place_estimate(members)
        ell = Ellipse95.of(cov)
        rows.append(
            {
                "seed": seed,
                "person": int(person),
                "tracks": len(tracks),
                "error_m": float(np.hypot(*(center - truth))),
                "inside_95": bool(inside_95(center - truth, cov)[0]),
                "tracks_inside_95": int(sum(track_inside)),
                "semi_major_m": ell.semi_major_m,
                "semi_minor_m": ell.semi_minor_m,
            }
        )
    return rows


def summarize(rows: list[dict], args: argparse.Namespace, seeds: list[int], seconds: float) -> dict:
    inside = np.array([r["inside_95"] for r in rows])
    n_tracks = sum(r["tracks"] for r in rows)
    multi = np.array([r["tracks"] > 1 for r in rows])
    return {
        "set": args.set,
        "seeds": f"{seeds[0]}..{seeds[-1]}",
        "persons": len(rows),
        "places_inside_95": round(float(inside.mean()), 3),
        "multi_track_places": int(multi.sum()),
        "multi_track_places_inside_95": round(float(inside[multi].mean()), 3) if multi.any() else None,
        "tracks": n_tracks,
        "tracks_inside_95": round(sum(r["tracks_inside_95"] for r in rows) / max(n_tracks, 1), 3),
        "median_error_m": round(float(np.median([r["error_m"] for r in rows])), 3),
        "median_semi_major_m": round(float(np.median([r["semi_major_m"] for r in rows])), 3),
        "median_semi_minor_m": round(float(np.median([r["semi_minor_m"] for r in rows])), 3),
        "bias_averaging": args.averaging,
        "seconds": round(seconds, 1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", choices=sorted(SET_FIRST_SEED), default="fit", help="fit: seeds 1..N, test: 1001..")
    ap.add_argument("--seeds", type=int, default=40, help="sorties in the set")
    add_sortie_arguments(ap)
    ap.add_argument("--pass-gap", type=float, default=2.0, help="out of view longer than this: a new track (s)")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "geolocation-calibration")
    ap.add_argument("--json", type=Path, help="write the per-person rows and the summary here")
    args = ap.parse_args(argv)
    started = time.perf_counter()
    seeds = list(range(SET_FIRST_SEED[args.set], SET_FIRST_SEED[args.set] + args.seeds))
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            rows.extend(evaluate(cached(seed, args, Path(tmp)), args, seed))
    summary = summarize(rows, args, seeds, time.perf_counter() - started)
    print(json.dumps(summary, indent=1))
    if args.json:
        args.json.write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Geolocation on hilly simulated sorties: the DEM against flat ground, and how often truth is inside the 95 % ellipse.

Geometry only (no rendering, detection or tracking), so many sorties run in seconds: for each simulated sortie
(the simulator's own flight, scene, terrain and log errors, seeded as ``simulate_mission`` seeds them) every
person's body point (``--target-height`` over its terrain) is projected through the *true* camera of each frame
(at ``--rate`` Hz), jittered by ``--pixel-sigma`` px as a detector's box centre is, and located again through the
*logged* (noisy) pose, once on the truth DEM (``truth/dem.tif``, read back with rasterio) and once on flat ground
at take-off height. A person's position is the median over its frames, as ``analyzer.rank`` fuses a track. The
shipped covariance (:func:`analyzer.geo.uncertainty.observation_covariance`, the error budget set to the sortie's
simulated errors) gives each person's 95 % ellipse; calibration = the share of persons whose true position is
inside it.

    .venv/bin/python benchmarks/geolocation_terrain.py --seeds 20 --relief 30 --altitude 60 --gnss 0.1 --attitude 0.5
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from typing import Any
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from analyzer.geo.camera import CameraView, rotation_enu_from_cam
from analyzer.geo.local import LocalFrame
from analyzer.geo.terrain import load_terrain, takeoff_height
from analyzer.geo.uncertainty import ErrorBudget, Ellipse95, inside_95, observation_covariance, view_columns
from analyzer.records import ANGLE_FIELDS, CameraPose, Intrinsics
from analyzer.simulate import SimulationParams
from analyzer.simulate.flight import plan_trajectory
from analyzer.simulate.layout import build_scene
from analyzer.simulate.logs import LogErrorModel
from analyzer.simulate.truth import write_dem


def _measured_views(meas, local, intrinsics, terrain):
    cams = local.to_enu(meas.lat_deg, meas.lon_deg, meas.alt_rel_m)
    views = []
    for i in range(len(meas.t_s)):
        pose = CameraPose(
            t_ns=int(round(meas.t_s[i] * 1e9)),
            lat_deg=float(meas.lat_deg[i]),
            lon_deg=float(meas.lon_deg[i]),
            alt_rel_m=float(meas.alt_rel_m[i]),
            alt_msl_m=float(meas.alt_msl_m[i]),
            **{name: float(meas.angles_deg[name][i]) for name in ANGLE_FIELDS},
        )
        views.append(CameraView(intrinsics, rotation_enu_from_cam(pose), cams[i], 0.0, terrain))
    return views


@dataclass(frozen=True)
class HillySortie:
    """One simulated hilly sortie's scene and logged poses, its DEM read back as the pipeline reads one."""

    params: SimulationParams
    intrinsics: Intrinsics
    local: LocalFrame
    scene: Any
    t_s: np.ndarray
    truth: Any
    meas: Any
    cams: np.ndarray  # logged camera centres (east, north, up over take-off), m
    grid: Any


def hilly_sortie(seed: int, args: argparse.Namespace, tmp: Path) -> HillySortie:
    """The sortie of ``seed`` at ``args``' altitude, relief, GNSS and attitude noise, sampled at ``args.rate``."""
    params = SimulationParams(
        seed=seed,
        duration_s=args.duration,
        altitude_m=args.altitude,
        terrain_relief_m=args.relief,
        gnss_sigma_m=args.gnss,
        attitude_sigma_deg=args.attitude,
    )
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(params.seed).spawn(6)]
    rng_flight, rng_scene, rng_logs, _, rng_realism, _ = streams
    intrinsics = Intrinsics.from_hfov(params.width, params.height, params.hfov_deg)
    local = LocalFrame(params.origin_lat_deg, params.origin_lon_deg)
    trajectory = plan_trajectory(params, rng_flight)
    scene = build_scene(params, trajectory, intrinsics, rng_scene, rng_realism)
    t_s = np.arange(0.0, trajectory.end_s, 1.0 / args.rate)
    truth = trajectory.at(t_s)
    meas = LogErrorModel(params, trajectory, rng_logs).measure(truth, local)
    dem_path = tmp / f"dem-{seed}.tif"
    write_dem(dem_path, scene.terrain, scene.ground, params)
    h0, _ = takeoff_height(meas.alt_msl_m, meas.alt_rel_m, "msl", 0.0)
    cams = local.to_enu(meas.lat_deg, meas.lon_deg, meas.alt_rel_m)
    pad = 3 * args.altitude + 50
    bounds = (cams[:, 0].min() - pad, cams[:, 1].min() - pad, cams[:, 0].max() + pad, cams[:, 1].max() + pad)
    grid, _ = load_terrain(dem_path, local, bounds, "msl", 0.0, h0)
    return HillySortie(params, intrinsics, local, scene, t_s, truth, meas, cams, grid)


def sortie(seed: int, args: argparse.Namespace, tmp: Path) -> list[dict]:
    """One simulated sortie: per person, the fused errors (DEM, flat) and whether truth is inside the ellipse."""
    hs = hilly_sortie(seed, args, tmp)
    params, intrinsics, local, scene, t_s, truth, meas, cams, grid = (
        hs.params, hs.intrinsics, hs.local, hs.scene, hs.t_s, hs.truth, hs.meas, hs.cams, hs.grid)
    on_dem = _measured_views(meas, local, intrinsics, grid)
    on_flat = _measured_views(meas, local, intrinsics, None)
    cols = view_columns(on_dem)
    view_cols = np.column_stack(list(cols.values()))
    budget = ErrorBudget(
        gnss_sigma_m=np.hypot(params.gnss_sigma_m, 0.0),
        gnss_vertical_sigma_m=params.alt_sigma_m,
        attitude_sigma_deg=params.attitude_sigma_deg,
        lens_sigma_px=args.pixel_sigma,
        gnss_correlation_s=params.gnss_correlation_s if args.averaging else 0.0,
        attitude_correlation_s=params.attitude_correlation_s if args.averaging else 0.0,
    )
    rng = np.random.default_rng(1000 + seed)
    rows = []
    for person in scene.persons:
        if person.moving:
            continue
        e, n = person.track_en[0]
        up = float(scene.terrain.up_m(np.array([e]), np.array([n]))[0]) + args.target_height
        frames, px_list, dem_pts, flat_pts = [], [], [], []
        for i in range(len(t_s)):
            px = truth.camera_view(i, intrinsics).world_to_pixels(np.array([[e, n, up]]))[0]
            if not (np.isfinite(px).all() and 0 <= px[0] < intrinsics.width and 0 <= px[1] < intrinsics.height):
                continue
            px = px + rng.normal(0.0, args.pixel_sigma, 2)
            frames.append(i)
            px_list.append(px)
            dem_pts.append(on_dem[i].pixels_to_ground(px[None], args.target_height)[0])
            flat_pts.append(on_flat[i].pixels_to_ground(px[None], args.target_height)[0])
        if len(frames) < 3:
            continue
        idx = np.array(frames)
        dem_pts, flat_pts = np.array(dem_pts), np.array(flat_pts)
        ok = np.isfinite(dem_pts).all(axis=1)
        fused = np.median(dem_pts[ok], axis=0)
        flat = np.nanmedian(flat_pts, axis=0)
        cov = observation_covariance(
            cams[idx][ok], view_cols[idx][ok], np.array(px_list)[ok], dem_pts[ok],
            np.round(t_s[idx][ok] * 1e9).astype(np.int64), budget, 1.0,
        )
        ell = Ellipse95.of(cov)
        rows.append(
            {
                "seed": seed,
                "person": person.object_id,
                "frames": int(ok.sum()),
                "error_dem_m": float(np.hypot(*(fused - [e, n]))),
                "error_flat_m": float(np.hypot(*(flat - [e, n]))),
                "inside_95": bool(inside_95(fused - [e, n], cov)[0]),
                "semi_major_m": ell.semi_major_m,
                "semi_minor_m": ell.semi_minor_m,
                "terrain_up_m": up - args.target_height,
            }
        )
    return rows


def add_sortie_arguments(ap: argparse.ArgumentParser) -> None:
    """The hilly sortie's and the error budget's options (:func:`hilly_sortie`), shared by the calibration study."""
    ap.add_argument("--relief", type=float, default=30.0, help="terrain relief (m)")
    ap.add_argument("--altitude", type=float, default=60.0, help="flight height over take-off (m)")
    ap.add_argument("--gnss", type=float, default=0.1, help="GNSS 1-sigma of the slow error (m)")
    ap.add_argument("--attitude", type=float, default=0.5, help="attitude 1-sigma of the slow error (deg)")
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--rate", type=float, default=5.0, help="frames per second located")
    ap.add_argument("--pixel-sigma", type=float, default=1.0)
    ap.add_argument("--target-height", type=float, default=0.5)
    ap.add_argument(
        "--averaging",
        action="store_true",
        help="budget: GNSS and attitude errors decorrelate with the simulator's correlation times (default: constant)",
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="sorties (seeds 1..N)")
    add_sortie_arguments(ap)
    ap.add_argument("--json", type=Path, help="write the per-person rows and the summary here")
    args = ap.parse_args(argv)
    started = time.perf_counter()
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, args.seeds + 1):
            rows.extend(sortie(seed, args, Path(tmp)))
    err_dem = np.array([r["error_dem_m"] for r in rows])
    err_flat = np.array([r["error_flat_m"] for r in rows])
    inside = np.array([r["inside_95"] for r in rows])
    summary = {
        "sorties": args.seeds,
        "persons": len(rows),
        "relief_m": args.relief,
        "altitude_m": args.altitude,
        "gnss_sigma_m": args.gnss,
        "attitude_sigma_deg": args.attitude,
        "median_error_dem_m": round(float(np.median(err_dem)), 3),
        "p90_error_dem_m": round(float(np.quantile(err_dem, 0.9)), 3),
        "median_error_flat_m": round(float(np.nanmedian(err_flat)), 3),
        "p90_error_flat_m": round(float(np.nanquantile(err_flat, 0.9)), 3),
        "bias_averaging": args.averaging,
        "inside_95_share": round(float(inside.mean()), 3),
        "median_semi_major_m": round(float(np.median([r["semi_major_m"] for r in rows])), 3),
        "seconds": round(time.perf_counter() - started, 1),
    }
    print(json.dumps(summary, indent=1))
    if args.json:
        args.json.write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A run directory for the report tests: the builders' tables plus thumbnails, a clip, coverage and exports."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from analyzer.geo.local import LocalFrame
from analyzer.records import Intrinsics
from analyzer.report.coverage import coverage_features
from analyzer.report.exports import write_exports
from analyzer.report.geojson import write_candidate_ellipses, write_candidates_geojson, write_feature_collection
from analyzer.report.html import write_report

from .builders import LAT0, LON0, VIDEO, make_candidate, write_output_dir


def write_report_dir(out: Path) -> Path:
    """``out`` with report.html over three candidates (one without a position), thumbnails and clips."""
    write_output_dir(out)
    (out / "thumbs").mkdir()
    (out / "clips").mkdir()
    cands = []
    for rank in (1, 2, 3):
        thumb, clip = f"thumbs/rank-0{rank}.png", f"clips/rank-0{rank}.mp4"
        cv2.imwrite(str(out / thumb), np.full((32, 48, 3), 60 * rank, np.uint8))
        writer = cv2.VideoWriter(str(out / clip), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (48, 32))
        for _ in range(5):
            writer.write(np.full((32, 48, 3), 40 * rank, np.uint8))
        writer.release()
        extra = {"lat_deg": float("nan"), "lon_deg": float("nan")} if rank == 3 else {}
        if rank == 1:  # rank 2 has no ellipse: the page draws its circle
            extra = {"ellipse_major_95_m": 3.5, "ellipse_minor_95_m": 1.2, "ellipse_orientation_deg": 30.0}
        cands.append(make_candidate(rank, thumbnail=thumb, clip=clip, **extra))
    path = {VIDEO: (LAT0 + np.linspace(0, 5e-4, 20), LON0 + np.linspace(0, 8e-4, 20))}
    write_candidates_geojson(out / "candidates.geojson", cands, path)
    write_candidate_ellipses(out / "candidates-ellipses.geojson", cands, LocalFrame(LAT0, LON0))
    write_exports(out, cands)
    write_feature_collection(out / "coverage.geojson", _coverage(), name="coverage")
    doc = json.loads((out / "run.json").read_text())
    doc["warnings"] = ["a <warning> to escape"]
    write_report(out / "report.html", doc)
    return out


def _coverage() -> list[dict]:
    """coverage.geojson's features of a nadir line 60 m north from the origin at 40 m."""
    import pandas as pd

    from analyzer.records import POSE_FIELDS
    from analyzer.report.coverage import footprints

    local, n = LocalFrame(LAT0, LON0), 21
    ll = local.to_wgs84(np.zeros(n), np.linspace(0.0, 60.0, n))
    table = {name: np.full(n, np.nan) for name in POSE_FIELDS}
    table.update(lat_deg=ll[:, 0], lon_deg=ll[:, 1], alt_rel_m=np.full(n, 40.0))
    table.update(gimbal_pitch_deg=np.full(n, -90.0), gimbal_yaw_deg=np.zeros(n), gimbal_roll_deg=np.zeros(n))
    enu = local.to_enu(ll[:, 0], ll[:, 1], 40.0)
    df = pd.DataFrame({"frame": np.arange(n), **table, "east_m": enu[:, 0], "north_m": enu[:, 1], "up_m": enu[:, 2]})
    intr = Intrinsics(640, 512, 800.0, 800.0, 320.0, 256.0)
    return coverage_features([footprints(df, intr, video=VIDEO)], local, 5.0, 0.1)

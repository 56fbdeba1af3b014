"""Pipelines on a grid of sorties from the independent renderer (tests/independent_render.py), not our simulator.

A check, never a fit set: nothing is chosen on it. The renderer's camera model, ground and persons (featureless
warm ellipses, standing 0.5 x 0.4 m and lying 1.7 x 0.45 m) were written apart from ``analyzer.simulate``; the
grid crosses flight height, view, the persons' contrast and how warm the two rocks are (0.3 x the persons'
contrast, the test's case, or as warm as the persons). Per sortie: persons with a candidate within 5 m, false
candidates (farther than 5 m from every person), duplicates (more candidates within 5 m of a found person).

    .venv/bin/python benchmarks/independent_sweep.py --out OUT --pipelines sar-default OTHER.toml

Writes ``OUT/sorties.csv`` and prints the totals per pipeline. About 10 s per sortie and pipeline on 2 cores.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from dataclasses import replace
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from independent_render import Sortie, WarmObject, default_objects, render  # noqa: E402

from analyzer.cli import main as cli_main  # noqa: E402
from analyzer.geo.local import geodesic_distance_m  # noqa: E402

MATCH_M = 5.0
HEIGHTS_M = (35.0, 50.0, 70.0, 100.0)
PITCHES_DEG = (-90.0, -65.0)
CONTRASTS = (40.0, 70.0)
ROCKS = {"cool": 0.3, "warm": 1.0}  # the rocks' contrast over the persons'
HFOV_DEG = (40.0, 32.0, 45.0, 36.0)


def sorties() -> list[tuple[str, Sortie]]:
    """The grid: (name, sortie), each with its own seed and HFOV."""
    out = []
    for i, (h, pitch, contrast, rocks) in enumerate(itertools.product(HEIGHTS_M, PITCHES_DEG, CONTRASTS, ROCKS)):
        objects = tuple(
            o if o.is_person else replace(o, contrast=ROCKS[rocks] * contrast) for o in default_objects(contrast)
        )
        ahead_m = 0.0 if pitch <= -89.0 else h / math.tan(math.radians(-pitch))  # where the optical axis meets ground
        sortie = Sortie(
            hfov_deg=HFOV_DEG[i % len(HFOV_DEG)],
            height_m=h,
            gimbal_pitch_deg=pitch,
            heading_deg=(30.0 + 37.0 * i) % 360.0,
            start_along_m=-15.0 - ahead_m,
            duration_s=10.0,
            seed=900 + i,
            objects=objects,
        )
        out.append((f"h{h:g}-p{-pitch:g}-c{contrast:g}-{rocks}", sortie))
    return out


def score(candidates: pd.DataFrame, persons: list[dict[str, float]]) -> dict[str, int]:
    """Persons found, false candidates and duplicates at MATCH_M."""
    dist = [
        [geodesic_distance_m(c.lat_deg, c.lon_deg, p["lat_deg"], p["lon_deg"]) for p in persons]
        for c in candidates.itertuples()
    ]
    near = [[d <= MATCH_M for d in row] for row in dist]
    per_person = [sum(row[j] for row in near) for j in range(len(persons))]
    return {
        "persons": len(persons),
        "found": sum(n > 0 for n in per_person),
        "false": sum(not any(row) for row in near),
        "duplicates": sum(max(n - 1, 0) for n in per_person),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--pipelines", nargs="+", default=["sar-default"], help="names or TOML paths")
    ap.add_argument("--only", default="", help="only the sorties whose name contains this (e.g. c40)")
    args = ap.parse_args(argv)
    rows = []
    for name, sortie in sorties():
        if args.only not in name:
            continue
        folder = args.out / "sorties" / name
        persons = render(sortie, folder)
        for k, pipeline in enumerate(args.pipelines):
            out = args.out / "runs" / f"{k}-{Path(pipeline).stem}" / name
            code = cli_main(["-q", "run", str(folder / "flight.mp4"), "--camera", f"hfov={sortie.hfov_deg:g}",
                             "--pipeline", pipeline, "--out", str(out), "--force"])
            if code != 0:
                raise SystemExit(f"{name}: run with {pipeline} failed ({code})")
            row = {"sortie": name, "pipeline": pipeline, "height_m": sortie.height_m,
                   "pitch_deg": sortie.gimbal_pitch_deg, "hfov_deg": sortie.hfov_deg}
            rows.append({**row, **score(pd.read_csv(out / "candidates.csv"), persons)})
            print(rows[-1], flush=True)
    table = pd.DataFrame(rows)
    table.to_csv(args.out / "sorties.csv", index=False)
    totals = table.groupby("pipeline", sort=False)[["persons", "found", "false", "duplicates"]].sum()
    print(totals.to_string())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

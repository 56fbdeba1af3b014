"""The default pipeline on sorties rendered by independent code (tests/independent_render.py), not our simulator.

Guards against tuning the defaults to ``analyzer.simulate``: a different camera model and ground, persons of
moderate contrast (70 levels: ~3x the hot-spot threshold, which the hot-spot score calibrated on HIT-UAV rates
only ~0.2), a DJI bracket SRT with absolute gimbal angles, the camera given as ``hfov=DEG``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from independent_render import Sortie, default_objects, render

from analyzer.cli import main
from analyzer.geo.local import geodesic_distance_m

CASES = {
    "nadir-hfov40-contrast70": Sortie(hfov_deg=40.0, gimbal_pitch_deg=-90.0, objects=default_objects(70.0)),
    "oblique65-hfov32-contrast100": Sortie(
        hfov_deg=32.0,
        gimbal_pitch_deg=-65.0,
        heading_deg=200.0,
        start_along_m=-40.0,
        duration_s=12.0,
        objects=default_objects(100.0),
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_default_pipeline_finds_every_person(case: str, tmp_path: Path) -> None:
    sortie = CASES[case]
    persons = render(sortie, tmp_path / "sortie")
    out = tmp_path / "run"
    video = tmp_path / "sortie" / "flight.mp4"
    assert main(["-q", "run", str(video), "--camera", f"hfov={sortie.hfov_deg:g}", "--out", str(out)]) == 0
    candidates = pd.read_csv(out / "candidates.csv")
    dist = [
        [geodesic_distance_m(c.lat_deg, c.lon_deg, p["lat_deg"], p["lon_deg"]) for p in persons]
        for c in candidates.itertuples()
    ]
    nearest_candidate = [min((row[j] for row in dist), default=float("inf")) for j in range(len(persons))]
    assert all(d <= 3.0 for d in nearest_candidate), f"person -> nearest candidate, m: {nearest_candidate}"
    false = [i for i, row in enumerate(dist) if min(row) > 3.0]
    assert not false, f"candidates near no person (the cool rocks?): {candidates.iloc[false].to_dict('records')}"
    run = json.loads((out / "run.json").read_text())
    assert run["videos"][0]["video"] == "flight"


def test_faint_persons_of_a_low_flight_are_seen_at_the_models_scale(tmp_path: Path, load_benchmark) -> None:
    """35 m, 65 deg, persons 40 levels over smooth ground (benchmarks/independent_sweep.py's h35-p65-c40-cool): at
    4 cm/px the featureless bodies are larger than the model's training persons and the hot spots score them ~0.06.
    With the model's input shrunk to 6 cm/px (sar-default's gsd_reference_m) it finds 3 of the 4; at its native
    input 0 (docs/generalization.md, "The model's input scaled to the ground sample distance")."""
    sweep = load_benchmark("independent_sweep")
    sortie = dict(sweep.sorties())["h35-p65-c40-cool"]
    persons = render(sortie, tmp_path / "sortie")
    out = tmp_path / "run"
    video = tmp_path / "sortie" / "flight.mp4"
    assert main(["-q", "run", str(video), "--camera", f"hfov={sortie.hfov_deg:g}", "--out", str(out)]) == 0
    outcome = sweep.score(pd.read_csv(out / "candidates.csv"), persons)
    assert outcome["found"] >= 2 and outcome["false"] <= 1, outcome

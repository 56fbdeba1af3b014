"""The default pipeline keeps finding persons on textured ground (issue 9's regression guard).

Three short sorties of the calibrated simulator at fixed seeds, unlike the demo: HIT-UAV's measured background
texture (x1.25) and person contrast (persons at their local ground level plus a measured contrast, not "always
the hottest"), AGC jumps, motion blur, NUC drift, each at its own altitude, view and HFOV; warm clutter at the
demo's warmth. The test fails when sar-default finds fewer than MIN_RECALL of the persons in view for at least
2 s (within 5 m), pooled over the three. Measured 2026-12-17 (late evening): 12/14 (0.86) with today's default (the
hybrid: hot spots scored by the learned model); 11/14 (0.79) with the hot spots alone (sar-hotspot, the previous
default), 7/14 (0.50) with the learned model alone (sar-learned) and with sar-strict, all of which this test fails.
Issue 9's target is 0.9: not reached yet, so the bound guards what is measured, not the target. The benchmark behind it, with a
fit/test split and dense warm clutter: benchmarks/generalization.py (docs/generalization.md).
"""

from __future__ import annotations

import json

import pandas as pd
import pytest

from analyzer.config import load_pipeline
from analyzer.evaluation.sortie import evaluate_run, persons_in_view
from analyzer.mission import Sortie
from analyzer.run import run_mission
from analyzer.simulate import SimulationParams, simulate_mission

REALISM = {
    "duration_s": 10.0,
    "n_persons": 5,
    "n_under_canopy": 0,
    "n_walking": 1,
    "n_rocks": 20,
    "n_animals": 1,
    "n_canopy": 3,
    "ground_texture": "measured",
    "ground_texture_gain": 1.25,
    "person_contrast": "measured",
    "noise_sigma_levels": 2.0,
    "agc_jump_rate_hz": 0.05,
    "motion_blur_px": 1.0,
    "nuc_drift_levels": 3.0,
}
SORTIES = [  # (seed, altitude m, gimbal pitch range, HFOV deg)
    (301, 40.0, (-90.0, -80.0), 40.0),
    (302, 55.0, (-75.0, -60.0), 35.0),
    (303, 70.0, (-90.0, -75.0), 45.0),
]
MIN_RECALL = 0.8  # measured 12/14; the hot spots' 11/14 fails (issue 9's target 0.9 is not reached)
# The same sorties with the ground around the persons as varied as HIT-UAV's (surround_texture_gain 1, since
# 2026-12-22, session 13: local SNR as in real frames, docs/simulator.md). Measured there: sar-default 8/14,
# sar-learned 7/14, examples/more-persons.toml 11/14. This bound guards what is measured (a drop below 7/14).
MIN_RECALL_SURROUND = 0.5


def textured_outcomes(tmp_path_factory, surround: float):
    rows = []
    cfg = load_pipeline(None, {"output": {"clips": False, "thumbnails": False}})
    for seed, altitude, (pitch_lo, pitch_hi), hfov in SORTIES:
        root = tmp_path_factory.mktemp(f"textured-{seed}-s{surround:g}")
        params = SimulationParams().replace(
            seed=seed, altitude_m=altitude, gimbal_pitch_min_deg=pitch_lo, gimbal_pitch_max_deg=pitch_hi,
            hfov_deg=hfov, **REALISM, surround_texture_gain=surround,
        )
        simulate_mission(root / "mission", params)
        run_mission([Sortie(root / "mission" / "sortie.mp4", root / "mission" / "sortie.SRT")], root / "run", cfg,
                    camera_spec=f"hfov={hfov}")
        metrics = evaluate_run(root / "run", root / "mission" / "truth", match_radius_m=5.0)
        persons = pd.read_csv(root / "mission" / "truth" / "persons.csv")
        fps = json.loads((root / "mission" / "mission.json").read_text())["fps"]
        wanted = set(persons_in_view(persons, fps, 2.0)["person_id"])
        found = {p["person_id"] for p in metrics["persons"] if p["found"]}
        rows.append((seed, len(wanted), len(wanted & found), metrics["candidates"]["false"]))
    return rows


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    return textured_outcomes(tmp_path_factory, 0.0)


def test_default_pipeline_finds_persons_on_textured_ground(outcomes):
    eligible = sum(r[1] for r in outcomes)
    found = sum(r[2] for r in outcomes)
    assert eligible >= 8, outcomes  # the sorties show enough persons for the bound to mean something
    per_sortie = f"(seed, in view, found, false) {outcomes}"
    assert found / eligible >= MIN_RECALL, f"recall {found}/{eligible}; {per_sortie}"


def test_default_pipeline_finds_persons_on_ground_as_varied_as_real_frames(tmp_path_factory):
    outcomes = textured_outcomes(tmp_path_factory, 1.0)
    eligible = sum(r[1] for r in outcomes)
    found = sum(r[2] for r in outcomes)
    assert eligible >= 8, outcomes
    per_sortie = f"(seed, in view, found, false) {outcomes}"
    assert found / eligible >= MIN_RECALL_SURROUND, f"recall {found}/{eligible}; {per_sortie}"

"""The scene-relative evidence gate end to end: warm rocks much fainter than the persons of the same sortie go to
others.* as "faint" (class 11 in both tables), every person stays a candidate."""

from __future__ import annotations

import numpy as np
import pandas as pd

from analyzer.config import load_pipeline
from analyzer.mission import discover_sorties
from analyzer.rank import FAINT_CLASS_ID
from analyzer.run import run_mission
from analyzer.simulate import SimulationParams, simulate_mission

NEAR_M = 3.0
SCENE = {"n_persons": 3, "n_walking": 0, "n_under_canopy": 0, "n_canopy": 0, "n_animals": 0, "n_rocks": 20}


def _near(xy: np.ndarray, points: np.ndarray) -> np.ndarray:
    if not len(xy) or not len(points):
        return np.zeros(len(xy), bool)
    return (np.linalg.norm(xy[:, None, :] - points[None, :, :], axis=2) <= NEAR_M).any(axis=1)


def test_faint_rocks_go_to_others_and_persons_stay_candidates(tmp_path) -> None:
    mission = simulate_mission(tmp_path / "m", SimulationParams(seed=43, duration_s=40.0, fps=10.0, **SCENE))
    # The gate's mechanism at the values it was designed with: 0.6 of the 90th percentile (sar-default runs 0.5 of
    # the 75th percentile, chosen on the generalization benchmark's fit sorties; 0.6 of the 75th is stricter and
    # demotes one of these persons; at 0.3 more rocks stay candidates and one merges with a person 5 m off)
    rank = {"min_relative_evidence": 0.6, "reference_quantile": 0.9}
    cfg = load_pipeline(None, overrides={"output": {"clips": False, "thumbnails": False}, "rank": rank})
    out = tmp_path / "run"
    doc = run_mission(discover_sorties(mission.video), out, cfg, argv=[])  # validates every output file

    others = pd.read_csv(out / "others.csv")
    faint = others[others["label"] == "faint"]
    assert len(faint) >= 1 and faint["probability"].isna().all()
    assert sorted(faint["track_id"]) == sorted(t["track_id"] for t in doc["faint"]["tracks"])
    assert all(t["relative_evidence"] < doc["faint"]["min_relative_evidence"] for t in doc["faint"]["tracks"])

    rocks = pd.read_csv(mission.truth_dir / "clutter.csv")[["east_m", "north_m"]].to_numpy()
    persons = pd.read_csv(mission.truth_dir / "persons.csv")[["east_m", "north_m"]].to_numpy()
    candidates = pd.read_csv(out / "candidates.csv")[["east_m", "north_m"]].to_numpy()
    # The run's local frame and the simulator's share the take-off point, so ENU metres compare directly.
    assert _near(faint[["east_m", "north_m"]].to_numpy(), rocks).all()
    assert _near(persons, candidates).all()

    tracks = pd.read_parquet(out / "tracks.parquet")
    dets = pd.read_parquet(out / "detections.parquet")
    ids = set(faint["track_id"])
    assert set(tracks.loc[tracks["track_id"].isin(ids), "class_id"]) == {FAINT_CLASS_ID}
    matched = tracks[tracks["track_id"].isin(ids) & (tracks["det_index"] >= 0)]
    keyed = dets.set_index(["frame", "det_index"])["class_id"]
    assert set(keyed.loc[list(zip(matched["frame"], matched["det_index"], strict=True))]) == {FAINT_CLASS_ID}

"""A small simulated sortie end to end: a grazing deer is demoted into others.*, the persons stay candidates."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from analyzer.config import load_pipeline
from analyzer.mission import discover_sorties
from analyzer.run import run_mission
from analyzer.simulate import SimulationParams, simulate_mission

NEAR_M = 3.0
# Seed 13 (reserved for this test, never fitted on): a walker, a standing person and two deer in 20 s at 10 fps.
SCENE = {"n_persons": 2, "n_walking": 1, "n_under_canopy": 0, "n_canopy": 0, "n_animals": 2, "n_rocks": 0}


def _near(xy: np.ndarray, points: np.ndarray) -> np.ndarray:
    if not len(xy) or not len(points):
        return np.zeros(len(xy), bool)
    return (np.linalg.norm(xy[:, None, :] - points[None, :, :], axis=2) <= NEAR_M).any(axis=1)


def test_a_deer_goes_to_others_and_not_to_the_candidates(tmp_path) -> None:
    mission = simulate_mission(tmp_path / "m", SimulationParams(seed=13, duration_s=20.0, fps=10.0, **SCENE))
    cfg = load_pipeline("sar-hotspot", overrides={"output": {"clips": False, "thumbnails": False}})
    out = tmp_path / "run"
    doc = run_mission(discover_sorties(mission.video), out, cfg, argv=[])  # validates every output file

    clutter = pd.read_csv(mission.truth_dir / "clutter.csv")
    deer = clutter.loc[clutter["kind"] == "animal", ["east_m", "north_m"]].to_numpy()
    persons = pd.read_csv(mission.truth_dir / "persons.csv")
    walks = pd.read_csv(mission.truth_dir / "persons_track.csv")
    others = pd.read_csv(out / "others.csv")
    candidates = pd.read_csv(out / "candidates.csv")
    other_xy = others[["east_m", "north_m"]].to_numpy()
    cand_xy = candidates[["east_m", "north_m"]].to_numpy()

    assert doc["classify"]["tracks_demoted"] == len(others) >= 1
    assert set(others["label"]) == {"animal"}
    demoted_deer = deer[_near(deer, other_xy)]
    assert len(demoted_deer) >= 1  # a deer is in the others layer ...
    assert not _near(demoted_deer, cand_xy).any()  # ... and not among the candidates
    for person_id in persons["person_id"]:  # every person (anywhere on its walk) is a candidate, none demoted
        path = walks.loc[walks.iloc[:, 0] == person_id, ["east_m", "north_m"]].to_numpy()
        if not len(path):  # a still person has no track file rows
            path = persons.loc[persons["person_id"] == person_id, ["east_m", "north_m"]].to_numpy()
        assert _near(cand_xy, path).any() and not _near(other_xy, path).any()

    tracks = pd.read_parquet(out / "tracks.parquet")
    dets = pd.read_parquet(out / "detections.parquet")
    demoted_ids = set(others["track_id"])
    assert set(tracks.loc[tracks["track_id"].isin(demoted_ids), "class_id"]) == {10}
    matched = tracks[tracks["track_id"].isin(demoted_ids) & (tracks["det_index"] >= 0)]
    keyed = dets.set_index(["frame", "det_index"])["class_id"]
    assert set(keyed.loc[list(zip(matched["frame"], matched["det_index"], strict=True))]) == {10}
    fc = json.loads((out / "others.geojson").read_text())
    assert len(fc["features"]) == len(others) and "others.geojson" in doc["outputs"]

"""tools/missed_persons.py: each missed person sorted into never tracked / tracked elsewhere / beside a candidate."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

LAT0, LON0 = 46.5, 8.0
M_PER_DEG_LAT = 6_371_000.0 * np.pi / 180


@pytest.fixture(scope="module")
def mp(load_tool):
    return load_tool("missed_persons")


def north_of(metres: float) -> float:
    return LAT0 + metres / M_PER_DEG_LAT


def write_sortie(root, persons, found, tracks, candidates):
    mission, run = root / "missions" / "s1", root / "runs" / "s1"
    (mission / "truth").mkdir(parents=True)
    run.mkdir(parents=True)
    (mission / "mission.json").write_text(json.dumps({"fps": 10.0}))
    pd.DataFrame(persons).to_csv(mission / "truth" / "persons.csv", index=False)
    metrics = {"persons": [{"person_id": pid, "found": pid in found} for pid in (p["person_id"] for p in persons)]}
    (run / "metrics.json").write_text(json.dumps(metrics))
    pd.DataFrame(tracks).to_parquet(run / "tracks.parquet")
    pd.DataFrame(candidates).to_csv(run / "candidates.csv", index=False)
    return run, mission


def test_each_missed_person_is_sorted_by_where_it_was_lost(mp, tmp_path) -> None:
    person = {"posture": "sitting", "under_canopy": 0, "lon_deg": LON0}
    persons = [
        {**person, "person_id": 1, "lat_deg": north_of(0), "frames_visible": 50},  # found
        {**person, "person_id": 2, "lat_deg": north_of(100), "frames_visible": 50},  # never tracked
        {**person, "person_id": 3, "lat_deg": north_of(200), "frames_visible": 50},  # tracked, merged 8 m off
        {**person, "person_id": 4, "lat_deg": north_of(300), "frames_visible": 5},  # in view 0.5 s: not counted
    ]
    track = {"matched": True, "confirmed": True, "score": 0.5, "lon_deg": LON0}
    tracks = [{**track, "track_id": 7, "lat_deg": north_of(200.5)}, {**track, "track_id": 7, "lat_deg": north_of(201)},
              {**track, "track_id": 9, "lat_deg": north_of(0)}]  # fmt: skip
    candidates = [{"track_ids": "7;8", "lat_deg": north_of(208), "lon_deg": LON0},
                  {"track_ids": "9", "lat_deg": north_of(0), "lon_deg": LON0}]  # fmt: skip
    run, mission = write_sortie(tmp_path, persons, {1}, tracks, candidates)
    rows = {r["person_id"]: r for r in mp.missed_in_sortie(run, mission, min_visible_s=2.0, radius_m=3.0)}
    assert set(rows) == {2, 3}
    assert rows[2]["near_obs"] == 0 and rows[2]["holding_candidate_m"] is None
    assert rows[3]["near_obs"] == 2 and rows[3]["confirmed_obs"] == 2
    assert rows[3]["holding_candidate_m"] == pytest.approx(8.0, abs=0.1)
    assert rows[3]["nearest_candidate_m"] == pytest.approx(8.0, abs=0.1)

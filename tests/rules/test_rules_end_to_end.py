"""The example rules (examples/rules.toml) through `run` on a simulated sortie with scripted behaviour: a walker,
a lying and a sitting person, a standing one under canopy. Each event is matched to the person the truth puts
nearest to it at the event's time."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analyzer.cli import main
from analyzer.geo.local import geodesic_distance_m
from analyzer.simulate import SimulationParams, simulate_mission

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "rules.toml"
MATCH_M = 3.0


@pytest.fixture(scope="module")
def events_by_person(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[int, set[str]], pd.DataFrame]:
    root = tmp_path_factory.mktemp("rules-e2e")
    params = SimulationParams(seed=7, duration_s=40.0, fps=10.0, n_persons=4, n_walking=1, n_under_canopy=1)
    simulate_mission(root / "m", params, force=True)
    run = ["-q", "run", str(root / "m" / "sortie.mp4"), "--out", str(root / "o"), "--pipeline", str(EXAMPLE)]
    assert main(run) == 0
    persons = pd.read_csv(root / "m" / "truth" / "persons.csv")
    tracks = pd.read_csv(root / "m" / "truth" / "persons_track.csv")
    fired: dict[int, set[str]] = {int(p): set() for p in persons["person_id"]}
    for feature in json.loads((root / "o" / "events.geojson").read_text())["features"]:
        lon, lat = feature["geometry"]["coordinates"][:2]
        props = feature["properties"]
        mid_s = (props["t_start_s"] + props["t_end_s"]) / 2.0
        best = (MATCH_M, None)
        for p in persons.itertuples():
            walk = tracks[tracks["person_id"] == p.person_id]
            if len(walk):  # a walker: where it was at the event's time
                k = int(np.argmin(np.abs(walk["time_s"].to_numpy() - mid_s)))
                plat, plon = walk["lat_deg"].iloc[k], walk["lon_deg"].iloc[k]
            else:
                plat, plon = p.lat_deg, p.lon_deg
            d = geodesic_distance_m(lat, lon, plat, plon)
            if d <= best[0]:
                best = (d, int(p.person_id))
        if best[1] is not None:
            fired[best[1]].add(props["rule"])
    return fired, persons


def _ids(persons: pd.DataFrame, posture: str) -> list[int]:
    return [int(i) for i in persons.loc[persons["posture"] == posture, "person_id"]]


def test_walker_fires_walking_and_static_persons_do_not(events_by_person) -> None:
    fired, persons = events_by_person
    (walker,) = _ids(persons, "walking")
    assert "walking" in fired[walker] and "stationary" not in fired[walker], fired
    for posture in ("lying", "sitting"):
        for pid in _ids(persons, posture):
            assert "walking" not in fired[pid], (posture, fired)


def test_lying_and_sitting_persons_fire_stationary(events_by_person) -> None:
    fired, persons = events_by_person
    for posture in ("lying", "sitting"):
        for pid in _ids(persons, posture):
            assert "stationary" in fired[pid], (posture, fired)

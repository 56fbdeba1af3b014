"""candidates-ellipses.geojson: one Polygon per candidate, its 95 % ellipse about the candidate in the run's frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from analyzer.geo.local import LocalFrame
from analyzer.report.geojson import ellipse_feature, write_candidate_ellipses
from analyzer.report.tables import read_candidates_csv, write_candidates_csv
from analyzer.report.validate import validate_json_file

from .builders import LAT0, LON0, make_candidate

ELLIPSE = {"ellipse_major_95_m": 4.0, "ellipse_minor_95_m": 1.5, "ellipse_orientation_deg": 30.0}


def test_the_ring_has_the_ellipse_axes_and_bearing_about_the_candidate() -> None:
    local = LocalFrame(LAT0, LON0)
    c = make_candidate(1, **ELLIPSE)
    f = ellipse_feature(c, local)
    ring = np.array(f["geometry"]["coordinates"][0])
    assert f["geometry"]["type"] == "Polygon" and np.array_equal(ring[0], ring[-1])
    en = local.to_enu(ring[:, 1], ring[:, 0])[:, :2] - [c.east_m, c.north_m]
    r = np.hypot(en[:, 0], en[:, 1])
    assert r.max() == pytest.approx(4.0, abs=0.02) and r.min() == pytest.approx(1.5, abs=0.05)
    far = en[np.argmax(r)]
    assert np.degrees(np.arctan2(far[0], far[1])) % 180 == pytest.approx(30.0, abs=0.5)
    x, y = ring[:, 0], ring[:, 1]
    assert np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]) > 0  # counter-clockwise (RFC 7946)
    assert f["properties"]["rank"] == 1 and f["properties"]["ellipse_minor_95_m"] == 1.5


def test_the_layer_validates_and_a_candidate_without_an_ellipse_has_no_geometry(tmp_path: Path) -> None:
    path = tmp_path / "candidates-ellipses.geojson"
    cands = [make_candidate(2), make_candidate(1, **ELLIPSE)]
    write_candidate_ellipses(path, cands, LocalFrame(LAT0, LON0))
    fc = json.loads(path.read_text())
    assert [f["properties"]["rank"] for f in fc["features"]] == [1, 2] and fc["name"] == "candidates-ellipses"
    assert fc["features"][1]["geometry"] is None
    assert validate_json_file(path, "candidates-ellipses.geojson") == []
    fc["features"][0]["properties"]["ellipse_orientation_deg"] = 200.0
    path.write_text(json.dumps(fc))
    assert validate_json_file(path, "candidates-ellipses.geojson")  # outside 0..180: a problem


def test_candidates_csv_carries_the_ellipse_and_reads_it_back(tmp_path: Path) -> None:
    path = tmp_path / "candidates.csv"
    write_candidates_csv(path, [make_candidate(1, **ELLIPSE)])
    back = read_candidates_csv(path)[0]
    assert (back.ellipse_major_95_m, back.ellipse_minor_95_m, back.ellipse_orientation_deg) == (4.0, 1.5, 30.0)

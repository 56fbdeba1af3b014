"""coverage.geojson's features validated each against its own kind's definition: the same verdict as the
schema's oneOf over all kinds, on a valid file and on broken ones."""

from __future__ import annotations

import copy
import json

import pytest

from analyzer.report.validate import _validator, validate_instance, validate_json_file


def _square(lon: float, lat: float, d: float = 1e-4) -> list[list[list[float]]]:
    return [[[lon, lat], [lon + d, lat], [lon + d, lat + d], [lon, lat + d], [lon, lat]]]


def _coverage() -> dict:
    head = {
        "type": "Feature",
        "geometry": {"type": "Polygon", "coordinates": _square(8.0, 47.0, 1e-3)},
        "properties": {"kind": "coverage", "area_m2": 9000.0, "footprints": 12, "videos": ["a.mp4"],
                       "skipped_frames": 0, "cell_m": 10.0, "max_gsd_m": 0.05},
    }  # fmt: skip
    cells = [
        {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": _square(8.0 + i * 1e-4, 47.0)},
         "properties": {"kind": "cell", "looks": 1 + i, "best_gsd_m": 0.02}}
        for i in range(5)
    ]  # fmt: skip
    gap = {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": _square(8.0, 47.0005)},
           "properties": {"kind": "gap", "area_m2": 4.0}}  # fmt: skip
    return {"type": "FeatureCollection", "name": "coverage", "features": [head, *cells, gap]}


def _broken(change) -> dict:
    fc = copy.deepcopy(_coverage())
    change(fc)
    return fc


BROKEN = {
    "looks 0": lambda fc: fc["features"][2]["properties"].update(looks=0),
    "latitude 95": lambda fc: fc["features"][3]["geometry"]["coordinates"][0][1].__setitem__(1, 95.0),
    "a ring of 2 positions": lambda fc: fc["features"][4]["geometry"].update(coordinates=[[[8, 47], [8, 47]]]),
    "an extra property": lambda fc: fc["features"][1]["properties"].update(note="x"),
    "an unknown kind": lambda fc: fc["features"][5]["properties"].update(kind="hole"),
    "a kind's definition that is no alternative": lambda fc: fc["features"][5]["properties"].update(kind="ring"),
    "properties not an object": lambda fc: fc["features"][2].update(properties=[1]),
    "a feature that is a string": lambda fc: fc["features"].__setitem__(3, "cell"),
    "a gap as a MultiPolygon": lambda fc: fc["features"][6]["geometry"].update(type="MultiPolygon"),
    "no coverage feature first": lambda fc: fc["features"].pop(0),
    "a wrong name": lambda fc: fc.update(name="cover"),
}


def test_a_valid_coverage_file_passes(tmp_path) -> None:
    path = tmp_path / "coverage.geojson"
    path.write_text(json.dumps(_coverage()))
    assert validate_json_file(path, "coverage") == []
    assert _validator("coverage").is_valid(_coverage())


@pytest.mark.parametrize("what", sorted(BROKEN))
def test_a_broken_coverage_file_is_rejected_as_the_oneof_rejects_it(what, tmp_path) -> None:
    fc = _broken(BROKEN[what])
    assert not _validator("coverage").is_valid(fc)  # the schema's own verdict, every alternative tried
    problems = validate_instance(fc, "coverage", "coverage.geojson")
    assert problems and all(p.startswith("coverage.geojson: ") for p in problems), problems
    if what not in ("no coverage feature first", "a wrong name"):
        assert all("/features/" in p for p in problems), problems


def test_local_refs_are_inlined_and_a_recursive_definition_is_left_to_jsonschema() -> None:
    from analyzer.report.validate import _inlined, _Recursive

    defs = {"pos": {"type": "array"}, "ring": {"type": "array", "items": {"$ref": "#/$defs/pos"}}}
    assert _inlined({"$ref": "#/$defs/ring"}, defs) == {"type": "array", "items": {"type": "array"}}
    with pytest.raises(_Recursive):
        _inlined({"$ref": "#/$defs/tree"}, {"tree": {"items": {"$ref": "#/$defs/tree"}}})

"""The one parameter reader (analyzer.params) and the pipeline schema generated from the stage dataclasses."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jsonschema
import pytest

from analyzer.config import load_pipeline, load_schema, validate_tables
from analyzer.detect._params import DETECTOR_PARAMS, CascadeParams, FusionParams, HotspotParams, HybridParams
from analyzer.errors import ConfigError
from analyzer.params import Params, bounds_of, field_types, json_schema, param
from analyzer.pipeline_schema import pipeline_schema, stage_params
from analyzer.rank import RankParams
from analyzer.telemetry.params import TelemetryParams
from analyzer.track.config import TrackerConfig

SHIPPED = load_schema("pipeline.schema.json")


def _strip(schema):
    """A schema without its prose (descriptions)."""
    if isinstance(schema, dict):
        return {k: _strip(v) for k, v in schema.items() if not (k == "description" and isinstance(v, str))}
    if isinstance(schema, list):
        return [_strip(v) for v in schema]
    return schema


def test_shipped_pipeline_schema_is_the_generated_one() -> None:
    assert pipeline_schema(SHIPPED) == SHIPPED, "run: python -m analyzer.pipeline_schema > schemas/pipeline.schema.json"


@pytest.mark.parametrize("table", sorted(stage_params()))
def test_every_stage_table_has_exactly_the_dataclass_keys_types_and_bounds(table) -> None:
    cls = stage_params()[table]
    shipped = _strip(SHIPPED["properties"][table])
    assert shipped["additionalProperties"] is False
    assert list(shipped["properties"]) == [f.name for f in dataclasses.fields(cls)]
    assert {k: v for k, v in shipped.items() if k != "title"} == _strip(cls.schema())


@pytest.mark.parametrize("kind", sorted(DETECTOR_PARAMS))
def test_every_detector_type_is_strict_and_matches_its_dataclass(kind) -> None:
    shipped = _strip(SHIPPED["$defs"][f"detect_{kind}"])
    cls = DETECTOR_PARAMS[kind]
    assert shipped["additionalProperties"] is False
    assert set(shipped["properties"]) == {"type"} | {f.name for f in dataclasses.fields(cls)}
    generated = _strip(json_schema(cls))
    assert {k: v for k, v in shipped["properties"].items() if k != "type"} == generated["properties"]
    assert SHIPPED["$defs"]["detector"]["properties"]["type"]["enum"] == list(DETECTOR_PARAMS)


def _outside(f: dataclasses.Field, tp) -> list:
    """Values just outside a numeric field's bounds, or not among its choices."""
    b = bounds_of(f)
    out: list = []
    if b.choices is not None:
        out.append("no-such-choice")
    if tp in (int, float):
        step = 1 if tp is int else 1e-3
        if b.lo is not None:
            out.append(b.lo if b.lo_open else (b.lo - step))
        if b.hi is not None:
            out.append(b.hi + step)
        out.append("text")
    if tp is bool:
        out.append(1)
    return out


def _cases():
    classes = {**stage_params(), **{f"detect:{k}": c for k, c in DETECTOR_PARAMS.items()}}
    for name, cls in classes.items():
        hints = field_types(cls)
        for f in dataclasses.fields(cls):
            for bad in _outside(f, hints[f.name]):
                yield pytest.param(name, cls, f.name, bad, id=f"{name}.{f.name}={bad!r}")


@pytest.mark.parametrize(("table", "cls", "name", "bad"), list(_cases()))
def test_reader_and_schema_refuse_the_same_out_of_bounds_values(table, cls, name, bad) -> None:
    if table.startswith("detect:"):
        key, instance = "detect", {"type": cls.type, name: bad}
        if cls is FusionParams:
            instance["detectors"] = [{"type": "hotspot"}, {"type": "hotspot"}]
        if cls is CascadeParams:
            instance.update(proposer={"type": "hotspot"}, confirmer={"type": "hotspot"})
        if cls is HybridParams:
            instance.update(proposer={"type": "hotspot"}, scorer={"type": "onnx"})
        holder = {"detect": instance}
    else:
        key, holder = table, {table: {name: bad}}
    with pytest.raises(ConfigError) as reader:
        cls.from_table({k: v for k, v in holder[key].items() if k != "type"}, key)
    assert reader.value.key == f"{key}.{name}"
    with pytest.raises(ConfigError) as schema:
        validate_tables(holder, "test.toml")
    assert schema.value.key == f"{key}.{name}"


@pytest.mark.parametrize(
    ("table", "value"),
    [
        ("track", {"algoritm": "sort"}),
        ("reid", {"enable": True}),
        ("detect", {"type": "hotspot", "treshold": 3}),
        ("detect", {"type": "fusion", "detectors": [{"type": "hotspot", "k": 1}, {"type": "hog"}]}),
        ("preprocess", {"metod": "none"}),
        ("telemetry", {"coverag": "skip"}),
    ],
)
def test_unknown_keys_are_refused_by_the_schema_of_every_strict_table(table, value) -> None:
    with pytest.raises(ConfigError, match="unknown key"):
        validate_tables({table: value}, "test.toml")


def test_pipeline_parses_every_table_once_and_gives_the_objects() -> None:
    cfg = load_pipeline(None)
    assert isinstance(cfg.params("track"), TrackerConfig)
    assert isinstance(cfg.params("detect"), HybridParams)
    assert isinstance(cfg.params("detect").proposer, HotspotParams)
    assert isinstance(cfg.params("telemetry"), TelemetryParams)
    assert isinstance(cfg.params("rank"), RankParams)
    assert cfg.params("track") is cfg.params("track")
    assert cfg.params("telemetry").coverage == cfg.tables["telemetry"].get("coverage", "error")
    with pytest.raises(ValueError, match="no stage table"):
        cfg.params("trak")


def test_a_bad_value_the_schema_cannot_see_fails_when_the_pipeline_loads(tmp_path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('[track]\nmin_hits = 6\nconfirm_window = 5\n')
    with pytest.raises(ConfigError) as err:
        load_pipeline(p)
    assert err.value.key == "track.min_hits" and err.value.source == str(p)


@dataclass(frozen=True)
class Inner(Params):
    gain: float = param(1.0, lo=0.0, lo_open=True)


@dataclass(frozen=True)
class Outer(Params):
    count: int = param(2, lo=1, hi=5)
    ratio: float = param(0.5, lo=0.0, hi=1.0)
    mode: str = param("a", choices=("a", "b"))
    flag: bool = param(False)
    sizes: tuple[int, int] = param((8, 8), lo=1)
    limit: float | None = param(None, lo=0.0)
    inner: Inner = param(factory=Inner)


def test_reader_converts_and_checks_every_kind_of_field() -> None:
    o = Outer.from_table({"count": 3, "ratio": 1, "sizes": [4, 6], "limit": 2, "inner": {"gain": 3}}, "x")
    assert o == Outer(count=3, ratio=1.0, sizes=(4, 6), limit=2.0, inner=Inner(gain=3.0))
    assert isinstance(o.ratio, float) and isinstance(o.inner.gain, float)
    assert Outer.from_table(None, "x") == Outer()
    assert type(Outer.from_table({"count": 4.0}, "x").count) is int  # a whole float is an integer
    assert o.to_table()["sizes"] == [4, 6] and o.to_table()["inner"] == {"gain": 3.0}


@pytest.mark.parametrize(
    ("table", "key", "reason"),
    [
        ({"cont": 1}, "x.cont", "unknown key (known: count, flag, inner, limit, mode, ratio, sizes)"),
        ({"count": 1.5}, "x.count", "must be an integer, got 1.5"),
        ({"count": True}, "x.count", "must be an integer, got True"),
        ({"count": 6}, "x.count", "must be <= 5, got 6"),
        ({"ratio": math.inf}, "x.ratio", "must be a finite number, got inf"),
        ({"ratio": -0.1}, "x.ratio", "must be >= 0, got -0.1"),
        ({"mode": "c"}, "x.mode", "must be one of a, b, got 'c'"),
        ({"flag": "yes"}, "x.flag", "must be true or false, got 'yes'"),
        ({"sizes": [1, 2, 3]}, "x.sizes", "must be an array of 2 values, got [1, 2, 3]"),
        ({"sizes": [1, 0]}, "x.sizes", "must be >= 1, got 0"),
        ({"limit": -1}, "x.limit", "must be >= 0, got -1"),
        ({"inner": {"gain": 0}}, "x.inner.gain", "must be > 0, got 0"),
        ({"inner": {"bias": 0}}, "x.inner.bias", "unknown key (known: gain)"),
        ({"inner": 3}, "x.inner", "must be a table, got int"),
    ],
)
def test_reader_names_the_dotted_key_of_the_first_problem(table, key, reason) -> None:
    with pytest.raises(ConfigError) as err:
        Outer.from_table(table, "x")
    assert (err.value.key, err.value.reason) == (key, reason)


def test_generated_schema_validates_what_the_reader_accepts() -> None:
    schema = json_schema(Outer)
    good = {"count": 3, "ratio": 1, "sizes": [4, 6], "limit": 2, "inner": {"gain": 3}, "mode": "b", "flag": True}
    jsonschema.validate(good, schema)
    Outer.from_table(good, "x")
    for bad in ({"count": 0}, {"mode": "c"}, {"inner": {"gain": 0}}, {"sizes": [1]}, {"zzz": 1}):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, schema)
        with pytest.raises(ConfigError):
            Outer.from_table(bad, "x")

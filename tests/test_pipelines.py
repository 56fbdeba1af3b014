"""Every named pipeline in pipelines/ loads, validates, and builds every stage it names."""

import pytest

from analyzer.config import available_pipelines, load_pipeline
from analyzer.detect.registry import build_detector
from analyzer.geo.geolocate import GeolocationParams
from analyzer.preprocess import build_preprocessor
from analyzer.rank import RankParams
from analyzer.telemetry.params import TelemetryParams
from analyzer.track import build_tracker


@pytest.mark.parametrize("name", available_pipelines())
def test_named_pipeline_builds(name):
    cfg = load_pipeline(name)
    assert cfg.name == name
    TelemetryParams.from_table({k: v for k, v in cfg.table("telemetry").items()})
    build_preprocessor(cfg.table("preprocess"))
    detector = build_detector(cfg.table("detect"))
    assert detector.name
    build_tracker(cfg.table("track"))
    GeolocationParams.from_table(cfg.table("geolocate"))
    RankParams.from_table(cfg.table("rank"))


def test_the_expected_pipelines_ship():
    assert {"sar-default", "sar-learned", "sar-cascade", "thermaltrack"} <= set(available_pipelines())


def test_rules_example_parses():
    from pathlib import Path

    from analyzer.rules import parse_rules

    path = Path(__file__).resolve().parent.parent / "examples" / "rules.toml"
    cfg = load_pipeline(path)
    assert cfg.table("reid")["enabled"] is True
    assert [r.kind for r in parse_rules(cfg.rules, "rules")] == ["lying_still", "stationary", "moving", "group"]


EXAMPLES = sorted((__import__("pathlib").Path(__file__).resolve().parent.parent / "examples").glob("*.toml"))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_pipeline_builds(path):
    cfg = load_pipeline(path)
    assert build_detector(cfg.table("detect")).name
    build_tracker(cfg.table("track"))
    RankParams.from_table(cfg.table("rank"))


def test_learned_flips_example_is_sar_learned_with_four_views():
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "examples" / "learned-flips.toml"
    cfg, learned = load_pipeline(path), load_pipeline("sar-learned")
    detector = build_detector(cfg.table("detect"))
    assert detector.flip_views == 4
    assert cfg.parsed["pipeline"].analysis_fps == learned.parsed["pipeline"].analysis_fps
    for table in ("track", "reid", "classify", "rank", "output"):
        assert cfg.tables[table] == learned.tables[table]

import pytest

from analyzer.config import available_pipelines, load_pipeline
from analyzer.errors import ConfigError, UsageError


def test_default_pipeline_loads_and_names_every_stage():
    cfg = load_pipeline()
    assert cfg.name == "sar-default"
    for table in ("telemetry", "preprocess", "detect", "track", "geolocate", "rank", "output"):
        assert table in cfg.tables
    assert "sar-default" in available_pipelines()


def test_user_table_replaces_default_table_whole(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('[pipeline]\nname = "mine"\n[rank]\npad_s = 5.0\n')
    cfg = load_pipeline(p)
    assert cfg.name == "mine"
    assert cfg.tables["rank"] == {"pad_s": 5.0}
    assert cfg.tables["detect"]["type"] == "hybrid"  # untouched tables come from sar-default


def test_a_file_with_a_base_starts_from_that_shipped_pipeline(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('[pipeline]\nbase = "sar-learned"\nname = "mine"\n[rank]\npad_s = 5.0\n')
    cfg = load_pipeline(p)
    learned = load_pipeline("sar-learned")
    assert cfg.name == "mine"
    assert cfg.tables["rank"] == {"pad_s": 5.0}  # a table given still replaces the base's whole
    assert cfg.tables["detect"] == learned.tables["detect"]  # the rest is the base's, not sar-default's
    assert cfg.tables["classify"] == learned.tables["classify"]
    assert cfg.parsed["pipeline"].analysis_fps == 0.0  # [pipeline] too: the base's analysis_fps is not kept


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[rank]\npadding = 5.0\n", r"bad\.toml: rank\.padding: unknown key"),
        ("[detectors]\ntype = 'hotspot'\n", "detectors: unknown key"),
        ('[pipeline]\nbase = "sar-lerned"\n', r"bad\.toml: pipeline\.base: 'sar-lerned' is not a shipped pipeline"),
        ('[pipeline]\nbase = "../mine"\n', "pipeline.base: '../mine' is not a shipped pipeline"),
    ],
    ids=["unknown key", "unknown table", "unknown base", "a path as base"],
)
def test_what_a_file_cannot_ask_is_refused_naming_the_file_and_key(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_pipeline(p)


def test_bad_value_names_the_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[telemetry]\ncoverage = 'sometimes'\n")
    with pytest.raises(ConfigError, match="telemetry.coverage"):
        load_pipeline(p)


def test_invalid_toml_and_missing_pipeline(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[rank\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_pipeline(p)
    with pytest.raises(UsageError, match="no such pipeline"):
        load_pipeline("does-not-exist")


def test_overrides_apply_and_are_validated():
    cfg = load_pipeline(None, {"telemetry": {"time_offset_s": 1.5}})
    assert cfg.tables["telemetry"]["time_offset_s"] == 1.5
    assert cfg.tables["telemetry"]["max_gap_s"] == 2.0


def test_analysis_fps_sets_each_video_s_stride(tmp_path):
    p = tmp_path / "rate.toml"
    p.write_text("[pipeline]\nanalysis_fps = 10.0\n")
    params = load_pipeline(p).params("pipeline")
    assert [params.stride_for(fps) for fps in (30.0, 29.97, 25.0, 10.0, 8.0, None)] == [3, 3, 2, 1, 1, 1]
    assert load_pipeline().params("pipeline").stride_for(30.0) == 3  # sar-default analyses ~10 frames/s
    assert load_pipeline("sar-hotspot").params("pipeline").stride_for(30.0) == 1
    p.write_text("[pipeline]\nanalysis_fps = 10.0\nframe_stride = 3\n")
    with pytest.raises(ConfigError, match="pipeline.analysis_fps: give frame_stride or analysis_fps, not both"):
        load_pipeline(p)

"""The object classifier: features, the shipped model's decisions, pooling, config and the model file."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from analyzer.classify import (
    ClassifyParams,
    classify_tracks,
    demote,
    detector_pad_px,
    pooled_logit,
    run_stage,
)
from analyzer.classify.features import FEATURES, motion_features, track_features
from analyzer.classify.model import MODEL_PATH, load_models
from analyzer.config import load_pipeline
from analyzer.errors import ConfigError

from .conftest import FPS, FX, PAD_PX, PLANE_UP_M, camera_above, scripted_track, wandering_path


def _features(obs: pd.DataFrame) -> pd.Series:
    feats = track_features(obs, camera_above(len(obs)), {"sortie": (FX, FX)}, PLANE_UP_M, PAD_PX)
    return feats.iloc[0]


def test_a_view_outside_the_model_domain_is_not_classified() -> None:
    graze, heading = wandering_path(6.0, 0.35, seed=5)
    nadir = _decide([scripted_track(1, graze, 1.3, 0.45, heading, contrast=66.0, score=0.7, seed=1)])
    assert nadir.tracks["probability"].isna().all() and not nadir.tracks["demoted"].any()  # 90 deg: never fitted


def test_physical_size_comes_back_from_pixels_and_range() -> None:
    path = np.zeros((150, 2))
    f = _features(scripted_track(1, path, length_m=1.8, width_m=0.5, heading_deg=0.0))
    assert f["long_m"] == pytest.approx(1.8, rel=0.02)
    assert f["short_m"] == pytest.approx(0.5, rel=0.05)
    assert f["depression_deg"] == pytest.approx(90.0, abs=1.0)
    assert f["duration_s"] == pytest.approx(149 / FPS)


def test_motion_features_tell_still_walking_and_grazing_apart() -> None:
    t = np.arange(180) / FPS
    rng = np.random.default_rng(1)
    still = motion_features(t, rng.normal(0, 0.1, (180, 2)))
    walk = motion_features(t, np.column_stack([1.2 * t, np.zeros_like(t)]) + rng.normal(0, 0.1, (180, 2)))
    graze, _ = wandering_path(6.0, 0.3, seed=3)
    grazing = motion_features(t, graze + rng.normal(0, 0.1, (180, 2)))
    assert still[0] < 0.1 and walk[0] == pytest.approx(1.2, abs=0.05)
    assert walk[1] < 0.2  # straight: the line explains the motion
    assert still[0] < grazing[0] < walk[0]


def _decide(tracks: list[pd.DataFrame], person_ids: pd.DataFrame | None = None):
    obs = pd.concat(tracks, ignore_index=True)
    n = int(obs["frame"].max()) + 1
    params = ClassifyParams(enabled=True)
    return classify_tracks(
        obs, camera_above(n), {"sortie": (FX, FX)}, PLANE_UP_M, params, params.load(), PAD_PX, person_ids
    )


def test_the_shipped_model_demotes_a_grazing_deer_and_keeps_lying_and_walking_persons() -> None:
    graze, heading = wandering_path(6.0, 0.35, seed=5)
    deer = scripted_track(1, graze + 20.0, 1.3, 0.45, heading, contrast=66.0, score=0.7, seed=1)
    lying = scripted_track(2, np.tile([20.0, -8.0], (180, 1)), 1.8, 0.5, 30.0, contrast=93.0, score=0.95, seed=2)
    t = np.arange(180) / FPS
    walker = scripted_track(3, np.column_stack([1.2 * t, -20 + 0 * t]), 0.45, 0.35, 90.0, contrast=85.0, seed=3)
    result = _decide([deer, lying, walker])
    by_id = result.tracks.set_index("track_id")
    assert by_id["probability"].notna().all()  # all three inside the model's domain (views 55-80 deg)
    assert bool(by_id.loc[1, "demoted"]) and by_id.loc[1, "label"] == "animal"
    assert not by_id.loc[2, "demoted"] and not by_id.loc[3, "demoted"]
    summary = result.summary()
    assert summary["tracks_demoted"] == 1 and summary["demoted_by_label"] == {"animal": 1}


def test_a_short_fragment_follows_its_reidentified_individual() -> None:
    graze, heading = wandering_path(6.0, 0.35, seed=5)
    deer = scripted_track(1, graze + 20.0, 1.3, 0.45, heading, contrast=66.0, score=0.7, seed=1)
    fragment = scripted_track(2, np.full((20, 2), 23.0), 1.3, 0.45, 0.0, contrast=66.0, score=0.7, seed=2)
    ids = pd.DataFrame({"video": "sortie", "track_id": [1, 2], "person_id": [7, 7]})
    alone = _decide([deer, fragment]).tracks.set_index("track_id")
    pooled = _decide([deer, fragment], ids).tracks.set_index("track_id")
    assert math.isnan(alone.loc[2, "probability"]) and not alone.loc[2, "demoted"]  # 0.6 s: not classified
    assert pooled.loc[2, "demoted"] and pooled.loc[1, "demoted"]


def test_pooled_logit_weights_by_frames_and_ignores_unclassified() -> None:
    logit = np.array([2.0, -1.0, np.nan, 0.5])
    pooled = pooled_logit(logit, np.array([30, 10, 5, 8]), np.array(["a", "a", "a", "b"]))
    assert pooled[:3] == pytest.approx([(2.0 * 30 - 10) / 40] * 3)
    assert pooled[3] == 0.5
    assert math.isnan(pooled_logit(np.array([np.nan]), np.array([3]), np.array(["c"]))[0])


def test_demote_changes_only_the_demoted_tracks_class() -> None:
    graze, heading = wandering_path(6.0, 0.35, seed=5)
    deer = scripted_track(1, graze + 20.0, 1.3, 0.45, heading, contrast=66.0, score=0.7, seed=1)
    walker = scripted_track(3, np.column_stack([np.arange(180) / 25, np.full(180, -20.0)]), 0.45, 0.35, seed=3)
    obs = pd.concat([deer, walker], ignore_index=True)
    out = demote(obs, _decide([deer, walker]))
    assert set(out.loc[out["track_id"] == 1, "class_id"]) == {10}
    assert set(out.loc[out["track_id"] == 3, "class_id"]) == {0}
    assert set(obs["class_id"]) == {0}  # the input is not modified


def test_the_shipped_model_file_is_valid_and_uses_known_features() -> None:
    models = load_models(MODEL_PATH)
    assert [m.label for m in models] == ["animal"]
    for model in models:
        assert set(model.features) <= set(FEATURES) and 0.0 < model.threshold < 1.0
    doc = json.loads(MODEL_PATH.read_text())
    assert set(doc["provenance"]["seeds"]).isdisjoint({7, 11, *range(14)})


def test_a_broken_model_file_is_refused_with_the_key(tmp_path) -> None:
    doc = json.loads(MODEL_PATH.read_text())
    doc["models"][0]["coef"] = doc["models"][0]["coef"][:-1]
    bad = tmp_path / "m.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="same length") as err:
        ClassifyParams(enabled=True, model=str(bad)).load()
    assert err.value.key == "classify.model"
    doc = json.loads(MODEL_PATH.read_text())
    doc["models"][0]["threshold"] = 2
    bad.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="threshold"):
        ClassifyParams(enabled=True, model=str(bad)).load()
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="cannot read"):
        ClassifyParams(enabled=True, model=str(bad)).load()


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"bogus": 1}, "classify.bogus"),
        ({"threshold_offset": "high"}, "classify.threshold_offset"),
        ({"class_id": 0}, "classify.class_id"),
        ({"enabled": "yes"}, "classify.enabled"),
        ({"min_duration_s": -1.0}, "classify.min_duration_s"),
    ],
)
def test_bad_classify_tables_are_refused_naming_the_key(table, key) -> None:
    with pytest.raises(ConfigError) as err:
        load_pipeline(None, overrides={"classify": table})
    assert err.value.key == key
    with pytest.raises(ConfigError) as err:
        ClassifyParams.from_table(table)
    assert err.value.key == key


def test_sar_hotspot_classifies_and_other_detectors_are_left_alone(caplog) -> None:
    cfg = load_pipeline("sar-hotspot")
    assert ClassifyParams.from_table(cfg.table("classify")).enabled
    # sar-default's hybrid runs at 10 frames/s, off the model's fitted 30: off there (docs/generalization.md)
    assert not ClassifyParams.from_table(load_pipeline(None).table("classify")).enabled
    obs = scripted_track(1, np.zeros((90, 2)), 0.5, 0.4)
    args = (obs, camera_above(90), {"sortie": (FX, FX)}, PLANE_UP_M)
    assert run_stage({"enabled": False}, {"type": "hotspot"}, *args) is None
    assert run_stage({"enabled": True}, {"type": "onnx"}, *args) is None
    assert "not applied to onnx tracks" in caplog.text
    assert run_stage({"enabled": True}, {"type": "hotspot"}, *args) is not None
    hybrid = {"type": "hybrid", "proposer": {"type": "hotspot"}, "scorer": {"type": "onnx"}}
    assert run_stage({"enabled": True}, hybrid, *args) is not None  # its boxes are the hot-spot proposals'
    assert detector_pad_px(hybrid) == detector_pad_px({"type": "hotspot"}) > 0


def test_a_higher_threshold_offset_demotes_less() -> None:
    graze, heading = wandering_path(6.0, 0.35, seed=5)
    deer = scripted_track(1, graze + 20.0, 1.3, 0.45, heading, contrast=66.0, score=0.7, seed=1)
    obs, cams = deer, camera_above(len(deer))
    loose = classify_tracks(
        obs, cams, {"sortie": (FX, FX)}, PLANE_UP_M, ClassifyParams(enabled=True), ClassifyParams().load(), PAD_PX
    )
    strict_params = ClassifyParams(enabled=True, threshold_offset=20.0)
    strict = classify_tracks(obs, cams, {"sortie": (FX, FX)}, PLANE_UP_M, strict_params, strict_params.load(), PAD_PX)
    assert loose.tracks["demoted"].all() and not strict.tracks["demoted"].any()

"""tools/export_sim_frames.py: frames, person boxes and the hard negatives (animals, warm rocks) of a simulated
sortie, written by the project's own simulator."""

import json

import cv2
import numpy as np
import pandas as pd
import pytest

from analyzer.evaluation.coco import load_annotations
from analyzer.simulate import SimulationParams, simulate_mission


@pytest.fixture(scope="module")
def exporter(load_tool):
    return load_tool("export_sim_frames")


def test_hard_negatives_are_the_clutter_boxes_of_each_exported_frame(exporter, tmp_path):
    mission = tmp_path / "missions" / "s1"
    simulate_mission(mission, SimulationParams(seed=11, duration_s=3.0, fps=10.0), force=True)
    out = tmp_path / "frames"
    (out / "images" / "sim").mkdir(parents=True)
    images, annotations, hard = [], [], {}
    exporter.export_sortie(mission, "s1", out, 1.0, 0.4, images, annotations, hard)
    assert [im["filename"] for im in images] == ["s1_00001.jpg", "s1_00011.jpg", "s1_00021.jpg"]
    assert set(hard) == {im["filename"] for im in images}
    clutter = pd.read_csv(mission / "truth" / "clutter_gt.txt", header=None,
                          names=["frame", "id", "x", "y", "w", "h", "conf", "cls", "vis"])
    for frame in (1, 11, 21):
        rows = clutter[(clutter.frame == frame) & clutter.cls.isin([2, 3]) & (clutter.vis >= 0.4)]
        expected = np.c_[rows.x, rows.y, rows.x + rows.w, rows.y + rows.h]
        np.testing.assert_allclose(np.asarray(hard[f"s1_{frame:05d}.jpg"]).reshape(-1, 4), expected)
    assert sum(len(v) for v in hard.values()) > 0  # the default scene has warm rocks in view
    assert cv2.imread(str(out / "images" / "sim" / "s1_00011.jpg"), cv2.IMREAD_GRAYSCALE).shape == (512, 640)


def test_the_annotations_read_as_a_hit_uav_root(exporter, tmp_path, monkeypatch):
    import analyzer.simulate.randomize as randomize

    monkeypatch.setattr(randomize, "domain_randomized",
                        lambda seed: SimulationParams(seed=seed, duration_s=2.0, fps=10.0))
    assert exporter.main(["--out", str(tmp_path), "--sorties", "1", "--seed-base", "60000", "--duration", "2"]) == 0
    gt = load_annotations(tmp_path / "annotations" / "sim.json")
    hard = json.loads((tmp_path / "annotations" / "sim-hard-negatives.json").read_text())
    assert [im.file_name for im in gt.images] == sorted(hard) == ["s60000_00001.jpg", "s60000_00011.jpg"]


def test_daylight_reaches_every_sortie_and_the_annotations(exporter, tmp_path, monkeypatch):
    import analyzer.simulate.randomize as randomize

    monkeypatch.setattr(randomize, "domain_randomized",
                        lambda seed: SimulationParams(seed=seed, duration_s=2.0, fps=10.0, person_contrast="measured"))
    args = ["--out", str(tmp_path), "--sorties", "1", "--seed-base", "60000", "--duration", "2", "--daylight", "day",
            "--surround-texture-gain", "1"]
    assert exporter.main(args) == 0
    manifest = json.loads((tmp_path / "missions" / "s60000" / "mission.json").read_text())
    assert manifest["params"]["daylight"] == "day" and manifest["params"]["surround_texture_gain"] == 1.0
    info = json.loads((tmp_path / "annotations" / "sim.json").read_text())["info"]
    assert info["daylight"] == "day" and info["surround_texture_gain"] == 1.0

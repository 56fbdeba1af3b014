"""The training script's box targets and GIoU loss (tools/train_detector.py; needs torch, skipped without it)."""

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def td(load_tool):
    return load_tool("train_detector")


def targets(td, boxes, **kw):
    boxes = np.asarray(boxes, np.float32)
    return td.build_targets(boxes, np.zeros(len(boxes), int), np.zeros((0, 4), np.float32), (16, 16), 4, **kw)


def test_neighbour_cells_point_back_to_the_centre(td):
    # box 8..20 x 10..30 px = cells 2..5 x 2.5..7.5: centre (3.5, 5.0) in cell (3, 5)
    heat, valid, reg, centre, weight, _ = targets(td, [[8, 10, 20, 30]], box_radius=1)
    assert centre.sum() == 1 and centre[5, 3] == 1
    cells = np.argwhere(weight > 0)
    assert len(cells) == 9 and weight.sum() == pytest.approx(1.0)
    for jy, jx in cells:  # every trained cell decodes to the same box
        np.testing.assert_allclose(reg[:, jy, jx], [3.0, 5.0, 3.5 - jx, 5.0 - jy], atol=1e-6)
    assert weight[5, 3] == weight.max()


def test_defaults_train_the_centre_only(td):
    heat, valid, reg, centre, weight, background = targets(td, [[8, 10, 20, 30]])
    assert (background == 1).all()  # no hard negatives: plain background weights
    np.testing.assert_array_equal(weight, centre)
    wide = targets(td, [[8, 10, 14, 22]], min_radius=1)[0][0]
    narrow = targets(td, [[8, 10, 14, 22]])[0][0]  # a 1.5 x 3 cell box: CenterNet radius 0
    assert (narrow > 0).sum() == 1 and (wide > 0).sum() == 9 and wide.max() == 1.0


def test_small_object_keeps_its_cells_next_to_a_large_one(td):
    big, small = [0, 0, 64, 64], [36, 36, 44, 44]  # small centre (10, 10) inside big's, big centre (8, 8)
    _, _, reg, centre, weight, _ = targets(td, [small, big], box_radius=2)
    assert centre[10, 10] == 1 and centre[8, 8] == 1
    np.testing.assert_allclose(reg[:2, 9, 9], [2.0, 2.0])  # in both regions: the small box keeps it
    np.testing.assert_allclose(reg[:2, 8, 8], [16.0, 16.0])  # the big box's centre is not taken over


def test_hard_negative_boxes_weigh_the_background_term(td):
    rock = np.asarray([[32, 16, 48, 24]], np.float32)  # cells 8..12 x 4..6
    background = targets(td, [[8, 10, 20, 30]], hard=rock, hard_weight=4.0)[5]
    assert (background[4:6, 8:12] == 4.0).all() and background.sum() == 16 * 16 - 8 + 8 * 4.0
    assert (targets(td, [[8, 10, 20, 30]], hard=rock, hard_weight=1.0)[5] == 1).all()
    heat = torch.zeros(1, 4, 16, 16)
    logits = torch.full((1, 4, 16, 16), -9.0)  # confident background everywhere ...
    logits[0, 0, 5, 9] = 1.0  # a person score on the rock
    args = (logits, torch.zeros(1, 4, 16, 16), heat, torch.ones(1, 16, 16), torch.zeros(1, 4, 16, 16),
            torch.zeros(1, 16, 16), torch.zeros(1, 16, 16))
    plain = td.centernet_loss(*args)[1][0]
    weighted = td.centernet_loss(*args, neg_weight=torch.from_numpy(background[None]))[1][0]
    assert weighted == pytest.approx(4.0 * plain, rel=1e-3)  # ... so the rock's cell is the loss, 4 x


def test_hard_negatives_follow_the_augmentation(td):
    """A hard-negative box goes through scale, crop, clipping and flips exactly as an ignore region does, and
    carrying it changes none of the random draws."""
    img = np.arange(64 * 80, dtype=np.uint8).reshape(64, 80)
    person, rock = np.asarray([[10, 10, 20, 30]], np.float32), np.asarray([[50, 40, 60, 50]], np.float32)
    none = np.zeros((0, 4), np.float32)
    for seed in range(8):
        as_ignore = td.augment(img, person, rock, (48, 64), np.random.default_rng(seed))
        out = td.augment(img, person, none, (48, 64), np.random.default_rng(seed), rock)
        np.testing.assert_array_equal(out[0], as_ignore[0])  # same image, same person box
        np.testing.assert_array_equal(out[1], as_ignore[1])
        np.testing.assert_array_equal(out[4], as_ignore[3][:1])  # the rock where the ignore region went
        np.testing.assert_array_equal(out[3], as_ignore[3][1:])  # the ignores: only the boxes the crop cut


def test_giou_loss(td):
    reg = torch.zeros(1, 4, 2, 2)
    reg[0, :, 0, 0] = torch.tensor([2.0, 2.0, 0.5, 0.5])
    weight = torch.zeros(1, 2, 2)
    weight[0, 0, 0] = 1.0
    assert td.giou_loss(reg.clone(), reg, weight).item() == pytest.approx(0.0, abs=1e-6)
    pred = reg.clone()
    pred[0, 2, 0, 0] = 1.5  # shifted by half a width: IoU 1/3, hull = union, so GIoU = IoU
    assert td.giou_loss(pred, reg, weight).item() == pytest.approx(1 - 1 / 3, abs=1e-6)
    pred[0, 2, 0, 0] = 4.5  # disjoint: 1 - GIoU = 1 + (hull - union) / hull
    assert td.giou_loss(pred, reg, weight).item() == pytest.approx(1 + (12 - 8) / 12, abs=1e-6)


def _tiny_hituav(tmp_path):
    """tests/data/hit-uav's five real images laid out as a HIT-UAV root with only a train split."""
    import shutil

    src = Path(__file__).resolve().parents[1] / "data" / "hit-uav"
    (tmp_path / "images" / "train").mkdir(parents=True)
    (tmp_path / "annotations").mkdir()
    for image in src.glob("*.jpg"):
        shutil.copy(image, tmp_path / "images" / "train" / image.name)
    shutil.copy(src / "annotations.json", tmp_path / "annotations" / "train.json")
    return tmp_path


def _run(td, data, out, *extra):
    args = ["--data", str(data), "--out", str(out), "--onnx", str(out / "m.onnx"), "--epochs", "3", "--batch", "2",
            "--crop", "128", "160", "--holdout", "1", "--eval-every", "9", "--threads", "1", "--checkpoint-every", "1"]
    assert td.main([*args, *extra]) == 0
    return torch.load(out / "resume.pt", weights_only=False)


def test_resume_continues_the_run_exactly(td, tmp_path):
    data = _tiny_hituav(tmp_path / "data")
    straight = _run(td, data, tmp_path / "a", "--max-steps", "5")
    _run(td, data, tmp_path / "b", "--max-steps", "3")  # interrupted mid-epoch 1 (2 steps per epoch)
    resumed = _run(td, data, tmp_path / "b", "--max-steps", "5", "--resume")
    assert straight["step"] == resumed["step"] == 5
    for name, value in straight["model"].items():
        assert torch.equal(value, resumed["model"][name]), name
    assert resumed["elapsed_s"] > 0


def test_resume_without_a_checkpoint_is_refused(td, tmp_path):
    with pytest.raises(SystemExit, match="no checkpoint"):
        td.main(["--data", str(_tiny_hituav(tmp_path / "data")), "--out", str(tmp_path / "none"), "--holdout", "1",
                 "--resume"])


def test_onnx_warm_start_reproduces_the_shipped_model(td):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    model = Path(__file__).resolve().parents[2] / "analyzer" / "data" / "models" / "sar-centernet.onnx"
    net = td.ThermalCenterNet()
    td.load_onnx_weights(net, model)
    image = np.random.default_rng(3).integers(0, 255, (1, 1, 64, 96)).astype(np.float32)
    with torch.no_grad():
        ours = td.ExportWrapper(net).eval()(torch.from_numpy(image)).numpy()
    theirs = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"]).run(None, {"image8": image})[0]
    np.testing.assert_allclose(ours, theirs, atol=1e-4)

"""Test-time flips (analyzer/detect/view_fusion.py): mirroring back, the fusion of the views' boxes, and the onnx
detector's ``flip_views`` end to end on constant graphs and on the shipped model."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from test_onnx_detector import HITUAV_SAMPLES, SAMPLE_IOU, SAMPLE_MIN_PERSON_RECALL, constant_model, frame

from analyzer.boxes import pair_iou
from analyzer.detect.base import FrameContext
from analyzer.detect.onnx_detector import OnnxDetector, build
from analyzer.detect.view_fusion import (
    NEAR_PX,
    flip_tensor,
    fuse_views,
    mutual_best,
    near_pairs,
    unflip_boxes,
)
from analyzer.errors import ConfigError
from analyzer.evaluation.coco import box_iou, load_annotations


def test_unflip_undoes_the_mirror_of_the_input():
    boxes = np.array([[2, 3, 10, 7], [30, 0, 32, 16]], np.float32)
    h = unflip_boxes(boxes, 32, 16, True, False)
    np.testing.assert_array_equal(h, [[22, 3, 30, 7], [0, 0, 2, 16]])
    np.testing.assert_array_equal(unflip_boxes(h, 32, 16, True, False), boxes)
    np.testing.assert_array_equal(unflip_boxes(boxes, 32, 16, False, True), [[2, 9, 10, 13], [30, 0, 32, 16]])
    tensor = np.arange(6, dtype=np.float32).reshape(1, 1, 2, 3)
    np.testing.assert_array_equal(flip_tensor(tensor, True, True)[0, 0], [[5, 4, 3], [2, 1, 0]])


def test_one_object_per_box_all_views_see_and_mean_scores():
    person = np.array([[10, 10, 20, 30]], np.float32)
    shifted = person + [1, 0, 1, 0]
    views = [(person, np.array([0.8], np.float32), np.array([0])),
             (shifted, np.array([0.4], np.float32), np.array([0]))]  # fmt: skip
    xyxy, score, cls = fuse_views(views)
    assert len(score) == 1 and cls[0] == 0
    np.testing.assert_allclose(score, [0.6])
    np.testing.assert_allclose(xyxy[0], [10 + 1 / 3, 10, 20 + 1 / 3, 30], atol=1e-5)  # score-weighted


def test_boxes_one_view_sees_keep_their_share_and_neighbours_stay_apart():
    a = np.array([[10, 10, 20, 30], [24, 10, 34, 30]], np.float32)  # two persons side by side (IoU 0)
    b = np.array([[10, 10, 20, 30]], np.float32)
    views = [(a, np.array([0.9, 0.6], np.float32), np.array([0, 0])),
             (b, np.array([0.7], np.float32), np.array([0]))]  # fmt: skip
    xyxy, score, _ = fuse_views(views)
    order = np.argsort(xyxy[:, 0])
    np.testing.assert_allclose(score[order], [0.8, 0.3])
    # another class at the same place is another object
    views = [(b, np.array([0.9], np.float32), np.array([0])), (b, np.array([0.9], np.float32), np.array([1]))]
    _, score, cls = fuse_views(views)
    assert sorted(cls.tolist()) == [0, 1] and np.allclose(score, 0.45)
    empty = (np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64))
    xyxy, score, cls = fuse_views([empty, (b, np.array([0.5], np.float32), np.array([0])), empty, empty])
    np.testing.assert_allclose(score, [0.125])


def test_near_pairs_hold_every_pair_of_near_centres():
    rng = np.random.default_rng(4)
    for _ in range(20):
        def boxes(n):
            xy = rng.uniform(0, 60, (n, 2))
            wh = rng.uniform(4, 40, (n, 2))
            return np.c_[xy, xy + wh].astype(np.float32)
        a, b = boxes(60), boxes(50)
        centre_a, centre_b = (a[:, :2] + a[:, 2:]) / 2, (b[:, :2] + b[:, 2:]) / 2
        near = (np.abs(centre_a[:, None] - centre_b[None]) < NEAR_PX).all(axis=2)
        i, j = near_pairs(a, b)
        found = np.zeros_like(near)
        found[i, j] = True
        assert (found == near).all() and len(i) == near.sum()
        np.testing.assert_allclose(pair_iou(a[i], b[j]), box_iou(a, b)[i, j], atol=1e-6)


def test_mutual_best_pairs_are_each_others_best():
    i = np.array([0, 0, 1, 1])
    j = np.array([0, 1, 0, 1])
    iou = np.array([0.9, 0.5, 0.8, 0.4])  # 0 and 1 both like column 0 best; 0 has it
    bi, bj = mutual_best(i, j, iou)
    assert list(zip(bi.tolist(), bj.tolist(), strict=True)) == [(0, 0)]
    assert mutual_best(np.zeros(0, int), np.zeros(0, int), np.zeros(0))[0].size == 0


def _peak_model(tmp_path, cell_x: int, offset_x: float):
    out = np.zeros((1, 1 + 4, 8, 8), np.float32)
    out[0, 0, 3, cell_x] = 0.9
    out[0, 1:, 3, cell_x] = [8.0, 6.0, offset_x, 0.5]
    return constant_model(tmp_path / f"peak-{cell_x}.onnx", [1, 1, 32, 32], out)


@pytest.mark.parametrize("views", [2, 4])
def test_flip_views_of_a_model_that_sees_the_same_body_in_every_view(tmp_path, views):
    # a graph that always answers "a body centred at x = (3 + 1) * 4 = 16": the middle of the 32 px input, so the
    # left-right mirror of every view's answer is the same box; the top-bottom mirror moves it (y 14 -> 18)
    det = OnnxDetector(_peak_model(tmp_path, 3, 1.0), score_threshold=0.1, flip_views=views)
    result = det.detect(frame(32, 32))
    if views == 2:
        assert len(result) == 1
        np.testing.assert_allclose(result.score, [0.9], atol=1e-6)
        np.testing.assert_allclose(result.xyxy[0], [12, 11, 20, 17], atol=1e-5)
    else:  # two places (y 14 and 18: IoU 0.2 < MATCH_IOU), each seen by two of the four views
        assert len(result) == 2
        np.testing.assert_allclose(result.score, [0.45, 0.45], atol=1e-6)


def test_flip_views_of_a_model_that_sees_a_body_in_one_view_only(tmp_path):
    # always "a body at x = 22" whatever the input: in the mirrored view that is x = 10 of the frame, so the two
    # views disagree and each place keeps half the score
    det = OnnxDetector(_peak_model(tmp_path, 5, 0.5), score_threshold=0.1, flip_views=2)
    result = det.detect(frame(32, 32))
    centres = np.sort((result.xyxy[:, 0] + result.xyxy[:, 2]) / 2)
    np.testing.assert_allclose(centres, [10, 22], atol=1e-5)
    np.testing.assert_allclose(result.score, [0.45, 0.45], atol=1e-6)


def test_flip_views_must_be_1_2_or_4():
    with pytest.raises(ConfigError) as info:
        build({"flip_views": 3}, "detect.scorer")
    assert info.value.key == "detect.scorer.flip_views"


def test_shipped_model_with_flips_finds_the_annotated_persons():
    det = build({"score_threshold": 0.3, "flip_views": 2, "threads": 1}, "detect")
    gt = load_annotations(HITUAV_SAMPLES / "annotations.json")
    found = total = 0
    for im in gt.images:
        img = cv2.imread(str(HITUAV_SAMPLES / im.file_name), cv2.IMREAD_GRAYSCALE)
        result = det.detect(FrameContext(index=0, t_ns=0, image8=img, raw=img))
        iou = box_iou(im.xyxy[im.class_id == 0], result.xyxy[result.class_id == 0])
        found += int((iou.max(axis=1, initial=0.0) >= SAMPLE_IOU).sum())
        total += int((im.class_id == 0).sum())
    assert total >= 20 and found / total >= SAMPLE_MIN_PERSON_RECALL

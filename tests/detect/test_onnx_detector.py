"""OnnxDetector: decoding of the three layouts, letterbox un-mapping, class-aware NMS, config validation, and
the shipped model on a few real HIT-UAV frames."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from analyzer.detect.base import FrameContext
from analyzer.detect.onnx_detector import (
    BUILTIN_MODEL,
    OnnxDetector,
    box_ring_contrast,
    build,
    nms_class_aware,
)
from analyzer.errors import ConfigError
from analyzer.evaluation.coco import box_iou, load_annotations

HITUAV_SAMPLES = Path(__file__).resolve().parents[1] / "data" / "hit-uav"
# The shipped model finds 43 of the 49 persons here at score >= 0.3 (IoU >= 0.2); the bound leaves margin.
SAMPLE_MIN_PERSON_RECALL = 0.75  # measured 45/49 = 0.92 at score 0.3 (sar-centernet; 43/49 with the previous model; see the README there)
SAMPLE_IOU = 0.2


def constant_model(path: Path, input_shape: list, output: np.ndarray, metadata: dict[str, str] | None = None) -> Path:
    """A graph whose output is ``output`` (plus 0 x mean(input), so the input is really consumed)."""
    const = numpy_helper.from_array(output.astype(np.float32), "const")
    nodes = [
        helper.make_node("ReduceMean", ["image"], ["mean"], keepdims=0),
        helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
        helper.make_node("Add", ["const", "nothing"], ["out"]),
    ]
    graph = helper.make_graph(
        nodes,
        "constant",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, input_shape)],
        [helper.make_tensor_value_info("out", TensorProto.FLOAT, list(output.shape))],
        initializer=[const, numpy_helper.from_array(np.zeros((), np.float32), "zero")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for k, v in (metadata or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def frame(w: int, h: int, value: int = 100) -> FrameContext:
    img = np.full((h, w), value, np.uint8)
    return FrameContext(index=0, t_ns=0, image8=img, raw=img)


def test_yolov8_layout_letterbox_unmapping_and_class_aware_nms(tmp_path):
    # (1, 4 + 2, N): cx, cy, w, h in model px. A: class 0; B: class-0 duplicate of A (suppressed); C: class 1
    # on top of A (kept: NMS is per class); D and the zero columns: below the threshold.
    boxes = np.array([[20, 21, 20, 20], [20, 20, 21, 40], [10, 10, 10, 10], [10, 10, 10, 10]], np.float32)
    scores = np.array([[0.9, 0.6, 0.1, 0.05], [0.0, 0.1, 0.7, 0.0]], np.float32)
    out = np.concatenate([np.concatenate([boxes, scores]), np.zeros((6, 6), np.float32)], axis=1)[None]
    path = constant_model(tmp_path / "v8.onnx", [1, 3, 64, 64], out)
    det = build({"model": str(path), "score_threshold": 0.3, "class_map": {"0": 0, "1": 5}}, "detect")
    assert det.format == "yolov8"  # guessed from (1, 6, 10): channels < anchors
    result = det.detect(frame(128, 96))  # scale 0.5 into the 64x64 input
    order = np.argsort(result.class_id)
    assert result.class_id[order].tolist() == [0, 5]
    np.testing.assert_allclose(result.score[order], [0.9, 0.7], rtol=1e-6)
    # model px x2 -> frame px
    np.testing.assert_allclose(result.xyxy[order[0]], [30, 30, 50, 50], atol=1e-4)
    np.testing.assert_allclose(result.xyxy[order[1]], [30, 32, 50, 52], atol=1e-4)
    assert np.isfinite(result.contrast).all()


def test_yolov8_unmapped_class_is_dropped(tmp_path):
    out = np.zeros((6, 8), np.float32)
    out[:, 0] = [20, 20, 10, 10, 0.1, 0.9]
    out = out[None]
    path = constant_model(tmp_path / "v8.onnx", [1, 1, 64, 64], out, {"format": "yolov8"})
    det = build({"model": str(path), "class_map": {"0": 0}}, "detect")
    assert len(det.detect(frame(64, 64))) == 0


def test_yolox_grid_decoding_with_padding(tmp_path):
    n_anchors = 8 * 8 + 4 * 4 + 2 * 2  # strides 8, 16, 32 on 64x64
    out = np.zeros((1, n_anchors, 5 + 2), np.float32)
    # stride-16 cell (x=2, y=1): index 64 + 1 * 4 + 2
    out[0, 70] = [0.5, 0.5, math.log(2.0), 0.0, 0.9, 0.1, 0.8]
    out[0, 0] = [0.0, 0.0, 0.0, 0.0, 0.2, 0.5, 0.5]  # score 0.1: below threshold
    path = constant_model(tmp_path / "yolox.onnx", [1, 1, 64, 64], out)
    det = OnnxDetector(path, score_threshold=0.3, measure_contrast=False)
    assert det.format == "yolox"
    result = det.detect(frame(64, 48))  # scale 1, bottom padding only
    assert len(result) == 1
    assert result.class_id.tolist() == [1]
    np.testing.assert_allclose(result.score, [0.72], rtol=1e-5)
    # centre ((2 + .5) * 16, (1 + .5) * 16) = (40, 24), w = 2 * 16, h = 16
    np.testing.assert_allclose(result.xyxy[0], [24, 16, 56, 32], atol=1e-4)
    assert np.isnan(result.contrast).all()
    # a frame twice as large is resized by 0.5: the box doubles
    np.testing.assert_allclose(det.detect(frame(128, 96)).xyxy[0], [48, 32, 112, 64], atol=1e-3)


def test_centernet_layout_and_clipping(tmp_path):
    out = np.zeros((1, 1 + 4, 8, 8), np.float32)
    out[0, 0, 3, 5] = 0.9
    out[0, 1:, 3, 5] = [8.0, 6.0, 0.5, 0.25]
    out[0, 0, 0, 0] = 0.5
    out[0, 1:, 0, 0] = [10.0, 10.0, 0.0, 0.0]  # centred on the corner: clipped to the frame
    path = constant_model(tmp_path / "cn.onnx", [1, 1, 32, 32], out)
    det = OnnxDetector(path, score_threshold=0.3)
    assert det.format == "centernet"
    result = det.detect(frame(32, 32))
    order = np.argsort(-result.score)
    # stride 32 / 8 = 4: centre ((5 + .5) * 4, (3 + .25) * 4) = (22, 13)
    np.testing.assert_allclose(result.xyxy[order[0]], [18, 10, 26, 16], atol=1e-5)
    np.testing.assert_allclose(result.xyxy[order[1]], [0, 0, 5, 5], atol=1e-5)


def test_nms_keeps_other_classes_and_orders_by_score():
    boxes = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [0, 0, 10, 10], [50, 50, 60, 60]], np.float32)
    keep = nms_class_aware(boxes, np.array([0.5, 0.9, 0.8, 0.4]), np.array([0, 0, 1, 0]), 0.5)
    assert keep.tolist() == [1, 2, 3]
    assert nms_class_aware(np.zeros((0, 4)), np.zeros(0), np.zeros(0, int), 0.5).tolist() == []


def test_ring_contrast_of_a_warm_square():
    img = np.full((40, 40), 50, np.uint8)
    img[10:20, 10:20] = 150
    np.testing.assert_allclose(box_ring_contrast(img, np.array([[10, 10, 20, 20]], np.float32)), [100.0])


@pytest.mark.parametrize(
    ("params", "key"),
    [
        ({"threshold": 0.2}, "detect.threshold"),
        ({"format": "ssd"}, "detect.format"),
        ({"score_threshold": 1.5}, "detect.score_threshold"),
        ({"input_size": [640]}, "detect.input_size"),
        ({"class_map": {"person": 0}}, "detect.class_map"),
        ({"model": "/nonexistent/model.onnx"}, "detect.model"),
        ({"threads": -1}, "detect.threads"),
    ],
)
def test_config_errors_name_the_key(params, key):
    with pytest.raises(ConfigError) as info:
        build(params, "detect")
    assert info.value.key == key


def test_shipped_model_finds_annotated_persons_in_hituav_samples():
    assert BUILTIN_MODEL.is_file(), "the shipped model is part of the package"
    det = build({"score_threshold": 0.3}, "detect")
    assert det.format == "centernet" and json.loads(det.metadata["classes"])[0] == "Person"
    gt = load_annotations(HITUAV_SAMPLES / "annotations.json")
    found = total = 0
    for im in gt.images:
        img = cv2.imread(str(HITUAV_SAMPLES / im.file_name), cv2.IMREAD_GRAYSCALE)
        result = det.detect(FrameContext(index=0, t_ns=0, image8=img, raw=img))
        persons = im.xyxy[im.class_id == 0]
        mine = result.xyxy[result.class_id == 0]
        iou = box_iou(persons, mine)
        found += int((iou.max(axis=1, initial=0.0) >= SAMPLE_IOU).sum())
        total += len(persons)
    assert total >= 20
    assert found / total >= SAMPLE_MIN_PERSON_RECALL


def _view(alt_m: float, pitch_deg: float = -90.0, hfov_deg: float = 40.0):
    from analyzer.geo.camera import CameraView, rotation_enu_from_cam
    from analyzer.records import CameraPose, Intrinsics

    pose = CameraPose(0, 0.0, 0.0, alt_m, alt_m, 0.0, 0.0, 0.0, 0.0, pitch_deg, 0.0)
    return CameraView(Intrinsics.from_hfov(640, 512, hfov_deg), rotation_enu_from_cam(pose), np.array([0.0, 0.0, alt_m]))


def test_gsd_reference_shrinks_fine_frames_to_it_and_never_enlarges():
    from analyzer.detect.registry import build_detector
    from analyzer.geo.camera import slant_sample_distance_m

    det = build_detector({"type": "onnx", "model": "builtin", "gsd_reference_m": 0.08, "threads": 1})
    low, high = _view(50.0), _view(150.0)
    gsd_low = float(slant_sample_distance_m(low, np.array([[320.0, 256.0]]))[0])
    assert gsd_low == pytest.approx(2 * 50.0 * math.tan(math.radians(20.0)) / 640, rel=1e-3)  # nadir: the GSD
    assert det.input_scale_for(low) == pytest.approx(gsd_low / 0.08)
    assert det.input_scale_for(high) == 1.0  # coarser than the reference: native
    assert det.input_scale_for(None) == 1.0  # no pose: native
    assert det.input_scale_for(_view(10.0)) == 0.5  # min_input_scale
    oblique = _view(50.0, -45.0)  # farther along the line of sight: a coarser slant GSD, less shrinking
    assert det.input_scale_for(low) < det.input_scale_for(oblique) <= 1.0
    # the model runs at the shrunk size (multiples of 32) and the boxes come back in frame pixels
    tensor, scale = det.letterbox(np.zeros((512, 640), np.uint8), det.input_scale_for(low))
    assert tensor.shape[2:] == (384, 480) and scale == 0.75  # 0.71 x 640 x 512, rounded up to multiples of 32
    off = build_detector({"type": "onnx", "model": "builtin", "threads": 1})
    assert off.input_scale_for(low) == 1.0  # off by default: the shipped behaviour


def test_gsd_reference_scaled_boxes_are_in_frame_pixels():
    from analyzer.detect.base import FrameContext
    from analyzer.detect.registry import build_detector

    frame = np.full((512, 640), 90, np.uint8)
    cv2.ellipse(frame, (400, 300), (9, 22), 0, 0, 360, 200, -1)  # a warm upright body, ~44 px tall
    det = build_detector({"type": "onnx", "model": "builtin", "gsd_reference_m": 0.08, "threads": 1,
                          "score_threshold": 0.01})
    xyxy, score, _ = det.raw_detections(frame, 0.01, 0.5)
    assert len(xyxy) and (xyxy[:, 2] <= 640).all() and (xyxy[:, 3] <= 512).all()
    best = xyxy[np.argmax(score)]
    assert abs((best[0] + best[2]) / 2 - 400) < 12 and abs((best[1] + best[3]) / 2 - 300) < 12
    # detect() takes the scale from the frame's view (35 m: finer than 0.04 m/px, so the 0.5 floor)
    via_view = det.detect(FrameContext(0, 0, frame, frame, _view(35.0)))
    direct = det.detect_from(frame, *det.raw_detections(frame, 0.01, 0.5))
    native = det.detect(FrameContext(0, 0, frame, frame, None))
    np.testing.assert_array_equal(via_view.xyxy, direct.xyxy)
    assert len(native) and not np.array_equal(native.score, via_view.score)


def test_gsd_reference_refuses_a_fixed_input_size(tmp_path):
    from analyzer.detect.registry import build_detector

    with pytest.raises(ConfigError) as info:
        build_detector({"type": "onnx", "model": "builtin", "gsd_reference_m": 0.08, "input_size": [320, 256]})
    assert info.value.key == "detect.gsd_reference_m"
    # a model whose graph fixes its input size: the setting would be ignored, so it is refused
    fixed = constant_model(tmp_path / "fixed.onnx", [1, 1, 64, 64], np.zeros((1, 6, 16), np.float32),
                           {"format": "yolov8"})
    build_detector({"type": "onnx", "model": str(fixed)})  # fine without it
    with pytest.raises(ConfigError) as info:
        build_detector({"type": "onnx", "model": str(fixed), "gsd_reference_m": 0.08})
    assert info.value.key == "detect.gsd_reference_m" and "fixed input size" in str(info.value)

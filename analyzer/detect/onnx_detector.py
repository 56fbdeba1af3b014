"""Run an ONNX detection model on the CPU through onnxruntime.

Three output layouts are decoded (``format``):

* ``"centernet"``: the shipped model's ``(1, C + 4, h, w)``: per-class heatmaps already passed through sigmoid
  and 3x3 peak suppression, then box width/height in input px and the centre's sub-cell offset in cells;
  the stride is the input height over ``h``.
* ``"yolox"``: YOLOX raw grid outputs ``(1, N, 5 + C)`` (``x, y, log w, log h, objectness, classes``; sigmoid
  already applied to objectness and classes as in YOLOX's ONNX export), anchors on the strides ``strides``
  in row-major order, stride by stride; decoded as ``(grid + xy) * s`` and ``exp(wh) * s``.
* ``"yolov8"``: Ultralytics ``(1, 4 + C, N)``: ``cx, cy, w, h`` in input px and class scores.

``"auto"`` takes the model's ``format`` metadata when it has one, else guesses from the output shape: 4-D ->
centernet; 3-D ``(1, a, b)`` with ``a < b`` -> yolov8; ``a > b`` -> yolox (a transposed YOLOv8 output looks
like YOLOX: name the format then).

Input: ``FrameContext.image8`` (gray uint8), letterboxed to the model's input size (top-left aligned, padded
with ``pad_value``), multiplied by ``input_scale`` and replicated to 3 channels if the model wants them.
The shipped model normalises inside its graph and takes 0..255 levels (``input_scale = 1``); YOLOv8 exports
want 0..1 (``input_scale = 1/255``). A model with dynamic height/width runs at ``input_size`` or, by default,
at the frame size rounded up to a multiple of ``size_multiple`` (no resampling of small targets).
Boxes are mapped back to the original frame, clipped, filtered by ``score_threshold``, suppressed by
class-aware NMS and renamed through ``class_map`` (model class index -> pipeline class id; 0 = person;
indices not in the map are dropped).
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from analyzer.cpu import compute_threads
from analyzer.detect._params import ONNX_FORMATS, OnnxParams
from analyzer.detect.base import FrameContext
from analyzer.detect.view_fusion import VIEW_FLIPS, flip_tensor, fuse_views, unflip_boxes
from analyzer.errors import ConfigError, ModelError
from analyzer.geo.camera import CameraView, slant_sample_distance_m
from analyzer.records import Detections

log = logging.getLogger(__name__)

BUILTIN_MODEL = Path(__file__).resolve().parents[1] / "data" / "models" / "sar-centernet.onnx"
BUILTIN_CLASS_MAP = {0: 0, 1: 1, 2: 2, 3: 3}  # HIT-UAV Person, Car, Bicycle, OtherVehicle
FORMATS = ONNX_FORMATS
PROBE_FRAME_WH = (640, 512)  # frame size used to guess the output format of a dynamic-size model
CONTRAST_RING_FRACTION = 0.5  # ring width as a fraction of the box's larger side
CONTRAST_RING_MIN_PX = 2


def build(params: OnnxParams | dict[str, Any] | None, key: str = "detect") -> OnnxDetector:
    """From the parsed ``type = "onnx"`` parameters (or the table, parsed here; keys: :class:`OnnxParams`)."""
    p = params if isinstance(params, OnnxParams) else OnnxParams.from_table(params, key)
    path = BUILTIN_MODEL if p.model == "builtin" else Path(p.model).expanduser()
    if not path.is_file():
        raise ConfigError(f"{key}.model", f"no such model file: {path}")
    class_map = p.class_ids(key)
    if class_map is None and p.model == "builtin":
        class_map = dict(BUILTIN_CLASS_MAP)
    detector = OnnxDetector(
        path,
        fmt=p.format,
        score_threshold=p.score_threshold,
        nms_iou=p.nms_iou,
        max_detections=p.max_detections,
        input_size=p.input_size,
        size_multiple=p.size_multiple,
        input_scale=p.input_scale,
        pad_value=p.pad_value,
        strides=p.strides,
        class_map=class_map,
        threads=p.threads,
        measure_contrast=p.measure_contrast,
        gsd_reference_m=p.gsd_reference_m,
        min_input_scale=p.min_input_scale,
        flip_views=p.flip_views,
    )
    if p.gsd_reference_m > 0 and detector.fixed_size is not None:
        reason = f"{path} has a fixed input size {detector.fixed_size}: it cannot be scaled"
        raise ConfigError(f"{key}.gsd_reference_m", reason)
    return detector


def open_session(model_path: Path, threads: int) -> Any:
    """An ONNX Runtime CPU session on ``threads`` intra-op threads, or ModelError naming the file."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.log_severity_level = 3
    # No busy-waiting between runs: the pipeline decodes, tracks and writes between model passes on the same
    # cores (benchmarks/bench_pipeline.py, sar-default, 2 rounds interleaved: per-frame stages 1.17x, whole run
    # 1.09x faster; docs/measurements/run-speed-hybrid.txt)
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        return ort.InferenceSession(str(model_path), options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own untyped errors
        raise ModelError(f"{model_path}: cannot load ONNX model: {exc}") from exc


class OnnxDetector:
    """An onnxruntime session plus letterboxing, output decoding, NMS and the class map."""

    def __init__(
        self,
        model_path: Path,
        *,
        fmt: str = "auto",
        score_threshold: float = 0.3,
        nms_iou: float = 0.5,
        max_detections: int = 300,
        input_size: tuple[int, int] | None = None,
        size_multiple: int = 32,
        input_scale: float | None = None,
        pad_value: float = 114.0,
        strides: tuple[int, ...] = (8, 16, 32),
        class_map: dict[int, int] | None = None,
        threads: int = 0,
        measure_contrast: bool = True,
        gsd_reference_m: float = 0.0,
        min_input_scale: float = 0.5,
        flip_views: int = 1,
    ) -> None:
        self.threads = threads or compute_threads()  # 0: auto
        self.session = open_session(Path(model_path), self.threads)
        inputs = self.session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise ModelError(f"{model_path}: expected one (N, C, H, W) input, got {[i.shape for i in inputs]}")
        self.input_name = inputs[0].name
        _, channels, height, width = inputs[0].shape
        self.channels = channels if isinstance(channels, int) else 1
        if self.channels not in (1, 3):
            raise ModelError(f"{model_path}: input has {channels} channels; 1 or 3 are supported")
        self.fixed_size = (width, height) if isinstance(width, int) and isinstance(height, int) else None
        meta = self.session.get_modelmeta().custom_metadata_map
        self.metadata = dict(meta)
        self.format = fmt if fmt != "auto" else meta.get("format", "auto")
        self.class_names: list[str] = json.loads(meta["classes"]) if "classes" in meta else []
        self.name = f"onnx:{Path(model_path).name}"
        log.debug("%s: %d threads", self.name, self.threads)
        self.model_path = Path(model_path)
        self.score_threshold = score_threshold
        self.nms_iou = nms_iou
        self.max_detections = max_detections
        self.input_size = input_size
        self.size_multiple = size_multiple
        self.input_scale = input_scale
        self.pad_value = pad_value
        self.strides = strides
        self.class_map = class_map
        self.measure_contrast = measure_contrast
        self.gsd_reference_m = gsd_reference_m
        self.min_input_scale = min_input_scale
        if flip_views not in VIEW_FLIPS:
            raise ConfigError("flip_views", f"must be one of {sorted(VIEW_FLIPS)}, got {flip_views}")
        self.flip_views = flip_views
        if self.format == "auto":
            # Guess once from the outputs of a blank frame (output shapes are often symbolic in the graph).
            probe_w, probe_h = self.model_size_for(*PROBE_FRAME_WH)
            probe = np.zeros((1, self.channels, probe_h, probe_w), np.float32)
            self.format = guess_format(self.raw_outputs(probe))
        if self.format not in FORMATS[1:]:
            raise ModelError(f"{model_path}: unknown format {self.format!r} in the model's metadata")

    # -------------------------------------------------------------------------------------- geometry
    def model_size_for(self, frame_w: int, frame_h: int, scale: float = 1.0) -> tuple[int, int]:
        """The ``(width, height)`` the model runs at for a frame of this size, shrunk by ``scale`` (<= 1) where
        the model's input size is free."""
        if self.fixed_size is not None:
            return self.fixed_size
        if self.input_size is not None:
            return self.input_size
        m = self.size_multiple
        return (math.ceil(frame_w * scale / m) * m, math.ceil(frame_h * scale / m) * m)

    def input_scale_for(self, view: CameraView | None) -> float:
        """How much to shrink a frame before the model so that its slant sample distance at the image centre
        is ``gsd_reference_m`` (never enlarged, at most ``min_input_scale``); 1 without a view or when off.
        Persons far larger in pixels than the model's training persons (low flights, narrow lenses) shrink to
        the sizes it learned (docs/measurements/generalization/fit-hybrid-runs.md, "GSD-scaled model input")."""
        if self.gsd_reference_m <= 0 or view is None or self.fixed_size is not None:
            return 1.0
        centre = np.array([[view.intrinsics.cx, view.intrinsics.cy]])
        gsd = float(slant_sample_distance_m(view, centre)[0])
        if not math.isfinite(gsd) or gsd <= 0:
            return 1.0
        return float(np.clip(gsd / self.gsd_reference_m, self.min_input_scale, 1.0))

    def letterbox(self, image8: np.ndarray, scale: float = 1.0) -> tuple[np.ndarray, float]:
        """Gray frame -> ``(1, C, H, W)`` float32 model input and the scale applied (top-left aligned)."""
        h, w = image8.shape[:2]
        in_w, in_h = self.model_size_for(w, h, scale)
        scale = min(in_w / w, in_h / h)
        if abs(scale - 1.0) > 1e-9:
            new_w, new_h = min(round(w * scale), in_w), min(round(h * scale), in_h)
            interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
            image8 = cv2.resize(image8, (new_w, new_h), interpolation=interp)
        canvas = np.full((in_h, in_w), self.pad_value, np.float32)
        canvas[: image8.shape[0], : image8.shape[1]] = image8
        fmt = self.format
        input_scale = self.input_scale if self.input_scale is not None else (1 / 255.0 if fmt == "yolov8" else 1.0)
        if input_scale != 1.0:
            canvas *= input_scale
        tensor = np.broadcast_to(canvas, (1, self.channels, in_h, in_w))
        return np.ascontiguousarray(tensor), scale

    # ------------------------------------------------------------------------------------------ run
    def raw_outputs(self, tensor: np.ndarray) -> list[np.ndarray]:
        try:
            return self.session.run(None, {self.input_name: tensor})
        except Exception as exc:  # onnxruntime's errors are untyped
            raise ModelError(f"{self.model_path}: inference failed: {exc}") from exc

    def detect(self, ctx: FrameContext) -> Detections:
        scale = self.input_scale_for(ctx.view)
        return self.detect_from(ctx.image8, *self.raw_detections(ctx.image8, self.score_threshold, scale))

    def detect_from(self, image8: np.ndarray, xyxy: np.ndarray, score: np.ndarray, mapped: np.ndarray) -> Detections:
        """This detector's output from its :meth:`raw_detections` (at any threshold up to its own): the boxes
        scoring >= ``score_threshold``, class-aware NMS, the best ``max_detections``, ring contrast."""
        sel = score >= self.score_threshold
        xyxy, score, mapped = xyxy[sel], score[sel], mapped[sel]
        order = nms_class_aware(xyxy, score, mapped, self.nms_iou)[: self.max_detections]
        xyxy, score, mapped = xyxy[order], score[order], mapped[order]
        contrast = box_ring_contrast(image8, xyxy) if self.measure_contrast else None
        return Detections.build(xyxy, score, mapped, contrast)

    def raw_detections(
        self, image8: np.ndarray, threshold: float, scale: float = 1.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The model's boxes scoring >= ``threshold`` before NMS: ``xyxy (N, 4)`` in frame px (clipped),
        ``score (N,)``, pipeline class id ``(N,)``; classes outside ``class_map`` dropped. ``scale`` < 1
        shrinks the frame before the model (:meth:`input_scale_for`)."""
        if image8.ndim != 2 or image8.dtype != np.uint8:
            raise ModelError(f"{self.name}: expects a (H, W) uint8 image8, got {image8.shape} {image8.dtype}")
        tensor, scale = self.letterbox(image8, scale)
        xyxy, score, cls = self.model_boxes(tensor, threshold)
        h, w = image8.shape
        xyxy = np.clip(xyxy / scale, 0, [w, h, w, h]).astype(np.float32)
        keep = (xyxy[:, 2] > xyxy[:, 0]) & (xyxy[:, 3] > xyxy[:, 1])
        mapped = cls.astype(np.int64)
        if self.class_map is not None:
            lut = np.full(int(mapped.max(initial=0)) + 1, -1, np.int64)
            for index, class_id in self.class_map.items():
                if index < len(lut):
                    lut[index] = class_id
            mapped = lut[mapped]
        keep &= mapped >= 0
        return xyxy[keep], score[keep], mapped[keep]

    def model_boxes(self, tensor: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The model's boxes on one input tensor (in its px) scoring >= ``threshold``; with ``flip_views`` > 1
        the views' outputs averaged first (:mod:`analyzer.detect.view_fusion`)."""
        flips = VIEW_FLIPS[self.flip_views]
        in_hw = tensor.shape[2:]
        if len(flips) == 1:
            return decode_outputs(self.raw_outputs(tensor), self.format, in_hw, self.strides, threshold)
        views = []
        for horizontal, vertical in flips:  # each view from threshold / n: a box all views see there still counts
            outputs = self.raw_outputs(flip_tensor(tensor, horizontal, vertical))
            xyxy, score, cls = decode_outputs(outputs, self.format, in_hw, self.strides, threshold / len(flips))
            views.append((unflip_boxes(xyxy, in_hw[1], in_hw[0], horizontal, vertical), score, cls))
        xyxy, score, cls = fuse_views(views)
        keep = score >= threshold
        return xyxy[keep], score[keep], cls[keep]


# ----------------------------------------------------------------------------------------- decoders
def guess_format(outputs: list[np.ndarray]) -> str:
    """Output layout from shapes (see the module docstring)."""
    out = outputs[0]
    if out.ndim == 4:
        return "centernet"
    if out.ndim == 3:
        return "yolov8" if out.shape[1] < out.shape[2] else "yolox"
    raise ModelError(f"cannot guess the output format from shape {out.shape}; set format")


def decode_outputs(
    outputs: list[np.ndarray], fmt: str, input_hw: tuple[int, int], strides: tuple[int, ...], score_threshold: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Model outputs -> ``xyxy (N, 4)`` in model-input px, ``score (N,)``, model class index ``(N,)``."""
    if fmt == "auto":
        fmt = guess_format(outputs)
    out = np.asarray(outputs[0], np.float32)
    if out.shape[0] != 1:
        raise ModelError(f"expected batch size 1, got output shape {out.shape}")
    if fmt == "centernet":
        return decode_centernet(out[0], input_hw, score_threshold)
    if fmt == "yolox":
        return decode_yolox(out[0], input_hw, strides, score_threshold)
    if fmt == "yolov8":
        return decode_yolov8(out[0], score_threshold)
    raise ModelError(f"unknown output format {fmt!r}")


def decode_centernet(out: np.ndarray, input_hw: tuple[int, int], score_threshold: float):
    """``(C + 4, h, w)`` peak heatmaps + wh (px) + offset (cells)."""
    if out.ndim != 3 or out.shape[0] < 5:
        raise ModelError(f"centernet output must be (1, C+4, h, w), got (1, {', '.join(map(str, out.shape))})")
    n_classes = out.shape[0] - 4
    stride = input_hw[0] / out.shape[1]
    c, iy, ix = np.nonzero(out[:n_classes] >= max(score_threshold, 1e-6))
    score = out[c, iy, ix]
    bw, bh = out[n_classes, iy, ix], out[n_classes + 1, iy, ix]
    cx = (ix + out[n_classes + 2, iy, ix]) * stride
    cy = (iy + out[n_classes + 3, iy, ix]) * stride
    return np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], 1).reshape(-1, 4), score, c


def yolox_grid(input_hw: tuple[int, int], strides: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Anchor cell origins ``(N, 2)`` (x, y in cells) and their strides ``(N,)``, stride by stride, row-major."""
    grids, stride_list = [], []
    for s in strides:
        gh, gw = input_hw[0] // s, input_hw[1] // s
        yv, xv = np.meshgrid(np.arange(gh), np.arange(gw), indexing="ij")
        grids.append(np.stack([xv.ravel(), yv.ravel()], 1))
        stride_list.append(np.full(gh * gw, s))
    return np.concatenate(grids).astype(np.float32), np.concatenate(stride_list).astype(np.float32)


def decode_yolox(out: np.ndarray, input_hw: tuple[int, int], strides: tuple[int, ...], score_threshold: float):
    """``(N, 5 + C)`` raw grid predictions."""
    grid, stride = yolox_grid(input_hw, strides)
    if out.ndim != 2 or out.shape[1] < 6 or out.shape[0] != len(grid):
        raise ModelError(
            f"yolox output (1, {', '.join(map(str, out.shape))}) does not match {len(grid)} anchors of strides "
            f"{list(strides)} at input {input_hw[1]}x{input_hw[0]} (need (1, N, 5+C))"
        )
    cls_scores = out[:, 4:5] * out[:, 5:]
    cls = np.argmax(cls_scores, axis=1)
    score = cls_scores[np.arange(len(cls)), cls]
    sel = score >= score_threshold
    o, g, s = out[sel], grid[sel], stride[sel, None]
    centre = (o[:, :2] + g) * s
    half = np.exp(np.clip(o[:, 2:4], -20, 20)) * s / 2
    return np.concatenate([centre - half, centre + half], 1), score[sel], cls[sel]


def decode_yolov8(out: np.ndarray, score_threshold: float):
    """``(4 + C, N)``: cx, cy, w, h in input px, class scores."""
    if out.ndim != 2 or out.shape[0] < 5:
        raise ModelError(f"yolov8 output must be (1, 4+C, N), got (1, {', '.join(map(str, out.shape))})")
    scores = out[4:]
    cls = np.argmax(scores, axis=0)
    score = scores[cls, np.arange(scores.shape[1])]
    sel = score >= score_threshold
    cx, cy, w, h = out[:4, sel]
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], 1), score[sel], cls[sel]


# -------------------------------------------------------------------------------------- post-process
def nms_class_aware(xyxy: np.ndarray, score: np.ndarray, class_id: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy NMS within each class; indices kept, in descending score order."""
    if len(score) == 0:
        return np.zeros(0, np.int64)
    # Shift each class into its own region so one pass never suppresses across classes.
    span = float(np.max(xyxy)) + 1.0
    boxes = xyxy.astype(np.float64) + (class_id.astype(np.float64) * span)[:, None]
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    order = np.argsort(-score, kind="mergesort")
    keep = []
    while len(order):
        i = order[0]
        keep.append(i)
        rest = order[1:]
        w = np.clip(np.minimum(boxes[i, 2], boxes[rest, 2]) - np.maximum(boxes[i, 0], boxes[rest, 0]), 0, None)
        h = np.clip(np.minimum(boxes[i, 3], boxes[rest, 3]) - np.maximum(boxes[i, 1], boxes[rest, 1]), 0, None)
        inter = w * h
        iou = inter / np.maximum(areas[i] + areas[rest] - inter, 1e-12)
        order = rest[iou <= iou_threshold]
    return np.asarray(keep, np.int64)


def box_ring_contrast(image8: np.ndarray, xyxy: np.ndarray) -> np.ndarray:
    """Mean level inside each box minus the mean of a surrounding ring (8-bit levels), via an integral image."""
    if len(xyxy) == 0:
        return np.zeros(0, np.float32)
    h, w = image8.shape
    integral = cv2.integral(image8, sdepth=cv2.CV_64F)
    inner = np.round(xyxy).astype(np.int64)
    inner[:, [0, 2]] = np.clip(inner[:, [0, 2]], 0, w)
    inner[:, [1, 3]] = np.clip(inner[:, [1, 3]], 0, h)
    side = np.maximum(inner[:, 2] - inner[:, 0], inner[:, 3] - inner[:, 1])
    ring = np.maximum(np.round(side * CONTRAST_RING_FRACTION), CONTRAST_RING_MIN_PX).astype(np.int64)
    outer = inner + np.stack([-ring, -ring, ring, ring], 1)
    outer[:, [0, 2]] = np.clip(outer[:, [0, 2]], 0, w)
    outer[:, [1, 3]] = np.clip(outer[:, [1, 3]], 0, h)

    def box_sum(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x0, y0, x1, y1 = b.T
        s = integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]
        return s, ((b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])).astype(np.float64)

    s_in, a_in = box_sum(inner)
    s_out, a_out = box_sum(outer)
    a_ring = a_out - a_in
    with np.errstate(invalid="ignore", divide="ignore"):
        contrast = np.where((a_in > 0) & (a_ring > 0), s_in / a_in - (s_out - s_in) / a_ring, np.nan)
    return contrast.astype(np.float32)

"""The ``[detect]`` table of every detector type, declared once with :mod:`analyzer.params`.

A light module (no OpenCV, no ONNX Runtime): the pipeline loader parses a ``[detect]`` table here when the
pipeline loads (:func:`parse_detector`), so a bad key fails before any frame is read; the detector modules'
builders take the parsed object. ``type`` selects the class (:data:`DETECTOR_PARAMS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from analyzer.errors import ConfigError
from analyzer.params import Params, param

BACKGROUNDS = ("box", "median")
SIZE_MODELS = ("slant", "ground")
CLASSIFIERS = ("none", "rules")
ONNX_FORMATS = ("auto", "centernet", "yolox", "yolov8")
BOX_FROM = ("proposer", "confirmer")


@dataclass(frozen=True)
class DetectorParams(Params):
    """Base of a detector's parameters; ``type`` is the ``[detect] type`` that selects it."""

    type: ClassVar[str] = ""
    schema_ref: ClassVar[str] = "#/$defs/detector"  # a nested detector table of any type

    def to_table(self) -> dict[str, Any]:
        return {"type": self.type, **super().to_table()}


@dataclass(frozen=True)
class HotspotParams(DetectorParams):
    """The detector's settings: the ``[detect]`` keys of ``type = "hotspot"``, defaults tuned on HIT-UAV."""

    type: ClassVar[str] = "hotspot"
    background_px: int = param(64, lo=3, hi=1024, doc="local background box, full-resolution px")
    background: str = param("box", choices=BACKGROUNDS, doc="filter of the downscaled image")
    downscale: int = param(4, lo=1, hi=16, doc="background computed at 1/downscale resolution")
    threshold: float = param(24.0, lo=0.0, hi=255.0, doc="fixed residual threshold, 8-bit levels")
    k_sigma: float = param(5.0, lo=0.0, hi=100.0, doc="threshold in robust noise sigmas (0: fixed only)")
    noise_stride: int = param(4, lo=1, hi=32, doc="subsample step of the noise estimate")
    merge_px: int = param(1, lo=0, hi=5, doc="join fragments this close (0: plain 8-connectivity)")
    grow_ratio: float = param(1.0, lo=0.0, lo_open=True, hi=1.0, doc="hysteresis: grow over ratio * T (1: off)")
    person_min_m: float = param(0.3, lo=0.0, lo_open=True, doc="size gate with a camera view, metres")
    person_max_m: float = param(2.0, lo=0.0, lo_open=True)
    size_model: str = param("slant", choices=SIZE_MODELS, doc="pixel size model")
    min_area_px: int = param(16, lo=1, doc="size gate without a view, box area in px")
    max_area_px: int = param(1600, lo=1)
    classifier: str = param("none", choices=CLASSIFIERS)
    max_aspect: float = param(4.0, lo=1.0, doc="rules: long/short box side at most")
    min_fill: float = param(0.25, lo=0.0, hi=1.0, doc="rules: blob pixels / box area at least")
    min_contrast: float = param(0.0, lo=0.0, hi=255.0, doc="rules: mean contrast bounds, 8-bit levels")
    max_contrast: float = param(255.0, lo=0.0, hi=255.0)
    min_scene_peak: float = param(
        0.0, lo=0.0, hi=10.0, doc="rules: peak above the frame median, in units of (hottest 0.1 % - median)"
    )
    contrast_mid: float = param(2.85, lo=0.0, doc="score logistic: contrast ratio at score 0.5")
    contrast_width: float = param(0.47, lo=0.0, lo_open=True, doc="score logistic: contrast ratio per logit")
    size_weight: float = param(1.4, lo=0.0, doc="score: weight of the squared log-size distance")
    shape_weight: float = param(0.0, lo=0.0, doc="score: weight of log compactness")
    box_pad_px: int = param(2, lo=0, hi=32, doc="output box grown by this on each side")
    max_detections: int = param(200, lo=1, doc="best-scoring kept per frame")
    score_threshold: float = param(0.0, lo=0.0, hi=1.0, doc="detections scoring less are dropped")

    def check(self, key: str) -> None:
        if self.person_max_m <= self.person_min_m:
            raise ConfigError(f"{key}.person_max_m", f"must be > person_min_m ({self.person_min_m:g})")
        if self.max_area_px <= self.min_area_px:
            raise ConfigError(f"{key}.max_area_px", f"must be > min_area_px ({self.min_area_px})")
        if self.max_contrast < self.min_contrast:
            raise ConfigError(f"{key}.max_contrast", f"must be >= min_contrast ({self.min_contrast:g})")
        if self.background_px < self.downscale:
            raise ConfigError(f"{key}.background_px", f"must be >= downscale ({self.downscale})")


@dataclass(frozen=True)
class HaarParams(DetectorParams):
    """``type = "haar"``: OpenCV's Viola-Jones cascades."""

    type: ClassVar[str] = "haar"
    cascade: str = param("fullbody", doc="fullbody | upperbody | lowerbody | frontalface | path to an XML")
    scale_factor: float = param(1.1, lo=1.0, lo_open=True, hi=4.0)
    min_neighbors: int = param(3, lo=0)
    min_size_px: tuple[int, int] = param((50, 50), lo=1)
    max_size_px: tuple[int, int] | None = param(None, lo=1, doc="none: no upper bound")
    upscale: float = param(1.0, lo=0.1, hi=8.0)
    invert: bool = param(False)
    weight_scale: float = param(1.0, lo=0.0, lo_open=True)

    def check(self, key: str) -> None:
        mx, mn = self.max_size_px, self.min_size_px
        if mx is not None and (mx[0] < mn[0] or mx[1] < mn[1]):
            raise ConfigError(f"{key}.max_size_px", f"must be >= min_size_px {list(mn)}")


@dataclass(frozen=True)
class HogParams(DetectorParams):
    """``type = "hog"``: OpenCV's HOG + linear SVM people detector."""

    type: ClassVar[str] = "hog"
    win_stride: tuple[int, int] = param((8, 8), lo=1, doc="multiples of 8 px (OpenCV's block stride)")
    padding: tuple[int, int] = param((8, 8), lo=0)
    scale: float = param(1.05, lo=1.0, lo_open=True, hi=4.0)
    hit_threshold: float = param(0.0, lo=-10.0, hi=10.0)
    upscale: float = param(1.0, lo=0.1, hi=8.0)
    invert: bool = param(False)
    weight_scale: float = param(1.0, lo=0.0, lo_open=True)

    def check(self, key: str) -> None:
        if any(v % 8 for v in self.win_stride):
            raise ConfigError(f"{key}.win_stride", f"must be multiples of 8 px, got {list(self.win_stride)}")


@dataclass(frozen=True)
class OnnxParams(DetectorParams):
    """``type = "onnx"``: a CenterNet / YOLOX / YOLOv8 model through ONNX Runtime."""

    type: ClassVar[str] = "onnx"
    model: str = param("builtin", doc="'builtin' or a path to an .onnx file", min_length=1)
    format: str = param("auto", choices=ONNX_FORMATS)
    score_threshold: float = param(0.3, lo=0.0, hi=1.0)
    nms_iou: float = param(0.5, lo=0.0, hi=1.0)
    max_detections: int = param(300, lo=1)
    input_size: tuple[int, int] | None = param(
        None, lo=1, doc="[width, height]; none: the model's fixed size or the frame rounded up"
    )
    size_multiple: int = param(32, lo=1)
    input_scale: float | None = param(None, lo=0.0, lo_open=True, doc="none: 1/255 for yolov8, 1 otherwise")
    pad_value: float = param(114.0)
    strides: tuple[int, ...] = param((8, 16, 32), lo=1, min_length=1)
    class_map: dict[str, int] | None = param(None, doc="{model index = class id}; none: identity")
    threads: int = param(0, lo=0, doc="model threads; 0: the cores, shared between concurrent runs (analyzer.cpu)")
    measure_contrast: bool = param(True)
    gsd_reference_m: float = param(
        0.0, lo=0.0, hi=10.0, doc="frames finer than this slant GSD (m/px, image centre) are downscaled to it; 0: off"
    )
    min_input_scale: float = param(0.5, lo=0.1, hi=1.0, doc="the most gsd_reference_m may shrink a frame")
    flip_views: int = param(
        1, choices=(1, 2, 4), doc="model passes on the frame and its mirror images, boxes fused (view_fusion)"
    )

    def check(self, key: str) -> None:
        self.class_ids()
        if self.gsd_reference_m > 0 and self.input_size is not None:
            raise ConfigError(f"{key}.gsd_reference_m", "cannot be used with input_size (a fixed model input)")

    def class_ids(self, key: str = "detect") -> dict[int, int] | None:
        """``class_map`` with integer keys (TOML keys are strings)."""
        if self.class_map is None:
            return None
        try:
            out = {int(k): int(v) for k, v in self.class_map.items()}
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{key}.class_map", f"keys and values must be integers: {exc}") from exc
        if any(v < 0 for v in out.values()):
            raise ConfigError(f"{key}.class_map", "class ids must be >= 0")
        return out


@dataclass(frozen=True)
class FusionParams(DetectorParams):
    """``type = "fusion"``: the union of >= 2 detectors' boxes, fused where they overlap by ``iou``."""

    type: ClassVar[str] = "fusion"
    detectors: tuple[DetectorParams, ...] = param(doc="a list of >= 2 detector tables", min_length=2)
    iou: float = param(0.7, lo=0.0, hi=1.0)

    @classmethod
    def prepare(cls, table: dict[str, Any], key: str) -> dict[str, Any]:
        tables = table.get("detectors")
        if not isinstance(tables, list) or len(tables) < 2 or not all(isinstance(v, dict) for v in tables):
            raise ConfigError(f"{key}.detectors", "must be a list of at least 2 tables")
        return {**table, "detectors": [parse_detector(t, f"{key}.detectors[{i}]") for i, t in enumerate(tables)]}

    def to_table(self) -> dict[str, Any]:
        return {**super().to_table(), "detectors": [d.to_table() for d in self.detectors]}


@dataclass(frozen=True)
class CascadeParams(DetectorParams):
    """``type = "cascade"``: a cheap proposer whose boxes a second detector confirms."""

    type: ClassVar[str] = "cascade"
    proposer: DetectorParams = param(doc="a detector table: the cheap first stage")
    confirmer: DetectorParams = param(doc="a detector table: confirms the proposer's boxes")
    confirm_iou: float = param(0.3, lo=0.0, hi=1.0)
    center_rule: bool = param(True)
    proposer_weight: float = param(0.5, lo=0.0, hi=1.0)
    box_from: str = param("proposer", choices=BOX_FROM)
    dedup_iou: float = param(0.7, lo=0.0, hi=1.0)

    @classmethod
    def prepare(cls, table: dict[str, Any], key: str) -> dict[str, Any]:
        return parse_members(table, key, ("proposer", "confirmer"))

    def to_table(self) -> dict[str, Any]:
        return {**super().to_table(), "proposer": self.proposer.to_table(), "confirmer": self.confirmer.to_table()}


@dataclass(frozen=True)
class HybridParams(DetectorParams):
    """``type = "hybrid"``: every proposal of a high-recall detector, scored with a learned model's evidence at
    its place, plus the model's own detections that no proposal covers (``analyzer.detect.fusion``)."""

    type: ClassVar[str] = "hybrid"
    proposer: DetectorParams = param(doc="a detector table: the high-recall stage (hot spots)")
    scorer: DetectorParams = param(doc="an onnx detector table: its evidence scores the proposals")
    proposer_weight: float = param(0.5, lo=0.0, hi=1.0, doc="score = w x proposal + (1 - w) x model evidence")
    evidence_floor: float = param(0.02, lo=0.0, lo_open=True, hi=1.0, doc="model boxes scoring less: no evidence")
    evidence_grow: float = param(0.5, lo=0.0, hi=4.0, doc="proposal grown by this x its size when matching")
    model_only: bool = param(True, doc="keep the model's detections (>= its score_threshold) no proposal covers")
    score_rule: str = param(
        "mix",
        choices=("mix", "max"),
        doc="mix: w x proposal + (1 - w) x evidence, model-only (1 - w) x theirs; max: never below the model's own",
    )
    dedup_iou: float = param(0.7, lo=0.0, hi=1.0)

    @classmethod
    def prepare(cls, table: dict[str, Any], key: str) -> dict[str, Any]:
        out = parse_members(table, key, ("proposer", "scorer"))
        if out["scorer"].type != "onnx":
            raise ConfigError(f"{key}.scorer.type", f"must be \"onnx\" (a learned model), got {out['scorer'].type!r}")
        floor = out.get("evidence_floor", cls.__dataclass_fields__["evidence_floor"].default)
        if isinstance(floor, (int, float)) and floor > out["scorer"].score_threshold:
            raise ConfigError(f"{key}.evidence_floor", "must not exceed the scorer's score_threshold")
        return out

    def to_table(self) -> dict[str, Any]:
        return {**super().to_table(), "proposer": self.proposer.to_table(), "scorer": self.scorer.to_table()}


def parse_members(table: dict[str, Any], key: str, names: tuple[str, ...]) -> dict[str, Any]:
    """``table`` with its nested detector tables ``names`` parsed (each required, named in errors)."""
    out = dict(table)
    for name in names:
        value = table.get(name)
        if not isinstance(value, dict):
            raise ConfigError(f"{key}.{name}", "must be a table" if name in table else "missing (a detector table)")
        out[name] = parse_detector(value, f"{key}.{name}")
    return out


DETECTOR_PARAMS: dict[str, type[DetectorParams]] = {
    cls.type: cls
    for cls in (HotspotParams, HaarParams, HogParams, OnnxParams, FusionParams, CascadeParams, HybridParams)
}


def parse_detector(table: Any, key: str = "detect") -> DetectorParams:
    """A ``[detect]`` table (with its ``type``) as the parameters of that detector type."""
    if not isinstance(table, dict):
        raise ConfigError(key, f"must be a table, got {type(table).__name__}")
    kind = table.get("type")
    if kind not in DETECTOR_PARAMS:
        raise ConfigError(f"{key}.type", f"unknown detector {kind!r}; one of {', '.join(sorted(DETECTOR_PARAMS))}")
    return DETECTOR_PARAMS[kind].from_table({k: v for k, v in table.items() if k != "type"}, key)

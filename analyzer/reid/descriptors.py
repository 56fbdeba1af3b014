"""Appearance descriptors of box crops in a preprocessed (uint8) thermal frame.

Every descriptor maps ``describe(image8 (H, W) uint8, xyxy (N, 4) px) -> (N, D) float32`` with L2-normalised
rows. A box with no pixel inside the image gets a row of NaN (the package's "missing" value).

Descriptors, by ``type`` of the ``[reid.descriptor]`` table:

* ``stats``: intensity histogram of the resized crop, mean and peak contrast against a surrounding ring,
  box aspect and area -- cheap and robust for small thermal blobs.
* ``hog``: :class:`cv2.HOGDescriptor` of the resized crop (edge layout).
* ``centrist``: CENsus TRansform hISTogram (Wu & Rehg 2011): the 8-neighbour census code of every pixel of the
  resized crop, 256-bin histograms over a spatial pyramid (level 0 = whole crop, level l = 2^l x 2^l cells).
* ``onnx``: a user embedding network; crops are resized to the model's fixed input size.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from analyzer.cpu import compute_threads
from analyzer.errors import ConfigError, ModelError
from analyzer.registry import Registry
from analyzer.reid import params as p

log = logging.getLogger(__name__)

LEVELS_8BIT = 256
# log2 of a box area (px^2) that maps to 1.0 in the stats descriptor's area feature (256 x 256 px).
AREA_LOG2_SCALE = 16.0
# |log(aspect)| that maps to 1.0 in the stats descriptor's aspect feature (aspect 4:1).
ASPECT_LOG_SCALE = float(np.log(4.0))


@runtime_checkable
class AppearanceDescriptor(Protocol):
    """Describes the appearance of boxes in one frame; stateless between calls."""

    name: str
    dim: int

    def describe(self, image8: np.ndarray, xyxy: np.ndarray) -> np.ndarray:
        """``(N, dim)`` float32 L2-normalised rows for boxes ``(N, 4)``; NaN rows for boxes off the image."""
        ...


def l2_normalize(x: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length; all-zero rows stay zero."""
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    return (x / np.where(norm > 0, norm, 1.0)).astype(np.float32)


def clip_boxes(xyxy: np.ndarray, shape_hw: tuple[int, int], pad_fraction: float = 0.0) -> np.ndarray:
    """Boxes ``(N, 4)`` grown by ``pad_fraction`` of their size on each side, as int pixel ranges clipped to
    the image: ``x0, y0, x1, y1`` with ``x1``/``y1`` exclusive; an empty range means no pixel inside."""
    xyxy = np.asarray(xyxy, np.float64).reshape(-1, 4)
    w = xyxy[:, 2] - xyxy[:, 0]
    h = xyxy[:, 3] - xyxy[:, 1]
    grown = xyxy + pad_fraction * np.column_stack([-w, -h, w, h])
    height, width = shape_hw
    x0 = np.clip(np.floor(grown[:, 0]), 0, width)
    y0 = np.clip(np.floor(grown[:, 1]), 0, height)
    x1 = np.clip(np.ceil(grown[:, 2]), 0, width)
    y1 = np.clip(np.ceil(grown[:, 3]), 0, height)
    bad = ~np.isfinite(grown).all(axis=1)
    out = np.column_stack([x0, y0, x1, y1])
    out[bad] = 0
    return out.astype(np.int64)


def resized_crops(
    image8: np.ndarray, xyxy: np.ndarray, size_wh: tuple[int, int], pad_fraction: float
) -> tuple[list[np.ndarray], np.ndarray]:
    """Crops resized to ``size_wh`` and the ``(N,)`` bool mask of boxes that had pixels in the image."""
    ranges = clip_boxes(xyxy, image8.shape[:2], pad_fraction)
    valid = (ranges[:, 2] > ranges[:, 0]) & (ranges[:, 3] > ranges[:, 1])
    crops = []
    for x0, y0, x1, y1 in ranges[valid]:
        crop = image8[y0:y1, x0:x1]
        shrinking = crop.shape[1] > size_wh[0] and crop.shape[0] > size_wh[1]
        crops.append(
            cv2.resize(crop, size_wh, interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)
        )
    return crops, valid


def _scatter(rows: list[np.ndarray], valid: np.ndarray, dim: int) -> np.ndarray:
    out = np.full((len(valid), dim), np.nan, np.float32)
    if rows:
        out[valid] = l2_normalize(np.stack(rows).astype(np.float64))
    return out


def _box_sums(integral: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """Pixel sums of the ``(N, 4)`` integer ranges from a ``cv2.integral`` image (vectorised)."""
    x0, y0, x1, y1 = ranges.T
    return integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]


class StatsDescriptor:
    """Thermal intensity and shape statistics.

    Row = [sqrt-normalised histogram of the resized crop (``bins``) * histogram_weight,
    (mean contrast, peak contrast) vs the ring around the box / 255 * contrast_weight,
    (log aspect / log 4, log2 area / 16) * shape_weight], L2-normalised.
    The ring is the box grown by ``ring_fraction`` of its size on each side, minus the box.
    """

    name = "stats"

    def __init__(
        self,
        crop_px: tuple[int, int] = (16, 16),
        bins: int = 16,
        ring_fraction: float = 0.5,
        histogram_weight: float = 1.0,
        contrast_weight: float = 1.0,
        shape_weight: float = 1.0,
    ) -> None:
        self.crop_px = crop_px
        self.bins = bins
        self.ring_fraction = ring_fraction
        self.histogram_weight = histogram_weight
        self.contrast_weight = contrast_weight
        self.shape_weight = shape_weight
        self.dim = bins + 4

    def describe(self, image8: np.ndarray, xyxy: np.ndarray) -> np.ndarray:
        xyxy = np.asarray(xyxy, np.float64).reshape(-1, 4)
        crops, valid = resized_crops(image8, xyxy, self.crop_px, 0.0)
        if not crops:
            return np.full((len(xyxy), self.dim), np.nan, np.float32)
        integral = cv2.integral(image8, sdepth=cv2.CV_64F)
        inner = clip_boxes(xyxy[valid], image8.shape[:2], 0.0)
        outer = clip_boxes(xyxy[valid], image8.shape[:2], self.ring_fraction)
        n_inner = (inner[:, 2] - inner[:, 0]) * (inner[:, 3] - inner[:, 1])
        n_ring = (outer[:, 2] - outer[:, 0]) * (outer[:, 3] - outer[:, 1]) - n_inner
        sum_inner = _box_sums(integral, inner)
        sum_ring = _box_sums(integral, outer) - sum_inner
        mean_inner = sum_inner / n_inner
        # A box filling the whole image has no ring: its contrast is measured against itself (0).
        mean_ring = np.where(n_ring > 0, sum_ring / np.maximum(n_ring, 1), mean_inner)
        stack = np.stack(crops).astype(np.float64).reshape(len(crops), -1)
        peak = stack.max(axis=1)
        hist = np.stack(
            [
                np.bincount(c.ravel().astype(np.int64) * self.bins // LEVELS_8BIT, minlength=self.bins)
                for c in crops
            ]
        )
        hist = np.sqrt(hist / hist.sum(axis=1, keepdims=True))
        w = xyxy[valid, 2] - xyxy[valid, 0]
        h = xyxy[valid, 3] - xyxy[valid, 1]
        aspect = np.log(np.maximum(w, 1.0) / np.maximum(h, 1.0)) / ASPECT_LOG_SCALE
        area = np.log2(np.maximum(w * h, 1.0)) / AREA_LOG2_SCALE
        contrast = np.column_stack([mean_inner - mean_ring, peak - mean_ring]) / (LEVELS_8BIT - 1)
        rows = np.hstack(
            [
                hist * self.histogram_weight,
                contrast * self.contrast_weight,
                np.column_stack([aspect, area]) * self.shape_weight,
            ]
        )
        return _scatter(list(rows), valid, self.dim)


class HogDescriptor:
    """OpenCV HOG of the crop (grown by ``pad_fraction``) resized to ``window_px``."""

    name = "hog"

    def __init__(
        self,
        window_px: tuple[int, int] = (32, 32),
        block_px: int = 16,
        block_stride_px: int = 8,
        cell_px: int = 8,
        bins: int = 9,
        pad_fraction: float = 0.1,
    ) -> None:
        self.window_px = window_px
        self.pad_fraction = pad_fraction
        self._hog = cv2.HOGDescriptor(
            window_px, (block_px, block_px), (block_stride_px,) * 2, (cell_px,) * 2, bins
        )
        self.dim = int(self._hog.getDescriptorSize())

    def describe(self, image8: np.ndarray, xyxy: np.ndarray) -> np.ndarray:
        crops, valid = resized_crops(image8, xyxy, self.window_px, self.pad_fraction)
        rows = [self._hog.compute(c).reshape(-1) for c in crops]
        return _scatter(rows, valid, self.dim)


def census_transform(image: np.ndarray) -> np.ndarray:
    """8-bit census codes ``(H-2, W-2)`` uint8: bit k is set where the centre >= its k-th neighbour
    (neighbours in raster order, the most significant bit first, as in CENTRIST)."""
    img = np.asarray(image, np.int16)
    h, w = img.shape
    centre = img[1 : h - 1, 1 : w - 1]
    code = np.zeros(centre.shape, np.uint8)
    offsets = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)]
    for bit, (dy, dx) in enumerate(offsets):
        neighbour = img[1 + dy : h - 1 + dy, 1 + dx : w - 1 + dx]
        code |= (centre >= neighbour).astype(np.uint8) << np.uint8(7 - bit)
    return code


class CentristDescriptor:
    """Census-transform histograms over a spatial pyramid of the resized crop.

    ``pyramid_levels`` L gives sum(4^l, l = 0..L) histograms of 256 bins, each normalised to sum 1 before the
    whole row is L2-normalised. ``drop_uniform`` removes codes 0 and 255 (flat regions), which otherwise
    dominate small, smooth thermal crops.
    """

    name = "centrist"

    def __init__(
        self,
        crop_px: tuple[int, int] = (32, 32),
        pyramid_levels: int = 1,
        pad_fraction: float = 0.1,
        drop_uniform: bool = False,
    ) -> None:
        self.crop_px = crop_px
        self.pyramid_levels = pyramid_levels
        self.pad_fraction = pad_fraction
        self.drop_uniform = drop_uniform
        self._keep = np.arange(LEVELS_8BIT)
        if drop_uniform:
            self._keep = self._keep[1:-1]
        self.dim = len(self._keep) * sum(4**level for level in range(pyramid_levels + 1))

    def _row(self, crop: np.ndarray) -> np.ndarray:
        code = census_transform(crop)
        parts = []
        for level in range(self.pyramid_levels + 1):
            cells = 2**level
            ys = np.linspace(0, code.shape[0], cells + 1).astype(int)
            xs = np.linspace(0, code.shape[1], cells + 1).astype(int)
            for i in range(cells):
                for j in range(cells):
                    cell = code[ys[i] : ys[i + 1], xs[j] : xs[j + 1]]
                    hist = np.bincount(cell.ravel(), minlength=LEVELS_8BIT)[self._keep].astype(np.float64)
                    total = hist.sum()
                    parts.append(hist / total if total > 0 else hist)
        return np.concatenate(parts)

    def describe(self, image8: np.ndarray, xyxy: np.ndarray) -> np.ndarray:
        crops, valid = resized_crops(image8, xyxy, self.crop_px, self.pad_fraction)
        return _scatter([self._row(c) for c in crops], valid, self.dim)


class OnnxDescriptor:
    """A user ONNX embedding network: input ``(B, C, H, W)`` float32 with C = 1 or 3 and fixed H, W;
    the first output, flattened per crop, is the descriptor. Pixels enter as ``(value - mean) / std``."""

    name = "onnx"

    def __init__(
        self, path: str | Path, mean: float = 0.0, std: float = 255.0, pad_fraction: float = 0.1
    ) -> None:
        try:
            import onnxruntime as ort
        except ImportError as exc:  # pragma: no cover - onnxruntime is a dependency
            raise ModelError("the onnx descriptor needs onnxruntime (pip install onnxruntime)") from exc
        self.path = str(path)
        try:
            options = ort.SessionOptions()
            options.intra_op_num_threads = compute_threads()
            self._session = ort.InferenceSession(self.path, options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own untyped errors
            raise ModelError(f"{self.path}: cannot load ONNX model: {exc}") from exc
        inp = self._session.get_inputs()[0]
        shape = list(inp.shape)
        if len(shape) != 4 or not all(isinstance(s, int) for s in shape[1:]) or shape[1] not in (1, 3):
            raise ModelError(f"{self.path}: input must be (B, 1|3, H, W) with fixed C, H, W; got {shape}")
        self._input_name = inp.name
        self._channels, height, width = int(shape[1]), int(shape[2]), int(shape[3])
        self.crop_px = (width, height)
        self._fixed_batch = shape[0] if isinstance(shape[0], int) else None
        self.mean, self.std, self.pad_fraction = float(mean), float(std), float(pad_fraction)
        probe = self._run(np.zeros((1, self._channels, height, width), np.float32))
        self.dim = int(probe.shape[1])

    def _run(self, batch: np.ndarray) -> np.ndarray:
        if self._fixed_batch == 1:
            outs = [
                self._session.run(None, {self._input_name: batch[i : i + 1]})[0] for i in range(len(batch))
            ]
            out = np.concatenate(outs) if outs else np.zeros((0, 1), np.float32)
        else:
            out = self._session.run(None, {self._input_name: batch})[0]
        return np.asarray(out, np.float32).reshape(len(batch), -1)

    def describe(self, image8: np.ndarray, xyxy: np.ndarray) -> np.ndarray:
        crops, valid = resized_crops(image8, xyxy, self.crop_px, self.pad_fraction)
        if not crops:
            return np.full((len(valid), self.dim), np.nan, np.float32)
        batch = (np.stack(crops).astype(np.float32) - self.mean) / self.std
        batch = np.repeat(batch[:, None], self._channels, axis=1)
        return _scatter(list(self._run(batch).astype(np.float64)), valid, self.dim)


DescriptorBuilder = Callable[[dict[str, Any], str], AppearanceDescriptor]

DESCRIPTORS: Registry[DescriptorBuilder] = Registry("descriptor", "reid.descriptor.type")


def build_descriptor(params: dict[str, Any], key: str = "reid.descriptor") -> AppearanceDescriptor:
    """The descriptor a ``[reid.descriptor]`` table describes; ``type`` selects it (default ``stats``)."""
    builder = DESCRIPTORS.get(params.get("type", "stats"), f"{key}.type")
    return builder({k: v for k, v in params.items() if k != "type"}, key)


@DESCRIPTORS.register("stats")
def _build_stats(rest: dict[str, Any], key: str) -> StatsDescriptor:
    p.check_keys(
        rest,
        ("crop_px", "bins", "ring_fraction", "histogram_weight", "contrast_weight", "shape_weight"),
        key,
    )
    return StatsDescriptor(
        crop_px=p.size_wh(rest, "crop_px", (16, 16), key),
        bins=p.integer(rest, "bins", 16, key, minimum=2),
        ring_fraction=p.number(rest, "ring_fraction", 0.5, key, minimum=0.0, exclusive_minimum=True),
        histogram_weight=p.number(rest, "histogram_weight", 1.0, key, minimum=0.0),
        contrast_weight=p.number(rest, "contrast_weight", 1.0, key, minimum=0.0),
        shape_weight=p.number(rest, "shape_weight", 1.0, key, minimum=0.0),
    )


@DESCRIPTORS.register("hog")
def _build_hog(rest: dict[str, Any], key: str) -> HogDescriptor:
    p.check_keys(rest, ("window_px", "block_px", "block_stride_px", "cell_px", "bins", "pad_fraction"), key)
    window = p.size_wh(rest, "window_px", (32, 32), key)
    block = p.integer(rest, "block_px", 16, key, minimum=2)
    stride = p.integer(rest, "block_stride_px", 8, key, minimum=1)
    cell = p.integer(rest, "cell_px", 8, key, minimum=1)
    if block % cell:
        raise ConfigError(f"{key}.block_px", f"must be a multiple of cell_px ({cell}), got {block}")
    if any(side < block or (side - block) % stride for side in window):
        raise ConfigError(
            f"{key}.window_px",
            f"each side must be block_px ({block}) plus a multiple of block_stride_px ({stride})",
        )
    return HogDescriptor(
        window_px=window,
        block_px=block,
        block_stride_px=stride,
        cell_px=cell,
        bins=p.integer(rest, "bins", 9, key, minimum=2),
        pad_fraction=p.number(rest, "pad_fraction", 0.1, key, minimum=0.0),
    )


@DESCRIPTORS.register("centrist")
def _build_centrist(rest: dict[str, Any], key: str) -> CentristDescriptor:
    p.check_keys(rest, ("crop_px", "pyramid_levels", "pad_fraction", "drop_uniform"), key)
    crop = p.size_wh(rest, "crop_px", (32, 32), key)
    levels = p.integer(rest, "pyramid_levels", 1, key, minimum=0)
    if min(crop) - 2 < 2**levels:
        raise ConfigError(f"{key}.pyramid_levels", f"{levels} levels need crop_px sides >= {2**levels + 2}")
    return CentristDescriptor(
        crop_px=crop,
        pyramid_levels=levels,
        pad_fraction=p.number(rest, "pad_fraction", 0.1, key, minimum=0.0),
        drop_uniform=p.boolean(rest, "drop_uniform", False, key),
    )


@DESCRIPTORS.register("onnx")
def _build_onnx(rest: dict[str, Any], key: str) -> OnnxDescriptor:
    p.check_keys(rest, ("path", "mean", "std", "pad_fraction"), key)
    path = rest.get("path")
    if not isinstance(path, str) or not path:
        raise ConfigError(f"{key}.path", "the onnx descriptor needs the path of an .onnx model")
    if not Path(path).is_file():
        raise ConfigError(f"{key}.path", f"no such file: {path}")
    return OnnxDescriptor(
        path,
        mean=p.number(rest, "mean", 0.0, key),
        std=p.number(rest, "std", 255.0, key, minimum=0.0, exclusive_minimum=True),
        pad_fraction=p.number(rest, "pad_fraction", 0.1, key, minimum=0.0),
    )

"""Hot-spot detector: warm blobs standing out of their local background, gated by a person's physical size.

Per frame (``ctx.image8``, uint8):

1. Local background: the image downscaled by ``downscale`` (bilinear sampling, 4x cheaper than INTER_AREA;
   the box filter that follows does the averaging), box-filtered over ``background_px`` (full-resolution
   pixels; several times a person's size), upscaled back (bilinear). Residual = image - background,
   saturating at 0 (only warmer-than-surroundings counts).
2. Threshold ``T = max(threshold, k_sigma * sigma)`` where ``sigma`` is the robust noise level
   ``1.4826 * MAD`` of the signed residual on a subsample (every ``noise_stride``-th pixel).
3. Labelling (8-connected ``cv2.connectedComponents``) joins fragments of one body split by the threshold:
   with ``merge_px`` >= 1 the mask is max-pooled 2x2 (after a dilation by ``merge_px - 1``) and labelled at
   half resolution, which always bridges gaps of ``2 * merge_px - 1`` px (and wider by one pixel at half of
   the alignments) at a quarter of the cost of labelling a dilated full-resolution mask. Statistics (pixel
   count, sum and peak of the residual, bounding box) are reduced over the thresholded full-resolution
   pixels, so the box is the tight box of the blob's own pixels (xyxy, x2 = x + w exclusive edge).
4. Size gate: with a camera view, the blob's physical size ``size_m = sqrt(w * h) * gsd_m`` must lie in
   ``[person_min_m, person_max_m]``; ``gsd_m`` is ``CameraView.ground_sample_distance_m`` at the blob centre
   (``size_model = "ground"``) or, by default (``"slant"``), that times ``sqrt(sin(depression))``: the pixel's
   size across the line of sight, which is what a standing person fills in an oblique view (the ground-plane
   footprint of a pixel stretches as 1/sin(depression) along the view; equal at nadir). Without a view, the
   pixel area ``w * h`` must lie in ``[min_area_px, max_area_px]``.
5. Output boxes are the blob's box grown by ``box_pad_px`` on each side (clipped to the frame): the
   threshold cuts a body where it is T above the background, while its image (optics blur) extends a pixel
   or two further. 2 px raised AP@IoU0.5 on HIT-UAV train from 0.28 to 0.37 (AP@0.2 0.46 -> 0.47).
6. Optional ``classifier = "rules"``: reject blobs with aspect ratio (long/short side) > ``max_aspect``,
   fill ratio (pixels / box area) < ``min_fill``, contrast outside ``[min_contrast, max_contrast]``, or a peak
   that is not among the scene's hottest: ``level - median < min_scene_peak * (hot - median)`` with the
   frame's median level and ``hot`` the level of its hottest 0.1 % (8-bit AGC video maps the scene's range to
   0..255, so a person — usually the warmest thing in view — stands out against that span, whatever the gain).

Score (0..1): a logistic of contrast, size plausibility and (optionally) compactness::

    r      = (peak + mean) / (2 T)                              # residual relative to the threshold, >= 1
    z      = ln(size / size_ref) / ln_halfwidth                 # size's distance from the typical one
    fill   = min(1, pixels / box area / ELLIPSE_FILL)           # compactness (1 for a filled ellipse)
    logit  = (r - contrast_mid) / contrast_width - size_weight * z^2 / 2 + shape_weight * ln(fill)
    score  = 1 / (1 + exp(-logit))

``size_ref`` is the geometric mean of the size gate's limits (metres, or sqrt px area without a view) and
``ln_halfwidth`` a quarter of its log-width (z = +-2 at the gate's limits). The defaults come from a logistic
regression of "matches a person (IoU >= 0.2)" on HIT-UAV train (1/3 of the images, HFOV 25 deg views), so the
score reads roughly as a precision (measured on train: 0.02 below score 0.1, 0.2-0.35 at 0.1-0.3, ~0.5 at
0.4-0.6, ~0.8 at 0.8-0.9, 0.89 above 0.9). Compactness lowered AP on that data (persons in oblique views
are elongated and ragged): ``shape_weight`` is 0 by default.

``contrast`` = mean image - background over the blob's pixels (8-bit levels).

Measured and left out (HIT-UAV train, AP at IoU 0.2): re-thresholding blobs above the size gate at their own
mean to split groups raised the recall ceiling 0.74 -> 0.78 but lowered AP 0.44 -> 0.40; hysteresis
(``grow_ratio`` < 1) and the ``"rules"`` classifier change AP by less than 0.01, so both are off by default.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import Any, NamedTuple

import cv2
import numpy as np

from analyzer.detect._params import HotspotParams
from analyzer.detect.base import FrameContext
from analyzer.geo.camera import slant_sample_distance_m
from analyzer.records import Detections

logger = logging.getLogger(__name__)

MAD_TO_SIGMA = 1.4826
ELLIPSE_FILL = math.pi / 4.0
RESIDUAL_LEVELS = 511  # signed residual -255..255
MIN_COMPONENT_PX = 2  # components smaller than this are never a person (single hot pixels, noise)
SCENE_HOT_QUANTILE = 0.999  # "the hottest 0.1 % of the frame" of the scene-relative rule


class Blobs(NamedTuple):
    """Connected warm components as parallel arrays: tight box ``x0, y0, w, h`` (px), pixel ``count``,
    ``mean`` and ``peak`` residual (8-bit levels above the local background)."""

    x0: np.ndarray
    y0: np.ndarray
    w: np.ndarray
    h: np.ndarray
    count: np.ndarray
    mean: np.ndarray
    peak: np.ndarray
    level: np.ndarray | None = None  # hottest image level of the blob (8-bit), for the scene-relative rule


def scene_hot_span(image8: np.ndarray, stride: int = 4) -> tuple[float, float]:
    """The frame's median level and the level of its hottest 0.1 % (from a subsampled histogram)."""
    hist = np.bincount(image8[::stride, ::stride].ravel(), minlength=256).astype(np.float64)
    cdf = np.cumsum(hist) / hist.sum()
    return float(np.searchsorted(cdf, 0.5)), float(np.searchsorted(cdf, SCENE_HOT_QUANTILE))


class HotspotDetector:
    """Local-contrast blob detector; see the module docstring for the algorithm and score."""

    name = "hotspot"

    def __init__(self, params: HotspotParams | None = None, **overrides: Any) -> None:
        self.params = replace(params or HotspotParams(), **overrides)
        p = self.params
        grow = max(p.merge_px - 1, 0)  # the 2x2 pooling in _labels bridges the first pixel
        self._kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * grow + 1, 2 * grow + 1))

    # -- stages ---------------------------------------------------------------------------------------------
    def local_background(self, image8: np.ndarray) -> np.ndarray:
        """``(H, W)`` uint8 local background level."""
        h, w = image8.shape
        s = self.params.downscale
        small = cv2.resize(image8, (max(1, w // s), max(1, h // s)), interpolation=cv2.INTER_LINEAR)
        k = max(1, round(self.params.background_px / s))
        if self.params.background == "median":
            bg_small = cv2.medianBlur(small, k | 1)
        else:
            bg_small = cv2.blur(small, (k, k), borderType=cv2.BORDER_REFLECT)
        return cv2.resize(bg_small, (w, h), interpolation=cv2.INTER_LINEAR)

    def noise_sigma(self, image8: np.ndarray, background8: np.ndarray) -> float:
        """Robust noise level (8-bit levels) of the signed residual, from a subsample's histogram."""
        st = self.params.noise_stride
        signed = image8[::st, ::st].astype(np.int16) - background8[::st, ::st]
        hist = np.bincount((signed + 255).ravel(), minlength=RESIDUAL_LEVELS)
        median = _hist_median(hist)
        dev = np.abs(np.arange(RESIDUAL_LEVELS) - int(median))
        mad_hist = np.bincount(dev, weights=hist, minlength=RESIDUAL_LEVELS)
        return MAD_TO_SIGMA * _hist_median(mad_hist)

    def _labels(self, mask: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Component label of each mask pixel ``xy (P, 2)``; fragments ``2 * merge_px - 1`` px apart join."""
        if self.params.merge_px == 0:
            _, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
            return labels[xy[:, 1], xy[:, 0]]
        if self.params.merge_px > 1:
            mask = cv2.dilate(mask, self._kernel)
        # 2x2 max-pooling then 8-connected labelling at half resolution: joins pixels up to 2-3 px apart
        # like a 1 px dilation would, at a quarter of the labelling cost.
        h, w = mask.shape
        pooled = cv2.resize(mask, ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_AREA)
        _, labels = cv2.connectedComponents(pooled, connectivity=8, ltype=cv2.CV_32S)
        return labels[xy[:, 1] // 2, xy[:, 0] // 2]

    def blobs(self, image8: np.ndarray) -> tuple[Blobs | None, float]:
        """The frame's warm blobs before any gate, and the threshold ``T`` (8-bit levels) that found them."""
        p = self.params
        background8 = self.local_background(image8)
        residual = cv2.subtract(image8, background8)
        thr = p.threshold
        if p.k_sigma:
            thr = max(thr, p.k_sigma * self.noise_sigma(image8, background8))
        thr = max(thr, 1.0)
        # Hysteresis: blobs grow over pixels above grow_ratio * T but must peak above T.
        _, mask = cv2.threshold(residual, thr * p.grow_ratio, 255, cv2.THRESH_BINARY)
        points = cv2.findNonZero(mask)
        if points is None:
            return None, thr
        xy = points.reshape(-1, 2)
        lab = self._labels(mask, xy)
        # Group the points by component (sort + reduceat: an order of magnitude faster than ufunc.at).
        order = np.argsort(lab, kind="stable")
        lab_sorted = lab[order]
        starts = np.concatenate(([0], np.flatnonzero(lab_sorted[1:] != lab_sorted[:-1]) + 1))  # np.r_ costs ~20 us
        count = np.diff(starts, append=len(lab_sorted))
        px_x, px_y = xy[order, 0], xy[order, 1]
        res = residual[px_y, px_x].astype(np.float64)
        peak = np.maximum.reduceat(res, starts)
        keep = (count >= MIN_COMPONENT_PX) & (peak > thr)
        if not keep.any():
            return None, thr
        x0 = np.minimum.reduceat(px_x, starts)[keep]
        y0 = np.minimum.reduceat(px_y, starts)[keep]
        return (
            Blobs(
                x0=x0,
                y0=y0,
                w=np.maximum.reduceat(px_x, starts)[keep] + 1 - x0,
                h=np.maximum.reduceat(px_y, starts)[keep] + 1 - y0,
                count=count[keep],
                mean=np.add.reduceat(res, starts)[keep] / count[keep],
                peak=peak[keep],
                level=np.maximum.reduceat(image8[px_y, px_x], starts)[keep],
            ),
            thr,
        )

    def detect(self, ctx: FrameContext) -> Detections:
        p = self.params
        b, thr = self.blobs(ctx.image8)
        if b is None:
            return Detections.empty()
        box_area = (b.w * b.h).astype(np.float64)
        if ctx.view is not None:
            centers = np.column_stack([b.x0 + b.w * 0.5, b.y0 + b.h * 0.5])
            if p.size_model == "slant":
                gsd_m = slant_sample_distance_m(ctx.view, centers)
            else:
                gsd_m = ctx.view.ground_sample_distance_m(centers)
            size = np.sqrt(box_area) * gsd_m
            size_lo, size_hi = p.person_min_m, p.person_max_m
        else:
            size = np.sqrt(box_area)
            size_lo, size_hi = math.sqrt(p.min_area_px), math.sqrt(p.max_area_px)
        ok = np.isfinite(size) & (size >= size_lo) & (size <= size_hi)
        fill = np.minimum(b.count / box_area, 1.0)
        if p.classifier == "rules":
            ok &= (np.maximum(b.w, b.h) <= p.max_aspect * np.minimum(b.w, b.h)) & (fill >= p.min_fill)
            ok &= (b.mean >= p.min_contrast) & (b.mean <= p.max_contrast)
            if p.min_scene_peak > 0 and b.level is not None:
                median, hot = scene_hot_span(ctx.image8)
                ok &= (b.level - median) >= p.min_scene_peak * max(hot - median, 1.0)
        if not ok.any():
            return Detections.empty()

        ratio = (b.peak[ok] + b.mean[ok]) / (2.0 * thr)
        size_ref = math.sqrt(size_lo * size_hi)
        ln_half = max(math.log(size_hi / size_lo) / 4.0, 1e-6)
        z = np.log(size[ok] / size_ref) / ln_half
        logit = (ratio - p.contrast_mid) / p.contrast_width - 0.5 * p.size_weight * z**2
        if p.shape_weight:
            logit += p.shape_weight * np.log(np.clip(fill[ok] / ELLIPSE_FILL, 1e-3, 1.0))
        score = 1.0 / (1.0 + np.exp(-logit))

        height, width = ctx.image8.shape
        pad = p.box_pad_px
        x0, y0 = b.x0[ok], b.y0[ok]
        xyxy = np.column_stack(
            [
                np.maximum(x0 - pad, 0),
                np.maximum(y0 - pad, 0),
                np.minimum(x0 + b.w[ok] + pad, width),
                np.minimum(y0 + b.h[ok] + pad, height),
            ]
        )
        det = Detections.build(xyxy, np.clip(score, 0.0, 1.0), None, b.mean[ok])
        if p.score_threshold > 0:
            det = det[det.score >= p.score_threshold]
        if len(det) > p.max_detections:
            det = det[np.argsort(-det.score, kind="stable")[: p.max_detections]]
        return det


def _hist_median(hist: np.ndarray) -> float:
    cdf = np.cumsum(hist)
    return float(np.searchsorted(cdf, cdf[-1] * 0.5, side="left"))


def build(params: HotspotParams | dict[str, Any] | None, key: str = "detect") -> HotspotDetector:
    """Build a :class:`HotspotDetector` from its parsed parameters (or its config table, parsed here)."""
    if not isinstance(params, HotspotParams):
        params = HotspotParams.from_table(params, key)
    return HotspotDetector(params)

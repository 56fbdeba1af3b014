"""Test-time flips: the model run on a frame and on its mirror images, the views' boxes fused into one set.

``flip_views`` of an ``onnx`` table (2: the frame and its left-right mirror; 4: also the top-bottom mirror and
both; 1: off). Each view's boxes are mirrored back onto the frame; then the views are folded in one after another:
a box and the box of the next view that are each other's best overlap (same class, IoU >= ``MATCH_IOU``, centres
within ``NEAR_PX``) are one object, the rest stay objects of their own. An object's box is the score-weighted mean
of its views' boxes, its score the sum of their scores over the number of views: the mean over the views of the
model's confidence there, so a body every view sees keeps its score and one seen in one view of four keeps a quarter.

Why: the shipped model was trained with both flips as augmentation, so each view is an equally valid look at the
frame, and averaging them lowers the variance of its scores on persons a few pixels across (measured on the 150
HIT-UAV train images held out of its training; docs/detectors.md, "Test-time flips"). Each view costs one model pass.
"""

from __future__ import annotations

import numpy as np

from analyzer.boxes import pair_iou

MATCH_IOU = 0.3  # the views' boxes of one ~10 px person overlap at least this much ...
NEAR_PX = 8.0  # ... and their centres differ by less than two model cells (stride 4) in x and y
KEY_ROW = 1 << 32  # cell (x, y) -> one sortable key
VIEW_FLIPS = {1: ((False, False),), 2: ((False, False), (True, False)),
              4: ((False, False), (True, False), (False, True), (True, True))}  # fmt: skip


def flip_tensor(tensor: np.ndarray, horizontal: bool, vertical: bool) -> np.ndarray:
    """A ``(1, C, H, W)`` model input mirrored left-right and/or top-bottom (contiguous)."""
    if horizontal:
        tensor = tensor[..., ::-1]
    if vertical:
        tensor = tensor[..., ::-1, :]
    return np.ascontiguousarray(tensor)


def unflip_boxes(xyxy: np.ndarray, width: int, height: int, horizontal: bool, vertical: bool) -> np.ndarray:
    """Boxes ``(N, 4)`` found in a mirrored ``width x height`` input, in the unmirrored input's coordinates."""
    xyxy = np.asarray(xyxy, np.float32).reshape(-1, 4)
    out = xyxy.copy()
    if horizontal:
        out[:, 0], out[:, 2] = width - xyxy[:, 2], width - xyxy[:, 0]
    if vertical:
        out[:, 1], out[:, 3] = height - xyxy[:, 3], height - xyxy[:, 1]
    return out


def near_pairs(a: np.ndarray, b: np.ndarray, near_px: float = NEAR_PX) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` of boxes of ``a`` and ``b`` whose centres differ by less than ``near_px`` in x and
    in y: the candidates for one object seen in two views (found through a ``near_px`` grid, its cell and the
    eight around it: a frame holds thousands of weak boxes, and the full N x M overlap table would cost more
    than the model pass)."""
    i, j = _grid_pairs(a, b, near_px)
    gap = np.abs((a[i, :2] + a[i, 2:]) - (b[j, :2] + b[j, 2:])) / 2
    ok = (gap < near_px).all(axis=1)
    return i[ok], j[ok]


def _grid_pairs(a: np.ndarray, b: np.ndarray, cell_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of boxes whose centres lie in the same or neighbouring ``cell_px`` cells."""
    ca = np.floor((a[:, :2] + a[:, 2:]) / (2 * cell_px)).astype(np.int64)
    cb = np.floor((b[:, :2] + b[:, 2:]) / (2 * cell_px)).astype(np.int64)
    key_b = cb[:, 0] * KEY_ROW + cb[:, 1]
    order = np.argsort(key_b, kind="stable")
    sorted_keys = key_b[order]
    rows, cols = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            key = (ca[:, 0] + dx) * KEY_ROW + (ca[:, 1] + dy)
            lo = np.searchsorted(sorted_keys, key, "left")
            count = np.searchsorted(sorted_keys, key, "right") - lo
            i = np.repeat(np.arange(len(a)), count)
            offset = np.arange(len(i)) - np.repeat(np.cumsum(count) - count, count)
            rows.append(i)
            cols.append(order[np.repeat(lo, count) + offset])
    return np.concatenate(rows), np.concatenate(cols)


def mutual_best(i: np.ndarray, j: np.ndarray, iou: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Of the candidate pairs ``(i, j)`` with their ``iou``, those whose two boxes are each other's best."""
    best_of_i = np.lexsort((-iou, i))
    first_i = best_of_i[np.r_[True, i[best_of_i][1:] != i[best_of_i][:-1]]] if len(i) else best_of_i
    best_of_j = np.lexsort((-iou, j))
    first_j = best_of_j[np.r_[True, j[best_of_j][1:] != j[best_of_j][:-1]]] if len(j) else best_of_j
    both = np.intersect1d(first_i, first_j)
    return i[both], j[both]


def fuse_views(
    views: list[tuple[np.ndarray, np.ndarray, np.ndarray]], match_iou: float = MATCH_IOU
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One ``(xyxy, score, class)`` from each view's, all on the frame's grid (module docstring)."""
    box_sum = views[0][0] * views[0][1][:, None]
    weight = views[0][1].astype(np.float64)
    classes = views[0][2]
    for xyxy, score, cls in views[1:]:
        current = box_sum / np.maximum(weight, 1e-12)[:, None]
        i, j = near_pairs(current, xyxy)
        iou = pair_iou(current[i], xyxy[j])
        ok = (iou >= match_iou) & (classes[i] == cls[j])
        i, j = mutual_best(i[ok], j[ok], iou[ok])
        box_sum[i] += xyxy[j] * score[j, None]
        weight[i] += score[j]
        rest = np.ones(len(score), bool)
        rest[j] = False
        box_sum = np.concatenate([box_sum, xyxy[rest] * score[rest, None]])
        weight = np.concatenate([weight, score[rest]])
        classes = np.concatenate([classes, cls[rest]])
    xyxy = (box_sum / np.maximum(weight, 1e-12)[:, None]).astype(np.float32)
    return xyxy.reshape(-1, 4), (weight / len(views)).astype(np.float32), classes

"""Train the shipped CenterNet-style thermal person/vehicle detector on HIT-UAV, on the CPU, and export ONNX.

Reproducible: one ``--seed`` seeds Python, numpy and torch; the data order and augmentation come from one
numpy Generator; the learning-rate schedule (warm-up, cosine) is a function of the step while the run keeps
pace with ``--time-budget-min``. When wall time runs ahead (a busy machine), the cosine follows elapsed time
instead so the run still ends at a low learning rate; it then stops at the budget and exports the best
checkpoint so far (the log and summary.json say so; such a run is seeded but not bit-reproducible).
``--init-from`` starts a continuation phase from a checkpoint's weights with its own schedule.
``--extra ROOT:SPLIT`` adds images in the same layout to the training set (frames of the calibrated simulator,
``tools/export_sim_frames.py``); selection stays on held-out HIT-UAV train, reporting on HIT-UAV val.
An extra set's ``annotations/SPLIT-hard-negatives.json`` (``{file name: [[x0, y0, x1, y1], ...]}``: the
simulator's warm rocks and animals) marks hard negatives: ``--hard-negative-weight K`` multiplies the focal
loss's background term inside those boxes by K (1: plain background, the file is then not read).
``--resume`` continues an interrupted run from ``OUT/resume.pt`` (written every ``--checkpoint-every`` steps and
at each epoch's end): weights, optimiser, step, position in the epoch, both random generators, history, best so
far and the training time already spent, so CPU time accumulates over several runs; the time budget counts the
whole run, not one sitting. Keep ``--out`` outside the work tree when the run must outlive a checkout.

Preprocessing is the pipeline's: the model's input is the ``image8`` frame (gray uint8, 0..255) as float32
``(1, 1, H, W)``; the normalisation ``(x / 255 - 0.5) / 0.25`` is *inside* the exported graph, so any caller
feeding ``FrameContext.image8`` sees exactly what training saw.

Output of the exported graph, one tensor ``centernet`` ``(1, C + 4, H / 4, W / 4)``:
channels ``0..C-1`` class heatmaps after sigmoid and 3x3 peak suppression (non-peaks are 0);
``C, C+1`` box width and height in input px; ``C+2, C+3`` the centre's sub-cell offset (x, y) in cells.

Model selection uses a held-out part of HIT-UAV *train* (``--holdout``, chosen by the seed), so the val split
that the model card reports stays untouched. Example::

    nohup nice -n 5 python tools/train_detector.py --data /work/shared/data/hit-uav --epochs 28 \
        --time-budget-min 78 --out tools/runs/hituav > tools/runs/train.log 2>&1 &
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import random
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from analyzer.evaluation.coco import average_precision, load_annotations, match_detections  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from hituav_holdout import holdout_names  # noqa: E402  (the one definition of the held-out draw)

log = logging.getLogger("train_detector")

CLASS_NAMES = ("Person", "Car", "Bicycle", "OtherVehicle")  # HIT-UAV category ids 0..3; 4 = DontCare
STRIDE = 4
INPUT_MEAN, INPUT_STD = 0.5, 0.25  # on image8 / 255
WH_LOSS_WEIGHT = 0.1
OFFSET_LOSS_WEIGHT = 1.0
GAUSSIAN_MIN_OVERLAP = 0.7
SCALE_JITTER = (0.7, 1.45)  # zoom factors: HIT-UAV altitudes span 60..130 m, a factor ~2.2
BRIGHTNESS_JITTER = 20.0  # +- 8-bit levels
CONTRAST_JITTER = (0.75, 1.3)
NOISE_STD_MAX = 4.0  # 8-bit levels
DECODE_SCORE_MIN = 0.01
DECODE_TOP_K = 100


# ----------------------------------------------------------------------------------------------- model
def conv_bn_relu(c_in: int, c_out: int, k: int = 3, stride: int = 1, groups: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, k, stride, k // 2, groups=groups, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(True)
    )


class SeparableBlock(nn.Module):
    """Depthwise 3x3 + pointwise 1x1 (BN, ReLU), residual when the shape is kept."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1) -> None:
        super().__init__()
        self.dw = conv_bn_relu(c_in, c_in, 3, stride, c_in)
        self.pw = nn.Sequential(nn.Conv2d(c_in, c_out, 1, bias=False), nn.BatchNorm2d(c_out))
        self.residual = c_in == c_out and stride == 1

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.pw(self.dw(x))
        return F.relu(y + x if self.residual else y)


class ThermalCenterNet(nn.Module):
    """1-channel separable backbone (strides 2..32), top-down FPN neck to stride 4, CenterNet heads."""

    def __init__(self, n_classes: int = len(CLASS_NAMES), widths=(16, 32, 64, 128, 192), neck: int = 48) -> None:
        super().__init__()
        w = widths
        self.stem = nn.Sequential(conv_bn_relu(1, w[0], 3, 2), conv_bn_relu(w[0], w[0]))
        self.c4 = nn.Sequential(SeparableBlock(w[0], w[1], 2), SeparableBlock(w[1], w[1]))
        self.c8 = nn.Sequential(SeparableBlock(w[1], w[2], 2), SeparableBlock(w[2], w[2]), SeparableBlock(w[2], w[2]))
        self.c16 = nn.Sequential(SeparableBlock(w[2], w[3], 2), SeparableBlock(w[3], w[3]), SeparableBlock(w[3], w[3]))
        self.c32 = nn.Sequential(SeparableBlock(w[3], w[4], 2), SeparableBlock(w[4], w[4]))
        self.lat32, self.lat16 = nn.Conv2d(w[4], neck, 1), nn.Conv2d(w[3], neck, 1)
        self.lat8, self.lat4 = nn.Conv2d(w[2], neck, 1), nn.Conv2d(w[1], neck, 1)
        self.fuse16, self.fuse8 = SeparableBlock(neck, neck), SeparableBlock(neck, neck)
        self.fuse4 = SeparableBlock(neck, neck)
        self.heatmap = nn.Sequential(SeparableBlock(neck, neck), nn.Conv2d(neck, n_classes, 1))
        self.regression = nn.Sequential(SeparableBlock(neck, neck), nn.Conv2d(neck, 4, 1))
        nn.init.constant_(self.heatmap[-1].bias, -4.6)  # prior 0.01 (focal-loss init)

    def forward(self, image8: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = (image8 / 255.0 - INPUT_MEAN) / INPUT_STD
        f4 = self.c4(self.stem(x))
        f8 = self.c8(f4)
        f16 = self.c16(f8)
        f32 = self.c32(f16)
        p = self.lat32(f32)
        p = self.fuse16(self.lat16(f16) + F.interpolate(p, scale_factor=2.0, mode="nearest"))
        p = self.fuse8(self.lat8(f8) + F.interpolate(p, scale_factor=2.0, mode="nearest"))
        p = self.fuse4(self.lat4(f4) + F.interpolate(p, scale_factor=2.0, mode="nearest"))
        return self.heatmap(p), self.regression(p)  # logits (B, C, h, w); (B, 4, h, w): wh/STRIDE, offset


class ExportWrapper(nn.Module):
    """The exported graph: sigmoid + 3x3 peak suppression, wh in input px, one output tensor."""

    def __init__(self, net: ThermalCenterNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, image8: torch.Tensor) -> torch.Tensor:
        logits, reg = self.net(image8)
        heat = torch.sigmoid(logits)
        peaks = heat * (F.max_pool2d(heat, 3, 1, 1) == heat).to(heat.dtype)
        return torch.cat([peaks, F.relu(reg[:, :2]) * STRIDE, reg[:, 2:]], dim=1)


# ------------------------------------------------------------------------------------------------ data
def gaussian_radius(h: float, w: float, min_overlap: float = GAUSSIAN_MIN_OVERLAP) -> float:
    """CenterNet's radius so that a box shifted by it keeps IoU >= min_overlap (the three-case bound)."""
    b1 = h + w
    c1 = w * h * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + math.sqrt(b1**2 - 4 * c1)) / 2
    b2 = 2 * (h + w)
    c2 = (1 - min_overlap) * w * h
    r2 = (b2 + math.sqrt(b2**2 - 16 * c2)) / 2
    a3 = 4 * min_overlap
    b3 = -2 * min_overlap * (h + w)
    c3 = (min_overlap - 1) * w * h
    r3 = (b3 + math.sqrt(b3**2 - 4 * a3 * c3)) / 2
    return min(r1, r2, r3)


def build_targets(
    boxes: np.ndarray,
    classes: np.ndarray,
    ignores: np.ndarray,
    out_hw: tuple[int, int],
    n_classes: int,
    min_radius: int = 0,
    box_radius: int = 0,
    hard: np.ndarray | None = None,
    hard_weight: float = 1.0,
):
    """Heatmap (C, h, w), ignore mask (h, w), regression targets (4, h, w), centre mask (h, w), box weights (h, w),
    background weights (h, w): ``hard_weight`` inside the hard-negative boxes ``hard`` (N, 4) px, 1 elsewhere.

    ``min_radius`` (cells) widens the Gaussian of tiny objects, whose CenterNet radius rounds to 0 (most HIT-UAV
    persons): the cells next to the centre are then not punished as hard as background. ``box_radius`` > 0 also
    sets the box targets on the cells within that many cells of the centre (inside the box; the offset points
    back to the true centre, so the exported decoder is unchanged) with weights ``exp(-d^2 / 2)`` normalised to
    sum 1 per object, for the GIoU loss: a peak one cell off still decodes to the right box. Objects are then
    written largest first so a small object keeps the cells it shares with a large one; a centre cell is never
    taken over by another object's neighbour cell.
    """
    h, w = out_hw
    heat = np.zeros((n_classes, h, w), np.float32)
    reg = np.zeros((4, h, w), np.float32)  # box w, h in cells; centre offset in cells
    reg_mask = np.zeros((h, w), np.float32)
    box_weight = np.zeros((h, w), np.float32)
    valid = np.ones((h, w), np.float32)
    for x0, y0, x1, y1 in ignores / STRIDE:
        valid[max(int(y0), 0) : max(int(math.ceil(y1)), 0), max(int(x0), 0) : max(int(math.ceil(x1)), 0)] = 0.0
    neg_weight = np.ones((h, w), np.float32)
    if hard is not None and hard_weight != 1.0:
        for x0, y0, x1, y1 in hard / STRIDE:
            rows = slice(max(int(y0), 0), max(int(math.ceil(y1)), 0))
            cols = slice(max(int(x0), 0), max(int(math.ceil(x1)), 0))
            np.maximum(neg_weight[rows, cols], hard_weight, out=neg_weight[rows, cols])
    yy, xx = np.mgrid[0:h, 0:w]
    cells = boxes / STRIDE
    order = np.arange(len(cells))
    if box_radius > 0:
        order = np.argsort(-(cells[:, 2] - cells[:, 0]) * (cells[:, 3] - cells[:, 1]), kind="stable")
    for k in order:
        x0, y0, x1, y1 = cells[k]
        c = classes[k]
        bw, bh = x1 - x0, y1 - y0
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        ix, iy = int(cx), int(cy)
        if not (0 <= ix < w and 0 <= iy < h) or bw <= 0 or bh <= 0:
            continue
        radius = max(min_radius, int(gaussian_radius(bh, bw)))
        sigma = (2 * radius + 1) / 6
        ys, xs = slice(max(iy - radius, 0), iy + radius + 1), slice(max(ix - radius, 0), ix + radius + 1)
        g = np.exp(-((xx[ys, xs] - ix) ** 2 + (yy[ys, xs] - iy) ** 2) / (2 * sigma**2))
        heat[c, ys, xs] = np.maximum(heat[c, ys, xs], g)
        heat[c, iy, ix] = 1.0
        valid[iy, ix] = 1.0
        if box_radius > 0:
            ys = slice(max(iy - box_radius, 0, int(y0)), min(iy + box_radius + 1, h, int(math.ceil(y1))))
            xs = slice(max(ix - box_radius, 0, int(x0)), min(ix + box_radius + 1, w, int(math.ceil(x1))))
            jy, jx = yy[ys, xs], xx[ys, xs]
            free = reg_mask[ys, xs] == 0
            free[iy - ys.start, ix - xs.start] = True
            jy, jx = jy[free], jx[free]
            wt = np.exp(-((jx - ix) ** 2 + (jy - iy) ** 2) / 2.0)
            box_weight[jy, jx] = wt / wt.sum()
            reg[:, jy, jx] = np.stack([np.full(jx.shape, bw), np.full(jx.shape, bh), cx - jx, cy - jy])
        else:
            box_weight[iy, ix] = 1.0
        reg[:, iy, ix] = (bw, bh, cx - ix, cy - iy)
        reg_mask[iy, ix] = 1.0
    return heat, valid, reg, reg_mask, box_weight, neg_weight


class HitUavSet:
    """Decoded gray images held in memory with their boxes (xyxy px), classes, ignore regions and hard negatives
    (``annotations/SPLIT-hard-negatives.json`` when ``hard_negatives`` and the file exists; else none)."""

    def __init__(self, root: Path, split: str, names: set[str] | None = None, hard_negatives: bool = False) -> None:
        gt = load_annotations(root / "annotations" / f"{split}.json")
        keep = [im for im in gt.images if names is None or im.file_name in names]
        self.names = [im.file_name for im in keep]
        self.images = [cv2.imread(str(root / "images" / split / im.file_name), cv2.IMREAD_GRAYSCALE) for im in keep]
        for name, img in zip(self.names, self.images, strict=True):
            if img is None:
                raise SystemExit(f"cannot read {name}")
        self.boxes = [im.xyxy for im in keep]
        self.classes = [im.class_id for im in keep]
        self.ignores = [im.ignore_xyxy for im in keep]
        hard_file = root / "annotations" / f"{split}-hard-negatives.json"
        hard = json.loads(hard_file.read_text()) if hard_negatives and hard_file.is_file() else {}
        self.hard = [np.asarray(hard.get(n, []), np.float32).reshape(-1, 4) for n in self.names]
        self.gt = keep

    def __len__(self) -> int:
        return len(self.images)

    def extend(self, other: HitUavSet) -> None:
        """Append another set's images (e.g. simulator frames, ``--extra``)."""
        for name in ("names", "images", "boxes", "classes", "ignores", "hard", "gt"):
            getattr(self, name).extend(getattr(other, name))


def augment(
    img: np.ndarray, boxes: np.ndarray, ignores: np.ndarray, crop_hw: tuple[int, int], rng: np.random.Generator,
    hard: np.ndarray | None = None,
):
    """Scale jitter (altitude), random crop, flips, gain/offset and noise; boxes follow the geometry. With ``hard``
    (hard-negative boxes) the clipped, flipped hard boxes are returned as a fifth value."""
    scale = math.exp(rng.uniform(math.log(SCALE_JITTER[0]), math.log(SCALE_JITTER[1])))
    h0, w0 = img.shape
    img = cv2.resize(img, (round(w0 * scale), round(h0 * scale)), interpolation=cv2.INTER_LINEAR)
    sx, sy = img.shape[1] / w0, img.shape[0] / h0
    ch, cw = crop_hw
    pad_h, pad_w = max(ch - img.shape[0], 0), max(cw - img.shape[1], 0)
    if pad_h or pad_w:
        img = cv2.copyMakeBorder(img, 0, pad_h, 0, pad_w, cv2.BORDER_CONSTANT, value=int(np.median(img)))
    y0 = int(rng.integers(0, img.shape[0] - ch + 1))
    x0 = int(rng.integers(0, img.shape[1] - cw + 1))
    img = img[y0 : y0 + ch, x0 : x0 + cw]
    shift = np.array([x0, y0, x0, y0], np.float32)
    stretch = np.array([sx, sy, sx, sy], np.float32)
    extra = [hard.reshape(-1, 4)] if hard is not None else []
    boxes, ignores, *extra = [r * stretch - shift for r in (boxes, ignores, *extra)]
    clip = np.array([cw, ch, cw, ch], np.float32)
    kept = []
    for b in boxes:
        c = np.clip(b, 0, clip)
        area, area_c = (b[2] - b[0]) * (b[3] - b[1]), (c[2] - c[0]) * (c[3] - c[1])
        kept.append(area_c >= 0.5 * area and area_c > 0)
    kept = np.asarray(kept, bool)
    cut = boxes[~kept]  # mostly cut off by the crop: neither positive nor negative
    regions = [boxes[kept], np.concatenate([ignores, cut]), *extra]
    regions = [np.clip(r, 0, clip).reshape(-1, 4) for r in regions]
    if rng.random() < 0.5:
        img = img[:, ::-1]
        regions = [np.stack([cw - r[:, 2], r[:, 1], cw - r[:, 0], r[:, 3]], 1).reshape(-1, 4) for r in regions]
    if rng.random() < 0.5:
        img = img[::-1, :]
        regions = [np.stack([r[:, 0], ch - r[:, 3], r[:, 2], ch - r[:, 1]], 1).reshape(-1, 4) for r in regions]
    out = img.astype(np.float32) * rng.uniform(*CONTRAST_JITTER)
    out += rng.uniform(-BRIGHTNESS_JITTER, BRIGHTNESS_JITTER)
    out += rng.normal(0.0, rng.uniform(0, NOISE_STD_MAX), out.shape).astype(np.float32)
    boxes, ignores, *extra = regions
    return (np.clip(out, 0, 255), boxes, kept, ignores, *extra)


def make_batch(data: HitUavSet, indices: np.ndarray, crop_hw, rng, n_classes, min_radius=0, box_radius=0,
               hard_weight=1.0):
    """Images (B, 1, H, W) and the targets of :func:`build_targets`, stacked, as tensors."""
    columns: list[list[np.ndarray]] = [[] for _ in range(7)]
    out_hw = (crop_hw[0] // STRIDE, crop_hw[1] // STRIDE)
    for i in indices:
        hard = data.hard[i] if hard_weight != 1.0 else None
        img, boxes, kept, ignores, *rest = augment(data.images[i], data.boxes[i], data.ignores[i], crop_hw, rng,
                                                   hard)
        targets = build_targets(boxes, data.classes[i][kept], ignores, out_hw, n_classes, min_radius, box_radius,
                                rest[0] if rest else None, hard_weight)
        for column, value in zip(columns, (img[None], *targets), strict=True):
            column.append(value)
    arrays = columns
    return tuple(torch.from_numpy(np.ascontiguousarray(np.stack(a))) for a in arrays)


# ------------------------------------------------------------------------------------------------ loss
def giou_loss(reg_pred: torch.Tensor, reg: torch.Tensor, box_weight: torch.Tensor) -> torch.Tensor:
    """Sum of ``weight * (1 - GIoU)`` of the decoded boxes (cell frame; wh through ReLU as in the export)."""
    sel = box_weight > 0
    p = reg_pred.permute(0, 2, 3, 1)[sel]  # (N, 4): w, h, offset x, offset y
    t = reg.permute(0, 2, 3, 1)[sel]
    pw, ph = F.relu(p[:, 0]), F.relu(p[:, 1])
    p0x, p1x, p0y, p1y = p[:, 2] - pw / 2, p[:, 2] + pw / 2, p[:, 3] - ph / 2, p[:, 3] + ph / 2
    t0x, t1x, t0y, t1y = t[:, 2] - t[:, 0] / 2, t[:, 2] + t[:, 0] / 2, t[:, 3] - t[:, 1] / 2, t[:, 3] + t[:, 1] / 2
    inter_w = (torch.min(p1x, t1x) - torch.max(p0x, t0x)).clamp(min=0)
    inter = inter_w * (torch.min(p1y, t1y) - torch.max(p0y, t0y)).clamp(min=0)
    union = pw * ph + t[:, 0] * t[:, 1] - inter
    hull = (torch.max(p1x, t1x) - torch.min(p0x, t0x)) * (torch.max(p1y, t1y) - torch.min(p0y, t0y))
    giou = inter / union.clamp(min=1e-6) - (hull - union) / hull.clamp(min=1e-6)
    return ((1 - giou) * box_weight[sel]).sum()


def centernet_loss(logits, reg_pred, heat, valid, reg, mask, box_weight, neg_weight=None, giou_weight: float = 0.0):
    """Penalty-reduced focal loss (alpha 2, beta 4) + L1 on wh (in cells) and offset at the centres, plus
    ``giou_weight`` times the GIoU loss of the decoded boxes (per object, over its box cells) when > 0.
    ``neg_weight`` (B, h, w) scales the background term per cell (hard negatives)."""
    pred = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = heat.eq(1.0).float()
    neg = (1 - pos) * valid[:, None]
    if neg_weight is not None:
        neg = neg * neg_weight[:, None]
    pos_loss = torch.log(pred) * (1 - pred) ** 2 * pos
    neg_loss = torch.log(1 - pred) * pred**2 * (1 - heat) ** 4 * neg
    n_pos = pos.sum().clamp(min=1.0)
    focal = -(pos_loss.sum() + neg_loss.sum()) / n_pos
    m = mask[:, None]
    n_reg = mask.sum().clamp(min=1.0)
    wh = (torch.abs(reg_pred[:, :2] - reg[:, :2]) * m).sum() / n_reg  # both in cells
    off = (torch.abs(reg_pred[:, 2:] - reg[:, 2:]) * m).sum() / n_reg
    loss = focal + WH_LOSS_WEIGHT * wh + OFFSET_LOSS_WEIGHT * off
    giou = giou_loss(reg_pred, reg, box_weight) / n_reg if giou_weight > 0 else torch.zeros(())
    loss = loss + giou_weight * giou
    return loss, (focal.item(), wh.item(), off.item(), giou.item())


# ----------------------------------------------------------------------------------------- evaluation
def decode(output: np.ndarray, n_classes: int):
    """Exported-layout output (C+4, h, w) -> xyxy (N, 4), score (N,), class (N,) (top-k peaks)."""
    peaks = output[:n_classes]
    flat = peaks.reshape(-1)
    top = np.argpartition(-flat, min(DECODE_TOP_K, flat.size - 1))[:DECODE_TOP_K]
    top = top[flat[top] >= DECODE_SCORE_MIN]
    c, iy, ix = np.unravel_index(top, peaks.shape)
    w, h = output[n_classes, iy, ix], output[n_classes + 1, iy, ix]
    cx = (ix + output[n_classes + 2, iy, ix]) * STRIDE
    cy = (iy + output[n_classes + 3, iy, ix]) * STRIDE
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], 1), flat[top], c


SELECTION_IOUS = np.array([0.5, 0.1, 0.75])  # AP50 selects; Person AP at 0.1 and 0.75 show localisation


@torch.no_grad()
def evaluate_ap50(net: ThermalCenterNet, data: HitUavSet, n_classes: int) -> dict[str, float]:
    """AP50 per class on full frames (the export wrapper's output; 640x512 is stride-32 aligned), and Person AP
    at IoU 0.1 and 0.75 (keys ``Person@0.1``, ``Person@0.75``)."""
    wrapper = ExportWrapper(net).eval()
    per_class: dict[int, list] = {c: [] for c in range(n_classes)}
    for img, gt in zip(data.images, data.gt, strict=True):
        out = wrapper(torch.from_numpy(img.astype(np.float32))[None, None])[0].numpy()
        xyxy, score, cls = decode(out, n_classes)
        for c in range(n_classes):
            sel = cls == c
            per_class[c].append(
                match_detections(xyxy[sel], score[sel], gt.xyxy[gt.class_id == c], gt.ignore_xyxy, SELECTION_IOUS)
            )
    ap = {CLASS_NAMES[c]: average_precision(per_class[c]) for c in range(n_classes)}
    out = {name: float(v[0]) for name, v in ap.items()}
    out.update({f"Person@{iou:g}": float(v) for iou, v in zip(SELECTION_IOUS[1:], ap["Person"][1:], strict=True)})
    return out


# ---------------------------------------------------------------------------------------------- export
def export_onnx(net: ThermalCenterNet, path: Path, meta: dict[str, str], input_hw=(512, 640)) -> None:
    import onnx

    wrapper = ExportWrapper(net).eval()
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.onnx.export(
        wrapper,
        torch.zeros(1, 1, *input_hw),
        str(path),
        input_names=["image8"],
        output_names=["centernet"],
        opset_version=17,
        dynamic_axes={"image8": {2: "height", 3: "width"}, "centernet": {2: "h4", 3: "w4"}},
        dynamo=False,
    )
    model = onnx.load(str(path))
    for k, v in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.save(model, str(path))


def load_onnx_weights(net: ThermalCenterNet, path: Path) -> None:
    """Warm start from a shipped ONNX model of this architecture (its BatchNorms are folded into the convs).

    Each conv of ``net`` (in forward order, as the exporter traced them) takes the folded weight; a conv followed
    by a BatchNorm gets the folded bias as the BN's shift and an identity BN (scale 1, mean 0, var 1 - eps), so
    the network in eval mode computes what the ONNX graph computes.
    """
    import onnx
    from onnx import numpy_helper

    model = onnx.load(str(path))
    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    onnx_convs = [node.input[1:] for node in model.graph.node if node.op_type == "Conv"]
    order: list[nn.Conv2d] = []
    hooks = [m.register_forward_hook(lambda mod, *_: order.append(mod))
             for m in net.modules() if isinstance(m, nn.Conv2d)]
    with torch.no_grad():
        net.eval()(torch.zeros(1, 1, 64, 64))
    for h in hooks:
        h.remove()
    if len(order) != len(onnx_convs):
        raise SystemExit(f"{path}: {len(onnx_convs)} convolutions, the network has {len(order)}")
    following_bn = {}
    for module in net.modules():
        children = list(module.children())
        for a, b in zip(children, children[1:]):
            if isinstance(a, nn.Conv2d) and isinstance(b, nn.BatchNorm2d):
                following_bn[id(a)] = b
    with torch.no_grad():
        for conv, names in zip(order, onnx_convs):
            weight = torch.from_numpy(inits[names[0]].copy())
            bias = torch.from_numpy(inits[names[1]].copy()) if len(names) > 1 else torch.zeros(weight.shape[0])
            if weight.shape != conv.weight.shape:
                raise SystemExit(f"{path}: conv weight {tuple(weight.shape)} vs {tuple(conv.weight.shape)}")
            conv.weight.copy_(weight)
            bn = following_bn.get(id(conv))
            if bn is None:
                conv.bias.copy_(bias)
            else:
                bn.weight.fill_(1.0)
                bn.bias.copy_(bias)
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0 - bn.eps)
    net.train()


def seed_everything(seed: int) -> np.random.Generator:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="HIT-UAV root (images/, annotations/)")
    ap.add_argument("--out", type=Path, default=Path("tools/runs/hituav"))
    ap.add_argument("--onnx", type=Path, default=Path("analyzer/data/models/sar-centernet.onnx"))
    ap.add_argument("--epochs", type=int, default=28)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--crop", type=int, nargs=2, default=(256, 320), metavar=("H", "W"))
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--weight-decay", type=float, default=1e-4)
    ap.add_argument("--warmup-steps", type=int, default=200)
    ap.add_argument("--holdout", type=int, default=150, help="train images held out for model selection")
    ap.add_argument("--eval-every", type=int, default=2)
    ap.add_argument("--seed", type=int, default=20231213)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--time-budget-min", type=float, default=75.0)
    ap.add_argument("--init-from", type=Path, default=None,
                    help="start from this checkpoint's weights, or a shipped .onnx of this architecture "
                    "(a continuation phase with its own schedule)")
    ap.add_argument("--max-steps", type=int, default=0, help="stop after this many steps (smoke runs)")
    ap.add_argument("--extra", action="append", default=[], metavar="ROOT:SPLIT",
                    help="more training images in the HIT-UAV layout (e.g. tools/export_sim_frames.py's ROOT:sim)")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out from its resume.pt")
    ap.add_argument("--checkpoint-every", type=int, default=100, help="steps between resume checkpoints")
    ap.add_argument("--giou-weight", type=float, default=0.0,
                    help="weight of a GIoU loss on the decoded boxes (0: off, the L1 losses only)")
    ap.add_argument("--box-radius", type=int, default=0,
                    help="also train the boxes on cells this many cells around each centre (for --giou-weight)")
    ap.add_argument("--min-radius", type=int, default=0,
                    help="smallest heatmap Gaussian radius in cells (0: CenterNet's rule alone)")
    ap.add_argument("--hard-negative-weight", type=float, default=1.0,
                    help="background loss weight inside the --extra sets' hard-negative boxes (1: plain background)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    torch.set_num_threads(args.threads)
    rng = seed_everything(args.seed)
    t_start = time.monotonic()
    n_classes = len(CLASS_NAMES)

    all_names = sorted(im.file_name for im in load_annotations(args.data / "annotations" / "train.json").images)
    holdout = holdout_names(all_names, args.seed, args.holdout)
    train = HitUavSet(args.data, "train", set(all_names) - holdout)
    select = HitUavSet(args.data, "train", holdout)
    for spec in args.extra:
        root, _, split = spec.rpartition(":")
        extra = HitUavSet(Path(root), split, hard_negatives=args.hard_negative_weight != 1.0)
        train.extend(extra)
        log.info("extra training set %s: %d images, %d hard-negative boxes", spec, len(extra),
                 sum(len(h) for h in extra.hard))
    log.info("train %d images, selection %d images (from train), loaded in %.1fs", len(train), len(select),
             time.monotonic() - t_start)

    net = ThermalCenterNet(n_classes)
    if args.init_from is not None:
        if args.init_from.suffix == ".onnx":
            load_onnx_weights(net, args.init_from)
        else:
            net.load_state_dict(torch.load(args.init_from, weights_only=True)["model"])
        log.info("initialised from %s", args.init_from)
    n_params = sum(p.numel() for p in net.parameters())
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    steps_per_epoch = len(train) // args.batch
    total_steps = steps_per_epoch * args.epochs
    log.info("params %d, %d steps/epoch, %d steps", n_params, steps_per_epoch, total_steps)

    budget_s = args.time_budget_min * 60
    time_governed = False
    resume_path = args.out / "resume.pt"
    state0 = None
    if args.resume:
        if not resume_path.is_file():
            raise SystemExit(f"{resume_path}: no checkpoint to resume from")
        state0 = torch.load(resume_path, weights_only=False)
        net.load_state_dict(state0["model"])
        opt.load_state_dict(state0["optimizer"])
        rng.bit_generator.state = state0["numpy_rng"]
        torch.set_rng_state(state0["torch_rng"])
        t_start -= state0["elapsed_s"]  # the budget and the schedule count the time of earlier sittings
        log.info("resumed %s at epoch %d step %d (%.1f min already trained)", resume_path, state0["epoch"],
                 state0["step"], state0["elapsed_s"] / 60)

    def lr_at(step: int) -> float:
        """Warm-up then cosine by step; if the wall-clock budget runs out first, by elapsed time instead."""
        nonlocal time_governed
        if step < args.warmup_steps:
            return args.lr * (step + 1) / args.warmup_steps
        progress = (step - args.warmup_steps) / max(total_steps - args.warmup_steps, 1)
        by_time = (time.monotonic() - t_start) / budget_s
        if by_time > progress:
            if not time_governed:
                log.warning("time budget is binding: the schedule now follows wall time (not bit-reproducible)")
            time_governed = True
            progress = by_time
        return args.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(progress, 1.0))))

    args.out.mkdir(parents=True, exist_ok=True)
    history, best = [], {"ap50_person": -1.0, "epoch": -1}
    step, stop, first_epoch, first_batch, resumed_order = 0, False, 0, 0, None
    if state0 is not None:
        history, best, step = state0["history"], state0["best"], state0["step"]
        first_epoch, first_batch, resumed_order = state0["epoch"], state0["batch"], state0["order"]

    def checkpoint(epoch: int, batch: int, order: np.ndarray | None) -> None:
        """Everything --resume needs, written atomically (a kill mid-write leaves the previous one)."""
        tmp = resume_path.with_suffix(".tmp")
        torch.save({"model": net.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch, "batch": batch,
                    "order": order, "step": step, "numpy_rng": rng.bit_generator.state,
                    "torch_rng": torch.get_rng_state(), "history": history, "best": best,
                    "elapsed_s": time.monotonic() - t_start}, tmp)
        tmp.replace(resume_path)

    for epoch in range(first_epoch, args.epochs):
        net.train()
        if resumed_order is not None:
            order, resumed_order = resumed_order, None
        else:
            order, first_batch = rng.permutation(len(train)), 0
        t_epoch, sums = time.monotonic(), np.zeros(5)
        b = first_batch
        for b in range(first_batch, steps_per_epoch):
            batch = make_batch(train, order[b * args.batch : (b + 1) * args.batch], tuple(args.crop), rng, n_classes,
                               args.min_radius, args.box_radius, args.hard_negative_weight)
            for g in opt.param_groups:
                g["lr"] = lr_at(step)
            logits, reg_pred = net(batch[0])
            loss, parts = centernet_loss(logits, reg_pred, *batch[1:], giou_weight=args.giou_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
            opt.step()
            sums += (loss.item(), *parts)
            step += 1
            if step % args.checkpoint_every == 0:
                checkpoint(epoch, b + 1, order)
            if step % 20 == 0:
                m = sums / (b + 1 - first_batch)
                log.info("ep %d step %d loss %.3f (focal %.3f wh %.3f off %.3f giou %.3f) lr %.2e %.2fs/step", epoch,
                         step, *m, lr_at(step), (time.monotonic() - t_epoch) / (b + 1 - first_batch))
            elapsed = time.monotonic() - t_start
            if (args.max_steps and step >= args.max_steps) or elapsed > budget_s:
                stop = True
                break
        torch.save({"model": net.state_dict(), "epoch": epoch, "step": step}, args.out / "last.pt")
        last = epoch == args.epochs - 1 or stop
        if (epoch + 1) % args.eval_every == 0 or last or epoch >= args.epochs - 4:
            t_eval = time.monotonic()
            ap50 = evaluate_ap50(net, select, n_classes)
            rec = {"epoch": epoch, "step": step, "loss": float(sums[0] / max(b + 1 - first_batch, 1)), "ap50": ap50,
                   "elapsed_min": (time.monotonic() - t_start) / 60}
            history.append(rec)
            log.info("epoch %d selection AP50 %s (eval %.0fs)", epoch, json.dumps(ap50), time.monotonic() - t_eval)
            if ap50["Person"] > best["ap50_person"]:
                best = {"ap50_person": ap50["Person"], "epoch": epoch, "step": step}
                torch.save({"model": net.state_dict(), "epoch": epoch, "step": step}, args.out / "best.pt")
        (args.out / "history.json").write_text(json.dumps({"history": history, "best": best}, indent=1))
        checkpoint(epoch, b + 1, order) if stop else checkpoint(epoch + 1, 0, None)
        if stop:
            log.info("stopping after epoch %d (time budget or max steps)", epoch)
            break

    if best["epoch"] < 0:
        torch.save({"model": net.state_dict(), "epoch": epoch, "step": step}, args.out / "best.pt")
    state = torch.load(args.out / "best.pt", weights_only=True)
    net.load_state_dict(state["model"])
    meta = {
        "format": "centernet",
        "stride": str(STRIDE),
        "classes": json.dumps(list(CLASS_NAMES)),
        "input": "image8 gray uint8 levels as float32 (1,1,H,W), H and W multiples of 32; normalisation inside",
        "trained_on": "HIT-UAV train (Suo et al. 2023, CC BY 4.0) minus a held-out selection subset"
        + "".join(f", plus {spec}" for spec in args.extra),
        "seed": str(args.seed),
        "epoch": str(state["epoch"]),
        "train_command": "python tools/train_detector.py " + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    export_onnx(net, args.onnx, meta)
    summary = {"best": best, "time_governed_schedule": time_governed, "params": n_params,
               "train_minutes": (time.monotonic() - t_start) / 60, "steps": step,
               "args": {k: str(v) for k, v in vars(args).items()}}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
    log.info("exported %s (best epoch %d, selection Person AP50 %.4f)", args.onnx, best["epoch"], best["ap50_person"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

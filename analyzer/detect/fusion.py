"""Combining detectors: ``fusion`` (ThermalTrack's overlap rule), ``cascade`` (cheap proposer, confirmer),
``hybrid`` (high-recall proposals scored by a learned model's evidence).

Fusion: every member detector runs on the frame; detections of the same class overlapping with IoU > ``iou``
defer to the one of higher confidence (greedy, best first); everything else is kept.

Cascade: the ``proposer`` runs on every frame, the ``confirmer`` only on frames with proposals. A proposal
survives when a confirmer detection of the same class overlaps it with IoU >= ``confirm_iou`` or (with
``center_rule``) when either box's centre lies inside the other (a small hot-spot box inside a body box);
its score becomes ``proposer_weight * proposal + (1 - proposer_weight) * confirmer`` with the best-overlapping
confirmer detection, its box the proposal's or the confirmer's (``box_from``). Survivors overlapping with
IoU > ``dedup_iou`` defer to the higher score (two fragments confirmed by one body keep one box).

Hybrid: the ``proposer`` (hot spots) and the ``scorer`` (an ONNX model) run on every frame. Every proposal is
kept, scored ``proposer_weight * proposal + (1 - proposer_weight) * evidence``, where ``evidence`` is the best
model score (>= ``evidence_floor``, before NMS, same class) among model boxes whose centre lies in the proposal
grown by ``evidence_grow`` x its size on each side, or that contain the proposal's centre; 0 when none. A
warm blob the model does not see as a body keeps its proposal score (recall), one it does see rises (ranking).
With ``model_only`` the model's own detections (>= its ``score_threshold``, after its NMS) that no proposal
covers are kept too, scored by the same rule with proposal 0. Overlaps > ``dedup_iou`` defer to the higher score.
``score_rule = "max"`` never scores a place below the model's own evidence there: a proposal gets
``max(evidence, w x proposal + (1 - w) x evidence)`` and the model's own detections keep their score (a hot spot
can only raise a place the model sees; one it does not see still gets ``w x proposal``).

Measured on HIT-UAV val (persons, AP at IoU 0.2, the shipped ONNX model): onnx alone 0.73; fusion with the
hot-spot detector 0.62 (``iou`` 0.7) / 0.65 (0.3): hot-spot boxes are tighter than the model's, so they
rarely reach the IoU and add false alarms; cascade hotspot > onnx 0.51-0.56 (recall capped by the
hot-spot detector's), onnx > hotspot 0.58. On such cluttered frames every frame has proposals, so the
cascade saves no model time either; it pays where most frames are empty (open water, snow).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from analyzer.boxes import box_iou  # noqa: F401  (re-exported: fusion.box_iou)
from analyzer.detect._params import CascadeParams, DetectorParams, FusionParams, HybridParams
from analyzer.detect.base import Detector, FrameContext
from analyzer.records import Detections

logger = logging.getLogger(__name__)


def centers_inside(points_px: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """``(N, M)`` bool: point ``i (N, 2)`` lies in box ``j (M, 4)`` (edges included)."""
    p = np.asarray(points_px, np.float64).reshape(-1, 2)
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    return (
        (p[:, None, 0] >= b[None, :, 0])
        & (p[:, None, 0] <= b[None, :, 2])
        & (p[:, None, 1] >= b[None, :, 1])
        & (p[:, None, 1] <= b[None, :, 3])
    )


def suppress_overlaps(det: Detections, iou: float) -> Detections:
    """Greedy, best score first: drop a detection overlapping a kept one of its class with IoU > ``iou``."""
    if len(det) < 2:
        return det
    order = np.argsort(-det.score, kind="stable")
    overlap = box_iou(det.xyxy[order], det.xyxy[order]) > iou
    overlap &= det.class_id[order][:, None] == det.class_id[order][None, :]
    keep = np.ones(len(order), bool)
    for i in range(len(order)):
        if keep[i]:
            keep[i + 1 :] &= ~overlap[i, i + 1 :]
    return det[np.sort(order[keep])]


class FusionDetector:
    """Runs every member and fuses by the overlap rule."""

    def __init__(self, members: list[Detector], iou: float = 0.7) -> None:
        self.members = members
        self.iou = iou
        self.name = "fusion(" + "+".join(m.name for m in members) + ")"

    def detect(self, ctx: FrameContext) -> Detections:
        return suppress_overlaps(Detections.concatenate([m.detect(ctx) for m in self.members]), self.iou)


class CascadeDetector:
    """Proposals from a cheap detector, kept where a costlier one confirms them."""

    def __init__(
        self,
        proposer: Detector,
        confirmer: Detector,
        *,
        confirm_iou: float = 0.3,
        center_rule: bool = True,
        proposer_weight: float = 0.5,
        box_from: str = "proposer",
        dedup_iou: float = 0.7,
    ) -> None:
        self.proposer, self.confirmer = proposer, confirmer
        self.confirm_iou = confirm_iou
        self.center_rule = center_rule
        self.proposer_weight = proposer_weight
        self.box_from = box_from
        self.dedup_iou = dedup_iou
        self.name = f"cascade({proposer.name}>{confirmer.name})"
        self.frames_confirmed = 0  # frames on which the confirmer ran (diagnostics)

    def detect(self, ctx: FrameContext) -> Detections:
        proposals = self.proposer.detect(ctx)
        if len(proposals) == 0:
            return proposals
        self.frames_confirmed += 1
        confirmed = self.confirmer.detect(ctx)
        if len(confirmed) == 0:
            return Detections.empty()
        iou = box_iou(proposals.xyxy, confirmed.xyxy)
        match = iou >= self.confirm_iou
        if self.center_rule:
            match |= centers_inside(confirmed.centers_px, proposals.xyxy).T
            match |= centers_inside(proposals.centers_px, confirmed.xyxy)
        match &= proposals.class_id[:, None] == confirmed.class_id[None, :]
        survives = match.any(axis=1)
        if not survives.any():
            return Detections.empty()
        # The partner of each proposal: its matching confirmer detection of highest IoU, then score.
        rank = np.where(match, iou + 1e-6 * confirmed.score[None, :], -1.0)
        partner = np.argmax(rank, axis=1)[survives]
        kept = proposals[survives]
        w = self.proposer_weight
        score = w * kept.score + (1.0 - w) * confirmed.score[partner]
        xyxy = kept.xyxy if self.box_from == "proposer" else confirmed.xyxy[partner]
        contrast = np.where(np.isfinite(kept.contrast), kept.contrast, confirmed.contrast[partner])
        fused = Detections.build(xyxy, np.clip(score, 0.0, 1.0), kept.class_id, contrast)
        return suppress_overlaps(fused, self.dedup_iou)


class HybridDetector:
    """Every proposal, scored with the model's evidence at its place; plus the model's uncovered detections."""

    def __init__(self, proposer: Detector, scorer: Any, params: HybridParams) -> None:
        self.proposer, self.scorer = proposer, scorer
        self.weight = params.proposer_weight
        self.floor = params.evidence_floor
        self.grow = params.evidence_grow
        self.model_only = params.model_only
        self.keep_model_score = params.score_rule == "max"
        self.own_factor = 1.0 if self.keep_model_score else 1.0 - params.proposer_weight  # model-only detections
        self.dedup_iou = params.dedup_iou
        self.name = f"hybrid({proposer.name}+{scorer.name})"

    def detect(self, ctx: FrameContext) -> Detections:
        proposals = self.proposer.detect(ctx)
        scale = self.scorer.input_scale_for(ctx.view)
        m_xyxy, m_score, m_class = self.scorer.raw_detections(ctx.image8, self.floor, scale)
        covers = self.coverage(proposals, m_xyxy, m_class)
        evidence = np.where(covers, m_score[:, None], 0.0).max(axis=0, initial=0.0)
        w = self.weight
        mixed = w * proposals.score + (1.0 - w) * evidence
        if self.keep_model_score:
            mixed = np.maximum(mixed, evidence)
        scored = Detections.build(
            proposals.xyxy,
            np.clip(mixed, 0.0, 1.0),
            proposals.class_id,
            proposals.contrast,
        )
        if not self.model_only:
            return scored
        own = self.scorer.detect_from(ctx.image8, m_xyxy, m_score, m_class)
        if len(own):
            uncovered = ~self.coverage(proposals, own.xyxy, own.class_id).any(axis=1)
            own = own[uncovered]
            own = Detections.build(own.xyxy, self.own_factor * own.score, own.class_id, own.contrast)
        return suppress_overlaps(Detections.concatenate([scored, own]), self.dedup_iou)

    def coverage(self, proposals: Detections, xyxy: np.ndarray, class_id: np.ndarray) -> np.ndarray:
        """``(N_model, M_proposals)``: model box ``i`` is evidence for proposal ``j`` (same class, centre in the
        grown proposal, or the proposal's centre in the model box)."""
        if len(proposals) == 0 or len(xyxy) == 0:
            return np.zeros((len(xyxy), len(proposals)), bool)
        p = proposals.xyxy.astype(np.float64)
        size = np.stack([p[:, 2] - p[:, 0], p[:, 3] - p[:, 1]], 1) * self.grow
        grown = p + np.concatenate([-size, size], 1)
        centres = np.stack([(xyxy[:, 0] + xyxy[:, 2]) / 2, (xyxy[:, 1] + xyxy[:, 3]) / 2], 1)
        match = centers_inside(centres, grown) | centers_inside(proposals.centers_px, xyxy).T
        return match & (class_id[:, None] == proposals.class_id[None, :])


def _build_member(params: DetectorParams, key: str) -> Detector:
    from analyzer.detect.registry import DETECTORS  # the registry imports this module lazily

    return DETECTORS.get(params.type, f"{key}.type")(params, key)


def build_fusion(params: FusionParams | dict[str, Any] | None, key: str = "detect") -> FusionDetector:
    """From the parsed ``type = "fusion"`` parameters (or the table, parsed here; keys: :class:`FusionParams`)."""
    p = params if isinstance(params, FusionParams) else FusionParams.from_table(params, key)
    members = [_build_member(m, f"{key}.detectors[{i}]") for i, m in enumerate(p.detectors)]
    return FusionDetector(members, p.iou)


def build_cascade(params: CascadeParams | dict[str, Any] | None, key: str = "detect") -> CascadeDetector:
    """From the parsed ``type = "cascade"`` parameters (or the table, parsed here; keys: :class:`CascadeParams`)."""
    p = params if isinstance(params, CascadeParams) else CascadeParams.from_table(params, key)
    return CascadeDetector(
        _build_member(p.proposer, f"{key}.proposer"),
        _build_member(p.confirmer, f"{key}.confirmer"),
        confirm_iou=p.confirm_iou,
        center_rule=p.center_rule,
        proposer_weight=p.proposer_weight,
        box_from=p.box_from,
        dedup_iou=p.dedup_iou,
    )


def build_hybrid(params: HybridParams | dict[str, Any] | None, key: str = "detect") -> HybridDetector:
    """From the parsed ``type = "hybrid"`` parameters (or the table, parsed here; keys: :class:`HybridParams`)."""
    p = params if isinstance(params, HybridParams) else HybridParams.from_table(params, key)
    return HybridDetector(_build_member(p.proposer, f"{key}.proposer"), _build_member(p.scorer, f"{key}.scorer"), p)

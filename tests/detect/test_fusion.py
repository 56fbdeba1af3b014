"""box_iou, ThermalTrack-style fusion and the proposer/confirmer cascade."""

from __future__ import annotations

import numpy as np
import pytest

from analyzer.detect.base import FrameContext
from analyzer.detect.fusion import CascadeDetector, FusionDetector, box_iou, build_cascade, build_fusion
from analyzer.detect.registry import build_detector
from analyzer.errors import ConfigError
from analyzer.records import Detections

CTX = FrameContext(0, 0, np.zeros((64, 64), np.uint8), np.zeros((64, 64), np.uint8))


class Fixed:
    """A detector returning the same detections every frame, counting its calls."""

    def __init__(self, name: str, xyxy, score, class_id=None, contrast=None) -> None:
        self.name = name
        self.det = Detections.build(xyxy, score, class_id, contrast)
        self.calls = 0

    def detect(self, ctx: FrameContext) -> Detections:
        self.calls += 1
        return self.det


def test_box_iou_values_and_shapes() -> None:
    a = np.array([[0, 0, 10, 10], [0, 0, 0, 0]], np.float32)
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]], np.float32)
    iou = box_iou(a, b)
    assert iou.shape == (2, 3)
    np.testing.assert_allclose(iou[0], [1.0, 50 / 150, 0.0])
    np.testing.assert_allclose(iou[1], 0.0)  # a degenerate box overlaps nothing
    assert box_iou(np.zeros((0, 4)), b).shape == (0, 3)
    assert box_iou(a, np.zeros((0, 4))).shape == (2, 0)


def test_fusion_defers_to_higher_confidence_above_iou() -> None:
    a = Fixed("a", [[0, 0, 10, 10], [30, 30, 40, 40]], [0.9, 0.4], contrast=[20, 30])
    b = Fixed("b", [[0, 0, 10, 11], [35, 30, 45, 40], [50, 50, 60, 60]], [0.6, 0.8, 0.5])
    out = FusionDetector([a, b], iou=0.7).detect(CTX)
    # (0,0,10,10)/(0,0,10,11): IoU 0.91 -> only a's 0.9 stays; (30..40)/(35..45): IoU 0.33 -> both stay.
    assert sorted(out.score.tolist()) == pytest.approx([0.4, 0.5, 0.8, 0.9])
    top = out[out.score == np.float32(0.9)]
    assert top.contrast[0] == 20


def test_fusion_keeps_overlapping_boxes_of_other_classes() -> None:
    a = Fixed("a", [[0, 0, 10, 10]], [0.9], class_id=[0])
    b = Fixed("b", [[0, 0, 10, 10]], [0.6], class_id=[1])
    assert len(FusionDetector([a, b], iou=0.7).detect(CTX)) == 2


def test_fusion_builds_members_from_tables_and_reports_nested_keys() -> None:
    det = build_detector(
        {
            "type": "fusion",
            "iou": 0.5,
            "detectors": [{"type": "hotspot"}, {"type": "hotspot", "threshold": 40}],
        }
    )
    assert isinstance(det, FusionDetector) and det.iou == 0.5 and det.name == "fusion(hotspot+hotspot)"
    assert len(det.detect(CTX)) == 0
    with pytest.raises(ConfigError) as e:
        build_fusion({"detectors": [{"type": "hotspot"}, {"type": "hotspot", "bogus": 1}]}, "detect")
    assert e.value.key == "detect.detectors[1].bogus"
    with pytest.raises(ConfigError, match="detect.detectors"):
        build_fusion({"detectors": [{"type": "hotspot"}]}, "detect")
    with pytest.raises(ConfigError, match=r"detect.detectors\[0\].type"):
        build_fusion({"detectors": [{"type": "yolo"}, {"type": "hotspot"}]}, "detect")


def test_cascade_confirms_by_iou_or_centre_and_mixes_scores() -> None:
    proposer = Fixed(
        "hot", [[10, 10, 14, 18], [40, 40, 44, 48], [0, 50, 4, 58]], [0.8, 0.6, 0.9], contrast=[30, 40, 50]
    )
    confirmer = Fixed("cnn", [[8, 6, 16, 22], [40, 40, 44, 47]], [0.5, 1.0])
    cascade = CascadeDetector(proposer, confirmer, confirm_iou=0.5, proposer_weight=0.25)
    out = cascade.detect(CTX)
    # #0 survives by the centre rule (IoU 0.25), #1 by IoU (0.875), #2 has no partner.
    assert len(out) == 2
    np.testing.assert_allclose(out.score, [0.25 * 0.8 + 0.75 * 0.5, 0.25 * 0.6 + 0.75 * 1.0], rtol=1e-6)
    np.testing.assert_allclose(out.xyxy, proposer.det.xyxy[:2])
    np.testing.assert_allclose(out.contrast, [30, 40])
    no_centre = CascadeDetector(proposer, confirmer, confirm_iou=0.5, center_rule=False, box_from="confirmer")
    out = no_centre.detect(CTX)
    assert len(out) == 1
    np.testing.assert_allclose(out.xyxy, confirmer.det.xyxy[1:2])


def test_cascade_keeps_one_box_where_two_fragments_share_a_partner() -> None:
    proposer = Fixed("hot", [[10, 10, 14, 16], [10, 17, 14, 22]], [0.6, 0.8])  # head and legs of one body
    confirmer = Fixed("cnn", [[9, 9, 15, 23]], [0.9])
    out = CascadeDetector(proposer, confirmer, box_from="confirmer").detect(CTX)
    assert len(out) == 1 and out.score[0] == pytest.approx(0.5 * 0.8 + 0.5 * 0.9)
    assert len(CascadeDetector(proposer, confirmer, box_from="proposer").detect(CTX)) == 2


def test_cascade_runs_confirmer_only_on_frames_with_proposals() -> None:
    confirmer = Fixed("cnn", [[0, 0, 10, 10]], [0.9])
    cascade = CascadeDetector(Fixed("hot", np.zeros((0, 4)), []), confirmer)
    assert len(cascade.detect(CTX)) == 0 and confirmer.calls == 0
    cascade = CascadeDetector(Fixed("hot", [[0, 0, 10, 10]], [0.5]), confirmer)
    assert len(cascade.detect(CTX)) == 1 and confirmer.calls == 1


def test_cascade_builder_and_errors() -> None:
    det = build_cascade(
        {"proposer": {"type": "hotspot"}, "confirmer": {"type": "hog"}, "confirm_iou": 0.2}, "detect"
    )
    assert isinstance(det, CascadeDetector) and det.name == "cascade(hotspot>hog)"
    with pytest.raises(ConfigError, match="detect.confirmer"):
        build_cascade({"proposer": {"type": "hotspot"}}, "detect")
    with pytest.raises(ConfigError, match="detect.box_from"):
        build_cascade(
            {"proposer": {"type": "hotspot"}, "confirmer": {"type": "hog"}, "box_from": "both"}, "detect"
        )
    with pytest.raises(ConfigError, match="detect.proposer.k_sigma"):
        build_cascade(
            {"proposer": {"type": "hotspot", "k_sigma": -1}, "confirmer": {"type": "hog"}}, "detect"
        )


class FixedModel(Fixed):
    """A scorer: fixed raw model boxes; its own detections are those >= its threshold (no NMS needed here)."""

    def __init__(self, xyxy, score, class_id=None, threshold: float = 0.3) -> None:
        super().__init__("cnn", xyxy, score, class_id)
        self.threshold = threshold
        self.floors: list[float] = []

    def input_scale_for(self, view):
        return 1.0

    def raw_detections(self, image8, threshold, scale=1.0):
        self.floors.append(threshold)
        assert scale == 1.0
        keep = self.det.score >= threshold
        return self.det.xyxy[keep], self.det.score[keep], self.det.class_id[keep]

    def detect_from(self, image8, xyxy, score, class_id):
        keep = score >= self.threshold
        return Detections.build(xyxy[keep], score[keep], class_id[keep])


def hybrid(proposer, scorer, **table):
    from analyzer.detect._params import HybridParams
    from analyzer.detect.fusion import HybridDetector

    params = HybridParams.from_table({"proposer": {"type": "hotspot"}, "scorer": {"type": "onnx"}, **table}, "detect")
    return HybridDetector(proposer, scorer, params)


def test_hybrid_keeps_every_proposal_and_scores_it_with_the_models_evidence() -> None:
    proposals = Fixed("hot", [[10, 10, 20, 20], [40, 40, 46, 46], [0, 50, 6, 56]], [0.4, 0.6, 0.5])
    # A body box around the first proposal (0.8); a weak box whose centre lies just outside the second one but
    # inside it grown by half its size (0.1); a car box over the third (other class: no evidence); a faint box
    # below the floor.
    model = FixedModel(
        [[8, 6, 22, 24], [45, 45, 51, 51], [0, 48, 8, 58], [30, 0, 34, 4]], [0.8, 0.1, 0.9, 0.01], [0, 0, 1, 0]
    )
    det = hybrid(proposals, model, proposer_weight=0.5, model_only=False).detect(CTX)
    assert model.floors == [0.02]
    np.testing.assert_allclose(det.xyxy, proposals.det.xyxy)  # every proposal, its own box
    np.testing.assert_allclose(det.score, [0.5 * 0.4 + 0.5 * 0.8, 0.5 * 0.6 + 0.5 * 0.1, 0.5 * 0.5], rtol=1e-6)


def test_hybrid_adds_the_models_uncovered_detections_with_proposal_zero() -> None:
    proposals = Fixed("hot", [[10, 10, 20, 20]], [0.4])
    model = FixedModel([[8, 6, 22, 24], [40, 40, 52, 60], [0, 40, 10, 50]], [0.8, 0.7, 0.2])
    det = hybrid(proposals, model, proposer_weight=0.25).detect(CTX)
    # the covered body box is folded into the proposal; the uncovered one is kept at (1 - w) x 0.7; the weak
    # one is under the model's own threshold
    assert len(det) == 2
    np.testing.assert_allclose(sorted(det.score), sorted([0.25 * 0.4 + 0.75 * 0.8, 0.75 * 0.7]), rtol=1e-6)
    np.testing.assert_allclose(det.xyxy[np.argmax(det.xyxy[:, 0])], [40, 40, 52, 60])
    empty = hybrid(Fixed("hot", np.zeros((0, 4)), []), model, proposer_weight=0.25).detect(CTX)
    assert len(empty) == 2  # no proposals: the model's own detections still count


def test_hybrid_max_rule_never_scores_a_place_below_the_models_own_evidence() -> None:
    proposals = Fixed("hot", [[10, 10, 20, 20], [40, 40, 46, 46], [0, 50, 6, 56]], [0.4, 0.9, 0.5])
    # the first proposal inside a confident body (0.8 > its mix), the second a strong hot spot on weak evidence
    # (its mix is above the evidence), the third seen by nothing; an uncovered body elsewhere
    model = FixedModel([[8, 6, 22, 24], [41, 41, 45, 45], [100, 100, 112, 124]], [0.8, 0.1, 0.7])
    det = hybrid(proposals, model, proposer_weight=0.3, score_rule="max").detect(CTX)
    order = np.argsort(det.xyxy[:, 0] * 1000 + det.xyxy[:, 1])
    np.testing.assert_allclose(
        det.score[order], [0.3 * 0.5, 0.8, 0.3 * 0.9 + 0.7 * 0.1, 0.7], rtol=1e-6
    )  # x order: third, first, second proposal, then the model's own body at its own score
    with pytest.raises(ConfigError, match="detect.score_rule"):
        hybrid(proposals, model, score_rule="sum")


def test_hybrid_builder_and_errors() -> None:
    with pytest.raises(ConfigError, match="detect.scorer.type"):
        build_detector({"type": "hybrid", "proposer": {"type": "hotspot"}, "scorer": {"type": "hog"}})
    with pytest.raises(ConfigError, match="detect.scorer"):
        build_detector({"type": "hybrid", "proposer": {"type": "hotspot"}})
    with pytest.raises(ConfigError, match="detect.evidence_floor"):
        build_detector(
            {"type": "hybrid", "proposer": {"type": "hotspot"}, "evidence_floor": 0.5,
             "scorer": {"type": "onnx", "score_threshold": 0.3}}
        )
    det = build_detector({"type": "hybrid", "proposer": {"type": "hotspot"}, "scorer": {"type": "onnx"}})
    assert det.name == "hybrid(hotspot+onnx:sar-centernet.onnx)"
    image = np.full((128, 160), 60, np.uint8)
    image[60:72, 80:86] = 200  # a warm blob: a proposal whatever the model makes of it
    out = det.detect(FrameContext(0, 0, image, image))
    assert len(out) >= 1 and ((out.xyxy[:, 0] <= 80) & (out.xyxy[:, 2] >= 86)).any()

"""The ``[track]`` table of a pipeline: every key, its default, its validation."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

from analyzer.errors import ConfigError
from analyzer.track.cmc import CMC_NAMES, CmcOptions
from analyzer.track.kalman import KalmanNoise

ALGORITHMS = ("sort", "bytetrack")
ASSOCIATIONS = ("iou", "ground")
GROUND_ANCHORS = ("center", "bottom")
OUTPUT_BOXES = ("kalman", "detection", "blend")
MAX_IOU_BUFFER = 2.0
MAX_CONFIRM_WINDOW = 64  # hits are kept as a 64-bit mask per track
CHI2_4DOF_99 = 13.2767  # 99 % quantile of chi-square with 4 degrees of freedom (BoostTrack's DUO limit)


@dataclass(frozen=True)
class TrackerConfig:
    """Validated tracker parameters (see :func:`analyzer.track.build_tracker`).

    ``algorithm``: ``"sort"`` (one association of the detections with ``score >= min_score``) or
    ``"bytetrack"`` (detections ``>= high_score`` first, then the weaker ones ``>= min_score`` to the
    still unmatched tracks that were matched in the previous frame, gated by ``low_iou_threshold``; only
    detections ``>= new_track_score`` start tracks). ``boost_dlo``/``boost_duo``: BoostTrack's confidence
    boosting (:mod:`analyzer.track.boost`). A tracker that uses weak detections (ByteTrack, boosting) is fed the
    detector's output down to ``detection_floor`` while the run still reports the detector's own
    ``score_threshold`` (:mod:`analyzer.track.feed`). ``output_box``: the box reported for a matched track: the
    Kalman estimate, the detection, or ``"blend"`` = prediction + ``blend_weight`` * (detection - prediction),
    the detector-tracker compensation filter.
    """

    algorithm: str = "sort"
    cmc: str = "pose-homography"
    association: str = "iou"
    iou_threshold: float = 0.2  # least IoU of a match (ByteTrack's first-stage match_thresh 0.8 on 1 - IoU)
    # boxes grown by this share of their size on each side before IoU (C-BIoU, Yang et al. 2023): small
    # thermal blobs whose predicted position is off by CMC/pose noise of a few pixels still overlap
    iou_buffer: float = 0.3
    max_distance_m: float = 2.0  # largest ground distance of a match (association = "ground")
    ground_anchor: str = "center"  # box point on the ground: "center" (nadir views) or "bottom" (oblique)
    min_hits: int = 3
    confirm_window: int = 5
    max_coast_s: float = 1.5
    delete_outside_image: bool = True  # a coasting track whose centre left the image is deleted
    min_score: float = 0.3
    high_score: float = 0.5  # bytetrack: first-stage detections (ByteTrack's track_thresh)
    new_track_score: float = 0.6  # bytetrack: least score that starts a track (ByteTrack: track_thresh + 0.1)
    low_iou_threshold: float = 0.5  # bytetrack: second-stage gate (ByteTrack's 0.5 on 1 - IoU)
    # bytetrack / boosting: least detector score the tracker is fed (ByteTrack's low threshold 0.1); detections
    # below the detector's own score_threshold reach the tracker only, never detections.parquet
    detection_floor: float = 0.1
    boost_dlo: bool = False
    dlo_coef: float = 0.65
    boost_duo: bool = False
    duo_mahalanobis_limit: float = CHI2_4DOF_99
    duo_iou_limit: float = 0.3
    output_box: str = "kalman"
    blend_weight: float = 0.5
    kalman: dict[str, Any] = field(default_factory=dict)  # [track.kalman]: KalmanNoise fields
    cmc_options: dict[str, Any] = field(default_factory=dict)  # [track.cmc_options]: CmcOptions fields

    @classmethod
    def from_params(cls, params: dict[str, Any], key: str = "track") -> TrackerConfig:
        known = {f.name for f in fields(cls)}
        for name in params:
            if name not in known:
                raise ConfigError(f"{key}.{name}", f"unknown key (known: {', '.join(sorted(known))})")
        cfg = cls(**params)
        cfg._validate(key)
        return cfg

    def resolved(self, key: str = "track") -> dict[str, Any]:
        """Every parameter with its value, defaults filled in (nested tables too), to echo into outputs."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["kalman"] = asdict(self.kalman_noise(key))
        out["cmc_options"] = asdict(CmcOptions.from_params(self.cmc_options, f"{key}.cmc_options"))
        return out

    @property
    def uses_weak_detections(self) -> bool:
        """True when detections weaker than the detector's reporting threshold can change the tracks:
        ByteTrack's second stage, BoostTrack's DLO (raises them) or DUO (lifts them to start tracks)."""
        return self.algorithm == "bytetrack" or self.boost_dlo or self.boost_duo

    @property
    def start_score(self) -> float:
        """The least (possibly boosted) score of a detection that starts a track."""
        return self.new_track_score if self.algorithm == "bytetrack" else self.min_score

    def _validate(self, key: str) -> None:
        choices = {
            "algorithm": ALGORITHMS,
            "cmc": CMC_NAMES,
            "association": ASSOCIATIONS,
            "ground_anchor": GROUND_ANCHORS,
            "output_box": OUTPUT_BOXES,
        }
        for name, allowed in choices.items():
            value = getattr(self, name)
            if value not in allowed:
                raise ConfigError(f"{key}.{name}", f"must be one of {', '.join(allowed)}, got {value!r}")
        unit = ("iou_threshold", "min_score", "high_score", "new_track_score", "low_iou_threshold",
                "detection_floor", "dlo_coef", "duo_iou_limit", "blend_weight")  # fmt: skip
        for name in unit:
            value = getattr(self, name)
            if not _is_number(value) or not 0.0 <= value <= 1.0:
                raise ConfigError(f"{key}.{name}", f"must be a number in 0..1, got {value!r}")
        positive = ("max_distance_m", "max_coast_s", "duo_mahalanobis_limit")
        if not _is_number(self.iou_buffer) or not 0.0 <= self.iou_buffer <= MAX_IOU_BUFFER:
            raise ConfigError(f"{key}.iou_buffer", f"must be a number in 0..{MAX_IOU_BUFFER}")
        for name in positive:
            value = getattr(self, name)
            if not _is_number(value) or not value > 0.0:
                raise ConfigError(f"{key}.{name}", f"must be a positive number, got {value!r}")
        for name in ("boost_dlo", "boost_duo", "delete_outside_image"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{key}.{name}", "must be true or false")
        if not _is_int(self.confirm_window) or not 1 <= self.confirm_window <= MAX_CONFIRM_WINDOW:
            raise ConfigError(f"{key}.confirm_window", f"must be an integer in 1..{MAX_CONFIRM_WINDOW}")
        if not _is_int(self.min_hits) or not 1 <= self.min_hits <= self.confirm_window:
            raise ConfigError(f"{key}.min_hits", "must be an integer in 1..confirm_window")
        if self.algorithm == "bytetrack" and not self.min_score <= self.high_score <= self.new_track_score:
            raise ConfigError(
                f"{key}.high_score", "bytetrack needs min_score <= high_score <= new_track_score"
            )
        if not isinstance(self.cmc_options, dict):
            raise ConfigError(f"{key}.cmc_options", "must be a table")
        self.kalman_noise(key)

    def kalman_noise(self, key: str = "track") -> KalmanNoise:
        """The ``[<key>.kalman]`` table as :class:`KalmanNoise` (all values positive numbers)."""
        if not isinstance(self.kalman, dict):
            raise ConfigError(f"{key}.kalman", "must be a table")
        known = {f.name for f in fields(KalmanNoise)}
        for name, value in self.kalman.items():
            if name not in known:
                raise ConfigError(f"{key}.kalman.{name}", f"unknown key (known: {', '.join(sorted(known))})")
            if not _is_number(value) or not value > 0.0:
                raise ConfigError(f"{key}.kalman.{name}", f"must be a positive number, got {value!r}")
        return KalmanNoise(**self.kalman)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)

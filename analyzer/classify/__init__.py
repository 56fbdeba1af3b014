"""Track-level object classifier: confirmed tracks that look like an animal, not a person, are demoted.

A hot-spot (or any thermal) detector cannot tell a deer from a person in one frame: both are warm and about a
metre across. Over a track the difference shows: a deer is longer (1.0-1.8 m body and head) than a standing or
sitting person, and it grazes — slow, turning, stopping — where a person stands still, or walks fast and straight.
This stage runs after tracking, geolocation and re-identification, on each ever-confirmed track's matched frames
(``analyzer.classify.features``): physical size and elongation at the frame's slant sample distance, box-shape
change, and motion on the ground in metres and seconds. A logistic model per non-person label
(``analyzer.classify.model``, fitted by ``tools/fit_object_classifier.py`` on simulated sorties disjoint from the
demo and the tests; the shipped file has one label, "animal") gives P(label). Thermal contrast and view angle are
measured but not used by the shipped model: both depend on the scene and camera more than on the object, and with
them a lying person of moderate contrast in an independently rendered sortie looked like a deer.

Demote, never delete: a track with P(label) >= threshold gets ``class_id`` (10 by default) in tracks.parquet
and on its detections in detections.parquet, so it is not a person candidate and not a person in the metrics; it
is written to ``others.geojson`` / ``others.csv`` (what it is, probability, time span, position) for the
coordinator to check. The threshold the model ships with is the most conservative one: on held-out seeds no
person reached it. Tracks seen for less than ``min_duration_s`` are not classified on their own evidence (too
little motion to measure); re-identification pools a person's (or an animal's) tracks, so the decision is taken
once per individual on all of its tracks, and a short fragment follows its individual.

The builtin model was fitted on tracks of the hot-spot detector (its box sizes) at 30 frames/s. With another
detector the stage classifies nothing and says so in run.json's warnings. The ``hybrid`` detector counts as its
proposer (hot spots): its boxes are the proposals', and the model's own boxes only where no proposal is. Views
outside the fitted slant ranges and depressions (the model's ``domain``) are not classified either.

Class ids: 0 person, 1 car, 2 bicycle, 3 other vehicle (the learned detector's classes), 10 warm non-person
(``[classify] class_id``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analyzer.classify.features import FEATURES, KEY_COLUMNS, track_features
from analyzer.classify.model import MODEL_PATH, LogisticModel, load_models
from analyzer.errors import ConfigError
from analyzer.params import Params, param

log = logging.getLogger(__name__)

DEFAULT_CLASS_ID = 10
MODEL_DETECTOR = "hotspot"  # the detector whose tracks the builtin model was fitted on


@dataclass(frozen=True)
class ClassifyParams(Params):
    """``[classify]`` table."""

    enabled: bool = param(False)
    model: str = param(
        "builtin", min_length=1, doc='"builtin" (analyzer/data/classify/object-classifier.json) or a model file'
    )
    threshold_offset: float = param(0.0, doc="log-odds added to every model's threshold (> 0 demotes less)")
    class_id: int = param(DEFAULT_CLASS_ID, lo=1, doc="class id of demoted tracks (not 0, the person class)")
    min_duration_s: float = param(2.0, lo=0.0)

    @classmethod
    def from_table(cls, table: Any, key: str = "classify") -> ClassifyParams:
        return super().from_table(table, key)

    def load(self, base_dir: Path | None = None, key: str = "classify") -> tuple[LogisticModel, ...]:
        if self.model == "builtin":
            return load_models(MODEL_PATH, f"{key}.model")
        path = Path(self.model)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        return load_models(path, f"{key}.model")


@dataclass(frozen=True)
class Classification:
    """The stage's result. ``tracks``: one row per ever-confirmed track — ``KEY_COLUMNS``, ``n_frames``,
    ``FEATURES`` (NaN when it has too few frames), ``group`` (see :func:`track_table`), ``label`` (the non-person
    label its group came closest to), ``probability`` (the track's own P of that label, NaN when not classified),
    ``group_probability`` (its group's, pooled; NaN when no track of the group was classified) and ``demoted``;
    and the class id demoted tracks get."""

    tracks: pd.DataFrame
    class_id: int

    @property
    def demoted(self) -> pd.DataFrame:
        return self.tracks[self.tracks["demoted"]].reset_index(drop=True)

    def summary(self) -> dict[str, Any]:
        """For run.json."""
        demoted = self.demoted
        return {
            "class_id": self.class_id,
            "tracks_classified": int(self.tracks["probability"].notna().sum()),
            "tracks_demoted": len(demoted),
            "demoted_by_label": {str(k): int(v) for k, v in demoted["label"].value_counts().sort_index().items()},
            "demoted": [
                {
                    "video": str(r.video),
                    "track_id": int(r.track_id),
                    "label": str(r.label),
                    "probability": round(float(r.group_probability), 4),
                }
                for r in demoted.itertuples()
            ],
        }


def pooled_logit(logit: np.ndarray, n_frames: np.ndarray, group: np.ndarray) -> np.ndarray:
    """Per row, the frame-weighted mean of the finite ``logit`` values of its ``group`` (NaN if it has none)."""
    ok = np.isfinite(logit)
    _, inverse = np.unique(group, return_inverse=True)
    w = np.where(ok, n_frames, 0.0).astype(np.float64)
    num = np.bincount(inverse, weights=np.where(ok, logit, 0.0) * w)
    den = np.bincount(inverse, weights=w)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den[inverse] > 0, num[inverse] / den[inverse], np.nan)


def track_table(
    observations: pd.DataFrame,
    camera_enu: dict[str, pd.DataFrame],
    focal_px: dict[str, tuple[float, float]],
    plane_up_m: float,
    pad_px: float = 0.0,
    person_ids: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """One row per ever-confirmed track: ``KEY_COLUMNS``, ``n_frames`` (matched, located), ``FEATURES`` (NaN when
    it has too few frames) and ``group``: ``p<person_id>`` for a re-identified person, else ``t<video>#<id>``."""
    keys = list(KEY_COLUMNS)
    ever = observations.groupby(keys)["confirmed"].transform("any")
    located = observations["matched"] & np.isfinite(observations["east_m"].to_numpy(np.float64))
    tracks = observations.loc[ever, keys].drop_duplicates().reset_index(drop=True)
    counts = observations[ever & located].groupby(keys).size().rename("n_frames").reset_index()
    tracks = tracks.merge(counts, on=keys, how="left").fillna({"n_frames": 0})
    tracks = tracks.merge(track_features(observations, camera_enu, focal_px, plane_up_m, pad_px), on=keys, how="left")
    own = [f"t{v}#{t}" for v, t in zip(tracks["video"], tracks["track_id"], strict=True)]
    if person_ids is not None and not person_ids.empty:
        pid = tracks[keys].merge(person_ids[[*keys, "person_id"]], on=keys, how="left")["person_id"]
        own = [f"p{int(p)}" if pd.notna(p) else o for p, o in zip(pid, own, strict=True)]
    tracks["group"] = own
    return tracks


def _logit_of(p: float) -> float:
    return float(np.log(p / (1.0 - p)))


def decide(
    tracks: pd.DataFrame, models: tuple[LogisticModel, ...], min_duration_s: float, threshold_offset: float = 0.0
) -> pd.DataFrame:
    """``tracks`` (:func:`track_table`) with ``label``, ``probability``, ``group_probability`` and ``demoted``.

    Per model, each classified track's log-odds are pooled over its group; the group's label is the model whose
    pooled log-odds exceed its threshold (plus ``threshold_offset``) by the most, and the group is demoted when
    that margin is >= 0. Tracks shorter than ``min_duration_s``, or seen from outside a model's domain (range,
    depression), get no log-odds of their own from it (their group's decide; a group with none stays person)."""
    out = tracks.copy()
    complete = out[list(FEATURES)].notna().all(axis=1).to_numpy()
    long_enough = out["duration_s"].fillna(0.0).to_numpy() >= min_duration_s
    n_frames = out["n_frames"].to_numpy(np.float64)
    own = np.full((len(models), len(out)), np.nan)
    margin = np.full((len(models), len(out)), -np.inf)
    for k, model in enumerate(models):
        classified = complete & long_enough & model.in_domain(out)
        if classified.any():
            own[k, classified] = model.logit(out.loc[classified, list(model.features)].to_numpy(np.float64))
        pooled = pooled_logit(own[k], n_frames, out["group"].to_numpy())
        margin[k] = np.where(np.isfinite(pooled), pooled - _logit_of(model.threshold) - threshold_offset, -np.inf)
    best = np.argmax(margin, axis=0) if len(models) else np.zeros(len(out), np.int64)
    rows = np.arange(len(out))
    best_margin = margin[best, rows]
    pooled_best = np.array([_logit_of(models[b].threshold) for b in best]) + threshold_offset + best_margin
    out["label"] = [models[b].label for b in best]
    out["probability"] = 1.0 / (1.0 + np.exp(-own[best, rows]))
    with np.errstate(over="ignore"):
        out["group_probability"] = np.where(np.isfinite(best_margin), 1.0 / (1.0 + np.exp(-pooled_best)), np.nan)
    out["demoted"] = best_margin >= 0.0
    return out


def classify_tracks(
    observations: pd.DataFrame,
    camera_enu: dict[str, pd.DataFrame],
    focal_px: dict[str, tuple[float, float]],
    plane_up_m: float,
    params: ClassifyParams,
    models: tuple[LogisticModel, ...],
    pad_px: float = 0.0,
    person_ids: pd.DataFrame | None = None,
) -> Classification:
    """Every ever-confirmed track decided (:func:`decide`), pooled over the tracks re-identification made one
    individual (``person_ids``: video, track_id, person_id), so a person or an animal is decided once on all of
    its evidence and a group is demoted whole. ``pad_px``: the detector's box margin
    (:func:`analyzer.classify.features.per_frame_extent`)."""
    for model in models:
        missing = [f for f in model.features if f not in FEATURES]
        if missing:
            raise ConfigError("classify.model", f"unknown features {missing} (known: {', '.join(FEATURES)})")
    tracks = track_table(observations, camera_enu, focal_px, plane_up_m, pad_px, person_ids)
    decided = decide(tracks, models, params.min_duration_s, params.threshold_offset)
    return Classification(decided, params.class_id)


def demote(observations: pd.DataFrame, result: Classification) -> pd.DataFrame:
    """The tracks table with the demoted tracks' ``class_id`` replaced (a copy)."""
    out = observations.copy()
    keys = pd.MultiIndex.from_frame(result.demoted[list(KEY_COLUMNS)])
    hit = pd.MultiIndex.from_frame(out[list(KEY_COLUMNS)]).isin(keys)
    out.loc[hit, "class_id"] = np.int16(result.class_id)
    return out


def box_detector(detect: Any) -> Any:
    """The parsed params of the detector whose boxes the tracks carry: ``detect`` itself, or a hybrid's proposer
    (its boxes are the hot-spot proposals', the model's own only where none is). ``detect``: params or table."""
    from analyzer.detect._params import parse_detector

    params = parse_detector(detect) if isinstance(detect, dict) else detect
    return params.proposer if params.type == "hybrid" else params


def detector_pad_px(detect: Any) -> float:
    """The margin (px) the pipeline's hot-spot detector adds around each blob; 0 for other detectors.
    ``detect``: the parsed ``[detect]`` params or the raw table."""
    from analyzer.detect._params import HotspotParams

    params = box_detector(detect)
    return float(params.box_pad_px) if isinstance(params, HotspotParams) else 0.0


def run_stage(
    table: ClassifyParams | dict[str, Any],
    detect: Any,
    observations: pd.DataFrame,
    camera_enu: dict[str, pd.DataFrame],
    focal_px: dict[str, tuple[float, float]],
    plane_up_m: float,
    base_dir: Path | None = None,
    person_ids: pd.DataFrame | None = None,
) -> Classification | None:
    """The ``[classify]`` stage of a run: None when it is off, or when the detector is not the model's.
    ``table``/``detect``: the parsed ``[classify]`` and ``[detect]`` params (or their raw tables)."""
    params = table if isinstance(table, ClassifyParams) else ClassifyParams.from_table(table)
    if not params.enabled:
        return None
    models = params.load(base_dir)
    detect = box_detector(detect)
    detector = detect.type
    if detector != MODEL_DETECTOR:
        log.warning(
            "classify: the object classifier was fitted on %s tracks; not applied to %s tracks",
            MODEL_DETECTOR,
            detector,
        )
        return None
    pad = detector_pad_px(detect)
    return classify_tracks(observations, camera_enu, focal_px, plane_up_m, params, models, pad, person_ids)

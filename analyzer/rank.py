"""Ranking: persistent, geolocated tracks -> candidate subsequences, scored and ranked best first.

A track takes part when it was confirmed by the tracker, lasted ``min_track_s`` and was located in at least
``min_located_frames`` frames. Tracks of the ``classes`` ranked (persons by default) whose fused positions lie
within ``merge_distance_m`` of each other are one place on the ground — one candidate — whether they overlap in time
(fragments of one sighting, a group) or not (the same place seen on another pass or in another video); tracks seen at
the same time in one video for over a second are two things, one place only within ``concurrent_merge_distance_m``
(by default the same distance). A candidate's
subsequence (its clip) is the longest union of its tracks' padded, overlapping time spans in one video.

Score, in 0..1 before rule factors (each term saturates, weights from the config):

    persistence = 1 - exp(-seen_s / persistence_scale_s)         seconds with a matched detection
    viewpoints  = 1 - exp(-(n_viewpoints - 1) / viewpoint_scale)  distinct azimuth sectors it was seen from
    confidence  = mean detection score over matched frames
    contrast    = 1 - exp(-mean_contrast / contrast_scale)        8-bit levels over the local background
    score = (sum of weight * term) / (sum of weights) * product of rule rank factors
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from analyzer.geo.geolocate import R95_PER_SIGMA, GeolocationParams, count_viewpoints, fuse_positions
from analyzer.geo.local import LocalFrame
from analyzer.geo.uncertainty import (
    ELLIPSE_COLUMNS,
    SHARED_COLUMNS,
    SHARED_GROUPS,
    Ellipse95,
    covariance_matrices,
    pair_correlation,
    place_covariance,
    track_ellipse,
)
from analyzer.params import Params, param
from analyzer.records import Candidate

NS = 1_000_000_000
FAINT_CLASS_ID = 11  # tracks the scene-relative evidence gate keeps out of the candidates (run.json "faint")
CONCURRENT_MIN_OVERLAP_S = 1.0  # tracks of one video seen together longer than this are two objects


@dataclass(frozen=True)
class RankParams(Params):
    """``[rank]`` table."""

    classes: tuple[int, ...] = param((0,), lo=0, doc="class ids that become candidates")
    min_track_s: float = param(1.0, lo=0.0)
    min_located_frames: int = param(5, lo=0)
    merge_distance_m: float = param(6.0, lo=0.0)
    concurrent_merge_distance_m: float | None = param(
        None, lo=0.0, doc="tracks seen together (> 1 s, one video) are one place only this close; none: merge_distance_m"
    )
    pad_s: float = param(2.0, lo=0.0)
    persistence_scale_s: float = param(3.0, lo=0.0, lo_open=True)
    viewpoint_scale: float = param(2.0, lo=0.0, lo_open=True)
    contrast_scale: float = param(25.0, lo=0.0, lo_open=True)
    weight_persistence: float = param(0.35, lo=0.0)
    weight_viewpoints: float = param(0.15, lo=0.0)
    weight_confidence: float = param(0.30, lo=0.0)
    weight_contrast: float = param(0.20, lo=0.0)
    min_score: float = param(0.0, lo=0.0)
    max_candidates: int = param(200, lo=1)
    # Scene-relative evidence (0: off): a persistent track whose mean detection score is below this fraction of
    # the sortie's strong evidence (the reference_quantile of all persistent tracks' mean scores) is not a
    # candidate. A sortie whose persons are all faint keeps them; in a sortie with clear persons, much fainter
    # warm clutter (sun-warmed rocks) does not crowd the list.
    min_relative_evidence: float = param(0.0, lo=0.0, hi=1.0)
    reference_quantile: float = param(0.9, lo=0.0, hi=1.0)

    @classmethod
    def from_table(cls, table: Any, key: str = "rank") -> RankParams:
        return super().from_table(table, key)


TRACK_SUMMARY_COLUMNS = (
    "video",
    "track_id",
    "class_id",
    "t_start_ns",
    "t_end_ns",
    "frame_start",
    "frame_end",
    "n_matched",
    "seen_s",
    "east_m",
    "north_m",
    "uncertainty_95_m",
    *ELLIPSE_COLUMNS,
    "isotropic_95_m",
    "n_located",
    "mean_score",
    "mean_contrast",
)


def summarize_tracks(
    observations: pd.DataFrame, camera_enu: dict[str, pd.DataFrame], geo: GeolocationParams
) -> pd.DataFrame:
    """One row per ever-confirmed track: span, fused position and evidence.

    ``observations``: the tracks table (columns of tracks.parquet); ``camera_enu``: per video, a frame-indexed
    DataFrame with columns east_m, north_m, up_m of the camera.
    """
    rows: list[dict[str, Any]] = []
    if observations.empty:
        return pd.DataFrame(columns=TRACK_SUMMARY_COLUMNS)
    ever_confirmed = observations.groupby(["video", "track_id"])["confirmed"].transform("any")
    obs = observations[ever_confirmed & observations["matched"]]
    for (video, track_id), g in obs.groupby(["video", "track_id"], sort=True):
        cams = camera_enu[video].reindex(g["frame"].to_numpy())[["east_m", "north_m", "up_m"]].to_numpy()
        ground = g[["east_m", "north_m"]].to_numpy(np.float64)
        t = g["t_ns"].to_numpy(np.int64)
        fused = fuse_positions(ground, cams, t, geo)
        ellipse = track_ellipse(g, camera_enu[video], ground, t, geo, fused.uncertainty_95_m)
        dt = np.diff(t)
        frame_s = float(np.median(dt)) / NS if len(dt) else 0.0
        rows.append(
            {
                "video": video,
                "track_id": int(track_id),
                "class_id": int(g["class_id"].mode().iloc[0]),
                "t_start_ns": int(t.min()),
                "t_end_ns": int(t.max()),
                "frame_start": int(g["frame"].min()),
                "frame_end": int(g["frame"].max()),
                "n_matched": len(g),
                "seen_s": len(g) * frame_s,
                "east_m": fused.east_m,
                "north_m": fused.north_m,
                **ellipse,
                "isotropic_95_m": fused.uncertainty_95_m,  # the circle of fuse_positions: the merge's weights
                "n_located": fused.n_located,
                "mean_score": float(g["score"].mean()),
                "mean_contrast": float(g["contrast"].mean()) if g["contrast"].notna().any() else float("nan"),
            }
        )
    return pd.DataFrame(rows, columns=TRACK_SUMMARY_COLUMNS)


def _persistent(summaries: pd.DataFrame, params: RankParams) -> pd.Series:
    return (
        summaries["class_id"].isin(params.classes)
        & ((summaries["t_end_ns"] - summaries["t_start_ns"]) / NS >= params.min_track_s)
        & (summaries["n_located"] >= params.min_located_frames)
        & np.isfinite(summaries["east_m"].astype(float))
    )


def relative_evidence(summaries: pd.DataFrame, params: RankParams) -> np.ndarray:
    """Each track's mean detection score over the mission's strong evidence: the ``reference_quantile`` of the
    persistent tracks' mean scores (all ones when there is no such track)."""
    scores = summaries.loc[_persistent(summaries, params), "mean_score"].to_numpy(np.float64)
    reference = float(np.quantile(scores, params.reference_quantile)) if len(scores) else float("nan")
    if not np.isfinite(reference) or reference <= 0:
        return np.ones(len(summaries))
    return summaries["mean_score"].to_numpy(np.float64) / reference


def faint_tracks(summaries: pd.DataFrame, params: RankParams) -> pd.DataFrame:
    """Persistent tracks that ``min_relative_evidence`` keeps out of the candidates, with their
    ``relative_evidence``: warm objects much fainter than the strong evidence of the same sortie."""
    if params.min_relative_evidence <= 0:
        return summaries.iloc[:0].assign(relative_evidence=np.zeros(0))
    out = summaries.assign(relative_evidence=relative_evidence(summaries, params))
    keep = _persistent(summaries, params) & (out["relative_evidence"] < params.min_relative_evidence)
    return out[keep].reset_index(drop=True)


def eligible(summaries: pd.DataFrame, params: RankParams) -> pd.DataFrame:
    """Tracks that become candidates: persistent, located, of a ranked class and, with ``min_relative_evidence``
    > 0, not much fainter than the sortie's strong evidence (:func:`faint_tracks`)."""
    keep = _persistent(summaries, params)
    if params.min_relative_evidence > 0:
        keep &= relative_evidence(summaries, params) >= params.min_relative_evidence
    return summaries[keep].reset_index(drop=True)


def concurrent_pairs(summaries: pd.DataFrame, min_overlap_s: float = CONCURRENT_MIN_OVERLAP_S) -> np.ndarray:
    """``(N, N)`` bool: tracks of one video whose time spans overlap by more than ``min_overlap_s`` (seen together:
    two objects, not fragments of one; a hand-over between fragments overlaps by a few frames at most)."""
    video = summaries["video"].to_numpy()
    t0 = summaries["t_start_ns"].to_numpy(np.int64)
    t1 = summaries["t_end_ns"].to_numpy(np.int64)
    overlap = np.minimum(t1[:, None], t1[None, :]) - np.maximum(t0[:, None], t0[None, :])
    return (video[:, None] == video[None, :]) & (overlap > min_overlap_s * NS)


def group_by_place(
    summaries: pd.DataFrame,
    merge_distance_m: float,
    person_ids: pd.DataFrame | None = None,
    concurrent_merge_distance_m: float | None = None,
) -> np.ndarray:
    """Single-linkage groups of tracks whose positions lie within ``merge_distance_m`` (tracks seen together:
    within ``concurrent_merge_distance_m`` when given), and of tracks that re-identification gave one person id:
    ``(N,)`` group labels."""
    n = len(summaries)
    parent = np.arange(n)

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    xy = summaries[["east_m", "north_m"]].to_numpy(np.float64)
    if n:
        d = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2)
        same = d <= merge_distance_m
        if concurrent_merge_distance_m is not None and concurrent_merge_distance_m < merge_distance_m:
            same &= ~concurrent_pairs(summaries) | (d <= concurrent_merge_distance_m)
        if person_ids is not None and not person_ids.empty:
            pid = summaries[["video", "track_id"]].merge(person_ids, on=["video", "track_id"], how="left")[
                "person_id"
            ]
            p = pid.to_numpy(np.float64)
            same |= (p[:, None] == p[None, :]) & np.isfinite(p)[:, None]
        for i, j in zip(*np.nonzero(np.triu(same, k=1)), strict=True):
            parent[find(int(i))] = find(int(j))
    roots = np.array([find(i) for i in range(n)], dtype=np.int64)
    _, labels = np.unique(roots, return_inverse=True)
    return labels


def _merged_spans(starts: np.ndarray, ends: np.ndarray) -> list[tuple[int, int]]:
    order = np.argsort(starts)
    spans: list[list[int]] = []
    for s, e in zip(starts[order], ends[order], strict=True):
        if spans and s <= spans[-1][1]:
            spans[-1][1] = max(spans[-1][1], int(e))
        else:
            spans.append([int(s), int(e)])
    return [(s, e) for s, e in spans]


def place_estimate(members: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """A place's ``(east, north)`` and ``(2, 2)`` covariance from its member tracks' summary rows.

    The position is the mean weighted by the tracks' isotropic precisions (``isotropic_95_m``); the covariance
    combines the members' ellipses with the same weights (:func:`analyzer.geo.uncertainty.place_covariance`):
    their shared parts correlated by the time between the tracks (:func:`pair_correlation`). A member without an
    ellipse counts as its isotropic circle, all of it a bias that never decorrelates."""
    r95 = members["isotropic_95_m"].to_numpy(np.float64)
    inv_var = 1.0 / np.maximum(r95 / R95_PER_SIGMA, 1e-3) ** 2
    xy = members[["east_m", "north_m"]].to_numpy(np.float64)
    center = (xy * inv_var[:, None]).sum(axis=0) / inv_var.sum()
    m, nan = len(members), np.full((len(members), 2, 2), np.nan)
    has = {"cov_ee_m2", "gnss_correlation_s", "attitude_correlation_s", *SHARED_COLUMNS} <= set(members.columns)
    cov = covariance_matrices(members, "cov") if has else nan
    shared = np.stack([covariance_matrices(members, f"cov_{g}") if has else nan for g in SHARED_GROUPS])
    missing = ~(np.isfinite(cov).all(axis=(1, 2)) & np.isfinite(shared).all(axis=(0, 2, 3)))
    circle = (r95 / R95_PER_SIGMA)[:, None, None] ** 2 * np.eye(2)
    cov = np.where(missing[:, None, None], circle, cov)
    shared = np.where(missing[None, :, None, None], 0.0, shared)
    shared[0] = np.where(missing[:, None, None], circle, shared[0])  # "fixed": never decorrelates
    rho = [np.ones((m, m))]
    for g in SHARED_GROUPS[1:]:
        taus = members[f"{g}_correlation_s"].to_numpy(np.float64) if has else np.zeros(0)
        tau = float(taus[np.isfinite(taus)].max()) if np.isfinite(taus).any() else 0.0
        t0, t1 = members["t_start_ns"].to_numpy(), members["t_end_ns"].to_numpy()
        rho.append(pair_correlation(t0, t1, members["video"].to_numpy(), tau))
    return center, place_covariance(inv_var, xy, cov, shared, np.stack(rho))


def _member_cameras(
    members: pd.DataFrame, keys: set[tuple[str, int]], observations: pd.DataFrame, camera_enu: dict[str, pd.DataFrame]
) -> np.ndarray:
    """``(N, 3)`` camera positions (ENU m) of the frames where the place's tracks were matched to a detection."""
    member_obs = observations[
        pd.Series(list(zip(observations["video"], observations["track_id"], strict=True))).isin(keys).to_numpy()
        & observations["matched"].to_numpy()
    ]
    return np.concatenate(
        [
            camera_enu[v].reindex(g["frame"].to_numpy())[["east_m", "north_m", "up_m"]].to_numpy()
            for v, g in member_obs.groupby("video")
        ]
    )


def _clip_frames(members: pd.DataFrame, frame_times_ns: dict[str, np.ndarray], pad_ns: int) -> tuple[str, int, int]:
    """The place's clip: the video with the most evidence, its longest merged padded span, as first/last frame."""
    by_video = members.groupby("video")["n_matched"].sum()
    video = str(by_video.idxmax())
    in_video = members[members["video"] == video]
    spans = _merged_spans(in_video["t_start_ns"].to_numpy() - pad_ns, in_video["t_end_ns"].to_numpy() + pad_ns)
    t0, t1 = max(spans, key=lambda s: s[1] - s[0])
    times = frame_times_ns[video]
    f0 = int(np.searchsorted(times, t0, side="left"))
    f1 = int(np.searchsorted(times, t1, side="right")) - 1
    return video, max(0, f0), min(len(times) - 1, f1)


def _score_terms(
    seen_s: float, n_views: int, confidence: float, mean_contrast: float, params: RankParams
) -> np.ndarray:
    """The four evidence terms in [0, 1] the rank weights combine: persistence, viewpoints, confidence, contrast."""
    contrast = 0.5
    if np.isfinite(mean_contrast):
        contrast = 1.0 - np.exp(-max(mean_contrast, 0) / params.contrast_scale)
    return np.array(
        [
            1.0 - np.exp(-seen_s / params.persistence_scale_s),
            1.0 - np.exp(-max(n_views - 1, 0) / params.viewpoint_scale),
            confidence,
            contrast,
        ]
    )


@dataclass(frozen=True)
class _Sortie:
    """What every place of a sortie is drafted against (build_candidates' inputs beside the tracks)."""

    observations: pd.DataFrame
    camera_enu: dict[str, pd.DataFrame]
    frame_times_ns: dict[str, np.ndarray]
    local: LocalFrame
    params: RankParams
    rank_factors: dict[tuple[str, int], float]
    weights: np.ndarray  # of the four score terms (_score_terms)


def _place_draft(members: pd.DataFrame, sortie: _Sortie) -> dict[str, Any]:
    """One place's candidate fields (before ranking) from its member tracks."""
    params, frame_times_ns, rank_factors = sortie.params, sortie.frame_times_ns, sortie.rank_factors
    weights = sortie.weights
    center, cov = place_estimate(members)
    ellipse = Ellipse95.of(cov)
    keys = set(zip(members["video"], members["track_id"], strict=True))
    n_views = count_viewpoints(center, _member_cameras(members, keys, sortie.observations, sortie.camera_enu))
    video, f0, f1 = _clip_frames(members, frame_times_ns, int(params.pad_s * NS))
    times = frame_times_ns[video]
    seen_s = float(members["seen_s"].sum())
    confidence = float(np.average(members["mean_score"], weights=members["n_matched"]))
    contrasts = members["mean_contrast"].to_numpy(np.float64)
    mean_contrast = float(np.nanmean(contrasts)) if np.isfinite(contrasts).any() else float("nan")
    terms = _score_terms(seen_s, n_views, confidence, mean_contrast, params)
    factor = 1.0
    for key in keys:
        factor *= rank_factors.get((str(key[0]), int(key[1])), 1.0)
    score = float((weights * terms).sum() / max(weights.sum(), 1e-9)) * factor
    lat, lon, _ = sortie.local.to_wgs84(center[0], center[1])[0]
    return {
        "score": score,
        "video": video,
        "t_start_ns": int(times[f0]),
        "t_end_ns": int(times[f1]),
        "frame_start": f0,
        "frame_end": f1,
        "lat_deg": float(lat),
        "lon_deg": float(lon),
        "east_m": float(center[0]),
        "north_m": float(center[1]),
        "uncertainty_95_m": ellipse.semi_major_m,
        "ellipse_major_95_m": ellipse.semi_major_m,
        "ellipse_minor_95_m": ellipse.semi_minor_m,
        "ellipse_orientation_deg": ellipse.orientation_deg,
        "track_ids": tuple(sorted(int(t) for v, t in keys if v == video))
        + tuple(sorted(int(t) for v, t in keys if v != video)),
        "n_frames": int(members["n_matched"].sum()),
        "n_viewpoints": n_views,
        "mean_confidence": confidence,
        "mean_contrast": mean_contrast,
        "notes": tuple(sorted(f"{v}#{t}" for v, t in keys if v != video)),
        "_seen_s": seen_s,
    }


def build_candidates(
    summaries: pd.DataFrame,
    observations: pd.DataFrame,
    camera_enu: dict[str, pd.DataFrame],
    frame_times_ns: dict[str, np.ndarray],
    local: LocalFrame,
    params: RankParams,
    rank_factors: dict[tuple[str, int], float] | None = None,
    person_ids: pd.DataFrame | None = None,
) -> list[Candidate]:
    """Group eligible tracks into candidates, score them and return them ranked best first.

    ``person_ids`` (columns video, track_id, person_id, from re-identification) joins tracks of one person even
    when their positions lie further apart than ``merge_distance_m``.
    """
    tracks = eligible(summaries, params)
    if tracks.empty:
        return []
    labels = group_by_place(tracks, params.merge_distance_m, person_ids, params.concurrent_merge_distance_m)
    weights = np.array([params.weight_persistence, params.weight_viewpoints, params.weight_confidence,
                        params.weight_contrast])  # fmt: skip
    sortie = _Sortie(observations, camera_enu, frame_times_ns, local, params, rank_factors or {}, weights)
    drafts = [_place_draft(tracks[labels == label], sortie) for label in np.unique(labels)]
    drafts = [d for d in drafts if d["score"] >= params.min_score]
    drafts.sort(key=lambda d: (-d["score"], -d["_seen_s"], d["video"], d["t_start_ns"]))
    out = []
    for rank, d in enumerate(drafts[: params.max_candidates], start=1):
        d.pop("_seen_s")
        notes = d.pop("notes")
        out.append(
            Candidate(
                rank=rank,
                **d,
                notes=tuple(f"also seen as {n}" for n in notes),
            )
        )
    return out

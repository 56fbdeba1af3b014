"""Per-track features of the object classifier: physical size and shape, thermal contrast, motion on the ground.

Inputs are the tracks table (columns of tracks.parquet) of ever-confirmed tracks, the camera position per frame
(ENU metres) and the camera's focal lengths. Only frames with a matched detection count.

Per frame, the box's physical extent is its pixel size times the slant sample distance at its ground point::

    range_m = |camera_enu - (east_m, north_m, ground_elevation_m + target_height_m)|
    width_m = (x2 - x1 - 2 pad_px) * range_m / fx        height_m = (y2 - y1 - 2 pad_px) * range_m / fy

(the size of a pixel across the line of sight, which is what an object fills whether it stands or lies; the same
"slant" model as the hot-spot detector's size gate). ``pad_px`` is the margin the detector adds around a blob
(``detect.box_pad_px``): a fixed number of pixels is a different number of metres at every altitude.

Per track (``FEATURES``, in this order):

    size_m         median sqrt(width_m * height_m)
    long_m         median of the longer box side, metres
    short_m        median of the shorter box side, metres
    log_elong      median ln(long / short)
    contrast       median thermal contrast over the local background (8-bit levels; 0 when not measured)
    speed_mps      ground speed of a straight-line least-squares fit of position over time
    wander         the motion the straight line does not explain: sqrt(excess / duration_s), excess = path length
                   of the 1 s medians minus the fitted line's length over the same time (clipped at 0), in
                   sqrt(m/s). A walker is fast and straight; a grazing animal slow, turning and stopping; a waiting
                   person still (its points only jitter).
    duration_s     time from the first to the last matched frame
    aspect_sd      standard deviation over frames of ln(width / height): a turning animal's box changes shape,
                   a person's hardly (beyond the slow change of the view)
    depression_deg median angle of the line of sight below the horizon (90 = nadir): in oblique views a
                   standing body's height adds to its box, so size reads differently

Beside the features, ``range_m`` (the median slant range) is kept: with ``depression_deg`` it says whether a track
lies inside the views the model was fitted on (``LogisticModel.domain``).

The position jitter of a still object (pose noise, box noise) puts a floor under ``speed_mps`` and ``wander``
that shrinks with the track's duration; the classifier sees ``duration_s`` for that reason.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

FEATURES = (
    "size_m",
    "long_m",
    "short_m",
    "log_elong",
    "contrast",
    "speed_mps",
    "wander",
    "duration_s",
    "aspect_sd",
    "depression_deg",
)
KEY_COLUMNS = ("video", "track_id")
NS = 1_000_000_000
BIN_S = 1.0  # positions are reduced to medians over bins this long before the path length is measured
MIN_FEATURE_FRAMES = 3  # a track with fewer located, matched frames gets no feature record


def per_frame_extent(
    boxes_xyxy: np.ndarray,
    ground_en: np.ndarray,
    camera_enu: np.ndarray,
    fx: float,
    fy: float,
    plane_up_m: float,
    pad_px: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Box width and height in metres, the depression of the line of sight in degrees and the slant range in
    metres, ``(K,)`` each, at each
    box's ground point (the detector's ``pad_px`` margin taken off each side, at least one pixel left)."""
    target = np.column_stack([ground_en, np.full(len(ground_en), plane_up_m)])
    d = camera_enu - target
    range_m = np.linalg.norm(d, axis=1)
    w = np.maximum(boxes_xyxy[:, 2] - boxes_xyxy[:, 0] - 2 * pad_px, 1.0) * range_m / fx
    h = np.maximum(boxes_xyxy[:, 3] - boxes_xyxy[:, 1] - 2 * pad_px, 1.0) * range_m / fy
    depression = np.degrees(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])))
    return w, h, depression, range_m


def motion_features(t_s: np.ndarray, en: np.ndarray) -> tuple[float, float]:
    """(speed_mps, wander) of points ``en`` ``(K, 2)`` at times ``t_s`` ``(K,)``; see the module docstring."""
    duration = float(t_s[-1] - t_s[0])
    if duration <= 0 or len(t_s) < 2:
        return 0.0, 0.0
    tc = t_s - t_s.mean()
    velocity = (tc[:, None] * (en - en.mean(axis=0))).sum(axis=0) / max(float((tc * tc).sum()), 1e-12)
    speed = float(np.hypot(*velocity))
    bins = np.floor((t_s - t_s[0]) / BIN_S).astype(np.int64)
    _, start = np.unique(bins, return_index=True)
    medians = np.array([np.median(seg, axis=0) for seg in np.split(en, start[1:])])
    path = float(np.linalg.norm(np.diff(medians, axis=0), axis=1).sum()) if len(medians) > 1 else 0.0
    span = (len(medians) - 1) * BIN_S if len(medians) > 1 else 0.0
    excess = max(path - speed * span, 0.0)
    return speed, float(np.sqrt(excess / duration))


def track_features(
    observations: pd.DataFrame,
    camera_enu: Mapping[str, pd.DataFrame],
    focal_px: Mapping[str, tuple[float, float]],
    plane_up_m: float,
    pad_px: float = 0.0,
) -> pd.DataFrame:
    """One row per ever-confirmed track with enough located, matched frames: ``KEY_COLUMNS`` + ``FEATURES``.

    ``camera_enu``: per video a frame-indexed DataFrame (east_m, north_m, up_m); ``focal_px``: per video (fx, fy);
    ``plane_up_m``: the height of the geolocation plane (ground elevation + target height); ``pad_px``: the
    detector's box margin.
    """
    columns = [*KEY_COLUMNS, *FEATURES, "range_m"]
    if observations.empty:
        return pd.DataFrame(columns=columns)
    ever = observations.groupby(list(KEY_COLUMNS))["confirmed"].transform("any")
    obs = observations[ever & observations["matched"]]
    obs = obs[np.isfinite(obs["east_m"].to_numpy(np.float64)) & np.isfinite(obs["north_m"].to_numpy(np.float64))]
    rows = []
    for video, vobs in obs.groupby("video", sort=True):
        fx, fy = focal_px[str(video)]
        cams = camera_enu[str(video)].reindex(vobs["frame"].to_numpy())[["east_m", "north_m", "up_m"]].to_numpy()
        ok = np.isfinite(cams).all(axis=1)
        vobs, cams = vobs[ok], cams[ok]
        ground = vobs[["east_m", "north_m"]].to_numpy(np.float64)
        boxes = vobs[["x1", "y1", "x2", "y2"]].to_numpy(np.float64)
        w, h, depression, range_m = per_frame_extent(boxes, ground, cams, fx, fy, plane_up_m, pad_px)
        long_m, short_m = np.maximum(w, h), np.maximum(np.minimum(w, h), 1e-6)
        log_aspect = np.log(w / h)
        t_all = vobs["t_ns"].to_numpy(np.int64)
        contrast = np.nan_to_num(vobs["contrast"].to_numpy(np.float64), nan=0.0)
        ids = vobs["track_id"].to_numpy(np.int64)
        order = np.lexsort((t_all, ids))
        uniq, start = np.unique(ids[order], return_index=True)
        for track_id, idx in zip(uniq, np.split(order, start[1:]), strict=True):
            if len(idx) < MIN_FEATURE_FRAMES:
                continue
            t_s = (t_all[idx] - t_all[idx[0]]) / NS
            speed, wander = motion_features(t_s, ground[idx])
            rows.append(
                (
                    str(video),
                    int(track_id),
                    float(np.median(np.sqrt(long_m[idx] * short_m[idx]))),
                    float(np.median(long_m[idx])),
                    float(np.median(short_m[idx])),
                    float(np.median(np.log(long_m[idx] / short_m[idx]))),
                    float(np.median(contrast[idx])),
                    speed,
                    wander,
                    float(t_s[-1]),
                    float(np.std(log_aspect[idx])),
                    float(np.median(depression[idx])),
                    float(np.median(range_m[idx])),
                )
            )
    return pd.DataFrame(rows, columns=columns)

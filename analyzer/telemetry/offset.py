"""Clock offset between a video and its flight log, from motion.

What a global frame-to-frame shift measures is the motion of the image centre. :func:`expected_image_motion`
predicts it from the log: the ground point on the optical axis at one instant, re-projected into the camera
a moment later, lands that far from the principal point (in focal lengths; travel, pitch and roll move it, a
nadir camera's yaw turns the image about it). :func:`image_motion` measures the shift of the video (phase
correlation of downscaled frames). :func:`estimate_time_offset` slides one against the other over candidate
offsets and takes the offset of best Pearson correlation (log time + offset = video time).

Confidence is ``r_best - max(r_other, 0)`` clipped to 0..1, with ``r_other`` the best correlation outside the
peak's lobe (the run of candidates above half the peak's correlation): a strong, unique peak scores near 1; a
periodic flight (lawnmower legs) that matches at several offsets scores near 0.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from analyzer.records import Frame, PoseSeries
from analyzer.telemetry.timeparse import NS_PER_S

EARTH_RADIUS_M = 6_371_008.8
MIN_HEIGHT_M = 5.0  # heights below this (take-off, landing) would blow up the predicted motion
MIN_OVERLAP = 0.5  # fraction of the frames a candidate offset must keep inside the log
SIGNAL_STEP_S = 0.05
BASELINE_S = 0.5  # time between the two poses whose image shift is predicted
SMOOTH_S = 0.3  # moving average of both motion signals: phase-correlation and GNSS-speed noise


def rotations_enu_from_cam(p: PoseSeries) -> np.ndarray:
    """``(N, 3, 3)`` camera-to-ENU rotations of interpolated poses (NaN rows where angles are unknown)."""
    from scipy.spatial.transform import Rotation

    from analyzer.geo.camera import ENU_FROM_NED, FRD_FROM_CAM

    ypr = np.column_stack([p.gimbal_yaw_deg, p.gimbal_pitch_deg, np.nan_to_num(p.gimbal_roll_deg)])
    ok = np.isfinite(ypr).all(axis=1)
    r = Rotation.from_euler("ZYX", np.where(ok[:, None], ypr, 0.0), degrees=True).as_matrix()
    if p.gimbal_frame == "body":
        body = np.column_stack(
            [
                np.nan_to_num(p.aircraft_yaw_deg),
                np.nan_to_num(p.aircraft_pitch_deg),
                np.nan_to_num(p.aircraft_roll_deg),
            ]
        )
        r = Rotation.from_euler("ZYX", body, degrees=True).as_matrix() @ r
    out = ENU_FROM_NED @ r @ FRD_FROM_CAM
    out[~ok] = np.nan
    return out


def expected_image_motion(
    log: PoseSeries, step_s: float = SIGNAL_STEP_S, baseline_s: float = BASELINE_S
) -> tuple[np.ndarray, np.ndarray]:
    """(times ns on the log clock, predicted image-centre motion in focal lengths per second) on a uniform
    grid over the log: the shift between the poses ``baseline_s`` apart, centred on each grid time (a long
    baseline averages the log's rounding: 1e-6° of latitude is 0.11 m); 0 where the pose is unknown or the
    optical axis misses the ground."""
    from analyzer.telemetry.interpolate import poses_at

    step_ns = round(step_s * NS_PER_S)
    grid = np.arange(int(log.t_ns[0]), int(log.t_ns[-1]) + 1, step_ns, dtype=np.int64)
    p = poses_at(log, grid, {"edge_hold_s": 0.0, "max_gap_s": 1e6}, check_gnss=False)
    lat0, lon0 = np.nanmedian(p.lat_deg), np.nanmedian(p.lon_deg)
    center = np.column_stack(
        [
            np.radians(p.lon_deg - lon0) * np.cos(np.radians(lat0)) * EARTH_RADIUS_M,
            np.radians(p.lat_deg - lat0) * EARTH_RADIUS_M,
            np.maximum(p.alt_rel_m, MIN_HEIGHT_M),
        ]
    )
    rot = rotations_enu_from_cam(p)
    axis = rot[:, :, 2]  # optical axis in ENU
    with np.errstate(invalid="ignore", divide="ignore"):
        reach = -center[:, 2] / axis[:, 2]
        ground = center + axis * reach[:, None]  # where the optical axis meets the take-off plane
        ground[~(reach > 0)] = np.nan
        k = max(1, round(baseline_s / step_s))
        seen = np.einsum("nji,nj->ni", rot[k:], ground[:-k] - center[k:])  # in the camera k steps later
        shift = np.hypot(seen[:, 0] / seen[:, 2], seen[:, 1] / seen[:, 2]) / (k * step_s)
    motion = np.zeros(len(grid))
    first = k // 2  # shift between samples i and i + k belongs to the time between them
    motion[first : first + len(shift)] = np.where(np.isfinite(shift) & (seen[:, 2] > 0), shift, 0.0)
    return grid, motion


def image_motion(frames: Iterable[Frame], scale: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """(frame times ns, global shift between consecutive frames in full-size px/s) by phase correlation.

    The first frame's motion is 0.
    """
    import cv2

    times: list[int] = []
    shifts: list[float] = []
    previous = None
    window = None
    for frame in frames:
        image = frame.image.astype(np.float32)
        small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        if window is None:
            window = cv2.createHanningWindow(small.shape[::-1], cv2.CV_32F)
        if previous is None:
            shifts.append(0.0)
        else:
            (dx, dy), _response = cv2.phaseCorrelate(previous, small, window)
            dt_s = (frame.t_ns - times[-1]) / NS_PER_S
            shifts.append(float(np.hypot(dx, dy)) / scale / dt_s if dt_s > 0 else 0.0)
        previous = small
        times.append(frame.t_ns)
    return np.array(times, np.int64), np.array(shifts)


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1 or len(x) < n:
        return x
    return np.convolve(x, np.ones(n) / n, mode="same")


def _pearson_rows(a: np.ndarray, b: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Pearson correlation of the vector ``a`` with each row of ``b`` over the row's ``valid`` entries."""
    w = valid.astype(np.float64)
    n = w.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_a = (w * a).sum(axis=1) / n
        mean_b = (w * b).sum(axis=1) / n
        da = (a - mean_a[:, None]) * w
        db = (b - mean_b[:, None]) * w
        r = (da * db).sum(axis=1) / np.sqrt((da * da).sum(axis=1) * (db * db).sum(axis=1))
    return r


def estimate_time_offset(
    frame_t_ns: np.ndarray,
    image_motion_values: np.ndarray,
    log: PoseSeries,
    max_offset_s: float = 10.0,
    step_s: float | None = None,
    smooth_s: float = SMOOTH_S,
) -> tuple[float, float]:
    """``(offset_s, confidence)``: the shift that best aligns the log's expected motion with the measured
    image motion (log time + offset = video time); confidence in 0..1 (see the module docstring).

    ``image_motion_values`` may be in any unit (px/s, px/frame): only its correlation is used. Both signals
    are smoothed with a ``smooth_s`` moving average first (0 = none); ``step_s`` (default: one frame) spaces
    the candidate offsets.
    """
    t = np.asarray(frame_t_ns, np.int64)
    m = np.asarray(image_motion_values, np.float64)
    if len(t) != len(m) or len(t) < 3:
        raise ValueError("need at least 3 frames with one motion value each")
    if step_s is None:
        step_s = float(np.median(np.diff(t))) / NS_PER_S
    grid_step_s = min(step_s, SIGNAL_STEP_S)
    grid, signal = expected_image_motion(log, grid_step_s)
    frame_s = float(np.median(np.diff(t))) / NS_PER_S
    m = _moving_average(
        np.where(np.isfinite(m), m, np.nanmedian(m)), round(smooth_s / frame_s) if frame_s > 0 else 1
    )
    signal = _moving_average(signal, round(smooth_s / grid_step_s))
    offsets = np.arange(-max_offset_s, max_offset_s + step_s / 2, step_s)
    log_t = t[None, :] - np.round(offsets * NS_PER_S).astype(np.int64)[:, None]  # log time of each frame
    inside = (log_t >= grid[0]) & (log_t <= grid[-1]) & np.isfinite(m)[None, :]
    predicted = np.interp(log_t.ravel(), grid, signal).reshape(log_t.shape)
    r = _pearson_rows(np.nan_to_num(m)[None, :], predicted, inside)
    r[inside.mean(axis=1) < MIN_OVERLAP] = np.nan
    if not np.isfinite(r).any():
        return 0.0, 0.0
    best = int(np.nanargmax(r))
    offset = float(offsets[best])
    if 0 < best < len(r) - 1 and np.isfinite(r[best - 1]) and np.isfinite(r[best + 1]):
        denom = r[best - 1] - 2 * r[best] + r[best + 1]
        if denom < 0:
            offset += float(0.5 * (r[best - 1] - r[best + 1]) / denom) * step_s
    half = r[best] / 2  # the peak's lobe: the run of candidates above half its height
    left = best
    while left > 0 and np.isfinite(r[left - 1]) and r[left - 1] > half:
        left -= 1
    right = best
    while right < len(r) - 1 and np.isfinite(r[right + 1]) and r[right + 1] > half:
        right += 1
    outside = np.ones(len(r), bool)
    outside[left : right + 1] = False
    r_best = float(r[best])
    r_other = float(np.nanmax(r[outside])) if np.isfinite(r[outside]).any() else 0.0
    confidence = float(np.clip(r_best - max(r_other, 0.0), 0.0, 1.0)) if r_best > 0 else 0.0
    return offset, confidence


def estimate_source_offset(
    frames: Iterable[Frame], log: PoseSeries, max_offset_s: float = 10.0, scale: float = 0.25
) -> tuple[float, float]:
    """:func:`estimate_time_offset` for a frame source (or any iterable of frames) and its flight log: one
    decoding pass measures the image motion. Returns ``(time_offset_s, confidence)``."""
    t_ns, motion = image_motion(frames, scale)
    return estimate_time_offset(t_ns, motion, log, max_offset_s)

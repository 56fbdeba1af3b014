"""Gimbal-yaw bias between a flight log and the video's image motion, estimated as the clock offset is.

A heading error of the logged camera turns the image motion the log predicts: the camera thought to look 6 deg
further clockwise sees its own travel come in from the side. :func:`measure_pairs` measures the image motion
(phase correlation of downscaled frames ``BASELINE_S`` apart); :func:`estimate_yaw_bias` predicts, for each
candidate bias, where the ground point at one frame's centre appears in the next (the log's poses with their
yaw corrected by the candidate, the camera model, flat ground at take-off height), and takes the candidate whose
predicted directions match the measured ones best (weighted ``1 - cos`` of the angle between them, robust to
the magnitude errors of a flat-ground, centre-only prediction). Its uncertainty is a block jackknife: the
estimate left out one contiguous block of pairs at a time (errors within a few seconds are correlated).

``bias_deg`` is the log's yaw minus the yaw the image shows (clockwise, as DJI yaw): the correction subtracts it.
Where the log's yaw is an earth-frame gimbal yaw, that column is corrected; otherwise the aircraft's yaw (a
rotation of the whole aircraft about the vertical, exactly what a heading error is).

``[telemetry] yaw_bias``: ``"report"`` (default: estimated and reported in run.json, not applied), ``"estimate"``
(estimated and applied when observable), ``"off"`` (not estimated), or degrees (applied as given).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from analyzer.errors import ConfigError
from analyzer.records import Frame, Intrinsics, PoseSeries
from analyzer.telemetry.faults import TelemetryFault, stale_log_faults

log = logging.getLogger(__name__)

BASELINE_S = 0.3  # time between the two frames of a measured pair
SCALE = 0.25  # downscaling before phase correlation
MIN_RESPONSE = 0.05  # phase-correlation peaks weaker than this are no measurement (low texture, a turn)
MIN_SHIFT_PX = 3.0  # full-size px: shorter shifts carry no usable direction
SEARCH_DEG = 30.0
SEARCH_STEP_DEG = 0.25
MIN_PAIRS = 20
# Pairs measured at most (every pair of a 2-minute video at BASELINE_S; fewer moved the estimate: 240 pairs by
# 0.1-0.7 deg on the demo and the 120 s benchmark sorties, 96 by up to 2.3 deg), as SEGMENTS runs of
# consecutive pairs spread over a longer video, one seek each: the rest of it is not decoded.
MAX_PAIRS = 400
SEGMENTS = 12
SEEK_GAP = 32  # frames: a wanted frame nearer than this ahead is reached by grabbing, not seeking
BLOCKS = 10  # jackknife blocks
MAX_SIGMA_DEG = 3.0  # a larger 1-sigma is "not observable": estimate mode leaves the yaw as logged
NS = 1_000_000_000


@dataclass(frozen=True)
class ImagePairs:
    """Measured image motion between frame pairs: ``t0_ns``/``t1_ns`` (video clock) ``(N,)``, the shift of the
    image content ``shift_px`` ``(N, 2)`` in full-size px (u right, v down), the correlation peak ``response``."""

    t0_ns: np.ndarray
    t1_ns: np.ndarray
    shift_px: np.ndarray
    response: np.ndarray


@dataclass(frozen=True)
class YawBiasEstimate:
    """The estimate and what was done with it (``applied_deg``: the correction subtracted, 0 when none)."""

    bias_deg: float  # NaN when not estimated
    sigma_deg: float  # 1-sigma, block jackknife; NaN when not estimated
    pairs: int
    observable: bool
    mode: str
    applied_deg: float
    field: str  # the corrected column ("" when nothing was applied)

    def note(self) -> str:
        if self.mode == "given":
            given = f"{self.applied_deg:+.2f} deg (telemetry.yaw_bias, as given)"
            return f"telemetry: gimbal yaw bias {given} subtracted from {self.field}"
        found = (
            f"gimbal yaw bias (log minus image motion) {self.bias_deg:+.2f} +- {self.sigma_deg:.2f} deg "
            f"from {self.pairs} frame pairs"
            if np.isfinite(self.bias_deg)
            else f"gimbal yaw bias not estimated ({self.pairs} usable frame pairs)"
        )
        if self.mode == "estimate":
            done = f"subtracted from {self.field}" if self.applied_deg else "not observable: the logged yaw is used"
        else:
            done = 'reported only (telemetry.yaw_bias = "estimate" applies it)'
        return f"telemetry: {found}: {done}"

    def as_dict(self) -> dict[str, Any]:
        """For run.json: degrees rounded to 1e-3, NaN as null."""
        out = dataclasses.asdict(self)
        for name, value in out.items():
            if isinstance(value, float):
                out[name] = round(value, 3) if np.isfinite(value) else None
        return out


def pair_frames(frame_count: int, k: int) -> np.ndarray:
    """The frame indices to measure, sorted: every ``k``-th frame when that makes at most ``MAX_PAIRS`` pairs,
    else ``SEGMENTS`` runs of consecutive pairs spread evenly over the video (``MAX_PAIRS`` pairs in all)."""
    if (frame_count - 1) // k <= MAX_PAIRS:
        return np.arange(0, frame_count, k)
    per = -(-MAX_PAIRS // SEGMENTS)  # pairs per run
    starts = np.round(np.linspace(0, frame_count - 1 - per * k, SEGMENTS)).astype(np.int64)
    return np.unique((starts[:, None] + k * np.arange(per + 1)[None]).ravel())


class _Unmatched(Exception):
    """A frame reached by seeking whose container time is not one of the video's frame times."""


def _seek_frames(source: Any, wanted: np.ndarray, times_ns: np.ndarray) -> Iterator[Frame]:
    """The ``wanted`` frames of a video file (:class:`analyzer.sources.video.VideoSource`), decoded on one
    thread (cheaper in CPU than FFmpeg's frame threads), each run of them reached by one seek (a wanted frame
    less than ``SEEK_GAP`` frames ahead by grabbing, not retrieved in between): the frames between runs are not
    decoded. Every grabbed frame is identified by its container time (``_Unmatched`` when that is none of
    ``times_ns``), so an inexact seek costs a pair, never a wrong one. Pixels as the source's own frames."""
    import cv2

    from analyzer.sources.video import TIME_MATCH_NS

    params = [cv2.CAP_PROP_N_THREADS, 1] + ([cv2.CAP_PROP_CONVERT_RGB, 0] if source.bit_depth == 16 else [])
    cap = cv2.VideoCapture(str(source.path), cv2.CAP_FFMPEG, params)
    if not cap.isOpened():
        raise _Unmatched(f"{source.path}: does not open")
    position = -1  # index of the last frame grabbed
    try:
        for w in wanted.tolist():
            if w <= position:  # passed (an inexact seek): no frame
                continue
            if w - position > SEEK_GAP:
                cap.set(cv2.CAP_PROP_POS_FRAMES, w)
            while position < w:
                if not cap.grab():
                    return
                t_ns = round(cap.get(cv2.CAP_PROP_POS_MSEC) * 1e6)
                position = int(np.searchsorted(times_ns, t_ns - TIME_MATCH_NS))
                if position >= len(times_ns) or abs(int(times_ns[position]) - t_ns) > TIME_MATCH_NS:
                    raise _Unmatched(f"{source.path}: a frame at {t_ns} ns after a seek")
            if position == w:
                ok, image = cap.retrieve()
                if not ok:
                    return
                if image.ndim == 3:
                    image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
                yield Frame(w, int(times_ns[w]), image)
    finally:
        cap.release()


def _shifts(stream: Iterable[Frame], k: int) -> ImagePairs:
    """Phase-correlation shifts between the frames of ``stream`` exactly ``k`` frames apart."""
    import cv2

    rows: list[tuple[int, int, float, float, float]] = []
    previous = window = None
    for frame in stream:
        small = cv2.resize(frame.image.astype(np.float32), None, fx=SCALE, fy=SCALE, interpolation=cv2.INTER_AREA)
        if window is None:
            window = cv2.createHanningWindow(small.shape[::-1], cv2.CV_32F)
        if previous is not None and frame.index - previous[0] == k:
            (dx, dy), response = cv2.phaseCorrelate(previous[2], small, window)
            rows.append((previous[1], frame.t_ns, dx / SCALE, dy / SCALE, response))
        previous = (frame.index, frame.t_ns, small)
    a = np.array(rows, np.float64).reshape(-1, 5)
    return ImagePairs(a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), a[:, 2:4], a[:, 4])


def measure_pairs(frames: Any, frame_times_ns: np.ndarray, baseline_s: float = BASELINE_S) -> ImagePairs:
    """Phase-correlation shifts between frames ``baseline_s`` apart, at most ``MAX_PAIRS`` of them (the frames
    of :func:`pair_frames`) from ``frames``: a video file (seeking), a frame source with ``frames(keep)`` or
    any iterable of :class:`analyzer.records.Frame`."""
    from analyzer.sources.video import VideoSource

    times = np.asarray(frame_times_ns, np.int64)
    dt = float(np.median(np.diff(times))) / NS if len(times) > 1 else 1.0
    k = max(1, round(baseline_s / dt)) if dt > 0 else 1
    wanted = pair_frames(len(times), k)
    if isinstance(frames, VideoSource):
        try:
            return _shifts(_seek_frames(frames, wanted, times), k)
        except _Unmatched as exc:  # container times unusable: decode the whole video instead
            log.debug("yaw bias: no seeking (%s)", exc)
    chosen = np.zeros(len(times), bool)
    chosen[wanted] = True

    def keep(i: int) -> bool:
        return i < len(chosen) and bool(chosen[i])

    stream = frames.frames(keep) if hasattr(frames, "frames") else (f for f in frames if keep(f.index))
    return _shifts((f for f in stream if keep(f.index)), k)


def _heading_rotations(bias_deg: np.ndarray) -> np.ndarray:
    """``(B, 3, 3)`` ENU rotations about the vertical that take a camera logged with yaw ``psi`` to
    ``psi - bias`` (DJI yaw is clockwise seen from above; ENU angles counter-clockwise)."""
    a = np.radians(bias_deg)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((len(a), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out


def predicted_shifts(
    rot0: np.ndarray, rot1: np.ndarray, c0: np.ndarray, c1: np.ndarray, intrinsics: Intrinsics, bias_deg: np.ndarray
) -> np.ndarray:
    """``(B, N, 2)`` predicted image shift (px) of frame 0's centre ground point, for each candidate bias:
    ``rot*`` ``(N, 3, 3)`` camera-to-ENU, ``c*`` ``(N, 3)`` camera centres (up over the ground plane)."""
    h = _heading_rotations(bias_deg)  # (B, 3, 3)
    r0 = np.einsum("bij,njk->bnik", h, rot0)
    r1 = np.einsum("bij,njk->bnik", h, rot1)
    axis = r0[..., 2]  # (B, N, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        reach = -c0[None, :, 2] / axis[..., 2]
        ground = c0[None] + axis * reach[..., None]
        seen = np.einsum("bnji,bnj->bni", r1, ground - c1[None])  # in camera 1
        shift = np.stack([intrinsics.fx * seen[..., 0] / seen[..., 2], intrinsics.fy * seen[..., 1] / seen[..., 2]], -1)
    shift[~((reach > 0) & (seen[..., 2] > 0))] = np.nan
    return shift


def logged_shifts(poses0: PoseSeries, poses1: PoseSeries, intrinsics: Intrinsics) -> np.ndarray:
    """``(N, 2)`` image shift (px) of the frame centre's ground point that the log's own poses predict between
    each pair's two times (no bias; NaN where a pose is missing or the centre ray misses the ground)."""
    out = np.full((len(poses0.t_ns), 2), np.nan)
    ok = np.isfinite(poses0.lat_deg) & np.isfinite(poses1.lat_deg)
    if not ok.any():
        return out
    out[ok] = predicted_shifts(*_pair_cameras(poses0.select(ok), poses1.select(ok)), intrinsics, np.zeros(1))[0]
    return out


def _pair_cameras(p0: PoseSeries, p1: PoseSeries) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Camera-to-ENU rotations and camera centres (local ENU about the pairs' median position) at both times."""
    from analyzer.geo.local import LocalFrame
    from analyzer.telemetry.offset import rotations_enu_from_cam

    local = LocalFrame(float(np.median(p0.lat_deg)), float(np.median(p0.lon_deg)))
    c0, c1 = (local.to_enu(p.lat_deg, p.lon_deg, p.alt_rel_m) for p in (p0, p1))
    return rotations_enu_from_cam(p0), rotations_enu_from_cam(p1), c0, c1


def _argmin_refined(cost: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Per row of ``cost`` ``(R, B)``: the grid value of the minimum, refined by a parabola through its
    neighbours."""
    i = np.clip(np.argmin(cost, axis=1), 1, len(grid) - 2)
    rows = np.arange(len(cost))
    c0, c1, c2 = cost[rows, i - 1], cost[rows, i], cost[rows, i + 1]
    denom = c0 - 2 * c1 + c2
    with np.errstate(invalid="ignore", divide="ignore"):
        step = np.where(denom > 0, 0.5 * (c0 - c2) / denom, 0.0)
    return grid[i] + np.clip(step, -1, 1) * (grid[1] - grid[0])


def estimate_yaw_bias(
    pairs: ImagePairs, poses0: PoseSeries, poses1: PoseSeries, intrinsics: Intrinsics
) -> tuple[float, float, int]:
    """``(bias_deg, sigma_deg, pairs used)`` from measured ``pairs`` and the log's poses at their two times
    (already on the video clock; NaN, NaN when fewer than ``MIN_PAIRS`` pairs are usable)."""
    ok = np.isfinite(poses0.lat_deg) & np.isfinite(poses1.lat_deg) & (pairs.response >= MIN_RESPONSE)
    ok &= np.hypot(*pairs.shift_px.T) >= MIN_SHIFT_PX
    if ok.sum() < MIN_PAIRS:
        return float("nan"), float("nan"), int(ok.sum())
    grid = np.arange(-SEARCH_DEG, SEARCH_DEG + SEARCH_STEP_DEG / 2, SEARCH_STEP_DEG)
    pred = predicted_shifts(*_pair_cameras(poses0.select(ok), poses1.select(ok)), intrinsics, grid)
    meas = pairs.shift_px[ok]
    norm_p = np.linalg.norm(pred, axis=-1)
    cos = np.einsum("bnk,nk->bn", pred, meas) / (norm_p * np.linalg.norm(meas, axis=1)[None])
    usable = np.isfinite(cos).all(axis=0) & (norm_p[len(grid) // 2] >= MIN_SHIFT_PX)
    if usable.sum() < MIN_PAIRS:
        return float("nan"), float("nan"), int(usable.sum())
    weight = np.minimum(np.linalg.norm(meas, axis=1), norm_p[len(grid) // 2])[usable]
    cost = (1.0 - cos[:, usable]) * weight[None]  # (B, N)
    n = int(usable.sum())
    blocks = np.array_split(np.arange(n), min(BLOCKS, n // 4))
    block_cost = np.stack([cost[:, b].sum(axis=1) for b in blocks])  # (K, B)
    total = block_cost.sum(axis=0)
    bias = float(_argmin_refined(total[None], grid)[0])
    loo = _argmin_refined(total[None] - block_cost, grid)  # leave one block out
    k = len(blocks)
    sigma = float(np.sqrt((k - 1) / k * np.sum((loo - loo.mean()) ** 2)))
    return bias, sigma, n


def yaw_field(log_poses: PoseSeries, gimbal_frame: str) -> str:
    """The column a heading correction goes into (see the module docstring); ConfigError when the log has no yaw."""
    frame = gimbal_frame if gimbal_frame in ("earth", "body") else log_poses.gimbal_frame
    if frame == "earth" and log_poses.has("gimbal_yaw_deg"):
        return "gimbal_yaw_deg"
    if log_poses.has("aircraft_yaw_deg"):
        return "aircraft_yaw_deg"
    raise ConfigError("telemetry.yaw_bias", f"{log_poses.source}: the log has no yaw to correct")


def corrected(log_poses: PoseSeries, bias_deg: float, field: str) -> PoseSeries:
    """The log with ``bias_deg`` subtracted from its ``field`` yaw (wrapped to -180..180)."""
    yaw = (getattr(log_poses, field) - bias_deg + 180.0) % 360.0 - 180.0
    return dataclasses.replace(log_poses, **{field: yaw})


def resolve_yaw_bias(
    flight_log: PoseSeries, source: Any, frame_times_ns: np.ndarray, cfg: Any, intrinsics: Intrinsics
) -> tuple[PoseSeries, YawBiasEstimate | None, list[TelemetryFault]]:
    """``[telemetry] yaw_bias`` for one video: the log to use (corrected where asked), what was found and done
    (None with ``"off"``), and the spans where the image moved while the log stood still (a stale log,
    :func:`analyzer.telemetry.faults.stale_log_faults`). ``cfg`` is the video's TelemetryParams."""
    from analyzer.telemetry.interpolate import poses_at

    setting = cfg.yaw_bias
    if setting == "off":
        return flight_log, None, []
    if not isinstance(setting, str):  # degrees, written by the user: applied as given
        field = yaw_field(flight_log, cfg.gimbal_frame)
        estimate = YawBiasEstimate(float("nan"), float("nan"), 0, False, "given", float(setting), field)
        return corrected(flight_log, float(setting), field), estimate, []
    pairs = measure_pairs(source, frame_times_ns)
    if len(pairs.t0_ns) < MIN_PAIRS:  # a short video: nothing to estimate from
        return flight_log, YawBiasEstimate(float("nan"), float("nan"), len(pairs.t0_ns), False, setting, 0.0, ""), []
    plain = dataclasses.replace(cfg, smooth_s=0.0)
    at0 = poses_at(flight_log, pairs.t0_ns, plain, check_gnss=False)
    at1 = poses_at(flight_log, pairs.t1_ns, plain, check_gnss=False)
    bias, sigma, n = estimate_yaw_bias(pairs, at0, at1, intrinsics)
    stale = stale_log_faults(pairs.t0_ns, pairs.t1_ns, pairs.shift_px, pairs.response,
                             logged_shifts(at0, at1, intrinsics))
    observable = bool(np.isfinite(sigma) and sigma <= MAX_SIGMA_DEG and abs(bias) < SEARCH_DEG - 1)
    if setting == "estimate" and observable:
        field = yaw_field(flight_log, cfg.gimbal_frame)
        return corrected(flight_log, bias, field), YawBiasEstimate(bias, sigma, n, True, setting, bias, field), stale
    return flight_log, YawBiasEstimate(bias, sigma, n, observable, setting, 0.0, ""), stale

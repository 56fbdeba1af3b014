"""Measured flight logs: the true poses plus sensor errors, written as a DJI SRT and as a 10 Hz CSV log.

The errors are what a DJI aircraft's logs carry: GNSS horizontal error that wanders slowly (mean-reverting
random walk) plus white noise, barometric altitude error, and attitude errors on all angles. The SRT and the
CSV share the slow errors (same sensors) and have their own white noise and rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np

from analyzer.geo.local import LocalFrame
from analyzer.records import ANGLE_FIELDS, POSE_FIELDS
from analyzer.simulate.flight import GRID_DT_S, PoseArrays, Trajectory, ou_process, wrap_deg
from analyzer.simulate.params import SimulationParams

ALT_CORRELATION_S = 15.0
ALT_WHITE_SIGMA_M = 0.05
CSV_COLUMNS = ("time_s", *POSE_FIELDS)
SENSOR_WIDTH_35MM_MM = 36.0  # SRT focal_len is the 35 mm equivalent


@dataclass(frozen=True)
class MeasuredPoses:
    """Logged poses: WGS84 position, altitudes and DJI angles (degrees) at ``t_s``."""

    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_rel_m: np.ndarray
    alt_msl_m: np.ndarray
    angles_deg: dict[str, np.ndarray]


class LogErrorModel:
    """Slowly varying log errors on the trajectory's time grid, sampled with fresh white noise per stream."""

    def __init__(self, params: SimulationParams, trajectory: Trajectory, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._t = trajectory.grid.t_s
        n = len(self._t)
        self._slow = {
            "east_m": ou_process(rng, n, GRID_DT_S, params.gnss_sigma_m, params.gnss_correlation_s),
            "north_m": ou_process(rng, n, GRID_DT_S, params.gnss_sigma_m, params.gnss_correlation_s),
            "up_m": ou_process(rng, n, GRID_DT_S, params.alt_sigma_m, ALT_CORRELATION_S),
        }
        for name in ANGLE_FIELDS:
            self._slow[name] = ou_process(
                rng, n, GRID_DT_S, params.attitude_sigma_deg, params.attitude_correlation_s
            )

    def measure(self, truth: PoseArrays, frame: LocalFrame) -> MeasuredPoses:
        p = self.params
        m = len(truth)

        def err(name: str, white_sigma: float) -> np.ndarray:
            return np.interp(truth.t_s, self._t, self._slow[name]) + white_sigma * self._rng.standard_normal(
                m
            )

        east = truth.east_m + err("east_m", p.gnss_white_sigma_m)
        north = truth.north_m + err("north_m", p.gnss_white_sigma_m)
        up = truth.up_m + err("up_m", ALT_WHITE_SIGMA_M)
        wgs = frame.to_wgs84(east, north, up)
        angles = {}
        for name in ANGLE_FIELDS:
            value = getattr(truth, name) + err(name, p.attitude_white_sigma_deg)
            if name == "gimbal_pitch_deg":
                value = np.clip(value, -90.0, 0.0)  # a gimbal never reports beyond its stop
            angles[name] = wrap_deg(value) if name.endswith("yaw_deg") else value
        return MeasuredPoses(truth.t_s, wgs[:, 0], wgs[:, 1], up, up + p.origin_alt_msl_m, angles)


def _srt_time(ms: int) -> str:
    h, rem = divmod(ms, 3_600_000)
    mnt, rem = divmod(rem, 60_000)
    s, ms = divmod(rem, 1000)
    return f"{h:02d}:{mnt:02d}:{s:02d},{ms:03d}"


def write_srt(path: Path, poses: MeasuredPoses, params: SimulationParams) -> None:
    """One cue per frame in the current DJI bracketed format (6 decimals lat/lon, gimbal angles absolute)."""
    start = datetime.fromisoformat(params.start_time_utc)
    diff_ms = int(round(1000.0 / params.fps))
    focal_35mm = (SENSOR_WIDTH_35MM_MM / 2) / math.tan(math.radians(params.hfov_deg) / 2)
    frame_ms = [int(round(i * 1000.0 / params.fps)) for i in range(len(poses.t_s) + 1)]
    g = poses.angles_deg
    lines = []
    for i in range(len(poses.t_s)):
        stamp = (start + timedelta(milliseconds=frame_ms[i])).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]
        lines.append(
            f"{i + 1}\n{_srt_time(frame_ms[i])} --> {_srt_time(frame_ms[i + 1])}\n"
            f'<font size="28">FrameCnt: {i + 1}, DiffTime: {diff_ms}ms\n{stamp}\n'
            f"[iso: 100] [shutter: 1/{params.fps:.1f}] [fnum: 1.0] [ev: 0] [focal_len: {focal_35mm:.2f}] "
            f"[latitude: {poses.lat_deg[i]:.6f}] [longitude: {poses.lon_deg[i]:.6f}] "
            f"[rel_alt: {poses.alt_rel_m[i]:.3f} abs_alt: {poses.alt_msl_m[i]:.3f}] "
            f"[gb_yaw: {g['gimbal_yaw_deg'][i]:.1f} gb_pitch: {g['gimbal_pitch_deg'][i]:.1f} "
            f"gb_roll: {g['gimbal_roll_deg'][i]:.1f}] </font>\n"
        )
    path.write_text("\n".join(lines), encoding="utf-8")


def write_log_csv(path: Path, poses: MeasuredPoses, clock_offset_s: float = 0.0) -> None:
    """The 10 Hz flight log: ``CSV_COLUMNS``; ``time_s`` is the video time plus ``clock_offset_s``."""
    g = poses.angles_deg
    rows = [",".join(CSV_COLUMNS)]
    for i in range(len(poses.t_s)):
        rows.append(
            f"{poses.t_s[i] + clock_offset_s:.3f},{poses.lat_deg[i]:.8f},{poses.lon_deg[i]:.8f},"
            f"{poses.alt_rel_m[i]:.3f},"
            f"{poses.alt_msl_m[i]:.3f}," + ",".join(f"{g[name][i]:.2f}" for name in ANGLE_FIELDS)
        )
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")


def log_times_s(params: SimulationParams, end_s: float) -> np.ndarray:
    """Times of the 10 Hz log: from ``log_start_s`` on, until the first sample at or after the video's end."""
    dt = 1.0 / params.log_rate_hz
    n = int(math.ceil((params.duration_s - params.log_start_s) / dt)) + 1
    t = params.log_start_s + dt * np.arange(n)
    return t[t <= end_s]

"""Telemetry faults a real log carries: GNSS jumps and frozen (stale) positions, found and reported.

* ``gnss_jump``: consecutive fixes farther apart than ``max_speed_mps`` allows for their time step (BAMBI's real
  SRTs carry stale coordinates 5-1,000 m off). Reported; the positions are kept (interpolation smooths a single
  sample, and a wrong correction is worse than a flagged fault).
* ``frozen_position``: the same latitude/longitude, to the bit, for ``frozen_s`` or longer while the log's
  height or gimbal yaw changes (so the aircraft was not simply parked). Reported; frames in the span keep the
  frozen fix.

* the gimbal-yaw bias between the log and the image motion (:mod:`analyzer.telemetry.yaw_bias`): estimated,
  reported, applied as ``[telemetry] yaw_bias`` says.

:func:`analyzer.telemetry.checks.telemetry_report` runs them all for one video (with the second log's
combination): run.json's per-video ``telemetry`` and its notes.

* ``stale_log``: the image moves (phase correlation between frames 0.3 s apart, measured for the yaw-bias estimate)
  while the log's poses predict no motion at all, for ``frozen_s`` or longer: the log repeats a stale pose (a
  frozen SRT) while the aircraft or gimbal moves. Needs the image motion, so only with ``yaw_bias`` not ``"off"``.
  Reported; frames in the span keep the stale pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analyzer.geo.local import LocalFrame
from analyzer.records import PoseSeries

MAX_SPEED_MPS = 40.0  # faster than any multirotor a SAR team flies
FROZEN_S = 2.0
FROZEN_CHANGE_M = 1.0  # height change (m) during the span that shows the aircraft moved
FROZEN_CHANGE_DEG = 5.0  # ... or gimbal yaw change (deg)
NS = 1_000_000_000
STALE_IMAGE_SHIFT_PX = 4.0  # measured image motion between a pair's frames that shows the camera moved
STALE_LOG_SHIFT_PX = 0.5  # ... while the log's poses predict less than this
STALE_RESPONSE = 0.05  # phase-correlation peaks weaker than this measure nothing (yaw_bias.MIN_RESPONSE)
STALE_GAP_S = 1.5  # pairs farther apart than this do not make one span


@dataclass(frozen=True)
class TelemetryFault:
    kind: str  # "gnss_jump" | "frozen_position" | "stale_log"
    start_s: float
    end_s: float
    detail: str
    action: str

    def note(self) -> str:
        return f"telemetry fault: {self.kind} at {self.start_s:.2f}-{self.end_s:.2f} s ({self.detail}): {self.action}"


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) index pairs of the True runs of ``mask``."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def detect_faults(
    poses: PoseSeries, max_speed_mps: float = MAX_SPEED_MPS, frozen_s: float = FROZEN_S
) -> list[TelemetryFault]:
    """The faults of a parsed flight log (at its own sample times), in time order."""
    ok = np.flatnonzero(np.isfinite(poses.lat_deg) & np.isfinite(poses.lon_deg))
    if len(ok) < 2:
        return []
    t = poses.t_ns[ok].astype(np.float64) / NS
    lat, lon = poses.lat_deg[ok], poses.lon_deg[ok]
    enu = LocalFrame(float(lat[0]), float(lon[0])).to_enu(lat, lon)
    step = np.hypot(*np.diff(enu[:, :2], axis=0).T)
    dt = np.diff(t)
    faults = []
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(dt > 0, step / dt, np.inf)
    for i in np.flatnonzero((speed > max_speed_mps) & (step > 0)):
        faults.append(
            TelemetryFault(
                "gnss_jump", float(t[i]), float(t[i + 1]), f"{step[i]:.1f} m in {dt[i]:.2f} s",
                "flagged; positions kept",
            )
        )
    same = (np.diff(lat) == 0) & (np.diff(lon) == 0)
    alt, yaw = poses.alt_rel_m[ok], poses.gimbal_yaw_deg[ok]
    for a, b in _runs(same):
        i0, i1 = a, b + 1
        if t[i1] - t[i0] < frozen_s:
            continue
        alts = alt[i0 : i1 + 1][np.isfinite(alt[i0 : i1 + 1])]
        d_alt = float(np.ptp(alts)) if len(alts) else 0.0
        yaws = np.unwrap(np.radians(yaw[i0 : i1 + 1][np.isfinite(yaw[i0 : i1 + 1])]))
        d_yaw = float(np.degrees(np.ptp(yaws))) if len(yaws) else 0.0
        if d_alt > FROZEN_CHANGE_M or d_yaw > FROZEN_CHANGE_DEG:
            faults.append(
                TelemetryFault(
                    "frozen_position", float(t[i0]), float(t[i1]),
                    f"same fix for {t[i1] - t[i0]:.1f} s, height changed {d_alt:.1f} m, gimbal yaw {d_yaw:.0f} deg",
                    "flagged; the frozen fix is used",
                )
            )
    return sorted(faults, key=lambda f: f.start_s)



def stale_log_faults(
    t0_ns: np.ndarray, t1_ns: np.ndarray, shift_px: np.ndarray, response: np.ndarray, logged_px: np.ndarray,
    frozen_s: float = FROZEN_S,
) -> list[TelemetryFault]:
    """Spans where the measured image shift ``shift_px (N, 2)`` of frame pairs ``(t0, t1)`` is clear while the
    log's poses predict almost none (``logged_px (N, 2)``): ``stale_log`` faults, pairs in time order."""
    order = np.argsort(t0_ns, kind="stable")
    t0, t1 = t0_ns[order] / NS, t1_ns[order] / NS
    moved = np.hypot(*shift_px[order].T) >= STALE_IMAGE_SHIFT_PX
    with np.errstate(invalid="ignore"):
        still = np.hypot(*logged_px[order].T) < STALE_LOG_SHIFT_PX
    stale = moved & still & (response[order] >= STALE_RESPONSE)
    faults = []
    for a, b in _runs(stale):
        breaks = np.flatnonzero(np.diff(t0[a : b + 1]) > STALE_GAP_S)  # split a run at gaps between pairs
        for lo, hi in zip(np.r_[a, a + breaks + 1], np.r_[a + breaks, b], strict=True):
            if t1[hi] - t0[lo] < frozen_s:
                continue
            shift = float(np.median(np.hypot(*shift_px[order][lo : hi + 1].T)))
            faults.append(
                TelemetryFault(
                    "stale_log", float(t0[lo]), float(t1[hi]),
                    f"the image moved {shift:.1f} px per {t1[lo] - t0[lo]:.1f} s while the log's poses did not move",
                    "flagged; the stale poses are used (geolocation in the span is unreliable)",
                )
            )
    return faults

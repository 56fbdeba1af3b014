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

Not detected yet: a frozen position while only the image moves.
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


@dataclass(frozen=True)
class TelemetryFault:
    kind: str  # "gnss_jump" | "frozen_position"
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


"""A whole-flight log (the aircraft's CSV) and a video's SRT of the same flight: per field, the better source.

``[telemetry] flight_log = "FLIGHT.csv"`` names the aircraft's own log; each video's log (its SRT) is combined
with it:

* **clock**: the flight log's clock is found by matching its track to the SRT's (the offset whose median
  horizontal distance between the two tracks is least, searched over the flight log's whole span at
  ``COARSE_STEP_S``, refined at ``FINE_STEP_S``), so a flight log on its own clock needs no configuration;
* **position** (lat, lon, absolute altitude): the source with fewer faults (:func:`detect_faults`: jumps,
  frozen fixes) over the video's span, then the higher sample rate;
* **gimbal angles**: the SRT where it has them (recorded with the video), else the flight log;
* **aircraft attitude**: the source that has it;
* **height above take-off**: the flight log's (the aircraft's barometric height over its take-off point),
  else the SRT's.

Where the chosen source has no value (a flight log that starts after the video), the other source's is used.

The combined series has the position source's sample times within the SRT's span, on the SRT's clock (so
``time_offset_s`` keeps its meaning); fields from the other source are interpolated there (yaw on the circle).
Which source gave which field, the clock offset and the track mismatch go to run.json's telemetry report.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

import numpy as np

from analyzer.errors import TelemetryError
from analyzer.geo.local import LocalFrame
from analyzer.records import ANGLE_FIELDS, PoseSeries

log = logging.getLogger(__name__)

COARSE_STEP_S = 0.5
FINE_STEP_S = 0.02
MATCH_SAMPLES = 200  # SRT samples the clock search compares (evenly spread)
MAX_MISMATCH_M = 20.0  # a median track distance above this: not the same flight
NS = 1_000_000_000
AIRCRAFT = ("aircraft_roll_deg", "aircraft_pitch_deg", "aircraft_yaw_deg")
GIMBAL = ("gimbal_roll_deg", "gimbal_pitch_deg", "gimbal_yaw_deg")
POSITION = ("lat_deg", "lon_deg", "alt_msl_m")


def _track_distance(srt: PoseSeries, flight: PoseSeries, offsets_s: np.ndarray) -> np.ndarray:
    """Median horizontal distance (m) between the SRT's track and the flight log's at each clock offset
    (SRT time = flight-log time + offset); ``inf`` where fewer than half the samples overlap."""
    ok_s = np.flatnonzero(np.isfinite(srt.lat_deg) & np.isfinite(srt.lon_deg))
    ok_f = np.isfinite(flight.lat_deg) & np.isfinite(flight.lon_deg)
    pick = ok_s[np.linspace(0, len(ok_s) - 1, min(MATCH_SAMPLES, len(ok_s))).round().astype(int)]
    local = LocalFrame(float(srt.lat_deg[pick[0]]), float(srt.lon_deg[pick[0]]))
    s_en = local.to_enu(srt.lat_deg[pick], srt.lon_deg[pick])[:, :2]
    f_en = local.to_enu(flight.lat_deg[ok_f], flight.lon_deg[ok_f])[:, :2]
    f_t = flight.t_ns[ok_f].astype(np.float64) / NS
    query = srt.t_ns[pick].astype(np.float64)[None, :] / NS - offsets_s[:, None]  # (K, M) flight-log times
    inside = (query >= f_t[0]) & (query <= f_t[-1])
    e = np.interp(query, f_t, f_en[:, 0])
    n = np.interp(query, f_t, f_en[:, 1])
    d = np.hypot(e - s_en[None, :, 0], n - s_en[None, :, 1])
    d[~inside] = np.nan
    with np.errstate(all="ignore"):
        med = np.nanmedian(np.where(inside.any(axis=1)[:, None], d, 0.0), axis=1)
    med[inside.mean(axis=1) < 0.5] = np.inf
    return med


def clock_offset(srt: PoseSeries, flight: PoseSeries) -> tuple[float, float]:
    """``(offset_s, median track distance m)``: SRT time = flight-log time + offset."""
    lo = (int(srt.t_ns[0]) - int(flight.t_ns[-1])) / NS
    hi = (int(srt.t_ns[-1]) - int(flight.t_ns[0])) / NS
    coarse = np.arange(lo, hi + COARSE_STEP_S, COARSE_STEP_S)
    dist = _track_distance(srt, flight, coarse)
    best = float(coarse[int(np.argmin(dist))])
    fine = np.arange(best - COARSE_STEP_S, best + COARSE_STEP_S + FINE_STEP_S / 2, FINE_STEP_S)
    dist = _track_distance(srt, flight, fine)
    i = int(np.argmin(dist))
    return float(fine[i]), float(dist[i])


def _rate_hz(series: PoseSeries, span_ns: tuple[int, int]) -> float:
    inside = (series.t_ns >= span_ns[0]) & (series.t_ns <= span_ns[1]) & np.isfinite(series.lat_deg)
    return float(inside.sum()) / max((span_ns[1] - span_ns[0]) / NS, 1e-9)


def _faults_in(series: PoseSeries, span_ns: tuple[int, int]) -> int:
    from analyzer.telemetry.faults import detect_faults

    inside = (series.t_ns >= span_ns[0]) & (series.t_ns <= span_ns[1])
    return len(detect_faults(series.select(inside))) if inside.sum() >= 2 else 0


def _resampled(series: PoseSeries, t_ns: np.ndarray) -> dict[str, np.ndarray]:
    """Each field of ``series`` linearly interpolated at ``t_ns`` (same clock; yaw on the circle; NaN outside)."""
    out = {}
    t = series.t_ns.astype(np.float64)
    for name in (*POSITION, "alt_rel_m", *ANGLE_FIELDS):
        values = getattr(series, name)
        ok = np.isfinite(values)
        if ok.sum() < 2:
            out[name] = np.full(len(t_ns), np.nan)
            continue
        v = np.unwrap(values[ok], period=360.0) if name.endswith("yaw_deg") else values[ok]
        r = np.interp(t_ns.astype(np.float64), t[ok], v, left=np.nan, right=np.nan)
        out[name] = (r + 180.0) % 360.0 - 180.0 if name.endswith("yaw_deg") else r
    return out


def combine_logs(srt: PoseSeries, flight: PoseSeries) -> PoseSeries:
    """The per-field combination of a video's ``srt`` and the whole-flight log ``flight`` (module docstring);
    ``meta["combined"]`` says which source gave which field. TelemetryError when the tracks do not match."""
    offset_s, mismatch_m = clock_offset(srt, flight)
    if not mismatch_m <= MAX_MISMATCH_M:
        raise TelemetryError(
            flight.source,
            f"its track does not match {srt.source} at any clock offset (median {mismatch_m:.0f} m apart)",
        )
    shifted = dataclasses.replace(flight, t_ns=flight.t_ns + round(offset_s * NS))  # on the SRT's clock
    span = (int(srt.t_ns[0]), int(srt.t_ns[-1]))
    logs = {"srt": srt, "flight_log": shifted}
    score = {k: (_faults_in(s, span), -_rate_hz(s, span)) for k, s in logs.items()}
    position = min(logs, key=lambda k: score[k])
    base = logs[position]
    i0 = max(int(np.searchsorted(base.t_ns, span[0], "right")) - 1, 0)  # one sample past each end of the span
    i1 = min(int(np.searchsorted(base.t_ns, span[1], "left")) + 1, len(base))
    t = base.t_ns[i0:i1]
    fields = {k: _resampled(s, t) for k, s in logs.items()}

    def having(names: tuple[str, ...], order: tuple[str, str]) -> str:
        return next((k for k in order if np.isfinite(fields[k][names[-1]]).any()), order[0])

    choice = {
        "position": position,
        "gimbal": having(GIMBAL, ("srt", "flight_log")),
        "aircraft_attitude": having(AIRCRAFT, ("flight_log", "srt")),
        "height_above_takeoff": having(("alt_rel_m",), ("flight_log", "srt")),
    }
    groups = {"position": POSITION, "gimbal": GIMBAL, "aircraft_attitude": AIRCRAFT,
              "height_above_takeoff": ("alt_rel_m",)}  # fmt: skip
    other = {"srt": "flight_log", "flight_log": "srt"}
    columns = {  # where the chosen source has no value (outside its span), the other's
        name: np.where(np.isfinite(fields[choice[g]][name]), fields[choice[g]][name], fields[other[choice[g]]][name])
        for g, names in groups.items()
        for name in names
    }
    gimbal_frame = logs[choice["gimbal"]].gimbal_frame
    scalars = {k: v for k, v in srt.meta.items() if not isinstance(v, np.ndarray)}  # per-sample arrays: SRT rows
    meta = scalars | {
        "combined": {
            "sources": {"srt": str(srt.source), "flight_log": str(flight.source)},
            "fields": choice,
            "flight_log_clock_offset_s": round(offset_s, 3),
            "track_mismatch_m": round(mismatch_m, 3),
            "faults": {k: v[0] for k, v in score.items()},
            "rate_hz": {k: round(-v[1], 2) for k, v in score.items()},
        }
    }
    home = (srt.home_lat_deg, srt.home_lon_deg)
    if not np.isfinite(home[0]):
        home = (flight.home_lat_deg, flight.home_lon_deg)
    return PoseSeries.from_columns(
        t, **columns, gimbal_frame=gimbal_frame, home_lat_deg=home[0], home_lon_deg=home[1],
        source=srt.source, format=srt.format, meta=meta,
    )


def combined_note(meta: dict[str, Any]) -> str:
    c = meta["combined"]
    fields = ", ".join(f"{k} from the {v.replace('_', ' ')}" for k, v in c["fields"].items())
    return (
        f"telemetry: {c['sources']['srt']} combined with the flight log {c['sources']['flight_log']} "
        f"(its clock {c['flight_log_clock_offset_s']:+.2f} s, tracks {c['track_mismatch_m']:.2f} m apart): {fields}"
    )

"""Checks on a parsed flight log's values, the same for every format (``load_flight_log`` runs them).

* Latitude within -90..90 and longitude within -180..180 where given (NaN: no fix), the HOME point likewise.
* No pose field is ±inf (NaN means missing; an infinite value is a broken sample).
* At least one sample has a position.
* A height above take-off: ``alt_rel_m``, else ``alt_msl_m`` minus the first sample's (with a warning, as a
  bag without a height topic does); a log with neither cannot place the camera's ground footprint.

A refusal is a TelemetryError naming the file and the first bad sample: ``file:line`` where the parser kept
line numbers, else the sample's log time.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from analyzer.errors import TelemetryError
from analyzer.records import POSE_FIELDS, PoseSeries
from analyzer.telemetry.timeparse import NS_PER_S

log = logging.getLogger(__name__)

# field -> (what a message calls it, lowest, highest)
RANGES_DEG = {"lat_deg": ("latitude", -90.0, 90.0), "lon_deg": ("longitude", -180.0, 180.0)}
LABELS = {
    "lat_deg": "latitude",
    "lon_deg": "longitude",
    "alt_rel_m": "altitude above take-off (alt_rel_m)",
    "alt_msl_m": "altitude above sea level (alt_msl_m)",
}


def sample_where(series: PoseSeries, i: int) -> tuple[str, str]:
    """(location, problem prefix) of sample ``i``: ``file:line`` and no prefix where the parser kept line
    numbers, else the file and ``"sample at log time … s: "``."""
    lines = series.meta.get("lines")
    if lines is not None and len(lines) == len(series):
        return f"{series.source}:{int(lines[i])}", ""
    return series.source or "flight log", f"sample at log time {series.t_ns[i] / NS_PER_S:.3f} s: "


def _first_bad(series: PoseSeries) -> tuple[int, str] | None:
    """The earliest sample (in file order) with an out-of-range or infinite value, and its problem."""
    problems: list[tuple[int, str]] = []
    for name, (label, low, high) in RANGES_DEG.items():
        values = getattr(series, name)
        bad = np.flatnonzero(~np.isnan(values) & ((values < low) | (values > high)))
        if len(bad):
            i = int(bad[0])
            problems.append((i, f"{label} {values[i]:g} is outside {low:g}..{high:g}"))
    for name in POSE_FIELDS:
        if name in RANGES_DEG:
            continue
        values = getattr(series, name)
        bad = np.flatnonzero(np.isinf(values))
        if len(bad):
            i = int(bad[0])
            label = LABELS.get(name, name)
            problems.append((i, f"{label} is {values[i]:g}, not a finite number (a missing value is NaN/empty)"))
    return min(problems) if problems else None


def _check_home(series: PoseSeries) -> None:
    for label, value, (_, low, high) in (
        ("HOME latitude", series.home_lat_deg, RANGES_DEG["lat_deg"]),
        ("HOME longitude", series.home_lon_deg, RANGES_DEG["lon_deg"]),
    ):
        if not np.isnan(value) and not low <= value <= high:
            raise TelemetryError(series.source or "flight log", f"{label} {value:g} is outside {low:g}..{high:g}")


def _with_height(series: PoseSeries) -> PoseSeries:
    """The series with a height above take-off, derived from ``alt_msl_m`` where the log has only that."""
    if series.has("alt_rel_m"):
        return series
    if not series.has("alt_msl_m"):
        raise TelemetryError(
            series.source or "flight log",
            "the log has no altitude (neither above take-off nor above sea level), so the camera's ground "
            "footprint cannot be computed",
        )
    msl = series.alt_msl_m
    first = int(np.flatnonzero(np.isfinite(msl))[0])
    log.warning(
        "%s: no height above take-off; using the altitude above sea level minus the first sample's (%.1f m "
        "at log time %.3f s): wrong if the log starts in flight",
        series.source,
        msl[first],
        series.t_ns[first] / NS_PER_S,
    )
    return replace(series, alt_rel_m=msl - msl[first])


def check_values(series: PoseSeries) -> PoseSeries:
    """Refuse impossible values and a log without position or altitude (TelemetryError naming the file and
    the first bad sample); returns the series, with ``alt_rel_m`` derived from ``alt_msl_m`` if need be."""
    bad = _first_bad(series)
    if bad is not None:
        i, problem = bad
        location, prefix = sample_where(series, i)
        raise TelemetryError(location, prefix + problem)
    _check_home(series)
    if not (np.isfinite(series.lat_deg) & np.isfinite(series.lon_deg)).any():
        raise TelemetryError(
            series.source or "flight log", "no sample of the log has a valid GNSS position (latitude/longitude)"
        )
    return _with_height(series)

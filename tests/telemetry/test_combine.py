"""A video's SRT and the aircraft's whole-flight CSV: the flight log's clock found from the tracks, and per
field the better source (position: fewer faults, then rate; gimbal: the SRT; height: the flight log)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analyzer.errors import TelemetryError
from analyzer.geo.local import LocalFrame
from analyzer.records import PoseSeries
from analyzer.telemetry.combine import combine_logs

NS = 1_000_000_000
LOCAL = LocalFrame(46.5, 8.0)
CLOCK_S = -30.0  # SRT time = flight-log time + this


def _track(t_s: np.ndarray) -> np.ndarray:
    """East, north (m) of a flight that turns: 5 m/s east, then north."""
    east = np.where(t_s < 60, 5 * t_s, 300.0)
    north = np.where(t_s < 60, 0.0, 5 * (t_s - 60))
    return np.column_stack([east, north + 3 * np.sin(t_s / 7)])


def _srt(jump_at_s: float | None = None) -> PoseSeries:
    t = np.arange(20.0, 80.0, 1 / 30)  # the video: 60 s at 30 Hz
    en = _track(t)
    if jump_at_s is not None:
        en[np.argmin(np.abs(t - jump_at_s))] += 300.0  # a stale coordinate
    lat, lon, _ = LOCAL.to_wgs84(en[:, 0], en[:, 1]).T
    n = len(t)
    return PoseSeries.from_columns(
        np.round(t * NS).astype(np.int64), lat_deg=lat, lon_deg=lon, alt_rel_m=np.full(n, 55.0),  # wrong by 5 m
        alt_msl_m=np.full(n, 2050.0), gimbal_pitch_deg=np.full(n, -70.0), gimbal_yaw_deg=np.full(n, 91.0),
        gimbal_roll_deg=np.zeros(n), source="v.SRT", format="dji-srt",
    )  # fmt: skip


def _flight() -> PoseSeries:
    t = np.arange(0.0, 120.0, 0.1)  # the whole flight at 10 Hz, on its own clock
    en = _track(t + CLOCK_S)
    lat, lon, _ = LOCAL.to_wgs84(en[:, 0], en[:, 1]).T
    n = len(t)
    return PoseSeries.from_columns(
        np.round(t * NS).astype(np.int64), lat_deg=lat, lon_deg=lon, alt_rel_m=np.full(n, 50.0),
        alt_msl_m=np.full(n, 2050.0), aircraft_yaw_deg=np.full(n, 179.0), aircraft_pitch_deg=np.full(n, -5.0),
        aircraft_roll_deg=np.zeros(n), gimbal_yaw_deg=np.full(n, 85.0), gimbal_pitch_deg=np.full(n, -60.0),
        gimbal_roll_deg=np.zeros(n), source="flight.csv", format="csv",
    )  # fmt: skip


def test_the_clock_is_found_and_each_field_comes_from_its_better_source() -> None:
    out = combine_logs(_srt(), _flight())
    c = out.meta["combined"]
    assert c["flight_log_clock_offset_s"] == pytest.approx(CLOCK_S, abs=0.05) and c["track_mismatch_m"] < 0.5
    assert c["fields"] == {
        "position": "srt", "gimbal": "srt", "aircraft_attitude": "flight_log", "height_above_takeoff": "flight_log"
    }  # fmt: skip
    assert c["rate_hz"]["srt"] > c["rate_hz"]["flight_log"] and c["faults"] == {"srt": 0, "flight_log": 0}
    inside = (out.t_ns >= 20 * NS) & (out.t_ns <= 79.9 * NS)
    np.testing.assert_allclose(out.alt_rel_m[inside], 50.0)  # the flight log's height
    np.testing.assert_allclose(out.gimbal_yaw_deg[inside], 91.0)  # the SRT's gimbal
    np.testing.assert_allclose(out.aircraft_yaw_deg[inside], 179.0, atol=1e-9)
    assert out.t_ns[0] == _srt().t_ns[0]  # on the SRT's clock


def test_an_srt_with_a_stale_coordinate_gives_its_position_to_the_flight_log() -> None:
    out = combine_logs(_srt(jump_at_s=50.0), _flight())
    c = out.meta["combined"]
    assert c["fields"]["position"] == "flight_log" and c["faults"]["srt"] >= 1
    en = LOCAL.to_enu(out.lat_deg, out.lon_deg)[:, :2]
    t_s = out.t_ns / NS
    inside = (t_s >= 20) & (t_s <= 79.9)
    assert np.abs(en[inside] - _track(t_s[inside])).max() < 0.2  # no jump: the flight log's track
    assert np.median(np.diff(out.t_ns)) == pytest.approx(0.1 * NS, rel=1e-3)  # on its 10 Hz samples


def test_a_flight_log_of_another_flight_is_refused() -> None:
    other = _flight()
    far = PoseSeries.from_columns(
        other.t_ns, **{n: getattr(other, n) for n in ("alt_rel_m", "alt_msl_m")},
        lat_deg=other.lat_deg + 0.01, lon_deg=other.lon_deg, source="other.csv",
    )  # fmt: skip
    with pytest.raises(TelemetryError, match="other.csv: its track does not match v.SRT"):
        combine_logs(_srt(), far)


def test_telemetry_flight_log_combines_in_the_pipelines_telemetry_report(tmp_path: Path) -> None:
    from analyzer.cameras import resolve_camera
    from analyzer.telemetry.checks import telemetry_report
    from analyzer.telemetry.params import TelemetryParams

    f = _flight()
    rows = ["time_s,lat_deg,lon_deg,alt_rel_m,aircraft_yaw_deg"] + [
        f"{t / NS:.3f},{a:.9f},{b:.9f},{h:.2f},{y:.1f}"
        for t, a, b, h, y in zip(f.t_ns, f.lat_deg, f.lon_deg, f.alt_rel_m, f.aircraft_yaw_deg, strict=True)
    ]
    (tmp_path / "flight.csv").write_text("\n".join(rows) + "\n")
    cfg = TelemetryParams.from_table({"flight_log": str(tmp_path / "flight.csv"), "yaw_bias": "off"})
    srt = _srt()
    used, report, notes = telemetry_report(srt, None, srt.t_ns, cfg, resolve_camera("dji-h20t", 640, 512))
    assert report["combined"]["fields"]["height_above_takeoff"] == "flight_log"
    assert report["combined"]["sources"]["flight_log"].endswith("flight.csv")
    assert any("combined with the flight log" in n for n in notes)
    assert np.nanmedian(used.alt_rel_m) == pytest.approx(50.0)

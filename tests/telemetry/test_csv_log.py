"""Generic CSV and DJI flight-record CSV logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analyzer.errors import ConfigError, TelemetryError
from analyzer.telemetry import load_flight_log


def write(tmp_path: Path, text: str, name: str = "log.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_canonical_columns(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "time_s,lat_deg,lon_deg,alt_rel_m,alt_msl_m,gimbal_pitch_deg,gimbal_yaw_deg,"
        "gimbal_roll_deg,aircraft_yaw_deg\n"
        "0.0,47.0,8.0,50.0,600.0,-90,10,0,12\n0.5,47.1,8.1,51.0,601.0,-80,20,0,13\n",
    )
    s = load_flight_log(path, {})
    assert list(s.t_ns) == [0, 500_000_000]
    assert list(s.lat_deg) == [47.0, 47.1] and list(s.alt_msl_m) == [600.0, 601.0]
    assert list(s.gimbal_pitch_deg) == [-90.0, -80.0] and s.aircraft_yaw_deg[1] == 13.0
    assert np.isnan(s.aircraft_roll_deg).all()
    assert s.format == "csv" and s.meta["lines"].tolist() == [2, 3]


def test_aliases_are_case_insensitive_and_units_convert(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "Time (ms);Latitude;LONGITUDE;Height [ft];Gimbal Pitch(rad)\n"
        "0;47;8;100;-1.5707963267948966\n1000;47.001;8.001;200;0\n",
    )
    s = load_flight_log(path, {})
    assert list(s.t_ns) == [0, 1_000_000_000]
    assert s.alt_rel_m == pytest.approx([30.48, 60.96])
    assert s.gimbal_pitch_deg == pytest.approx([-90.0, 0.0])


def test_column_mapping_overrides(tmp_path: Path) -> None:
    path = write(tmp_path, "secs,GPS Lat,GPS Lon,latitude,Baro\n0,47,8,1,10\n1,47.5,8.5,1,11\n")
    params = {
        "csv": {
            "columns": {"time_s": "secs", "lat_deg": "GPS Lat", "lon_deg": "GPS Lon", "alt_rel_m": "baro"}
        }
    }
    s = load_flight_log(path, params)
    assert list(s.lat_deg) == [47.0, 47.5] and list(s.alt_rel_m) == [10.0, 11.0]
    with pytest.raises(TelemetryError, match="'nope'"):
        load_flight_log(path, {"csv": {"columns": {"lat_deg": "nope"}}})
    with pytest.raises(ConfigError) as err:
        load_flight_log(path, {"csv": {"columns": {"latitude": "GPS Lat"}}})
    assert err.value.key == "telemetry.csv.columns.latitude"


def test_missing_required_column_names_file_and_column(tmp_path: Path) -> None:
    path = write(tmp_path, "time_s,lat_deg,alt_rel_m\n0,47,10\n")
    with pytest.raises(TelemetryError) as err:
        load_flight_log(path, {})
    assert err.value.location == str(path) and "lon_deg" in err.value.problem
    path = write(tmp_path, "lat,lon,alt\n47,8,10\n", "b.csv")
    with pytest.raises(TelemetryError, match="time_s or timestamp"):
        load_flight_log(path, {})


def test_bad_number_names_the_line(tmp_path: Path) -> None:
    path = write(tmp_path, "time_s,lat,lon,alt\n0,47,8,10\n1,47,eight,10\n")
    with pytest.raises(TelemetryError) as err:
        load_flight_log(path, {})
    assert err.value.location == f"{path}:3" and "'eight'" in err.value.problem


def test_timestamps_relative_to_first_row_or_video_start(tmp_path: Path) -> None:
    path = write(
        tmp_path, "timestamp,lat,lon,alt\n2024-05-01T10:00:00Z,47,8,10\n2024-05-01T10:00:01.5Z,47,8,11\n"
    )
    s = load_flight_log(path, {})
    assert list(s.t_ns) == [0, 1_500_000_000]
    s = load_flight_log(path, {"video_start": "2024-05-01T09:59:58+00:00"})
    assert list(s.t_ns) == [2_000_000_000, 3_500_000_000]
    with pytest.raises(ConfigError):
        load_flight_log(path, {"video_start": "yesterday"})


def test_airdata_export_feet_and_recording_start(tmp_path: Path) -> None:
    header = (
        "time(millisecond),datetime(utc),latitude,longitude,height_above_takeoff(feet),"
        "altitude_above_seaLevel(feet),speed(mph), compass_heading(degrees), pitch(degrees), roll(degrees),"
        "isVideo,gimbal_heading(degrees),gimbal_pitch(degrees),gimbal_roll(degrees)\n"
    )
    rows = "".join(
        f"{t},2019-07-18 17:06:{21 + t // 1000:02d},43.5,-79.6,{10 * k},{300 + 10 * k},5,{90 + k},-5,1,"
        f"{1 if k >= 2 else 0},{91 + k},-90,0\n"
        for k, t in enumerate(range(0, 4000, 500))
    )
    path = write(tmp_path, header + rows, "Flight.csv")
    s = load_flight_log(path, {})
    assert s.format == "airdata"
    assert s.alt_rel_m[1] == pytest.approx(10 * 0.3048) and s.alt_msl_m[0] == pytest.approx(300 * 0.3048)
    assert s.aircraft_yaw_deg[2] == 92 and s.aircraft_pitch_deg[0] == -5 and s.gimbal_yaw_deg[0] == 91
    assert s.t_ns[1] == 500_000_000  # the millisecond clock, not the whole-second datetime
    assert s.meta["video_recording_starts_s"] == [1.0]


def test_dji_flight_record_export_with_dotted_names(tmp_path: Path) -> None:
    """PhantomHelp/FlightRecord-style headers: OSD./GIMBAL./CAMERA. prefixes, a unit-less and a unit column
    of the same name (the one with a known unit wins; "[360]" yaw is not taken)."""
    header = (
        "CUSTOM.updateTime [local],OSD.flyTime,OSD.flyTime [s],OSD.latitude,OSD.longitude,"
        "OSD.height [ft],OSD.altitude [ft],OSD.pitch,OSD.roll,OSD.yaw,OSD.yaw [360],GIMBAL.pitch,"
        "GIMBAL.roll,GIMBAL.yaw,GIMBAL.yaw [360],CAMERA.isVideo\n"
    )
    rows = "".join(
        f"10:00:0{k}.{k}00,0m {k}.0s,{k * 0.5},46.5{k},7.5,{100 + k},{1500 + k},-3,1,-170,190,-90,0,-169,191,"
        f"{'True' if k >= 2 else 'False'}\n"
        for k in range(4)
    )
    path = write(tmp_path, header + rows, "DJIFlightRecord.csv")
    s = load_flight_log(path, {})
    assert s.format == "airdata" and list(s.t_ns) == [0, 500_000_000, 1_000_000_000, 1_500_000_000]
    assert s.alt_rel_m[1] == pytest.approx(101 * 0.3048) and s.alt_msl_m[0] == pytest.approx(1500 * 0.3048)
    assert s.aircraft_yaw_deg[0] == -170 and s.gimbal_yaw_deg[0] == -169 and s.gimbal_pitch_deg[0] == -90
    assert s.lat_deg[3] == pytest.approx(46.53)
    assert s.meta["video_recording_starts_s"] == [1.0]


def test_bad_number_message_has_no_numpy_repr_and_the_right_line(tmp_path: Path) -> None:
    path = write(tmp_path, "time_s,lat_deg,lon_deg,alt_rel_m\n0,47,8,10\n\n1,47,abc,10\n")
    with pytest.raises(TelemetryError) as err:
        load_flight_log(path, {})
    assert str(err.value) == f"{path}:4: column 'lon_deg': 'abc' is not a number"

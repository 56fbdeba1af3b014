"""The value checks every flight log goes through after parsing (analyzer.telemetry.validate)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from analyzer.errors import InputError, TelemetryError
from analyzer.records import PoseSeries
from analyzer.telemetry import load_flight_log
from analyzer.telemetry.validate import check_values

S = 1_000_000_000
HEADER = "time_s,lat_deg,lon_deg,alt_rel_m,alt_msl_m\n"


def csv_log(tmp_path: Path, rows: list[str], header: str = HEADER) -> Path:
    path = tmp_path / "flight.csv"
    path.write_text(header + "".join(r + "\n" for r in rows))
    return path


def good_rows(n: int = 5) -> list[str]:
    return [f"{k * 0.5},47.0,8.0,50.0,600.0" for k in range(n)]


@pytest.mark.parametrize(
    ("row", "problem"),
    [
        ("1.5,200,8.0,50.0,600.0", "latitude 200 is outside -90..90"),
        ("1.5,47.0,400,50.0,600.0", "longitude 400 is outside -180..180"),
        ("1.5,-inf,8.0,50.0,600.0", "latitude -inf is outside -90..90"),
    ],
)
def test_out_of_range_coordinate_names_file_and_line(tmp_path: Path, row: str, problem: str) -> None:
    rows = good_rows()
    rows[3] = row  # line 5: the header is line 1
    with pytest.raises(InputError) as err:
        load_flight_log(csv_log(tmp_path, rows), {})
    assert err.value.location == f"{tmp_path / 'flight.csv'}:5"
    assert err.value.problem == problem


def test_every_row_out_of_range_names_the_first(tmp_path: Path) -> None:
    rows = [f"{k * 0.5},200,8.0,50.0,600.0" for k in range(5)]
    with pytest.raises(TelemetryError) as err:
        load_flight_log(csv_log(tmp_path, rows), {})
    assert str(err.value) == f"{tmp_path / 'flight.csv'}:2: latitude 200 is outside -90..90"


def test_infinite_altitude_is_refused_nan_is_missing(tmp_path: Path) -> None:
    rows = good_rows()
    rows[1] = "0.5,47.0,8.0,,600.0"  # empty: missing, fine
    assert np.isnan(load_flight_log(csv_log(tmp_path, rows), {}).alt_rel_m[1])
    rows[2] = "1.0,47.0,8.0,50.0,-inf"
    with pytest.raises(TelemetryError) as err:
        load_flight_log(csv_log(tmp_path, rows), {})
    assert err.value.location.endswith("flight.csv:4")
    assert "altitude above sea level (alt_msl_m) is -inf" in err.value.problem


def test_srt_out_of_range_names_the_cue_line(tmp_path: Path) -> None:
    path = tmp_path / "x.SRT"
    path.write_text(
        "1\n00:00:00,000 --> 00:00:01,000\nGPS(8.0,47.0,12) BAROMETER:3.0\n\n"
        "2\n00:00:01,000 --> 00:00:02,000\nGPS(400.0,47.0,12) BAROMETER:3.0\n"
    )
    with pytest.raises(TelemetryError) as err:
        load_flight_log(path, {})
    assert str(err.value) == f"{path}:5: longitude 400 is outside -180..180"


def test_without_line_numbers_the_sample_time_is_named() -> None:
    series = PoseSeries.from_columns(
        np.array([0, S, 2 * S]), lat_deg=[47, 47, 95.5], lon_deg=[8, 8, 8], alt_rel_m=[1, 2, 3], source="f.bag"
    )
    with pytest.raises(TelemetryError) as err:
        check_values(series)
    assert str(err.value) == "f.bag: sample at log time 2.000 s: latitude 95.5 is outside -90..90"


def test_no_altitude_at_all_is_refused(tmp_path: Path) -> None:
    rows = [f"{k * 0.5},47.0,8.0,," for k in range(5)]
    path = csv_log(tmp_path, rows)
    with pytest.raises(TelemetryError) as err:
        load_flight_log(path, {})
    assert err.value.location == str(path)
    assert "no altitude (neither above take-off nor above sea level)" in err.value.problem
    assert "ground footprint" in err.value.problem


def test_srt_with_only_latitude_longitude_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "mavic2.SRT"  # the mavic_2_style cues: no timing line, no height
    path.write_text(
        "1\n2017.08.05 14:11:51,393,525,393,525\n[latitude : -20.2533] [longtitude : 149.0251] [iso : 100]\n\n"
        "2\n2017.08.05 14:11:52,393,525\n[latitude : -20.2533] [longtitude : 149.0251] [iso : 100]\n"
    )
    with pytest.raises(TelemetryError) as err:
        load_flight_log(path, {})
    assert err.value.location == str(path) and "no altitude" in err.value.problem


def test_height_above_take_off_derived_from_msl(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    rows = [f"{k * 0.5},47.0,8.0,,{600 + k}" for k in range(5)]
    with caplog.at_level(logging.WARNING, logger="analyzer.telemetry"):
        s = load_flight_log(csv_log(tmp_path, rows), {})
    assert list(s.alt_rel_m) == [0, 1, 2, 3, 4] and list(s.alt_msl_m) == [600, 601, 602, 603, 604]
    assert "no height above take-off" in caplog.text


def test_log_without_any_fix_is_refused(tmp_path: Path) -> None:
    rows = [f"{k * 0.5},,,50.0," for k in range(5)]
    with pytest.raises(TelemetryError) as err:
        load_flight_log(csv_log(tmp_path, rows), {})
    assert "no sample of the log has a valid GNSS position" in err.value.problem

"""The pipeline parses a flight log once for the mission frame and the first video's preparation."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from analyzer.config import load_pipeline
from analyzer.mission import Sortie
from analyzer.pipeline import flight_log_of

DATA = Path(__file__).resolve().parent / "data" / "dji-srt"


def test_the_same_log_file_and_table_is_parsed_once_and_a_changed_one_again(tmp_path: Path) -> None:
    log = tmp_path / "flight.SRT"
    log.write_bytes((DATA / "p4_rtk.SRT").read_bytes())
    sortie = Sortie(tmp_path / "flight.mp4", log)
    telemetry = load_pipeline("sar-default").params("telemetry")
    first, name = flight_log_of(sortie, None, telemetry)
    assert name == str(log)
    assert flight_log_of(sortie, None, telemetry)[0] is first
    shifted = load_pipeline("sar-default", {"telemetry": {"time_offset_s": 1.0}}).params("telemetry")
    other = flight_log_of(sortie, None, shifted)[0]
    assert other is not first and np.array_equal(other.lat_deg, first.lat_deg, equal_nan=True)
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join(lines[: len(lines) // 2]))  # a rewritten file (new size and time) is parsed anew
    stat = log.stat()
    os.utime(log, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    assert len(flight_log_of(sortie, None, telemetry)[0]) < len(first)

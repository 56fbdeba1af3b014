"""A run parses each flight log once (the mission frame's parse of the first sortie's log is handed to that
video's preparation), and a second run in the same process still reports its own parse warnings."""

from __future__ import annotations

import json
from pathlib import Path

from mission_folders import two_sortie_mission

import analyzer.telemetry
from analyzer.cli import main


def test_each_log_is_parsed_once_per_run_and_every_run_reports_its_warnings(tmp_path, monkeypatch) -> None:
    folder = two_sortie_mission(tmp_path, 4.0, garbled_log="a")  # parse warnings in the first sortie's log
    parsed: list[str] = []
    load = analyzer.telemetry.load_flight_log

    def counting(path, *args, **kwargs):
        parsed.append(Path(path).name)
        return load(path, *args, **kwargs)

    monkeypatch.setattr(analyzer.telemetry, "load_flight_log", counting)
    pipeline = tmp_path / "no-clips.toml"
    pipeline.write_text("[output]\nclips = false\n")
    warnings = []
    for run in ("one", "two"):
        parsed.clear()
        assert main(["run", str(folder), "--out", str(tmp_path / run), "--pipeline", str(pipeline)]) == 0
        assert sorted(parsed) == ["a.SRT", "b.SRT"], parsed
        warnings.append(json.loads((tmp_path / run / "run.json").read_text())["warnings"])
    assert any("a.SRT" in w for w in warnings[0]), warnings[0]
    assert warnings[0] == warnings[1]

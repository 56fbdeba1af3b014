"""A run parses each flight log once (the mission frame's parse of the first sortie's log is handed to that
video's preparation), and a second run in the same process still reports its own parse warnings."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import analyzer.telemetry
from analyzer.cli import main
from analyzer.simulate import SimulationParams, simulate_mission


def test_each_log_is_parsed_once_per_run_and_every_run_reports_its_warnings(tmp_path, monkeypatch) -> None:
    folder = tmp_path / "mission"
    folder.mkdir()
    for name, seed in (("a", 5), ("b", 6)):
        one = tmp_path / name
        simulate_mission(one, SimulationParams(seed=seed, duration_s=4.0, fps=10.0), force=True)
        shutil.copy(one / "sortie.mp4", folder / f"{name}.mp4")
        shutil.copy(one / "sortie.SRT", folder / f"{name}.SRT")
    with (folder / "a.SRT").open("ab") as fh:
        fh.write(b"\n\xe9\n")  # parse warnings (Latin-1, a dropped cue) in the first sortie's log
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

"""The frame loop detects one frame ahead on a thread of its own (``[pipeline] detect_ahead``, on by default): the
run writes byte for byte what the plain loop writes, and the detector sees every analysed frame once, in order."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

import analyzer.pipeline as pipeline_module
from analyzer.cli import main
from analyzer.config import load_pipeline
from analyzer.simulate import SimulationParams, simulate_mission

DETECT = pipeline_module._detect_timed
TABLES = ("detections.parquet", "tracks.parquet", "reid.parquet", "candidates.csv", "candidates.geojson")


@pytest.fixture(scope="module")
def sortie(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ahead")
    simulate_mission(root / "m", SimulationParams(seed=5, duration_s=6.0, fps=30.0), force=True)
    return root / "m"


def _run(sortie: Path, out: Path, ahead: bool, calls: list[tuple[str, int]], monkeypatch: pytest.MonkeyPatch) -> None:
    def recording(detector, ctx):  # noqa: ANN001, ANN202
        calls.append((threading.current_thread().name, ctx.index))
        return DETECT(detector, ctx)

    monkeypatch.setattr(pipeline_module, "_detect_timed", recording)
    pipeline = out.parent / f"{out.name}.toml"  # sar-default at its 10 frames/s, no clips, detection ahead or not
    pipeline.write_text(
        f"[pipeline]\nanalysis_fps = 10.0\ndetect_ahead = {str(ahead).lower()}\n[output]\nclips = false\n"
    )
    assert load_pipeline(str(pipeline)).params("pipeline").detect_ahead is ahead
    args = ["-q", "run", str(sortie / "sortie.mp4"), "--out", str(out), "--pipeline", str(pipeline)]
    assert main(args) == 0


def test_detecting_ahead_writes_what_the_plain_loop_writes(
    sortie: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ahead_calls: list[tuple[str, int]] = []
    plain_calls: list[tuple[str, int]] = []
    _run(sortie, tmp_path / "ahead", True, ahead_calls, monkeypatch)
    _run(sortie, tmp_path / "plain", False, plain_calls, monkeypatch)
    main_thread = threading.main_thread().name
    assert ahead_calls and all(name.startswith("detect") for name, _ in ahead_calls)
    assert plain_calls and all(name == main_thread for name, _ in plain_calls)
    frames = [i for _, i in ahead_calls]
    assert frames == [i for _, i in plain_calls] == sorted(set(frames)) and frames[1] - frames[0] == 3
    for name in TABLES:
        assert (tmp_path / "ahead" / name).read_bytes() == (tmp_path / "plain" / name).read_bytes(), name
    assert len((tmp_path / "ahead" / "candidates.csv").read_text().splitlines()) > 1  # something was found

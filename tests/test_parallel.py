"""`run --workers N`: the videos of a mission analysed in parallel give the sequential run's outputs."""

from __future__ import annotations

import contextlib
import functools
import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mission_folders import two_sortie_mission

from analyzer import parallel
from analyzer.cli import main
from analyzer.reid.collector import CollectedDescriptors
from analyzer.report.sink import concat_parquet


@pytest.fixture(scope="module")
def mission(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two different short sorties (seeds 5 and 6) in one mission folder."""
    # warnings while b is analysed (Latin-1, a dropped cue): they must reach run.json
    return two_sortie_mission(tmp_path_factory.mktemp("parallel"), 8.0, garbled_log="b")


@contextlib.contextmanager
def _scheduler(name: str) -> Iterator[None]:
    """run_mission with ``--workers`` on Dask's ``name`` scheduler (the CLI always uses the default one)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(parallel, "analyze_in_parallel", functools.partial(parallel.analyze_in_parallel, scheduler=name))
        yield


@pytest.fixture(scope="module")
def runs(mission: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    root = tmp_path_factory.mktemp("runs")
    pipeline = root / "no-clips.toml"  # clips are tested in tests/report; thumbnails stay on
    pipeline.write_text("[output]\nclips = false\n")
    common = ["--pipeline", str(pipeline)]  # not -q: it would keep warnings out of run.json too
    assert main(["run", str(mission), "--out", str(root / "seq"), *common]) == 0
    assert main(["run", str(mission), "--out", str(root / "par"), "--workers", "2", *common]) == 0
    with _scheduler("processes"):
        assert main(["run", str(mission), "--out", str(root / "proc"), "--workers", "2", *common]) == 0
    return root / "seq", root / "par", root / "proc"


def test_parallel_run_writes_the_sequential_outputs(runs: tuple[Path, Path, Path]) -> None:
    seq, par, proc = runs
    for table in ("detections", "tracks", "telemetry"):
        a, b = pd.read_parquet(seq / f"{table}.parquet"), pd.read_parquet(par / f"{table}.parquet")
        assert len(a) and set(a["video"]) == {"a", "b"}
        pd.testing.assert_frame_equal(a, b)
        pd.testing.assert_frame_equal(a, pd.read_parquet(proc / f"{table}.parquet"))
    assert (seq / "candidates.csv").read_text() == (proc / "candidates.csv").read_text()
    warnings = json.loads((seq / "run.json").read_text())["warnings"]
    assert any("not UTF-8" in w for w in warnings)
    assert json.loads((proc / "run.json").read_text())["warnings"] == warnings  # back from the worker processes
    assert (seq / "candidates.csv").read_text() == (par / "candidates.csv").read_text()
    assert (seq / "candidates.geojson").read_text() == (par / "candidates.geojson").read_text()
    doc_seq, doc_par = (json.loads((d / "run.json").read_text()) for d in (seq, par))
    assert doc_par["videos"] == doc_seq["videos"]
    assert doc_par["reid"] == doc_seq["reid"]  # re-identification once, across both videos
    assert doc_par["warnings"] == doc_seq["warnings"]
    assert doc_par["stage_timings"]["frames"] == doc_seq["stage_timings"]["frames"]
    assert sorted(p.name for p in (par / "thumbs").iterdir()) == sorted(p.name for p in (seq / "thumbs").iterdir())
    assert not list(par.glob(".parts*")) and not list(par.parent.glob(".par.partial-*"))


def test_an_unreadable_video_is_one_error_naming_it(
    mission: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "mission"
    shutil.copytree(mission, broken)
    (broken / "b.mp4").write_bytes(b"not a video")
    out = tmp_path / "out"
    assert main(["-q", "run", str(broken), "--out", str(out), "--workers", "2"]) == 1
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("ERROR: ")]
    assert len(errors) == 1 and "b.mp4" in errors[0], errors
    assert not out.exists() and not list(tmp_path.glob(".out.partial-*"))


def test_workers_must_be_positive(tmp_path: Path) -> None:
    assert main(["-q", "run", str(tmp_path), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2


def test_concatenated_parts_keep_order_and_row_groups(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = pa.schema([pa.field("video", pa.string()), pa.field("frame", pa.int64())])
    parts = []
    for k, rows in enumerate((3, 0, 5)):
        path = tmp_path / f"p{k}.parquet"
        with pq.ParquetWriter(path, schema) as w:
            if rows:
                w.write_table(pa.table({"video": [f"v{k}"] * rows, "frame": list(range(rows))}, schema=schema))
        parts.append(path)
    concat_parquet(parts, tmp_path / "all.parquet")
    table = pq.read_table(tmp_path / "all.parquet")
    assert table.schema == schema and table["video"].to_pylist() == ["v0"] * 3 + ["v2"] * 5
    assert pq.ParquetFile(tmp_path / "all.parquet").num_row_groups == 2


def test_collected_descriptors_are_sorted_like_one_collector() -> None:
    d = np.ones((2, 3), np.float32)
    got = CollectedDescriptors([{("b", 1): d}, {("a", 2): d, ("a", 1): d}]).descriptors()
    assert list(got) == [("a", 1), ("a", 2), ("b", 1)]


def test_errors_come_back_from_a_worker_process_unchanged() -> None:
    import pickle

    from analyzer.errors import ConfigError, OutputError, TelemetryError, VideoError

    for error in (VideoError("b.mp4", "cannot be opened"), TelemetryError("b.SRT", "no cue"),
                  OutputError("out", "disk full"), ConfigError("detect.k", "unknown key", "p.toml")):  # fmt: skip
        back = pickle.loads(pickle.dumps(error))
        assert type(back) is type(error) and str(back) == str(error) and vars(back) == vars(error)


def test_a_failing_video_is_raised_once_every_other_video_has_ended(monkeypatch: pytest.MonkeyPatch) -> None:
    """The run removes its partial output when a video fails: no other video may still be writing into it."""
    import threading
    import time

    from analyzer.errors import VideoError

    ended: list[str] = []
    lock = threading.Lock()

    def analyze(name: str, seconds: float, fails: bool) -> str:
        time.sleep(seconds)
        with lock:
            ended.append(name)
        if fails:
            raise VideoError(name, "cannot be opened as video")
        return name

    monkeypatch.setattr(parallel, "analyze_sortie", analyze)
    tasks = [("a.mp4", 0.6, False), ("b.mp4", 0.0, True), ("c.mp4", 0.0, True)]
    with pytest.raises(VideoError, match="b.mp4"):  # the first failing video in the mission's order
        parallel.analyze_in_parallel(tasks, workers=3, scheduler="threads")
    assert sorted(ended) == ["a.mp4", "b.mp4", "c.mp4"]  # the slow video had ended before the error came back
    assert parallel.analyze_in_parallel([("a.mp4", 0.0, False)], 2, scheduler="threads") == ["a.mp4"]

"""`mission-analyzer batch`: the process pool and a real Dask LocalCluster give the sequential runs' outputs byte for
byte; a corrupt mission fails alone (exit 3); a SIGKILL mid-batch, then a rerun that finishes only what was left."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from analyzer.cli import main
from analyzer.cpu import compute_threads

from .conftest import GOOD, make_archive

VOLATILE = ("started_utc", "finished_utc", "elapsed_s", "command", "stage_timings", "mission_timings_s")
TIMED = ("report.html",)  # the run's report shows its start time and elapsed seconds: compared with those masked
_TIMES = re.compile(rb"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\.\d+)?(Z|[+-]\d\d:\d\d)?|elapsed</dt><dd>[^<]*")


def _stable_run_doc(data: bytes) -> dict:
    doc = {k: v for k, v in json.loads(data).items() if k not in VOLATILE}
    doc["output_sha256"] = {k: v for k, v in doc.get("output_sha256", {}).items() if k not in TIMED}
    return doc


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _assert_same_as_sequential(out: Path, sequential: Path) -> None:
    for name in GOOD:
        mid = name.replace("/", "__")
        got, want = _files(out / mid), _files(sequential / mid)
        assert sorted(got) == sorted(want), mid
        for rel in want:
            if rel == "run.json":
                assert _stable_run_doc(got[rel]) == _stable_run_doc(want[rel]), mid
            elif rel in TIMED:
                assert _TIMES.sub(b"T", got[rel]) == _TIMES.sub(b"T", want[rel]), f"{mid}/{rel} differs"
            else:
                assert got[rel] == want[rel], f"{mid}/{rel} differs"


def _check_batch(out: Path, capsys: pytest.CaptureFixture[str], rc: int, err_has: tuple[str, ...] = ()) -> dict:
    err = capsys.readouterr().err
    assert all(text in err for text in err_has), err
    assert rc == 3  # some failed
    doc = json.loads((out / "batch.json").read_text())
    assert doc["ran"] == ["a", "c__d"] and doc["failed"] == ["b-bad"] and doc["skipped"] == []
    bad = next(m for m in doc["missions"] if m["id"] == "b-bad")
    assert "b-bad/sortie.mp4" in bad["error"] and "\n" not in bad["error"]
    assert "ERROR: b-bad:" in err and "b-bad/sortie.mp4" in err
    return doc


def _check_index(out: Path) -> None:
    index = json.loads((out / "index.geojson").read_text())
    missions = {f["properties"]["mission"] for f in index["features"]}
    assert missions == {"a", "c__d"}
    for f in index["features"]:
        p = f["properties"]
        assert (out / p["thumbnail"]).is_file() and p["run_dir"] == p["mission"] + "/"
    rows = (out / "index.csv").read_text().splitlines()
    assert len(rows) == 1 + len(index["features"]) and rows[0].startswith("mission,rank,")
    report = (out / "report.html").read_text()
    target = "report.html" if (out / "a" / "report.html").is_file() else "candidates.geojson"
    assert f'href="a/{target}"' in report and "b-bad" in report


def test_process_pool_matches_sequential_runs(
    archive: Path, pipeline: Path, sequential: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    rc = main(["batch", str(archive), "--out", str(out), "--pipeline", str(pipeline), "--workers", "2"])
    doc = _check_batch(out, capsys, rc)
    assert all(m["worker_peak_rss_mb"] > 0 for m in doc["missions"] if m["status"] == "ran")
    _assert_same_as_sequential(out, sequential)
    _check_index(out)
    # a rerun skips what is done and identical, and retries the failed mission
    rc = main(["batch", str(archive), "--out", str(out), "--pipeline", str(pipeline), "--workers", "2"])
    doc = json.loads((out / "batch.json").read_text())
    assert rc == 3 and doc["skipped"] == ["a", "c__d"] and doc["failed"] == ["b-bad"] and doc["ran"] == []


@pytest.fixture
def environment_kept() -> Iterator[None]:
    """Starting a LocalCluster sets OMP_NUM_THREADS=1 in this process (its nanny's pre-spawn environment): undone
    after the test, so later tests' models keep their threads."""
    before = dict(os.environ)
    yield
    os.environ.clear()
    os.environ.update(before)


def test_dask_local_cluster_matches_sequential_runs(
    archive: Path,
    pipeline: Path,
    sequential: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    environment_kept: None,
) -> None:
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "out"
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
    ) as cluster:
        address = cluster.scheduler_address
        rc = main(["batch", str(archive), "--out", str(out), "--pipeline", str(pipeline), "--scheduler", address])
        with distributed.Client(address) as client:  # a Dask worker's model gets one thread (its nanny's env)
            assert client.submit(compute_threads, pure=False).result() == 1
    # its nanny also gave the workers MALLOC_TRIM_THRESHOLD_ (slower, same outputs): said once, with the fix
    _check_batch(out, capsys, rc, err_has=("2 of 2 Dask workers run with MALLOC_TRIM_THRESHOLD_=65536",))
    _assert_same_as_sequential(out, sequential)


def test_workers_without_a_malloc_threshold_get_no_warning(caplog: pytest.LogCaptureFixture) -> None:
    from analyzer.batch.runner import warn_of_malloc_trim

    assert warn_of_malloc_trim({"tcp://a": None, "tcp://b": None}) is None
    message = warn_of_malloc_trim({"tcp://a": None, "tcp://b": "65536"})
    assert message.startswith("1 of 2 Dask workers run with MALLOC_TRIM_THRESHOLD_=65536")
    assert "pre-spawn-environ.MALLOC_TRIM_THRESHOLD_: null" in message
    assert [r.levelname for r in caplog.records] == ["WARNING"]


def _partials(out: Path) -> list[Path]:
    return [p for p in out.iterdir() if ".partial-" in p.name]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "zombie" not in Path(f"/proc/{pid}/status").read_text().lower()


def test_sigkill_mid_batch_then_rerun_finishes_only_the_rest(
    tmp_path: Path, sortie: Path, pipeline: Path
) -> None:
    names = ("m1", "m2", "m3")
    archive = make_archive(tmp_path / "archive", sortie, names)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "analyzer", "-q", "batch", str(archive), "--out", str(out)]
    cmd += ["--pipeline", str(pipeline), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not any((out / n / "run.json").is_file() for n in names):
        assert proc.poll() is None and time.monotonic() < deadline, "the batch ended before it could be killed"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = {n for n in names if (out / n / "run.json").is_file()}
    assert done and done != set(names)
    pids = [int(re.search(r"-(\d+)-[^-]*$", p.name).group(1)) for p in _partials(out)]
    deadline = time.monotonic() + 10
    while any(_pid_alive(pid) for pid in pids):  # the pool's workers die with the batch
        assert time.monotonic() < deadline, "a worker outlived the killed batch"
        time.sleep(0.1)
    assert {n for n in names if (out / n / "run.json").is_file()} == done  # nothing finished after the kill
    rc = main(["-q", "batch", str(archive), "--out", str(out), "--pipeline", str(pipeline), "--workers", "2"])
    doc = json.loads((out / "batch.json").read_text())
    assert rc == 0
    assert set(doc["skipped"]) == done and set(doc["ran"]) == set(names) - done and doc["failed"] == []
    assert not _partials(out)
    assert all((out / n / "run.json").is_file() for n in names)

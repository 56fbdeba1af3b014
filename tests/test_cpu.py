"""analyzer.cpu: the model's thread count, OMP_NUM_THREADS honoured, the cores shared between concurrent runs."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from analyzer import cpu
from analyzer.detect.onnx_detector import build


@pytest.fixture(autouse=True)
def no_user_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(cpu.ENV, raising=False)


def test_compute_threads_is_the_cores_unless_omp_num_threads_says_otherwise(monkeypatch: pytest.MonkeyPatch) -> None:
    assert cpu.compute_threads() == cpu.available_cores() >= 1
    monkeypatch.setenv(cpu.ENV, "3")
    assert cpu.compute_threads() == 3
    for bad in ("0", "two", ""):
        monkeypatch.setenv(cpu.ENV, bad)
        assert cpu.compute_threads() == cpu.available_cores()


def test_sharing_divides_the_cores_and_restores(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cpu, "available_cores", lambda: 8)
    with cpu.sharing(3) as each:
        assert each == 2 and cpu.compute_threads() == 2
    assert cpu.ENV not in os.environ
    with cpu.sharing(16) as each:
        assert each == 1
    with cpu.sharing(1) as each:
        assert each == 8 and cpu.ENV not in os.environ


def test_sharing_leaves_a_value_the_user_set(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(cpu.ENV, "5")
    with cpu.sharing(2) as each:
        assert each == 5
    assert cpu.compute_threads() == 5


def test_worker_processes_started_while_sharing_inherit_the_share(monkeypatch: pytest.MonkeyPatch) -> None:
    spawn = multiprocessing.get_context("spawn")
    with cpu.sharing(2) as each, ProcessPoolExecutor(1, mp_context=spawn) as pool:
        assert pool.submit(cpu.compute_threads).result() == each == max(1, cpu.available_cores() // 2)


def test_onnx_threads_zero_is_auto_and_a_written_value_is_kept(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(cpu.ENV, "1")
    auto = build({"model": "builtin"})
    assert auto.threads == 1 and auto.session.get_session_options().intra_op_num_threads == 1
    written = build({"model": "builtin", "threads": 2})
    assert written.threads == 2 and written.session.get_session_options().intra_op_num_threads == 2


def test_a_containers_cpu_quota_bounds_the_cores(tmp_path: Path) -> None:
    v2, v1q, v1p = tmp_path / "cpu.max", tmp_path / "quota", tmp_path / "period"
    files = ((v2, None), (v1q, v1p))
    assert cpu.cgroup_cpu_limit(files) is None  # nothing readable
    v2.write_text("max 100000\n")
    assert cpu.cgroup_cpu_limit(files) is None  # unlimited
    v1q.write_text("-1\n")
    v1p.write_text("100000\n")
    assert cpu.cgroup_cpu_limit(files) is None
    v1q.write_text("150000\n")  # 1.5 CPUs (v1) -> 2
    assert cpu.cgroup_cpu_limit(files) == 2
    v2.write_text("200000 100000\n")  # v2 first: 2 CPUs
    assert cpu.cgroup_cpu_limit(files) == 2
    v2.write_text("50000 100000\n")
    assert cpu.cgroup_cpu_limit(files) == 1


def test_available_cores_is_the_affinity_within_the_quota(monkeypatch: pytest.MonkeyPatch) -> None:
    affinity = len(os.sched_getaffinity(0))
    monkeypatch.setattr(cpu, "cgroup_cpu_limit", lambda: None)
    assert cpu.available_cores() == affinity
    monkeypatch.setattr(cpu, "cgroup_cpu_limit", lambda: 1)
    assert cpu.available_cores() == 1
    monkeypatch.setattr(cpu, "cgroup_cpu_limit", lambda: affinity + 8)
    assert cpu.available_cores() == affinity

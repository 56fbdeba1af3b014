"""How many threads a compute library may use in this process, and how runs sharing the machine divide the cores.

``[detect.scorer] threads = 0`` (auto, as the shipped pipelines set it) asks :func:`compute_threads`:
``OMP_NUM_THREADS`` when it is set — Dask's worker processes get 1 from their nanny
(``distributed.nanny.pre-spawn-environ``), and a user may export it — else the cores this process may run on
(its CPU affinity, within a container's CPU quota).
When several runs share the machine (``batch --workers N``, ``run --workers N``), :func:`sharing` gives each
``cores // N`` threads (at least one) by setting ``OMP_NUM_THREADS`` for the duration, so the worker processes it
starts inherit it and the worker threads read it; a value the user exported is left as it is.

Measured on the 2-core machine (6 missions of 10 s, sar-default without clips, 3 interleaved rounds;
docs/measurements/batch-bench.txt): a run alone is 1.16x faster with its model on 2 threads than on 1; two
workers take the same time with 1 or 2 model threads each (ONNX Runtime does not busy-wait). The rule is for
machines with more cores, where a fixed count either leaves cores idle or oversubscribes them.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator
from pathlib import Path

ENV = "OMP_NUM_THREADS"
CGROUP_QUOTA_FILES = (
    (Path("/sys/fs/cgroup/cpu.max"), None),  # cgroup v2: "QUOTA PERIOD" or "max PERIOD"
    (Path("/sys/fs/cgroup/cpu/cpu.cfs_quota_us"), Path("/sys/fs/cgroup/cpu/cpu.cfs_period_us")),  # v1; -1: none
)


def cgroup_cpu_limit(files: tuple[tuple[Path, Path | None], ...] = CGROUP_QUOTA_FILES) -> int | None:
    """The CPUs a container's CFS quota allows (``docker run --cpus 2``: 2, rounded up), or None when unlimited
    or unreadable. A quota is not visible in the CPU affinity, and threads beyond it only wait for their turn."""
    for quota_file, period_file in files:
        try:
            fields = quota_file.read_text().split()
            if period_file is not None:
                fields += period_file.read_text().split()
            quota, period = float(fields[0]), float(fields[1])
        except (OSError, ValueError, IndexError):  # "max", absent, unreadable
            continue
        if quota > 0 and period > 0:
            return max(1, math.ceil(quota / period))
    return None


def available_cores() -> int:
    """The cores this process may run on: its CPU affinity where the platform has one, within a container's
    CPU quota."""
    try:
        cores = max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        cores = max(1, os.cpu_count() or 1)
    limit = cgroup_cpu_limit()
    return min(cores, limit) if limit is not None else cores


def compute_threads() -> int:
    """Threads for one compute session of this process: ``OMP_NUM_THREADS`` if set to a positive integer, else
    :func:`available_cores`."""
    value = os.environ.get(ENV, "").strip()
    if value.isdigit() and int(value) >= 1:
        return int(value)
    return available_cores()


@contextlib.contextmanager
def sharing(runs: int) -> Iterator[int]:
    """Within the block, ``runs`` concurrent runs share this machine's cores: ``OMP_NUM_THREADS`` is
    ``available_cores() // runs`` (at least 1) unless already set. Yields the threads each run gets."""
    ours = runs > 1 and ENV not in os.environ
    if ours:
        os.environ[ENV] = str(max(1, available_cores() // runs))
    try:
        yield compute_threads()
    finally:
        if ours:
            os.environ.pop(ENV, None)

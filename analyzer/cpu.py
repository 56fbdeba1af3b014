"""How many threads a compute library may use in this process, and how runs sharing the machine divide the cores.

``[detect.scorer] threads = 0`` (auto, as the shipped pipelines set it) asks :func:`compute_threads`:
``OMP_NUM_THREADS`` when it is set — Dask's worker processes get 1 from their nanny
(``distributed.nanny.pre-spawn-environ``), and a user may export it — else the cores this process may run on.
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
import os
from collections.abc import Iterator

ENV = "OMP_NUM_THREADS"


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the platform has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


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
    if runs <= 1 or ENV in os.environ:
        yield compute_threads()
        return
    os.environ[ENV] = str(max(1, available_cores() // runs))
    try:
        yield compute_threads()
    finally:
        os.environ.pop(ENV, None)

"""The videos of a mission analysed in parallel with Dask (``mission-analyzer run --workers N``).

Parallelism is only a choice of map: each video is one ``dask.delayed`` task running
:func:`analyzer.pipeline.analyze_sortie`, the function the sequential loop calls, into the part tables of its own
(:mod:`analyzer.report.sink`), which the run writes into its tables once all videos are done, in the mission's
video order; so the tables, and everything computed from them (re-identification across videos, rules, ranking,
clips), are those of the sequential run. A worker's log records (warnings for run.json)
are sent back and re-logged in the calling process; its stage times are added up (``stage_timings`` then sum the
workers' time, like the sequential run's).

The scheduler is Dask's ``threads``, picked by measurement (benchmarks/bench_workers.py, which runs both against
the sequential run, interleaved): on the 2-core development machine, shared and loaded while measured, 2 x 60 s
sorties ran at 0.74-1.60x (median 1.11x) the sequential speed with threads and 0.75-1.40x (median 0.91x) with
processes, which also cost each worker its import of the package (~1 CPU-s) and ~220 MB. Decoding and most of
the detector run in OpenCV without the GIL; about half of the per-frame time is Python holding it (tracker,
records, writers), so on a machine with many idle cores ``processes`` (``scheduler=``) would scale further than
threads, which cap near 2x. A script calling it with ``processes`` needs the usual
``if __name__ == "__main__":`` guard: Dask spawns its worker processes.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from typing import Any

from analyzer import cpu
from analyzer.pipeline import VideoPart, analyze_sortie

log = logging.getLogger(__name__)

SCHEDULERS = ("processes", "threads")
DEFAULT_SCHEDULER = "threads"


class _RecordCollector(logging.Handler):
    def __init__(self, level: int) -> None:
        super().__init__(level)
        self.records: list[tuple[str, int, str]] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append((record.name, record.levelno, record.getMessage()))


TaskResult = tuple[VideoPart | None, list[tuple[str, int, str]], Exception | None]


def _task(args: tuple[Any, ...], log_level: int | None) -> TaskResult:
    """:func:`analyze_sortie` of ``args``, the package's log records (logger, level, message) to re-log in the
    caller when in a worker process (``log_level`` given; threads share the caller's logging), and the video's
    error as a value: Dask then waits for every video, so no task still writes into the run's partial output
    while the caller, raising, removes it."""
    handler = _RecordCollector(log_level) if log_level is not None else None
    package_logger = logging.getLogger("analyzer")
    if handler is not None:
        package_logger.handlers[:] = [handler]
        package_logger.setLevel(handler.level)
        package_logger.propagate = False
    records = handler.records if handler is not None else []
    try:
        return analyze_sortie(*args), records, None
    except Exception as exc:  # handed back, raised by the caller once all tasks are done
        return None, records, exc
    finally:
        if handler is not None:
            package_logger.removeHandler(handler)


def analyze_in_parallel(
    tasks: list[tuple[Any, ...]], workers: int, scheduler: str = DEFAULT_SCHEDULER, progress: bool = False
) -> list[VideoPart]:
    """:func:`analyze_sortie` over ``tasks`` (its positional arguments, one tuple per video) with ``workers`` Dask
    workers; the parts in ``tasks`` order. A video's error is raised as is once every video's task has ended (the
    first failing video in ``tasks`` order). ``progress``: a bar of the videos done."""
    if scheduler not in SCHEDULERS:
        raise ValueError(f"scheduler must be one of {SCHEDULERS}, got {scheduler!r}")
    import dask

    level = logging.getLogger("analyzer").getEffectiveLevel() if scheduler == "processes" else None
    delayed = [dask.delayed(_task, pure=False)(args, level) for args in tasks]
    log.info("analysing %d videos with %d %s workers", len(delayed), workers, scheduler)
    n = min(workers, len(delayed))
    with cpu.sharing(n), _videos_done_bar(progress, [t.key for t in delayed]):
        done = dask.compute(*delayed, scheduler=scheduler, num_workers=n)
    for _, records, _ in done:
        for name, levelno, message in records:
            logging.getLogger(name).log(levelno, "%s", message)
    for _, _, error in done:
        if error is not None:
            raise error
    return [part for part, _, _ in done]


@contextlib.contextmanager
def _videos_done_bar(show: bool, keys: list[Any]) -> Iterator[None]:
    """A tqdm bar (stderr) advanced as each video's task finishes; the workers show none of their own."""
    if not show:
        yield
        return
    from dask.callbacks import Callback
    from tqdm import tqdm

    wanted = set(keys)
    with tqdm(total=len(keys), unit="video", desc="videos", leave=False) as bar:

        def done(key: Any, *_: Any) -> None:
            if key in wanted:
                bar.update(1)

        with Callback(posttask=done):
            yield

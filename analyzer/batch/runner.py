"""Running the missions of an archive: the same :func:`analyzer.run.run_mission` per mission, on a local process
pool or a Dask distributed cluster, skipping what is done and identical.

A mission is *done* when ``OUT/<id>/run.json`` exists (the directory is renamed into place only when its run
succeeded, :class:`analyzer.report.atomic.OutputDir`) and what it records matches the mission now: the tool
version, the SHA-256 of the resolved pipeline (``pipeline.resolved``), and every input's path, size and SHA-256
(``inputs``; a stills folder's files are digested into ``OUT/batch.json``, since run.json records a folder without
a hash). Anything else — no output, a failed mission, a changed input or pipeline, a newer tool — runs again,
replacing the previous output through ``run``'s own ``--force`` rules. ``OUT/batch.json`` is rewritten atomically
after each mission, so an interrupted batch leaves a true record of what finished.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from analyzer import __version__, cpu
from analyzer.batch.discover import Mission
from analyzer.config import PipelineConfig

log = logging.getLogger(__name__)

SUMMARY_NAME = "batch.json"


@dataclass(frozen=True)
class MissionTask:
    """What a worker needs to run one mission (picklable: sent to pool processes and Dask workers)."""

    mission: Mission
    out_dir: Path
    cfg: PipelineConfig
    argv: tuple[str, ...]
    verbose: int = 0


@dataclass(frozen=True)
class MissionOutcome:
    """One mission's result in ``batch.json``: ``status`` is "ran", "skipped" or "failed"."""

    id: str
    status: str
    path: str
    error: str | None = None
    candidates: int | None = None
    seconds: float = 0.0
    worker_peak_rss_mb: float | None = None  # the worker process's peak resident memory after this mission
    tree_sha256: dict[str, str] | None = None  # stills folders: digest of their files (run.json has none)


def pipeline_sha256(cfg: PipelineConfig) -> str:
    """SHA-256 of the resolved pipeline as run.json records it (``pipeline.resolved``, JSON, sorted keys)."""
    resolved = json.loads(json.dumps(cfg.to_dict(), default=str))
    return hashlib.sha256(json.dumps(resolved, sort_keys=True).encode()).hexdigest()


def tree_sha256(folder: Path) -> str:
    """One digest of a folder's files (relative names, sizes and SHA-256, sorted)."""
    from analyzer.report.atomic import file_sha256

    h = hashlib.sha256()
    for p in sorted(q for q in folder.rglob("*") if q.is_file()):
        h.update(f"{p.relative_to(folder).as_posix()}\0{p.stat().st_size}\0{file_sha256(p)}\n".encode())
    return h.hexdigest()


def _folder_digests(mission: Mission) -> dict[str, str]:
    return {str(p): tree_sha256(p) for p in mission.inputs if p.is_dir()}


def is_done(mission: Mission, out_dir: Path, cfg: PipelineConfig, previous: dict[str, Any]) -> bool:
    """True when ``out_dir`` holds a finished run of exactly this mission, pipeline and tool version."""
    if mission.error is not None:
        return False
    try:
        doc = json.loads((out_dir / "run.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    if not isinstance(doc, dict) or doc.get("version") != __version__:
        return False
    resolved = (doc.get("pipeline") or {}).get("resolved")
    if hashlib.sha256(json.dumps(resolved, sort_keys=True).encode()).hexdigest() != pipeline_sha256(cfg):
        return False
    recorded = doc.get("inputs")
    if not isinstance(recorded, list) or [r.get("path") for r in recorded] != [str(p) for p in mission.inputs]:
        return False
    for rec, path in zip(recorded, mission.inputs, strict=True):
        if path.is_file() and (rec.get("size_bytes") != path.stat().st_size):
            return False
    from analyzer.errors import AnalyzerError
    from analyzer.report.runinfo import describe_inputs

    try:
        if describe_inputs(mission.inputs) != recorded:
            return False
        digests = _folder_digests(mission)
    except (AnalyzerError, OSError):  # unreadable now: run it, and let the run report why
        return False
    return not digests or previous.get("tree_sha256") == digests


def run_one(task: MissionTask) -> MissionOutcome:
    """Run one mission into its directory; any error becomes the outcome's one-line ``error``."""
    from analyzer.run import run_mission

    m = task.mission
    t0 = time.perf_counter()
    if m.error is not None:
        return MissionOutcome(m.id, "failed", str(m.path), m.error)
    package_logger = logging.getLogger("analyzer")
    handler = None if package_logger.handlers else _worker_log_handler(m.id, task.verbose)  # a worker process
    if handler is not None:
        package_logger.addHandler(handler)
    try:
        doc = run_mission(list(m.sorties), task.out_dir, task.cfg, force=True, argv=list(task.argv))
        status, error, candidates = "ran", None, int(doc["candidates"])
    except Exception as exc:  # noqa: BLE001 - one bad mission never stops the rest: its error is its outcome
        status, error, candidates = "failed", _one_line(exc), None
        if task.verbose >= 2:
            log.exception("%s failed", m.id)
    finally:
        if handler is not None:
            package_logger.removeHandler(handler)
    digests = _folder_digests(m) if status == "ran" else None
    seconds = round(time.perf_counter() - t0, 3)
    return MissionOutcome(m.id, status, str(m.path), error, candidates, seconds, _peak_rss_mb(), digests or None)


def _one_line(exc: BaseException) -> str:
    from analyzer.errors import AnalyzerError

    text = str(exc).strip().splitlines()
    if isinstance(exc, AnalyzerError):
        return text[0] if text else type(exc).__name__
    if isinstance(exc, OSError) and exc.filename:
        return f"{exc.filename}: {exc.strerror or exc}"
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def _worker_log_handler(mission_id: str, verbose: int) -> logging.Handler:
    """A worker process's warnings on stderr, each naming its mission (run.json records them too; in the batch's
    own process, ``--workers 1``, the CLI's handler prints them)."""
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    handler = logging.StreamHandler(sys.stderr)
    handler.setLevel(level)
    handler.setFormatter(logging.Formatter(f"%(levelname)s: [{mission_id}] %(message)s"))
    return handler


def _peak_rss_mb() -> float | None:
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return None
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)  # KiB on Linux


def worker_init() -> None:  # pragma: no cover - runs in each pool process
    """A pool process dies with the batch (a SIGKILL of it included): its partial output is then a dead
    process's, removed by the next run into the same directory."""
    logging.getLogger("analyzer").setLevel(logging.INFO)
    logging.getLogger("analyzer").propagate = False
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
        if os.getppid() == 1:  # the batch died before the call above
            os._exit(1)


Runner = Callable[[list[MissionTask]], Iterator[MissionOutcome]]


def pool_runner(workers: int) -> Runner:
    """Outcomes from a local spawn process pool of ``workers`` processes, as they finish."""

    def run(tasks: list[MissionTask]) -> Iterator[MissionOutcome]:
        if workers == 1 or len(tasks) <= 1:
            yield from (run_one(t) for t in tasks)  # the same function, in this process
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = multiprocessing.get_context("spawn")
        n = min(workers, len(tasks))
        with cpu.sharing(n), ProcessPoolExecutor(n, mp_context=ctx, initializer=worker_init) as pool:
            futures = {pool.submit(run_one, t): t for t in tasks}
            try:
                for fut in as_completed(futures):
                    yield _result(fut, futures[fut])
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise

    return run


def dask_runner(scheduler: str) -> Runner:
    """Outcomes from an existing Dask distributed cluster (``tcp://HOST:PORT`` or a scheduler JSON file)."""

    def run(tasks: list[MissionTask]) -> Iterator[MissionOutcome]:
        from analyzer.errors import UsageError

        try:
            from distributed import Client, as_completed
        except ImportError as exc:  # pragma: no cover - distributed is an install requirement
            raise UsageError("--scheduler needs the 'distributed' package (pip install distributed)") from exc
        is_file = "://" not in scheduler and Path(scheduler).is_file()
        try:
            client = Client(scheduler_file=scheduler) if is_file else Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UsageError(f"--scheduler {scheduler}: cannot connect ({str(exc).splitlines()[0]})") from exc
        with client:
            warn_of_malloc_trim(client.run(_malloc_trim_threshold))
            futures = client.map(run_one, tasks, pure=False, key=[f"mission-{t.mission.id}" for t in tasks])
            by_key = {f.key: t for f, t in zip(futures, tasks, strict=True)}
            for fut in as_completed(futures):
                yield _result(fut, by_key[fut.key])

    return run


MALLOC_TRIM = "MALLOC_TRIM_THRESHOLD_"


def _malloc_trim_threshold() -> str | None:
    """(On a Dask worker) the worker process's ``MALLOC_TRIM_THRESHOLD_``, or None."""
    return os.environ.get(MALLOC_TRIM)


def warn_of_malloc_trim(by_worker: dict[str, str | None]) -> str | None:
    """Warn (and return the warning) when workers run with a glibc trim threshold, as Dask's nannies start them.

    Any explicit malloc threshold turns glibc's dynamic mmap threshold off: every array over 128 KiB (a frame and its
    temporaries) is then mapped and unmapped anew, ~8x the page faults and 2-3x the system time of a plain run; a
    2-worker LocalCluster ran a batch 0.84-0.96x as fast as one process with it and 1.17-1.28x without it (README,
    "Batch"). Outputs do not change; only the speed."""
    set_on = {w: v for w, v in by_worker.items() if v is not None}
    if not set_on:
        return None
    value = next(iter(set_on.values()))
    message = (
        f"{len(set_on)} of {len(by_worker)} Dask workers run with {MALLOC_TRIM}={value} (Dask's default nanny "
        f"environment), which slows every mission there; start them with the Dask config "
        f"distributed.nanny.pre-spawn-environ.{MALLOC_TRIM}: null (README, Batch)"
    )
    log.warning("%s", message)
    return message


def _result(fut: Any, task: MissionTask) -> MissionOutcome:
    """A finished future's outcome; a worker that died is the mission's failure, not the batch's."""
    try:
        return fut.result()
    except Exception as exc:  # noqa: BLE001 - e.g. BrokenProcessPool, KilledWorker
        return MissionOutcome(task.mission.id, "failed", str(task.mission.path), f"worker lost: {_one_line(exc)}")


def load_summary(out: Path) -> dict[str, dict[str, Any]]:
    """The previous ``batch.json``'s missions by id (empty when there is none or it cannot be read)."""
    try:
        doc = json.loads((out / SUMMARY_NAME).read_text(encoding="utf-8"))
        return {m["id"]: m for m in doc["missions"] if isinstance(m, dict) and "id" in m}
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        return {}


def write_summary(
    out: Path, cfg: PipelineConfig, outcomes: dict[str, MissionOutcome], order: list[str]
) -> dict[str, Any]:
    """``OUT/batch.json``: every mission's outcome in discovery order, and the ids that ran/skipped/failed."""
    from analyzer.report.atomic import atomic_write_text

    done = [outcomes[i] for i in order if i in outcomes]
    doc = {
        "tool": "mission-analyzer",
        "version": __version__,
        "pipeline": {"name": cfg.name, "source": cfg.source, "sha256": pipeline_sha256(cfg)},
        "missions": [{k: v for k, v in asdict(o).items() if v is not None} for o in done],
        "pending": [i for i in order if i not in outcomes],
    }
    for status in ("ran", "skipped", "failed"):
        doc[status] = [o.id for o in done if o.status == status]
    atomic_write_text(out / SUMMARY_NAME, json.dumps(doc, indent=2) + "\n")
    return doc

"""`mission-analyzer batch` throughput, 1 vs 2 local workers and a 2-worker Dask LocalCluster; a `run`'s fixed costs.

    python benchmarks/bench_batch.py [--missions 6] [--duration 10] [--repeat 1] [--no-clips] [--fixed-costs]
                                     [--pipeline NAME|FILE]

Renders an archive of ``--missions`` synthetic 640x512 sorties (seeds 31.., one folder each, cached under
benchmarks/.cache), then times the whole ``batch`` command in a fresh subprocess into a fresh OUT for each
configuration, interleaved over ``--repeat`` rounds: ``--workers 1`` (in-process, the baseline), ``--workers 2``
(spawn pool), and ``--scheduler`` on a ``distributed.LocalCluster(n_workers=2, threads_per_worker=1,
processes=True)`` started before the timing (its workers' first imports are inside it), once with Dask's worker
environment and once (``LocalCluster 2 *``) without its ``MALLOC_TRIM_THRESHOLD_``. Prints wall seconds,
missions/min, video frames/s, the speed-up over the same round's baseline, the load average at the start, and
checks every configuration wrote the same index.csv. ``--pipeline`` times another pipeline than the default
(``--no-clips`` then turns its ``[output] clips`` off).

``--fixed-costs``: one ``run`` of the first mission with wall-clock timestamps: interpreter start and imports
(``python -c 'import analyzer.run'`` and the whole CLI with the pipeline loaded), the run's own stage and
mission-level timings from run.json (clips, tables, reports, ...), and the rest of the run (input hashing, output
checks and the directory commit) as the difference.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CACHE = Path(__file__).resolve().parent / ".cache"
CLI = [sys.executable, "-m", "analyzer"]
# The environment the timed commands get: this process's at import. Starting a distributed.LocalCluster sets
# OMP_NUM_THREADS=1 in its parent's os.environ (its nanny's pre-spawn environment), which every later subprocess
# would inherit: the local configurations then ran with single-threaded numpy and model (before 2026-12-18 the
# in-process baseline of this benchmark was measured that way).
ENVIRONMENT = dict(os.environ)
# Dask's nannies also start their workers with MALLOC_TRIM_THRESHOLD_=65536 (to hand freed memory back soon). Any
# explicit malloc threshold turns off glibc's dynamic mmap threshold, so every array over 128 KiB (a 640x512 frame
# and its temporaries) is mmap'd and unmapped again: ~8x the page faults and 2-3x the system time of a plain run
# (measured 2026-12-22, README "Batch"). "LocalCluster 2 *" is the same cluster with that variable unset.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from analyzer.batch.runner import MALLOC_TRIM  # noqa: E402


def ensure_archive(missions: int, duration: float) -> Path:
    root = CACHE / f"archive-{missions}x{duration:g}s"
    names = [f"m{k + 1}" for k in range(missions)]
    if all((root / n / "sortie.mp4").is_file() for n in names):
        return root
    from analyzer.simulate import SimulationParams, simulate_mission

    for k, name in enumerate(names):
        one = CACHE / f"render-batch-{name}-{duration:g}s"
        simulate_mission(one, SimulationParams(seed=31 + k, duration_s=duration), force=True)
        (root / name).mkdir(parents=True, exist_ok=True)
        for f in ("sortie.mp4", "sortie.SRT"):
            shutil.copy(one / f, root / name / f)
    return root


def timed_batch(archive: Path, out: Path, extra: list[str], pipeline: str | None) -> float:
    cmd = [*CLI, "-q", "batch", str(archive), "--out", str(out), *extra]
    if pipeline:
        cmd += ["--pipeline", pipeline]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=ENVIRONMENT)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"batch failed ({proc.returncode}): {proc.stderr.strip()}")
    return wall


def frames_of(out: Path) -> tuple[int, float]:
    """Video frames analysed by the batch, and the largest worker peak RSS (MB) its missions report."""
    doc = json.loads((out / "batch.json").read_text())
    runs = [json.loads((out / m["id"] / "run.json").read_text()) for m in doc["missions"]]
    return sum(r["stage_timings"]["frames"] for r in runs), max(m["worker_peak_rss_mb"] for m in doc["missions"])


def throughput(args: argparse.Namespace, archive: Path, work: Path, pipeline: str | None) -> None:
    import dask
    from distributed import LocalCluster

    def cluster() -> LocalCluster:
        return LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)

    with contextlib.ExitStack() as stack:
        # first: a nanny writes its pre-spawn environment into this process's os.environ, which later workers inherit
        with dask.config.set({f"distributed.nanny.pre-spawn-environ.{MALLOC_TRIM}": None}):
            no_trim = stack.enter_context(cluster())
        dask_env = stack.enter_context(cluster())
        configs = [("workers 1", ["--workers", "1"]), ("workers 2", ["--workers", "2"]),
                   ("LocalCluster 2", ["--scheduler", dask_env.scheduler_address]),
                   ("LocalCluster 2 *", ["--scheduler", no_trim.scheduler_address])]  # fmt: skip
        print(f"{args.missions} missions x {args.duration:g} s, clips {'off' if args.no_clips else 'on'}")
        head = ("round", "config", "load1", "wall s", "missions/min", "frames/s", "speed-up")
        print("{:>5} {:16} {:>6} {:>7} {:>12} {:>9} {:>8}".format(*head))
        for r in range(args.repeat):
            base = None
            indexes = []
            for name, extra in configs:
                out = work / f"out-{r}-{name.replace(' ', '').replace('*', '-notrim')}"
                load = os.getloadavg()[0]
                wall = timed_batch(archive, out, extra, pipeline)
                base = base or wall
                frames, rss_mb = frames_of(out)
                indexes.append((out / "index.csv").read_bytes())
                print(f"{r:>5} {name:16} {load:6.1f} {wall:7.1f} {60 * args.missions / wall:12.2f} "
                      f"{frames / wall:9.1f} {base / wall:8.2f}  peak RSS {rss_mb:.0f} MB")  # fmt: skip
            print(f"      same index.csv in every configuration: {len(set(indexes)) == 1}")


def fixed_costs(archive: Path, work: Path, pipeline: str | None) -> None:
    for label, code in (("python start", "pass"), ("import analyzer.run", "import analyzer.run"),
                        ("imports + pipeline load", "import analyzer.cli, analyzer.run; "
                         "from analyzer.config import load_pipeline; load_pipeline(None)")):  # fmt: skip
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        print(f"{label:28s} {time.perf_counter() - t0:6.2f} s")
    out = work / "fixed-run"
    cmd = [*CLI, "-q", "run", str(archive / "m1" / "sortie.mp4"), "--out", str(out)]
    if pipeline:
        cmd += ["--pipeline", pipeline]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall = time.perf_counter() - t0
    doc = json.loads((out / "run.json").read_text())
    stages = {k: v["seconds"] for k, v in doc["stage_timings"].items() if isinstance(v, dict)}
    mission = doc["mission_timings_s"]
    print(f"{'whole run (wall)':28s} {wall:6.2f} s  ({doc['stage_timings']['frames']} frames)")
    print(f"{'  in run_mission':28s} {doc['elapsed_s']:6.2f} s; before it (start, imports, load) "
          f"{wall - doc['elapsed_s']:.2f} s")  # fmt: skip
    for k, v in {**stages, **mission}.items():
        print(f"    {k:24s} {v:6.2f} s")
    rest = doc["elapsed_s"] - sum(stages.values()) - sum(mission.values())
    print(f"{'  the rest (open, hash, validate, commit)':28s} {rest:6.2f} s")


def without_clips(spec: str | None) -> str:
    """The TOML text of pipeline ``spec`` (None: an empty overlay of the default) with ``[output] clips = false``."""
    from analyzer.config import resolve_pipeline_path

    if spec is None:
        return "[output]\nclips = false\n"
    text = resolve_pipeline_path(spec).read_text()
    lines = text.splitlines()
    if "[output]" not in lines:
        return text + "\n[output]\nclips = false\n"
    start = lines.index("[output]")
    for k in range(start + 1, len(lines)):
        if lines[k].startswith("["):
            break
        if lines[k].split("=")[0].strip() == "clips":
            lines[k] = "clips = false"
            return "\n".join(lines) + "\n"
    lines.insert(start + 1, "clips = false")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--missions", type=int, default=6)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--no-clips", action="store_true")
    p.add_argument("--fixed-costs", action="store_true")
    p.add_argument("--pipeline", default=None, help="a pipeline name or TOML file (default: the default pipeline)")
    args = p.parse_args()
    archive = ensure_archive(args.missions, args.duration)
    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
        work = Path(tmp)
        pipeline = args.pipeline
        if args.no_clips:
            pipeline = str(work / "noclips.toml")
            Path(pipeline).write_text(without_clips(args.pipeline))
        if args.fixed_costs:
            fixed_costs(archive, work, pipeline)
        else:
            throughput(args, archive, work, pipeline)


if __name__ == "__main__":
    main()

"""`run --workers N` on a mission folder of several videos: wall time against the sequential run, same benchmark.

    python benchmarks/bench_workers.py [--videos 2] [--duration 60] [--workers 2] [--repeat 2] [--no-clips]

Renders a mission folder of ``--videos`` synthetic 640x512 sorties (different seeds; cached under
benchmarks/.cache), then runs the whole job, each run in a fresh subprocess and the configurations interleaved
(sequential, Dask processes, Dask threads; ``--repeat`` rounds), so the ratios are against a baseline measured
in the same conditions. Prints wall seconds, the speed-up over the sequential run of the same round, frames/s of
the whole run, CPU seconds of the run and its workers, the peak RSS of the calling process and of the largest
worker (VmHWM / ru_maxrss of the children), and checks that every configuration wrote the same candidates.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

CACHE = Path(__file__).resolve().parent / ".cache"
CONFIGS = (("sequential", 1, "processes"), ("processes", 0, "processes"), ("threads", 0, "threads"))


def ensure_mission(videos: int, duration: float) -> Path:
    folder = CACHE / f"mission-{videos}x{int(duration)}s"
    names = [f"sortie{k + 1}" for k in range(videos)]
    if all((folder / f"{n}.mp4").is_file() for n in names):
        return folder
    from analyzer.simulate import SimulationParams, simulate_mission

    folder.mkdir(parents=True, exist_ok=True)
    for k, name in enumerate(names):
        one = CACHE / f"render-{name}-{int(duration)}s"
        simulate_mission(one, SimulationParams(seed=21 + k, duration_s=duration), force=True)
        shutil.copy(one / "sortie.mp4", folder / f"{name}.mp4")
        shutil.copy(one / "sortie.SRT", folder / f"{name}.SRT")
        shutil.rmtree(one)
    return folder


def peak_rss_mb(pid: str = "self") -> float:
    """VmHWM of a process (not ru_maxrss: Linux carries that across execve, so children report their parent's)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


class WorkerPeaks(threading.Thread):
    """Samples the VmHWM of this process's Python children (the Dask workers; not the ffmpeg encoders)."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.peak_mb = 0.0
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.wait(0.2):
            for children in Path("/proc/self/task").glob("*/children"):
                for pid in children.read_text().split():
                    try:
                        exe = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0]
                    except OSError:
                        continue
                    if Path(exe.decode(errors="replace")).name.startswith("python"):
                        self.peak_mb = max(self.peak_mb, peak_rss_mb(pid))


def child(mission: str, out: str, workers: int, scheduler: str, clips: bool) -> None:
    import functools

    from analyzer import parallel
    from analyzer.config import load_pipeline
    from analyzer.mission import discover_sorties
    from analyzer.run import run_mission

    # run_mission imports analyze_in_parallel when it needs it: this picks the scheduler the CLI does not offer
    parallel.analyze_in_parallel = functools.partial(parallel.analyze_in_parallel, scheduler=scheduler)
    overrides = {} if clips else {"output": {"clips": False, "thumbnails": False}}
    cfg = load_pipeline(None, overrides)
    peaks = WorkerPeaks()
    peaks.start()
    t0 = time.perf_counter()
    c0 = resource.getrusage(resource.RUSAGE_SELF)
    doc = run_mission(discover_sorties(Path(mission)), Path(out), cfg, force=True, workers=workers)
    seconds = time.perf_counter() - t0
    peaks.stop.set()
    c1 = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime) + kids.ru_utime + kids.ru_stime
    candidates = (Path(out) / "candidates.csv").read_text()
    print(
        json.dumps(
            {
                "seconds": seconds,
                "cpu_s": cpu,
                "frames": doc["stage_timings"]["frames"],
                "peak_rss_mb": peak_rss_mb(),
                "largest_worker_rss_mb": peaks.peak_mb,
                "mission_timings_s": doc["mission_timings_s"],
                "candidates_csv": candidates,
            }
        )
    )


def in_subprocess(*args: str) -> dict:
    env = os.environ | {"OPENCV_LOG_LEVEL": "ERROR", "OPENCV_FFMPEG_LOGLEVEL": "-8"}  # as the CLI sets them
    out = subprocess.run([sys.executable, __file__, *args], check=True, capture_output=True, text=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--videos", type=int, default=2)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--no-clips", action="store_true")
    ap.add_argument("--child", nargs=5)
    args = ap.parse_args()
    if args.child:
        mission, out, workers, scheduler, clips = args.child
        child(mission, out, int(workers), scheduler, clips == "1")
        return
    mission = ensure_mission(args.videos, args.duration)
    clips = "0" if args.no_clips else "1"
    print(f"{args.videos} x {args.duration:.0f} s sorties (640x512, 30 fps), sar-default, clips {clips == '1'}")
    reference = None
    for round_ in range(1, args.repeat + 1):
        base = None
        for label, workers, scheduler in CONFIGS:
            n = workers or args.workers
            r = in_subprocess("--child", str(mission), str(CACHE / f"workers-{label}"), str(n), scheduler, clips)
            reference = reference or r["candidates_csv"]
            same = r["candidates_csv"] == reference
            base = base or r["seconds"]
            print(
                f"  round {round_}  {label:<10} workers {n}  {r['seconds']:6.1f} s  x{base / r['seconds']:.2f}"
                f"  {r['frames'] / r['seconds']:5.0f} frames/s  cpu {r['cpu_s']:6.1f} s"
                f"  peak RSS {r['peak_rss_mb']:.0f} MB (largest worker {r['largest_worker_rss_mb']:.0f} MB)"
                f"  clips {r['mission_timings_s'].get('clips', 0):.1f} s  same candidates {same}"
            )


if __name__ == "__main__":
    main()

"""Whole-pipeline throughput and memory on a synthetic 640x512 sortie.

    python benchmarks/bench_pipeline.py [--durations 30 120] [--pipeline sar-default] [--no-clips]
                                        [--compare-code DIR] [--repeat N]

For each duration it renders a sortie (cached under benchmarks/.cache), then, each in a fresh subprocess so peak
memory is that run's own: (1) the baseline, decoding alone with the project's video source, and (2) the whole
`run` job. It prints frames/s per stage (from run.json's stage timings: per *analysed* frame, every
``frame_stride``-th with ``analysis_fps``), the end-to-end video frames/s of the per-frame part as a ratio to the
decode baseline, the whole run's video frames/s (clips, thumbnails, tables and reports included) and peak RSS, so
"memory flat as the video grows" can be read off. (Before 2026-12-18 the per-frame and whole-run figures divided
the analysed frames, a third of the video's at sar-default's 10 frames/s of 30.)

``--compare-code DIR`` also runs the whole job with another version of the package (DIR holds its ``analyzer/``
with the ``pipelines``/``schemas`` its links point to, e.g. ``git worktree add --detach DIR <commit>``),
interleaved with this one's, and prints the ratio of
the two whole-run times (and of the per-frame stages, and of decoding) measured in the same benchmark run.
The children run as ``python benchmarks/bench_pipeline.py``, so ``PYTHONPATH`` comes before the editable
install; ``python -m`` from the repository root would import the working tree's ``analyzer`` instead.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

CACHE = Path(__file__).resolve().parent / ".cache"


def ensure_sortie(duration: float, seed: int = 11) -> Path:
    folder = CACHE / f"sortie-{int(duration)}s"
    if not (folder / "truth" / "mission.json").is_file():
        from analyzer.simulate import SimulationParams, simulate_mission

        CACHE.mkdir(parents=True, exist_ok=True)
        simulate_mission(folder, SimulationParams(seed=seed, duration_s=duration), force=True)
    return folder


def peak_rss_mb() -> float:
    """This process's peak resident memory (VmHWM). Not ru_maxrss: Linux carries that across execve, so a child
    would report its parent's peak (the parent renders the sorties)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def child_decode(video: str) -> None:
    from analyzer.sources import open_source

    t0 = time.perf_counter()
    n = 0
    with open_source(Path(video), {}) as src:
        for _ in src:
            n += 1
    dt = time.perf_counter() - t0
    peak = peak_rss_mb()
    print(json.dumps({"frames": n, "seconds": dt, "fps": n / dt, "peak_rss_mb": peak}))


def child_run(video: str, out: str, pipeline: str, clips: bool) -> None:
    from analyzer.config import load_pipeline
    from analyzer.mission import discover_sorties
    from analyzer.run import run_mission

    overrides = {} if clips else {"output": {"clips": False, "thumbnails": False}}
    cfg = load_pipeline(pipeline, overrides)
    t0 = time.perf_counter()
    doc = run_mission(discover_sorties(Path(video)), Path(out), cfg, force=True)
    dt = time.perf_counter() - t0
    peak = peak_rss_mb()
    print(
        json.dumps(
            {
                "seconds": dt,
                "peak_rss_mb": peak,
                "stage_timings": doc["stage_timings"],
                "mission_timings_s": doc["mission_timings_s"],
                "candidates": doc["candidates"],
                "video_frames": sum(int(v["frames"]) for v in doc["videos"]),
            }
        )
    )


def in_subprocess(*args: str, code: str | None = None) -> dict:
    env = os.environ | {"OPENCV_LOG_LEVEL": "ERROR", "OPENCV_FFMPEG_LOGLEVEL": "-8"}  # as the CLI sets them
    if code is not None:
        env["PYTHONPATH"] = code
    out = subprocess.run([sys.executable, __file__, *args], check=True, capture_output=True, text=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def per_frame_seconds(run: dict) -> float:
    """Seconds in the per-frame stages (decode ... write) of one run, from run.json's stage timings."""
    return sum(v["seconds"] for v in run["stage_timings"].values() if isinstance(v, dict))


def whole_runs(
    video: str, out: str, pipeline: str, clips: str, repeat: int, other_code: str | None
) -> tuple[list[dict], list[dict]]:
    """``repeat`` whole runs of this code (and of ``other_code``), interleaved, the first of each pair
    alternating: a loaded machine drifts, so only same-benchmark ratios mean anything."""
    runs: list[dict] = []
    others: list[dict] = []
    jobs = [(runs, None)] + ([(others, other_code)] if other_code else [])
    for k in range(repeat):
        for target, code in jobs if k % 2 == 0 else jobs[::-1]:
            where = out if code is None else out + "-other"
            shutil.rmtree(where, ignore_errors=True)  # the benchmark's own; another version's may refuse --force
            target.append(in_subprocess("--child", "run", video, where, pipeline, clips, code=code))
    return runs, others


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--durations", type=float, nargs="+", default=[30.0, 120.0])
    ap.add_argument("--pipeline", default="sar-default")
    ap.add_argument("--no-clips", action="store_true")
    ap.add_argument("--compare-code", default=None, help="a folder holding another version's analyzer/")
    ap.add_argument("--repeat", type=int, default=1, help="whole runs per duration (and per code version)")
    ap.add_argument("--child", nargs="+")
    args = ap.parse_args()
    if args.child:
        if args.child[0] == "decode":
            child_decode(args.child[1])
        else:
            child_run(args.child[1], args.child[2], args.child[3], args.child[4] == "1")
        return
    print(f"pipeline {args.pipeline}; 640x512 synthetic sorties; each measurement in its own process")
    for duration in args.durations:
        folder = ensure_sortie(duration)
        video = str(folder / "sortie.mp4")
        base = in_subprocess("--child", "decode", video)
        clips = "0" if args.no_clips else "1"
        out = str(CACHE / f"run-{int(duration)}s")
        runs, others = whole_runs(video, out, args.pipeline, clips, args.repeat, args.compare_code)
        run = min(runs, key=lambda r: r["seconds"])
        st = run["stage_timings"]
        frames = st["frames"]  # analysed (every frame_stride-th); the stages' frames/s are per analysed frame
        video_frames = run["video_frames"]  # what decode alone and the whole-run figures count
        per_frame_s = per_frame_seconds(run)
        print(f"\n{duration:.0f} s sortie, {video_frames} video frames, {frames} analysed (stages: per analysed frame)")
        print(
            f"  decode alone (baseline)      {base['fps']:8.0f} frames/s   peak RSS {base['peak_rss_mb']:.0f} MB"
        )
        for stage, v in st.items():
            if isinstance(v, dict):
                print(f"  {stage:<28} {v['frames_per_s'] or 0:8.0f} frames/s")
        e2e = video_frames / per_frame_s
        print(
            f"  per-frame pipeline (all stages) {e2e:5.0f} video frames/s = {e2e / base['fps']:.3f} x decode alone"
        )
        whole = ", ".join(f"{video_frames / r['seconds']:.0f}" for r in runs)
        print(
            f"  whole run incl. mission stages  {whole} video frames/s   "
            f"peak RSS {run['peak_rss_mb']:.0f} MB   candidates {run['candidates']}"
        )
        print(f"  per-frame stages (s): { {k: v['seconds'] for k, v in st.items() if isinstance(v, dict)} }")
        print(f"  mission-level stages (s): {run['mission_timings_s']}")
        if others:
            pairs = ", ".join(f"{o['seconds'] / r['seconds']:.2f}" for r, o in zip(runs, others, strict=True))
            clip_pairs = ", ".join(
                f"{o['mission_timings_s'].get('clips', 0):.1f}/{r['mission_timings_s'].get('clips', 0):.1f}"
                for r, o in zip(runs, others, strict=True)
            )
            other_fps = ", ".join(f"{video_frames / o['seconds']:.0f}" for o in others)
            per_frame = ", ".join(
                f"{per_frame_seconds(o) / per_frame_seconds(r):.2f}" for r, o in zip(runs, others, strict=True)
            )
            decode = ", ".join(
                f"{o['stage_timings']['decode']['seconds'] / r['stage_timings']['decode']['seconds']:.2f}"
                for r, o in zip(runs, others, strict=True)
            )
            print(
                f"  --compare-code: whole run {other_fps} video frames/s; "
                f"its time / this time {pairs}; clips s (it/this) {clip_pairs}; "
                f"peak RSS {min(o['peak_rss_mb'] for o in others):.0f} MB"
            )
            print(f"  --compare-code: per-frame stages its time / this time {per_frame}; decode stage {decode}")
            best = min(others, key=lambda o: o["seconds"])
            stages = {k: v["seconds"] for k, v in best["stage_timings"].items() if isinstance(v, dict)}
            print(f"  --compare-code: per-frame stages (s) {stages}")
            print(f"  --compare-code: mission-level stages (s) {best['mission_timings_s']}")


if __name__ == "__main__":
    main()

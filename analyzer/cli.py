"""The ``mission-analyzer`` command line.

The one place that prints, configures logging and turns the package's exceptions into ``ERROR: ...`` lines and exit
codes: 0 ok, 1 analysis error (bad input, failed run), 2 usage error, 3 some missions of a batch failed.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path
from typing import Any

from analyzer import __version__
from analyzer.errors import AnalyzerError, ConfigError, UsageError

log = logging.getLogger("analyzer")

PALETTE_HELP = (
    "how the frames encode temperature: white-hot (default), black-hot, an OpenCV colour map (inferno, jet, "
    "turbo …) or the path of a colour-bar image; overrides [source] palette"
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line (argparse would print the usage block first), exit 2
        raise UsageError(f"{message} (see: {self.prog} --help)")


def _checked_palette(spec: str) -> str:
    from analyzer.sources.palette import check_palette

    check_palette(spec, "--palette")
    return spec


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _time_offset(text: str) -> float:
    from analyzer.telemetry.timeparse import MAX_TIME_OFFSET_S

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not abs(value) <= MAX_TIME_OFFSET_S:  # also NaN
        raise argparse.ArgumentTypeError(f"must be within ±{MAX_TIME_OFFSET_S:g} s (a day), got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mission-analyzer", description="Find persons in post-flight thermal drone video.")
    p.add_argument("--version", action="version", version=f"mission-analyzer {__version__}")
    p.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-vv: debug, tracebacks)"
    )
    p.add_argument("-q", "--quiet", action="store_true", help="only errors")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("run", help="analyse a sortie (video + flight log) or a folder of sorties")
    r.add_argument(
        "mission", nargs="?", type=Path, help="a video with its log beside it (same stem), or a folder"
    )
    r.add_argument("--video", type=Path, help="a video (or image folder / bag) to analyse")
    r.add_argument("--log", type=Path, help="the flight log of --video (.SRT, .csv, ...)")
    r.add_argument(
        "--out", type=Path, required=True, help="output directory (refused if it exists, unless --force)"
    )
    r.add_argument("--pipeline", default=None, help="pipeline name (see pipelines/) or a TOML file path")
    r.add_argument("--camera", default=None, help="camera preset name (see `cameras`) or hfov=DEG")
    r.add_argument(
        "--calibration", type=Path, default=None,
        help='an OpenCV calibration JSON {"mtx", "dist", "width", "height"} (instead of --camera)',
    )
    r.add_argument(
        "--time-offset", type=_time_offset, default=None,
        help="seconds to add to log times, within ±1 day (overrides config)",
    )
    r.add_argument("--palette", default=None, help=PALETTE_HELP)
    r.add_argument(
        "--force", action="store_true", help="replace an existing output directory of a previous run"
    )
    r.add_argument(
        "--workers", type=_positive_int, default=1,
        help="videos of a mission folder analysed at once (default 1)",
    )
    r.add_argument(
        "--area", type=Path, default=None,
        help="search-area polygon (GeoJSON): coverage.geojson adds the gaps not seen well enough",
    )

    s = sub.add_parser("simulate", help="write a synthetic thermal sortie with ground truth")
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--seed", type=int, default=None)
    s.add_argument("--duration", type=float, default=None, help="seconds of flight")
    s.add_argument("--fps", type=float, default=None)
    s.add_argument("--altitude", type=float, default=None, help="metres above ground")
    s.add_argument("--persons", type=int, default=None, help="number of persons")
    s.add_argument("--hfov", type=float, default=None, help="camera horizontal field of view, degrees")
    s.add_argument("--force", action="store_true")

    e = sub.add_parser("evaluate", help="score a run against a simulated mission's ground truth")
    e.add_argument("run_dir", type=Path)
    e.add_argument("--truth", type=Path, required=True, help="the truth/ folder (or the mission folder)")
    e.add_argument(
        "--match-radius", type=float, default=None, help="metres within which a candidate finds a person"
    )

    d = sub.add_parser("evaluate-detector", help="detector AP/precision/recall on annotated images")
    d.add_argument("--images", type=Path, required=True)
    d.add_argument("--annotations", type=Path, required=True, help="HIT-UAV or COCO JSON")
    d.add_argument("--pipeline", default=None)
    d.add_argument("--palette", default=None, help=PALETTE_HELP)
    d.add_argument("--limit", type=int, default=None, help="only the first N images")
    d.add_argument("--out", type=Path, default=None, help="also write the report as JSON here")

    st = sub.add_parser("study", help="trackers x CMC across frame rates or pose noise on simulated sorties")
    st.add_argument("kind", choices=("framerate", "pose-noise"))
    st.add_argument("--out", type=Path, required=True, help="study folder (missions, runs, study.csv)")
    st.add_argument("--seed", type=int, default=7, help="one simulated mission (see --seeds)")
    st.add_argument(
        "--seeds", type=int, nargs="+", default=None, help="several missions: each cell is their mean and spread"
    )
    st.add_argument("--duration", type=float, default=60.0, help="seconds of flight per simulated sortie")
    st.add_argument("--fps", type=float, nargs="+", default=None, help="effective frame rates (framerate study)")
    st.add_argument("--gnss", type=float, nargs="+", default=None, help="GNSS sigmas in m (pose-noise study)")
    st.add_argument("--attitude", type=float, nargs="+", default=None, help="attitude sigmas in deg (pose-noise)")
    st.add_argument("--trackers", nargs="+", default=None, help="sort, bytetrack")
    st.add_argument("--cmc", nargs="+", default=None, help="none, pose-translation, pose-homography, fused, ecc, flow")
    st.add_argument("--pipeline", default=None, help="base pipeline (tables other than [track] come from it)")

    b = sub.add_parser("batch", help="analyse every mission of an archive, resumably (exit 3: some failed)")
    b.add_argument("archive", type=Path, help="a folder of missions, or a missions.toml/.json listing them")
    b.add_argument("--out", type=Path, required=True, help="one run directory per mission, OUT/<mission-id>/")
    b.add_argument("--pipeline", default=None, help="pipeline name (see pipelines/) or a TOML file path")
    b.add_argument("--workers", type=_positive_int, default=None, help="missions at once, local processes (1)")
    b.add_argument("--scheduler", default=None, help="a Dask scheduler: tcp://HOST:PORT or a scheduler JSON file")

    lo = sub.add_parser(
        "locate", help="a pixel of a DJI still or of a mission's frame -> lat, lon, ground, slant range, GSD (JSON)"
    )
    lo.add_argument(
        "image", type=Path, metavar="TARGET",
        help="a DJI still (JPEG / R-JPEG with its XMP pose), a run output folder, or a mission as `run` takes it",
    )
    lo.add_argument("--pixel", type=float, nargs=2, required=True, metavar=("U", "V"), help="pixel column, row")
    lo.add_argument("--time", type=float, default=None, help="video time in seconds (a run or a mission)")
    lo.add_argument("--video", default=None, help="which video of a run or mission (its name or file name)")
    lo.add_argument("--pipeline", default=None, help="a mission's pipeline name or TOML path (as `run` takes it)")
    lo.add_argument("--time-offset", type=_time_offset, default=None, help="a mission's log time offset (s)")
    lo.add_argument("--camera", default=None, help="camera preset name (see `cameras`) or hfov=DEG")
    lo.add_argument("--calibration", type=Path, default=None, help="an OpenCV calibration JSON (see `run`)")
    lo.add_argument(
        "--ground-msl", type=float, default=None,
        help="a still's ground height above sea level (default: the LRF fix's height, else the take-off height)",
    )

    sub.add_parser("cameras", help="list the camera presets")
    sub.add_parser("pipelines", help="list the named pipelines")
    return p


def quiet_native_libraries(verbose: int) -> None:
    """OpenCV and its FFmpeg print probing messages (``h264_v4l2m2m ... Could not find a valid device``) straight
    to stderr; unless ``-vv`` asks for everything, keep them to errors. Read by OpenCV when it first opens a video,
    so this must run before any stage does."""
    if verbose < 2:
        os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET


def configure_logging(verbose: int, quiet: bool) -> None:
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(
        logging.Formatter(
            "%(levelname)s: %(message)s" if verbose < 2 else "%(levelname)s %(name)s: %(message)s"
        )
    )
    # The terminal's verbosity is the handler's; the package logger passes warnings on at any verbosity, so a
    # quiet run still records them in run.json (analyzer.run collects them with its own handler).
    handler.setLevel(level)
    root = logging.getLogger("analyzer")
    root.handlers[:] = [handler]
    root.setLevel(min(level, logging.WARNING))


def cmd_run(args: argparse.Namespace) -> int:
    from analyzer.cameras import SPEC_KEY
    from analyzer.config import load_pipeline
    from analyzer.mission import discover_sorties
    from analyzer.run import run_mission

    overrides: dict[str, dict[str, Any]] = {}
    if args.time_offset is not None:
        overrides["telemetry"] = {"time_offset_s": args.time_offset}
    if args.palette is not None:
        overrides["source"] = {"palette": _checked_palette(args.palette)}
    if args.calibration is not None:
        from analyzer.cameras import CALIBRATION_PREFIX

        if args.camera is not None:
            raise UsageError("give --camera or --calibration, not both")
        args.camera = f"{CALIBRATION_PREFIX}{args.calibration}"
    if args.camera is not None:
        from analyzer.cameras import check_camera_spec

        try:
            check_camera_spec(args.camera)
        except ConfigError as exc:
            raise UsageError(f"--camera: {exc.reason}") from None
    if args.area is not None and not args.area.is_file():
        raise UsageError(f"--area: {args.area}: no such file")
    cfg = load_pipeline(args.pipeline, overrides)
    sorties = discover_sorties(args.mission, args.video, args.log)
    try:
        doc = run_mission(
            sorties,
            args.out,
            cfg,
            camera_spec=args.camera,
            force=args.force,
            progress=sys.stderr.isatty() and not args.quiet,
            argv=sys.argv,
            workers=args.workers,
            area=args.area,
        )
    except ConfigError as exc:  # a stage refused a key: say which pipeline file it came from
        if exc.source is None and exc.key != SPEC_KEY:
            raise ConfigError(exc.key, exc.reason, cfg.source) from exc
        raise
    timings = doc["stage_timings"]
    fps = [
        f"{k} {v['frames_per_s']}" for k, v in timings.items() if isinstance(v, dict) and v["frames_per_s"]
    ]
    if not args.quiet:
        print(f"{doc['candidates']} candidates from {timings['frames']} frames -> {args.out}")
        print("frames/s per stage: " + ", ".join(fps))
        _print_top_candidates(args.out)
    return 0


def _print_top_candidates(out: Path, n: int = 10) -> None:
    import csv

    path = out / "candidates.csv"
    if not path.is_file():
        return
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows[:n]:
        lat, lon, r95 = float(row["lat_deg"]), float(row["lon_deg"]), float(row["uncertainty_95_m"])
        span = f"{float(row['t_start_s']):.1f}–{float(row['t_end_s']):.1f} s"
        where = f"{lat:.6f}, {lon:.6f}  ±{r95:.1f} m"
        print(f"  #{row['rank']:>2} score {float(row['score']):.2f}  {where}  {row['video']} {span}")


def cmd_simulate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from analyzer.simulate import SimulationParams, simulate_mission

    params = SimulationParams()
    changes = {
        "seed": args.seed,
        "duration_s": args.duration,
        "fps": args.fps,
        "altitude_m": args.altitude,
        "n_persons": args.persons,
        "hfov_deg": args.hfov,
    }
    params = replace(params, **{k: v for k, v in changes.items() if v is not None})
    manifest = simulate_mission(args.out, params, force=args.force)
    print(f"simulated sortie -> {args.out} ({manifest.frame_count} frames, {manifest.n_persons} persons)")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from analyzer.evaluation.sortie import evaluate_run, format_metrics

    metrics = evaluate_run(args.run_dir, args.truth, match_radius_m=args.match_radius)
    print(format_metrics(metrics))
    print(f"metrics -> {args.run_dir / 'metrics.json'}")
    from analyzer.report.html import rerender_with_metrics

    if rerender_with_metrics(args.run_dir):
        print(f"report with the metrics -> {args.run_dir / 'report.html'}")
    return 0


def cmd_evaluate_detector(args: argparse.Namespace) -> int:
    from analyzer.config import load_pipeline
    from analyzer.detect.registry import build_detector
    from analyzer.evaluation.detector_eval import evaluate_detector, format_detector_table

    palette = None if args.palette is None else {"source": {"palette": _checked_palette(args.palette)}}
    cfg = load_pipeline(args.pipeline, palette)
    detector = build_detector(cfg.params("detect"))
    palette = cfg.params("source").palette
    report = evaluate_detector(detector, args.images, args.annotations, limit=args.limit, palette=palette)
    report["pipeline"] = cfg.name
    print(format_detector_table(report))
    if args.pipeline is None:
        print(
            "note: the default pipeline's hot spots are tuned for wilderness SAR video (README, Measured); on urban "
            "or road scenes like HIT-UAV try --pipeline sar-learned"
        )
    if args.out is not None:
        from analyzer.report.atomic import atomic_write_text

        atomic_write_text(args.out, json.dumps(report, indent=2))
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    from analyzer.simulate.study import StudyPlan, format_study, run_study

    seeds = tuple(args.seeds) if args.seeds else (args.seed,)
    plan = StudyPlan(kind=args.kind, out=args.out, seeds=seeds, duration_s=args.duration, pipeline=args.pipeline)
    changes = {
        "fps_values": args.fps,
        "gnss_sigmas_m": args.gnss,
        "attitude_sigmas_deg": args.attitude,
        "trackers": args.trackers,
        "cmc_modes": args.cmc,
    }
    from dataclasses import replace

    plan = replace(plan, **{k: tuple(v) for k, v in changes.items() if v})
    print(format_study(run_study(plan)))
    print(f"table -> {args.out / 'study.csv'}")
    return 0


def cmd_batch(args: argparse.Namespace) -> int:
    from analyzer.batch.command import cmd_batch as run_batch_command

    return run_batch_command(args)


def cmd_locate(args: argparse.Namespace) -> int:
    from analyzer.cameras import CALIBRATION_PREFIX
    from analyzer.config import CameraParams
    from analyzer.locate import locate_in_mission, locate_still, mission_target
    from analyzer.sources.stills import JPEG_SUFFIXES

    if args.calibration is not None and args.camera is not None:
        raise UsageError("give --camera or --calibration, not both")
    spec = f"{CALIBRATION_PREFIX}{args.calibration}" if args.calibration is not None else args.camera
    if args.image.is_file() and args.image.suffix.lower() in JPEG_SUFFIXES:
        if args.time is not None or args.video is not None:
            raise UsageError(f"locate: {args.image}: a still has no --time or --video")
        out = locate_still(args.image, tuple(args.pixel), spec or CameraParams().preset, args.ground_msl)
    else:
        if not args.image.exists():
            raise UsageError(f"locate: {args.image}: no such still, run folder or mission")
        if args.time is None:
            raise UsageError(f"locate: {args.image}: a run or mission needs --time SECONDS")
        target = mission_target(args.image, args.pipeline, spec, args.time_offset)
        out = locate_in_mission(target, args.time, tuple(args.pixel), args.video)
    print(json.dumps(out, indent=1))
    return 0


def cmd_cameras(args: argparse.Namespace) -> int:
    from analyzer.cameras import format_presets_table

    print(format_presets_table())
    return 0


def cmd_pipelines(args: argparse.Namespace) -> int:
    from analyzer.config import available_pipelines, package_dir

    for name in available_pipelines():
        first = (package_dir("pipelines") / f"{name}.toml").read_text().splitlines()[:1]
        print(f"{name:24s} {first[0].lstrip('# ') if first else ''}")
    return 0


COMMANDS = {
    "run": cmd_run,
    "simulate": cmd_simulate,
    "evaluate": cmd_evaluate,
    "evaluate-detector": cmd_evaluate_detector,
    "study": cmd_study,
    "batch": cmd_batch,
    "locate": cmd_locate,
    "cameras": cmd_cameras,
    "pipelines": cmd_pipelines,
}


class _Terminated(BaseException):
    """SIGTERM/SIGHUP (``kill``, ``timeout``, a batch scheduler, a closed terminal) raised in the main thread, so
    the output directory's clean-up runs as it does for Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum: int, _frame: Any) -> None:
    raise _Terminated(signum)


def _install_signal_handlers() -> dict[int, Any]:
    """Handlers for SIGTERM/SIGHUP; returns the previous ones (main() puts them back when it returns)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}  # main() called from a thread: signals are handled by the main thread only
    previous = {}
    for name in ("SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signum = getattr(signal, name)
            previous[signum] = signal.signal(signum, _raise_terminated)
    return previous


def _os_error_line(exc: OSError, args: argparse.Namespace | None) -> str:
    """``<file>: <problem>`` of an OSError: its own file name, else the command's --out."""
    where = exc.filename or getattr(args, "out", None) or "output"
    problem = exc.strerror or (str(exc).strip().splitlines() or ["input/output error"])[-1]
    return f"{where}: {problem}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    verbose = 0
    previous_handlers = _install_signal_handlers()
    try:
        args = parser.parse_args(argv)
        verbose = args.verbose
        quiet_native_libraries(args.verbose)
        configure_logging(args.verbose, args.quiet)
        return COMMANDS[args.command](args)
    except UsageError as exc:
        print(f"ERROR: {exc}", file=sys.stderr)
        return 2
    except AnalyzerError as exc:
        if verbose >= 2:
            log.exception("failed")
        print(f"ERROR: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:  # output piped into `head` and the like
        return 0
    except OSError as exc:  # a disk full / read-only / quota error a writer below did not wrap: still one line
        if verbose >= 2:
            log.exception("failed")
        print(f"ERROR: {_os_error_line(exc, args if 'args' in locals() else None)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("ERROR: interrupted", file=sys.stderr)
        return 130
    except _Terminated as exc:
        import signal

        print(f"ERROR: stopped by {signal.Signals(exc.signum).name}", file=sys.stderr)
        return 128 + exc.signum
    except SystemExit as exc:  # argparse --help / --version
        return int(exc.code or 0)
    finally:
        import signal

        for signum, handler in previous_handlers.items():
            signal.signal(signum, handler)


if __name__ == "__main__":
    sys.exit(main())

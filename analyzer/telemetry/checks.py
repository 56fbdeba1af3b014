"""One video's telemetry checks for the pipeline: the second log's combination (:mod:`.combine`), the log's
faults (:mod:`.faults`) and the gimbal-yaw bias (:mod:`.yaw_bias`), as run.json's per-video ``telemetry``
entry and its assumption notes."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.records import Intrinsics, PoseSeries
from analyzer.telemetry.faults import detect_faults

log = logging.getLogger(__name__)


def telemetry_report(
    flight_log: PoseSeries, source: Any, frame_times_ns: np.ndarray, cfg: Any, intrinsics: Intrinsics
) -> tuple[PoseSeries, dict[str, Any], list[str]]:
    """One video's telemetry checks: ``(the log to use, run.json's "telemetry" entry, assumption notes)``.
    ``cfg`` is the video's TelemetryParams; ``source`` its frames (for the image motion)."""
    from analyzer.telemetry.yaw_bias import resolve_yaw_bias

    notes: list[str] = []
    if cfg.flight_log:
        flight_log = _combined(flight_log, cfg)
        from analyzer.telemetry.combine import combined_note

        notes.append(combined_note(flight_log.meta))
    faults = detect_faults(flight_log)
    flight_log, yaw, stale = resolve_yaw_bias(flight_log, source, frame_times_ns, cfg, intrinsics)
    faults = sorted(faults + stale, key=lambda f: f.start_s)
    notes += [fault.note() for fault in faults]
    if yaw is not None:
        notes.append(yaw.note())
        kept = yaw.mode == "estimate" and not yaw.observable  # asked for, not applied
        large = yaw.mode == "report" and yaw.observable and abs(yaw.bias_deg) > max(3 * yaw.sigma_deg, 2.0)
        if kept or large:
            log.warning("%s: %s", flight_log.source, yaw.note())
    report = {
        "faults": [dataclasses.asdict(f) for f in faults],
        "yaw_bias": None if yaw is None else yaw.as_dict(),
        "combined": flight_log.meta.get("combined"),
    }
    return flight_log, report, notes


def _combined(video_log: PoseSeries, cfg: Any) -> PoseSeries:
    """The video's log combined with ``[telemetry] flight_log`` (:mod:`analyzer.telemetry.combine`)."""
    from analyzer.telemetry import load_flight_log
    from analyzer.telemetry.combine import combine_logs

    flight = load_flight_log(Path(cfg.flight_log), dataclasses.replace(cfg, format="auto", flight_log=""))
    return combine_logs(video_log, flight)

"""The ``[output]`` table: which media a run writes beside its tables."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from analyzer.params import Params, param


@dataclass(frozen=True)
class OutputParams(Params):
    """``[output]`` table."""

    clips: bool = param(True, doc="write a short clip per candidate")
    thumbnails: bool = param(True, doc="write a thumbnail per candidate")
    max_clips: int = param(20, lo=0)
    clip_max_s: float = param(60.0, lo=0.0, lo_open=True)
    clip_fps: float = param(
        0.0, lo=0.0, doc="clips show every Nth video frame, N = the video's rate / this (rounded); 0: every frame"
    )  # at the pipeline's analysis rate a clip shows the frames the detector saw, each with its own boxes
    validate: bool = param(True, doc="validate every output against its schema")
    report_tiles: str = param(
        "", doc="tile URL template for report.html's map ({z}/{x}/{y}); empty: a metric grid, no request made"
    )
    coverage_max_gsd_m: float = param(
        0.10, lo=0.0, lo_open=True, doc="coverage.geojson: coarsest ground sample distance that counts as seen"
    )  # 0.10 m/px: a 0.5 m wide person spans at least 5 pixels
    coverage_cell_m: float = param(10.0, lo=0.5, doc="coverage.geojson: side of a grid cell (looks, best GSD)")
    coverage_frame_stride: int = param(5, lo=1, doc="coverage.geojson: the footprint of every Nth frame")
    # measured on the demo (2700 frames at 30 fps): every frame 5.3 s, every 5th 0.9 s, union area 1.3 % smaller

    @classmethod
    def from_table(cls, table: Any, key: str = "output") -> OutputParams:
        return super().from_table(table, key)

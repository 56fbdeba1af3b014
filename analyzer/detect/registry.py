"""Detector registry: the ``type`` of a ``[detect]`` table names a builder, imported lazily.

Each builder is a :data:`DetectorBuilder`, ``build(params: dict, key: str) -> Detector``; ``key`` is the dotted
TOML key of the table, used in ConfigError messages. Fusion/cascade builders receive nested detector tables
and call :func:`build_detector` for them. Adding a detector kind is one line here (its module is imported the
first time a pipeline names it, so OpenCV contrib / ONNX Runtime load only when used).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from analyzer.detect.base import Detector
from analyzer.registry import Registry

DetectorBuilder = Callable[[dict[str, Any], str], Detector]

DETECTORS: Registry[DetectorBuilder] = Registry("detector", "detect.type")
DETECTORS.register_lazy("hotspot", "analyzer.detect.hotspot:build")
DETECTORS.register_lazy("haar", "analyzer.detect.haar:build")
DETECTORS.register_lazy("hog", "analyzer.detect.hog:build")
DETECTORS.register_lazy("onnx", "analyzer.detect.onnx_detector:build")
DETECTORS.register_lazy("fusion", "analyzer.detect.fusion:build_fusion")
DETECTORS.register_lazy("cascade", "analyzer.detect.fusion:build_cascade")
DETECTORS.register_lazy("hybrid", "analyzer.detect.fusion:build_hybrid")


def build_detector(params: Any, key: str = "detect") -> Detector:
    """Build the detector a config table describes (``params["type"]`` selects it), or the one its parsed
    parameters (:func:`analyzer.detect._params.parse_detector`) describe."""
    from analyzer.detect._params import DetectorParams

    if isinstance(params, DetectorParams):
        return DETECTORS.get(params.type, f"{key}.type")(params, key)  # type: ignore[arg-type]
    builder = DETECTORS.get(params.get("type"), f"{key}.type")
    rest = {k: v for k, v in params.items() if k != "type"}
    return builder(rest, key)

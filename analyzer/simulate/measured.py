"""The real-footage statistics the simulator draws from: ``analyzer/data/simulate/thermal_stats.json``.

Written by ``tools/measure_thermal_stats.py`` from HIT-UAV train+val (8-bit display levels). A distribution is
given by its 5/25/50/75/95 % quantiles; :func:`draw` samples it by the piecewise-linear inverse CDF through
those points, extended linearly to the 0 % and 100 % ends (clipped at 0 for spreads).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.errors import InputError

STATS_PATH = Path(__file__).resolve().parents[1] / "data" / "simulate" / "thermal_stats.json"
BIN = "all"  # the margin over daylight x altitude x angle


@functools.lru_cache(maxsize=None)
def _stats(bin_name: str = BIN) -> dict[str, Any]:
    try:
        report = json.loads(STATS_PATH.read_text(encoding="utf-8"))
        return dict(report["bins"][bin_name])
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(STATS_PATH, f"cannot read the measured statistics: {exc}") from None


def quantile_points(key: str, bin_name: str = BIN) -> tuple[np.ndarray, np.ndarray]:
    """(probabilities (7,), values (7,)) of a measured distribution; ``key`` is a dotted path in the bin."""
    node: Any = _stats(bin_name)
    for part in key.split("."):
        node = node[part]
    q = np.asarray(node, np.float64)  # at 5, 25, 50, 75, 95 %
    p = np.array([0.05, 0.25, 0.5, 0.75, 0.95])
    lo = max(0.0, q[0] - (q[1] - q[0]) * 0.05 / 0.2)
    hi = q[-1] + (q[-1] - q[-2]) * 0.05 / 0.2
    return np.concatenate([[0.0], p, [1.0]]), np.concatenate([[lo], q, [hi]])


def median(key: str, bin_name: str = BIN) -> float:
    return float(quantile_points(key, bin_name)[1][3])


def draw(rng: np.random.Generator, key: str, size: int | tuple[int, ...], bin_name: str = BIN) -> np.ndarray:
    """``size`` draws from the measured distribution ``key`` (of the bin ``bin_name``)."""
    p, v = quantile_points(key, bin_name)
    return np.interp(rng.random(size), p, v)


def to_distribution(key: str, uniform: np.ndarray, bin_name: str = BIN) -> np.ndarray:
    """Map values in 0..1 (e.g. a smooth field's ranks) onto the measured distribution ``key``."""
    p, v = quantile_points(key, bin_name)
    return np.interp(uniform, p, v).astype(np.float32)


PERSON_CONTRAST_KEY = "contrast_levels"
TEXTURE_KEY = "texture_robust_std_levels.background"
RING_STD_KEY = "ring_robust_std_levels"  # around each person, 1-2 box sizes out
LOCAL_SNR_KEY = "local_snr"
PERSON_SIZE_KEYS = ("person_box_px.width", "person_box_px.height")

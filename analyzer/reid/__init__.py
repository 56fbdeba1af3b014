"""Re-identification: appearance descriptors of track crops, per-track sampling, and relinking of tracks into
persons across gaps, passes and videos of one mission.

Config (``[reid]`` table)::

    [reid]
    enabled = true         # the pipeline samples appearance and relinks only when true
    [reid.descriptor]      # analyzer.reid.descriptors.build_descriptor; type = stats | hog | centrist | onnx
    type = "stats"
    [reid.collect]         # CollectParams
    every_k_matched = 5
    [reid.relink]          # RelinkParams
    max_gap_s = 10.0
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from analyzer.errors import ConfigError
from analyzer.reid import params as _p
from analyzer.reid.collector import CollectParams, TrackAppearanceCollector
from analyzer.reid.descriptors import AppearanceDescriptor, build_descriptor
from analyzer.reid.metrics import Fragmentation, RetrievalScores, fragmentation, ranked_retrieval, retrieval_scores
from analyzer.reid.relink import RelinkParams, relink

__all__ = [
    "AppearanceDescriptor",
    "CollectParams",
    "Fragmentation",
    "ReidConfig",
    "RelinkParams",
    "RetrievalScores",
    "TrackAppearanceCollector",
    "build_collector",
    "build_descriptor",
    "fragmentation",
    "ranked_retrieval",
    "relink",
    "retrieval_scores",
]


@dataclass(frozen=True)
class ReidConfig:
    """The resolved ``[reid]`` table."""

    enabled: bool
    descriptor: AppearanceDescriptor
    collect: CollectParams
    relink: RelinkParams

    @classmethod
    def from_config(cls, params: dict[str, Any], key: str = "reid") -> ReidConfig:
        _p.check_keys(params, ("enabled", "descriptor", "collect", "relink"), key)
        tables = {}
        for name in ("descriptor", "collect", "relink"):
            value = params.get(name, {})
            if not isinstance(value, dict):
                raise ConfigError(f"{key}.{name}", "must be a table")
            tables[name] = value
        return cls(
            enabled=_p.boolean(params, "enabled", False, key),
            descriptor=build_descriptor(tables["descriptor"], f"{key}.descriptor"),
            collect=CollectParams.from_config(tables["collect"], f"{key}.collect"),
            relink=RelinkParams.from_config(tables["relink"], f"{key}.relink"),
        )

    def new_collector(self, video: str = "") -> TrackAppearanceCollector:
        return TrackAppearanceCollector(self.descriptor, self.collect, video)


def build_collector(params: dict[str, Any], key: str = "reid") -> TrackAppearanceCollector:
    """A collector for the whole mission from the ``[reid]`` table (feed it ``add(video, ctx, states)``)."""
    return ReidConfig.from_config(params, key).new_collector()

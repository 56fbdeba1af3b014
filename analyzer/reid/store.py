"""``reid.parquet``: the appearance descriptors a run sampled per track, as the relink used them.

One row per kept sample: ``video``, ``track_id``, ``sample`` (0.. in the order sampled) and ``descriptor``
(list of float32, the descriptor's L2-normalised row; every row of a run has the same length). ``evaluate``
scores re-identification retrieval from this file, so what it ranks is what the run's relink compared; the
resolved ``[reid.descriptor]`` table in run.json says which descriptor made the rows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from analyzer.errors import InputError

REID_SCHEMA = pa.schema(
    [
        pa.field("video", pa.string()),
        pa.field("track_id", pa.int64()),
        pa.field("sample", pa.int32()),
        pa.field("descriptor", pa.list_(pa.float32())),
    ]
)


def write_descriptors(path: Path, descriptors: dict[tuple[str, int], np.ndarray]) -> None:
    """Write ``{(video, track_id): (K, D)}`` descriptor sets (written temp-then-rename)."""
    keys = sorted(descriptors)
    table = REID_SCHEMA.empty_table()
    if keys:
        sets = [np.asarray(descriptors[k], np.float32).reshape(len(descriptors[k]), -1) for k in keys]
        counts = np.array([len(s) for s in sets], np.int64)
        dim = sets[0].shape[1]
        offsets = np.arange(int(counts.sum()) + 1, dtype=np.int32) * dim
        table = pa.Table.from_arrays(
            [
                pa.array(np.repeat([k[0] for k in keys], counts).astype(str), pa.string()),
                pa.array(np.repeat([k[1] for k in keys], counts).astype(np.int64), pa.int64()),
                pa.array(np.concatenate([np.arange(c) for c in counts]).astype(np.int32), pa.int32()),
                pa.ListArray.from_arrays(offsets, pa.array(np.concatenate(sets).reshape(-1), pa.float32())),
            ],
            schema=REID_SCHEMA,
        )
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp, compression="zstd")
    tmp.replace(path)


def read_descriptors(path: Path) -> dict[tuple[str, int], np.ndarray]:
    """``{(video, track_id): (K, D) float32}`` from a ``reid.parquet``."""
    path = Path(path)
    try:
        df = pd.read_parquet(path)
    except (OSError, pa.ArrowException) as exc:
        raise InputError(path, f"not a readable reid.parquet: {exc}") from None
    if list(df.columns) != REID_SCHEMA.names:
        raise InputError(path, f"columns {list(df.columns)} differ from {REID_SCHEMA.names}")
    out: dict[tuple[str, int], np.ndarray] = {}
    for (video, track_id), g in df.sort_values(["video", "track_id", "sample"]).groupby(["video", "track_id"]):
        out[(str(video), int(track_id))] = np.stack(g["descriptor"].to_numpy()).astype(np.float32)
    return out

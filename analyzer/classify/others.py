"""What the classifier demoted, kept for the coordinator: ``others.geojson`` and ``others.csv``; and the class id
of the demoted tracks written back into tracks.parquet and detections.parquet.

One row (one Point feature) per demoted track, in time order: what it is (``label``, e.g. "animal"), the
classifier's probability (pooled over the tracks re-identification made one individual), video, track id, time
span, fused position with its 95 % radius, and the size and speed the decision rested on.
Schemas: ``schemas/others.geojson.schema.json`` and ``schemas/others.csv.schema.json``.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from analyzer.classify import Classification
from analyzer.classify.features import KEY_COLUMNS
from analyzer.geo.local import LocalFrame
from analyzer.report.atomic import atomic_write_text
from analyzer.report.geojson import point_feature, write_feature_collection

NS = 1_000_000_000
OTHERS_CSV_COLUMNS = (
    "label",
    "probability",
    "video",
    "track_id",
    "t_start_s",
    "t_end_s",
    "frame_start",
    "frame_end",
    "lat_deg",
    "lon_deg",
    "east_m",
    "north_m",
    "uncertainty_95_m",
    "n_frames",
    "size_m",
    "long_m",
    "speed_mps",
)
_DECIMALS = {"probability": 4, "lat_deg": 7, "lon_deg": 7, "t_start_s": 3, "t_end_s": 3}  # others 2
_TEXT = frozenset({"label", "video"})
_INTEGER = frozenset({"track_id", "frame_start", "frame_end", "n_frames"})


def _place_rows(
    rows: pd.DataFrame, local: LocalFrame, n_frames: str, extra: Callable[[Any], dict[str, Any]]
) -> list[dict[str, Any]]:
    """``others.csv`` rows of time-sorted track summaries: the columns every listed place has (video, track,
    span, fused position with its 95 % radius, frames), then ``extra(row)``'s label, probability, size, speed."""
    rows = rows.sort_values(["t_start_ns", "video", "track_id"], kind="stable")
    east, north = rows["east_m"].to_numpy(np.float64), rows["north_m"].to_numpy(np.float64)
    latlon = local.to_wgs84(east, north)[:, :2]
    located = np.isfinite(east)
    out = []
    for k, r in enumerate(rows.itertuples()):
        row = {
            "video": str(r.video),
            "track_id": int(r.track_id),
            "t_start_s": r.t_start_ns / NS,
            "t_end_s": r.t_end_ns / NS,
            "frame_start": int(r.frame_start),
            "frame_end": int(r.frame_end),
            "lat_deg": float(latlon[k, 0]) if located[k] else float("nan"),
            "lon_deg": float(latlon[k, 1]) if located[k] else float("nan"),
            "east_m": float(east[k]),
            "north_m": float(north[k]),
            "uncertainty_95_m": float(r.uncertainty_95_m),
            "n_frames": int(getattr(r, n_frames)),
        } | extra(r)
        out.append({name: row[name] for name in OTHERS_CSV_COLUMNS})
    return out


def other_rows(result: Classification, summaries: pd.DataFrame, local: LocalFrame) -> list[dict[str, Any]]:
    """One dict per demoted track (``OTHERS_CSV_COLUMNS``), in time order; NaN where a value is unknown."""
    demoted = result.demoted
    if demoted.empty:
        return []
    rows = demoted.merge(summaries.drop(columns=["class_id"]), on=list(KEY_COLUMNS), how="left")
    return _place_rows(
        rows,
        local,
        "n_frames",
        lambda r: {
            "label": str(r.label),
            "probability": float(r.group_probability),
            "size_m": float(r.size_m),
            "long_m": float(r.long_m),
            "speed_mps": float(r.speed_mps),
        },
    )


def _cell(name: str, value: Any) -> str:
    if name in _TEXT:
        return str(value)
    if name in _INTEGER:
        return str(int(value))
    f = float(value)
    return "" if not np.isfinite(f) else f"{f:.{_DECIMALS.get(name, 2)}f}"


def write_others(out_dir: Path, rows: list[dict[str, Any]]) -> None:
    """``others.geojson`` (Points, layer name "others") and ``others.csv`` (header, one row each), atomically."""
    features = []
    for row in rows:
        props = {"kind": "other"} | {k: _rounded(k, v) for k, v in row.items() if k not in ("lat_deg", "lon_deg")}
        features.append(point_feature(row["lat_deg"], row["lon_deg"], props))
    write_feature_collection(out_dir / "others.geojson", features, name="others")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(OTHERS_CSV_COLUMNS)
    for row in rows:
        writer.writerow([_cell(name, row[name]) for name in OTHERS_CSV_COLUMNS])
    atomic_write_text(out_dir / "others.csv", buf.getvalue())


def _rounded(name: str, value: Any) -> Any:
    if name in _TEXT or name in _INTEGER:
        return value
    f = float(value)
    return round(f, _DECIMALS.get(name, 2)) if np.isfinite(f) else None


def faint_rows(faint: pd.DataFrame, local: LocalFrame) -> list[dict[str, Any]]:
    """``others.csv`` rows (label "faint", no probability, size and speed unknown) for the track summaries that
    the ranking's scene-relative evidence gate left out of the candidates (:func:`analyzer.rank.faint_tracks`)."""
    if faint.empty:
        return []
    nan = float("nan")
    unknown = {"label": "faint", "probability": nan, "size_m": nan, "long_m": nan, "speed_mps": nan}
    return _place_rows(faint, local, "n_matched", lambda r: unknown)


def relabel_tables(out_dir: Path, observations: pd.DataFrame, result: Classification) -> dict[str, int]:
    """Give the demoted tracks' rows in tracks.parquet, and the detections they matched in detections.parquet,
    ``result.class_id`` (see :func:`relabel_tracks`)."""
    return relabel_tracks(out_dir, observations, result.demoted[list(KEY_COLUMNS)], result.class_id)


def relabel_tracks(out_dir: Path, observations: pd.DataFrame, demoted: pd.DataFrame, class_id: int) -> dict[str, int]:
    """Give the rows of the tracks ``demoted`` (columns video, track_id) in tracks.parquet, and the detections they
    matched in detections.parquet, ``class_id``; each file is rewritten row group by row group into a temporary
    file, then renamed. Returns the number of rows changed per file."""
    demoted = demoted[list(KEY_COLUMNS)]
    if demoted.empty:
        return {"tracks.parquet": 0, "detections.parquet": 0}
    track_keys = pd.MultiIndex.from_frame(demoted)
    rows = observations[pd.MultiIndex.from_frame(observations[list(KEY_COLUMNS)]).isin(track_keys)]
    rows = rows[rows["det_index"] >= 0]
    det_keys = pd.MultiIndex.from_frame(rows[["video", "frame", "det_index"]].astype({"det_index": np.int64}))
    return {
        "tracks.parquet": _relabel(out_dir / "tracks.parquet", list(KEY_COLUMNS), track_keys, class_id),
        "detections.parquet": _relabel(
            out_dir / "detections.parquet", ["video", "frame", "det_index"], det_keys, class_id
        ),
    }


def _relabel(path: Path, key_columns: list[str], keys: pd.MultiIndex, class_id: int) -> int:
    source = pq.ParquetFile(path)
    schema = source.schema_arrow
    tmp = path.with_name(path.name + ".relabel")
    changed = 0
    with pq.ParquetWriter(tmp, schema, compression="zstd") as writer:
        for i in range(source.num_row_groups):
            table = source.read_row_group(i)
            frame = table.select(key_columns).to_pandas()
            frame = frame.astype({c: np.int64 for c in key_columns if c != "video"})
            hit = pd.MultiIndex.from_frame(frame).isin(keys)
            if hit.any():
                column = table.column("class_id").to_numpy().copy()
                column[hit] = class_id
                changed += int(hit.sum())
                table = table.set_column(
                    schema.get_field_index("class_id"), schema.field("class_id"), pa.array(column, pa.int16())
                )
            writer.write_table(table)
    os.replace(tmp, path)
    return changed


def apply_to_run(
    out_dir: Path, result: Classification, observations: pd.DataFrame, summaries: pd.DataFrame, local: LocalFrame
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Demote in the run directory (both Parquet tables, ``others.*``) and in the in-memory tables; returns the
    tracks table and the track summaries with the demoted tracks' class id."""
    from analyzer.classify import demote

    relabel_tables(out_dir, observations, result)
    observations = demote(observations, result)
    summaries = demote(summaries, result)
    write_others(out_dir, other_rows(result, summaries, local))
    return observations, summaries

"""Streaming table writers: detections, tracks and telemetry as Parquet; candidates as CSV.

The Parquet writers keep fixed Arrow schemas (``DETECTIONS_SCHEMA``, ``TRACKS_SCHEMA``, ``TELEMETRY_SCHEMA``)
and buffer columns as numpy chunks; a row group is written every ``row_group_rows`` rows so memory stays flat
however long the video. Use them as context managers::

    with DetectionTableWriter(out / "detections.parquet") as w:
        w.write("flight1.mp4", frame.index, frame.t_ns, detections, ground_en)

Missing values are NaN (floats). ``east_m``/``north_m`` are ENU metres about the mission origin; ``lat_deg``/
``lon_deg`` WGS84 degrees.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from analyzer.errors import InputError, OutputError
from analyzer.records import POSE_FIELDS, Candidate, Detections, PoseSeries, TrackStates

from .atomic import atomic_write_text

DEFAULT_ROW_GROUP_ROWS = 8192  # rows buffered before a row group is written (a few hundred kB per group)
PARQUET_COMPRESSION = "zstd"

_BOX_FIELDS = [pa.field(name, pa.float32()) for name in ("x1", "y1", "x2", "y2")]

DETECTIONS_SCHEMA = pa.schema(
    [
        pa.field("video", pa.string()),
        pa.field("frame", pa.int64()),
        pa.field("t_ns", pa.int64()),
        pa.field("det_index", pa.int32()),
        *_BOX_FIELDS,
        pa.field("score", pa.float32()),
        pa.field("class_id", pa.int16()),
        pa.field("contrast", pa.float32()),
        pa.field("east_m", pa.float64()),
        pa.field("north_m", pa.float64()),
    ]
)

TRACKS_SCHEMA = pa.schema(
    [
        pa.field("video", pa.string()),
        pa.field("frame", pa.int64()),
        pa.field("t_ns", pa.int64()),
        pa.field("track_id", pa.int64()),
        *_BOX_FIELDS,
        pa.field("score", pa.float32()),
        pa.field("class_id", pa.int16()),
        pa.field("confirmed", pa.bool_()),
        pa.field("matched", pa.bool_()),
        pa.field("det_index", pa.int32()),
        pa.field("contrast", pa.float32()),
        pa.field("east_m", pa.float64()),
        pa.field("north_m", pa.float64()),
        pa.field("lat_deg", pa.float64()),
        pa.field("lon_deg", pa.float64()),
    ]
)

TELEMETRY_SCHEMA = pa.schema(
    [
        pa.field("video", pa.string()),
        pa.field("frame", pa.int64()),
        pa.field("t_ns", pa.int64()),
        *[pa.field(name, pa.float64()) for name in POSE_FIELDS],
        pa.field("flags", pa.int32()),
        pa.field("east_m", pa.float64()),
        pa.field("north_m", pa.float64()),
        pa.field("up_m", pa.float64()),
    ]
)


class _ParquetTableWriter:
    """Buffers numpy column chunks and writes them as row groups of a fixed schema."""

    schema: pa.Schema

    def __init__(self, path: str | Path, row_group_rows: int = DEFAULT_ROW_GROUP_ROWS) -> None:
        if row_group_rows < 1:
            raise ValueError("row_group_rows must be >= 1")
        self.path = Path(path)
        self.row_group_rows = row_group_rows
        self.rows_written = 0
        self._chunks: dict[str, list[np.ndarray]] = {
            name: [] for name in self.schema.names if name != "video"
        }
        self._videos: list[tuple[str, int]] = []  # (video, rows) per appended chunk
        self._buffered = 0
        try:
            self._writer: pq.ParquetWriter | None = pq.ParquetWriter(
                self.path, self.schema, compression=PARQUET_COMPRESSION
            )
        except OSError as exc:
            raise OutputError(self.path, f"cannot write: {exc}") from exc

    def __enter__(self) -> _ParquetTableWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _append(self, video: str, n: int, columns: dict[str, Any]) -> None:
        if self._writer is None:
            raise ValueError(f"{self.path}: writer is closed")
        if n == 0:
            return
        for name, chunks in self._chunks.items():
            value = columns[name]
            dtype = self.schema.field(name).type.to_pandas_dtype()
            chunks.append(
                np.array(np.broadcast_to(np.asarray(value, dtype), (n,)))
            )  # copy: callers may reuse
        self._videos.append((video, n))
        self._buffered += n
        if self._buffered >= self.row_group_rows:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one row group."""
        if self._writer is None or self._buffered == 0:
            return
        names = np.array([v for v, _ in self._videos], dtype=object)
        counts = np.array([c for _, c in self._videos], dtype=np.int64)
        arrays = []
        for f in self.schema:
            if f.name == "video":
                arrays.append(pa.array(np.repeat(names, counts), type=f.type))
            else:
                arrays.append(pa.array(np.concatenate(self._chunks[f.name]), type=f.type))
        batch = pa.RecordBatch.from_arrays(arrays, schema=self.schema)
        try:
            self._writer.write_batch(batch)
        except OSError as exc:
            raise OutputError(self.path, f"cannot write: {exc}") from exc
        self.rows_written += self._buffered
        for chunks in self._chunks.values():
            chunks.clear()
        self._videos.clear()
        self._buffered = 0

    def close(self) -> None:
        if self._writer is None:
            return
        try:
            self.flush()
        finally:
            self._writer.close()
            self._writer = None


def _ground_columns(ground_en: np.ndarray | None, n: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    if ground_en is None:
        nan = np.full(n, np.nan)
        return nan, nan
    g = np.asarray(ground_en, np.float64)
    if g.shape != (n, 2):
        raise ValueError(f"{what} must be (N, 2) east/north metres, got {g.shape} for N={n}")
    return g[:, 0], g[:, 1]


class DetectionTableWriter(_ParquetTableWriter):
    """``detections.parquet``: one row per detection."""

    schema = DETECTIONS_SCHEMA

    def write(
        self,
        video: str,
        frame_index: int,
        t_ns: int,
        detections: Detections,
        ground_en: np.ndarray | None = None,
    ) -> None:
        """Append one frame's detections; ``ground_en`` ``(N, 2)``: east/north metres of each ground point."""
        n = len(detections)
        east, north = _ground_columns(ground_en, n, "ground_en")
        xyxy = detections.xyxy
        self._append(
            video,
            n,
            {
                "frame": frame_index,
                "t_ns": t_ns,
                "det_index": np.arange(n),
                "x1": xyxy[:, 0],
                "y1": xyxy[:, 1],
                "x2": xyxy[:, 2],
                "y2": xyxy[:, 3],
                "score": detections.score,
                "class_id": detections.class_id,
                "contrast": detections.contrast,
                "east_m": east,
                "north_m": north,
            },
        )


class TrackTableWriter(_ParquetTableWriter):
    """``tracks.parquet``: one row per live track per processed frame."""

    schema = TRACKS_SCHEMA

    def write(
        self,
        video: str,
        frame_index: int,
        t_ns: int,
        states: TrackStates,
        ground_en: np.ndarray | None = None,
        latlon: np.ndarray | None = None,
    ) -> None:
        """Append one frame's track states; ``ground_en`` ``(M, 2)`` metres, ``latlon`` ``(M, 2)`` degrees."""
        m = len(states)
        east, north = _ground_columns(ground_en, m, "ground_en")
        lat, lon = _ground_columns(latlon, m, "latlon")
        xyxy = states.xyxy
        self._append(
            video,
            m,
            {
                "frame": frame_index,
                "t_ns": t_ns,
                "track_id": states.track_id,
                "x1": xyxy[:, 0],
                "y1": xyxy[:, 1],
                "x2": xyxy[:, 2],
                "y2": xyxy[:, 3],
                "score": states.score,
                "class_id": states.class_id,
                "confirmed": states.confirmed,
                "matched": states.matched,
                "det_index": states.det_index,
                "contrast": states.contrast,
                "east_m": east,
                "north_m": north,
                "lat_deg": lat,
                "lon_deg": lon,
            },
        )


class TelemetryTableWriter(_ParquetTableWriter):
    """``telemetry.parquet``: the pose interpolated at each frame time."""

    schema = TELEMETRY_SCHEMA

    def write_series(
        self, video: str, frame_indices: np.ndarray, poses: PoseSeries, enu: np.ndarray | None = None
    ) -> None:
        """Append poses at frames ``frame_indices`` (length N); ``enu`` ``(N, 3)``: camera ENU metres."""
        n = len(poses)
        frames = np.asarray(frame_indices, np.int64)
        if frames.shape != (n,):
            raise ValueError(f"frame_indices must be ({n},), got {frames.shape}")
        if enu is None:
            enu_a = np.full((n, 3), np.nan)
        else:
            enu_a = np.asarray(enu, np.float64)
            if enu_a.shape != (n, 3):
                raise ValueError(f"enu must be (N, 3), got {enu_a.shape} for N={n}")
        # Slice long series so a row group never grows far past row_group_rows.
        for start in range(0, n, self.row_group_rows):
            sl = slice(start, min(n, start + self.row_group_rows))
            columns: dict[str, Any] = {"frame": frames[sl], "t_ns": poses.t_ns[sl], "flags": poses.flags[sl]}
            columns.update({name: getattr(poses, name)[sl] for name in POSE_FIELDS})
            columns.update({"east_m": enu_a[sl, 0], "north_m": enu_a[sl, 1], "up_m": enu_a[sl, 2]})
            self._append(video, sl.stop - sl.start, columns)


# ---------------------------------------------------------------------------------------------- candidates
# candidates.csv: one row per Candidate, header CANDIDATE_CSV_COLUMNS. Conversion of a csv.DictReader row back
# to typed values (parse_candidates_csv) is: empty string -> None (a NaN or absent value); integer columns ->
# int; number columns -> float; track_ids -> list of int split on ';'; notes -> list of str split on ' | '.
# schemas/candidates.csv.schema.json describes one row after that conversion.

CANDIDATE_CSV_COLUMNS = (
    "rank",
    "score",
    "video",
    "t_start_s",
    "t_end_s",
    "t_start_ns",
    "t_end_ns",
    "frame_start",
    "frame_end",
    "lat_deg",
    "lon_deg",
    "east_m",
    "north_m",
    "utm_zone",
    "utm_easting_m",
    "utm_northing_m",
    "mgrs",
    "uncertainty_95_m",
    "ellipse_major_95_m",
    "ellipse_minor_95_m",
    "ellipse_orientation_deg",
    "track_ids",
    "n_frames",
    "n_viewpoints",
    "mean_confidence",
    "mean_contrast",
    "clip",
    "thumbnail",
    "notes",
)
_CSV_INT_COLUMNS = frozenset(
    {"rank", "t_start_ns", "t_end_ns", "frame_start", "frame_end", "n_frames", "n_viewpoints"}
)
_CSV_STR_COLUMNS = frozenset({"video", "clip", "thumbnail", "utm_zone", "mgrs"})
_CSV_DECIMALS = {"lat_deg": 7, "lon_deg": 7, "t_start_s": 3, "t_end_s": 3}  # others: 2 (metres), 4 (scores)
_CSV_SCORE_COLUMNS = frozenset({"score", "mean_confidence", "mean_contrast"})
TRACK_ID_SEPARATOR = ";"
NOTES_SEPARATOR = " | "


def _fmt_float(value: float, decimals: int) -> str:
    return "" if not math.isfinite(value) else f"{value:.{decimals}f}"


def candidate_csv_row(c: Candidate) -> dict[str, str]:
    """The CSV cells of one candidate (all strings); UTM, MGRS: :func:`analyzer.report.exports.grid_reference`."""
    from .exports import grid_reference

    ref = grid_reference(c.lat_deg, c.lon_deg)
    values: dict[str, Any] = {
        "rank": c.rank,
        "score": c.score,
        "video": c.video,
        "t_start_s": c.t_start_ns / 1e9,
        "t_end_s": c.t_end_ns / 1e9,
        "t_start_ns": c.t_start_ns,
        "t_end_ns": c.t_end_ns,
        "frame_start": c.frame_start,
        "frame_end": c.frame_end,
        "lat_deg": c.lat_deg,
        "lon_deg": c.lon_deg,
        "east_m": c.east_m,
        "north_m": c.north_m,
        "utm_zone": ref.utm_zone,
        "utm_easting_m": ref.utm_easting_m,
        "utm_northing_m": ref.utm_northing_m,
        "mgrs": ref.mgrs,
        "uncertainty_95_m": c.uncertainty_95_m,
        "ellipse_major_95_m": c.ellipse_major_95_m,
        "ellipse_minor_95_m": c.ellipse_minor_95_m,
        "ellipse_orientation_deg": c.ellipse_orientation_deg,
        "n_frames": c.n_frames,
        "n_viewpoints": c.n_viewpoints,
        "mean_confidence": c.mean_confidence,
        "mean_contrast": c.mean_contrast,
        "clip": c.clip,
        "thumbnail": c.thumbnail,
    }
    row: dict[str, str] = {}
    for name in CANDIDATE_CSV_COLUMNS:
        if name == "track_ids":
            row[name] = TRACK_ID_SEPARATOR.join(str(int(t)) for t in c.track_ids)
        elif name == "notes":
            row[name] = NOTES_SEPARATOR.join(n.replace(NOTES_SEPARATOR, " ; ") for n in c.notes)
        elif name in _CSV_INT_COLUMNS:
            row[name] = str(int(values[name]))
        elif name in _CSV_STR_COLUMNS:
            row[name] = str(values[name])
        else:
            decimals = _CSV_DECIMALS.get(name, 4 if name in _CSV_SCORE_COLUMNS else 2)
            row[name] = _fmt_float(float(values[name]), decimals)
    return row


def write_candidates_csv(path: str | Path, candidates: Iterable[Candidate]) -> None:
    """Write ``candidates.csv`` atomically (UTF-8, header row, one row per candidate in the given order)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CANDIDATE_CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for c in candidates:
        writer.writerow(candidate_csv_row(c))
    atomic_write_text(path, buf.getvalue())


def convert_candidate_csv_row(row: dict[str, str]) -> dict[str, Any]:
    """One ``csv.DictReader`` row -> typed values (see the comment above); ValueError on a bad cell."""
    out: dict[str, Any] = {}
    for name, cell in row.items():
        if name is None:  # more cells than header names
            raise ValueError(f"extra cells {cell!r}")
        if cell is None:
            raise ValueError(f"missing cell {name!r}")
        if name in _CSV_STR_COLUMNS:
            out[name] = cell
        elif name == "track_ids":
            out[name] = [int(t) for t in cell.split(TRACK_ID_SEPARATOR)] if cell else []
        elif name == "notes":
            out[name] = cell.split(NOTES_SEPARATOR) if cell else []
        elif cell == "":
            out[name] = None
        elif name in _CSV_INT_COLUMNS:
            out[name] = int(cell)
        else:
            out[name] = float(cell)
    return out


def parse_candidates_csv(path: str | Path) -> tuple[list[str], list[dict[str, Any]]]:
    """Read ``candidates.csv``: its header and its rows converted to typed values."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            header = list(reader.fieldnames or [])
            rows = []
            for line_no, row in enumerate(reader, start=2):
                try:
                    rows.append(convert_candidate_csv_row(row))
                except ValueError as exc:
                    raise InputError(f"{path}:{line_no}", str(exc)) from exc
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from exc
    return header, rows


def read_candidates_csv(path: str | Path) -> list[Candidate]:
    """``candidates.csv`` -> Candidates: :func:`write_candidates_csv` inverted, to the written precision."""
    _, rows = parse_candidates_csv(path)

    def num(value: float | None) -> float:
        return float("nan") if value is None else float(value)

    return [
        Candidate(
            rank=r["rank"],
            score=num(r["score"]),
            video=r["video"],
            t_start_ns=r["t_start_ns"],
            t_end_ns=r["t_end_ns"],
            frame_start=r["frame_start"],
            frame_end=r["frame_end"],
            lat_deg=num(r["lat_deg"]),
            lon_deg=num(r["lon_deg"]),
            east_m=num(r["east_m"]),
            north_m=num(r["north_m"]),
            uncertainty_95_m=num(r["uncertainty_95_m"]),
            track_ids=tuple(r["track_ids"]),
            n_frames=r["n_frames"],
            n_viewpoints=r["n_viewpoints"],
            mean_confidence=num(r["mean_confidence"]),
            mean_contrast=num(r["mean_contrast"]),
            clip=r["clip"],
            thumbnail=r["thumbnail"],
            notes=tuple(r["notes"]),
            ellipse_major_95_m=num(r.get("ellipse_major_95_m")),  # absent in an older candidates.csv
            ellipse_minor_95_m=num(r.get("ellipse_minor_95_m")),
            ellipse_orientation_deg=num(r.get("ellipse_orientation_deg")),
        )
        for r in rows
    ]

"""The run's one writer layer: every file of a run directory is written through a :class:`RunSink`, which records
what it wrote (run.json's ``outputs``).

The per-frame tables stream, one video at a time, into part files of that video's own (``.parts/NNNN/``, memory
flat however long the video); the serial loop and the Dask workers write the same parts. Once the mission-level
stages have computed the class overrides (the classifier's class 10, the evidence gate's class 11: in memory, on
the observations), :meth:`RunSink.write_tables` writes ``detections``/``tracks``/``telemetry.parquet`` once, in
the mission's video order, row group by row group with the overrides applied, and removes the parts.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from analyzer.errors import OutputError
from analyzer.geo.local import LocalFrame

from .tables import PARQUET_COMPRESSION, DetectionTableWriter, TelemetryTableWriter, TrackTableWriter

log = logging.getLogger(__name__)

PARTS_DIR = ".parts"
TABLES = ("detections", "tracks", "telemetry")
TRACK_KEY = ("video", "track_id")
DETECTION_KEY = ("video", "frame", "det_index")


@dataclass(frozen=True)
class TableWriters:
    """The three streaming writers of one video's part."""

    detections: DetectionTableWriter
    tracks: TrackTableWriter
    telemetry: TelemetryTableWriter


@contextmanager
def part_tables(part_dir: Path) -> Iterator[TableWriters]:
    """Streaming writers into ``part_dir`` (created), closed on exit."""
    part_dir.mkdir(parents=True, exist_ok=True)
    with (
        DetectionTableWriter(part_dir / "detections.parquet") as det_w,
        TrackTableWriter(part_dir / "tracks.parquet") as trk_w,
        TelemetryTableWriter(part_dir / "telemetry.parquet") as tel_w,
    ):
        yield TableWriters(det_w, trk_w, tel_w)


@dataclass(frozen=True)
class ClassOverride:
    """``class_id`` for the rows of some tracks (``tracks`` keys: video, track_id) and for the detections they
    matched (``detections`` keys: video, frame, det_index)."""

    class_id: int
    tracks: pd.MultiIndex
    detections: pd.MultiIndex

    @classmethod
    def of_tracks(cls, observations: pd.DataFrame, demoted: pd.DataFrame, class_id: int) -> ClassOverride:
        """The override giving the tracks ``demoted`` (columns video, track_id) of ``observations`` (the tracks
        table) ``class_id``, and the detections those tracks' rows matched."""
        keys = pd.MultiIndex.from_frame(demoted[list(TRACK_KEY)].astype({"track_id": np.int64}))
        rows = observations[pd.MultiIndex.from_frame(observations[list(TRACK_KEY)]).isin(keys)]
        rows = rows[rows["det_index"] >= 0]
        det_keys = pd.MultiIndex.from_frame(rows[list(DETECTION_KEY)].astype({"det_index": np.int64}))
        return cls(int(class_id), keys, det_keys)


def apply_overrides(table: pa.Table, key_columns: Sequence[str], keys: Sequence[tuple[pd.MultiIndex, int]]) -> pa.Table:
    """``table`` with ``class_id`` set where its ``key_columns`` are in each ``keys`` index (later ones win)."""
    keys = [(k, c) for k, c in keys if len(k)]
    if not keys or table.num_rows == 0:
        return table
    frame = table.select(list(key_columns)).to_pandas()
    frame = frame.astype({c: np.int64 for c in key_columns if c != "video"})
    index = pd.MultiIndex.from_frame(frame)
    column = table.column("class_id").to_numpy().copy()
    changed = False
    for k, class_id in keys:
        hit = index.isin(k)
        if hit.any():
            column[hit] = class_id
            changed = True
    if not changed:
        return table
    i = table.schema.get_field_index("class_id")
    return table.set_column(i, table.schema.field("class_id"), pa.array(column, pa.int16()))


def concat_parquet(
    sources: list[Path], dest: Path, key_columns: Sequence[str] = (), keys: Sequence[tuple[pd.MultiIndex, int]] = ()
) -> None:
    """``sources`` (one schema) into ``dest``, row group by row group, in order, with ``keys``' class ids applied
    (:func:`apply_overrides`)."""
    schema = pq.read_schema(sources[0])
    try:
        with pq.ParquetWriter(dest, schema, compression=PARQUET_COMPRESSION) as writer:
            for path in sources:
                source = pq.ParquetFile(path)
                for i in range(source.num_row_groups):
                    writer.write_table(apply_overrides(source.read_row_group(i), key_columns, keys))
    except OSError as exc:
        raise OutputError(dest, f"cannot write: {exc}") from exc


class RunSink:
    """Writes the files of the run directory ``root`` and records each one (paths relative to ``root``)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self._written: set[str] = set()

    @property
    def outputs(self) -> list[str]:
        """The files written so far, sorted."""
        return sorted(self._written)

    def record(self, name: str) -> Path:
        """Note that the file ``name`` (relative to the root) is written; returns its path."""
        self._written.add(name)
        return self.root / name

    def part_dir(self, k: int) -> Path:
        """Where video ``k`` of the mission streams its tables (:func:`part_tables`)."""
        return self.root / PARTS_DIR / f"{k:04d}"

    def read_tracks(self, n_videos: int) -> pd.DataFrame:
        """The tracks table of all videos' parts, in video order (what tracks.parquet will hold, before overrides)."""
        parts = [pq.read_table(self.part_dir(k) / "tracks.parquet") for k in range(n_videos)]
        return pa.concat_tables(parts).to_pandas()

    def write_tables(self, n_videos: int, overrides: Sequence[ClassOverride] = ()) -> None:
        """The three Parquet tables from the parts, once, with ``overrides`` applied; then the parts go."""
        for table in TABLES:
            sources = [self.part_dir(k) / f"{table}.parquet" for k in range(n_videos)]
            dest = self.record(f"{table}.parquet")
            if table == "tracks":
                key_columns, keys = TRACK_KEY, [(o.tracks, o.class_id) for o in overrides]
            elif table == "detections":
                key_columns, keys = DETECTION_KEY, [(o.detections, o.class_id) for o in overrides]
            else:
                key_columns, keys = (), []
            if len(sources) == 1 and not any(len(k) for k, _ in keys):
                os.replace(sources[0], dest)  # nothing to change: the one part is the table
            else:
                concat_parquet(sources, dest, key_columns, keys)
        for k in range(n_videos):
            part = self.part_dir(k)
            for table in TABLES:
                (part / f"{table}.parquet").unlink(missing_ok=True)
            part.rmdir()
        (self.root / PARTS_DIR).rmdir()

    def write_reid(self, descriptors: dict[tuple[str, int], np.ndarray]) -> None:
        from .reid_table import write_descriptors

        write_descriptors(self.record("reid.parquet"), descriptors)

    def write_others(self, rows: list[dict[str, Any]]) -> None:
        from .others import OTHERS_FILES, write_others

        for name in OTHERS_FILES:
            self.record(name)
        write_others(self.root, rows)

    def write_candidates(
        self, candidates: list[Any], flight_paths: dict[str, np.ndarray], local: LocalFrame | None = None
    ) -> None:
        """``candidates.geojson``/``.csv`` and, given the run's local frame, ``candidates-ellipses.geojson``."""
        from .geojson import write_candidate_ellipses, write_candidates_geojson
        from .tables import write_candidates_csv

        write_candidates_geojson(self.record("candidates.geojson"), candidates, flight_paths)
        write_candidates_csv(self.record("candidates.csv"), candidates)
        if local is not None:
            write_candidate_ellipses(self.record("candidates-ellipses.geojson"), candidates, local)

    def write_features(self, name: str, features: list[dict[str, Any]]) -> None:
        """``<name>.geojson``: a FeatureCollection with layer name ``name``."""
        from .geojson import write_feature_collection

        write_feature_collection(self.record(f"{name}.geojson"), features, name=name)

    def write_run_json(self, doc: dict[str, Any]) -> dict[str, Any]:
        """``run.json`` with ``outputs`` set to every file written (run.json included); returns the document."""
        from .runinfo import write_run_json

        path = self.record("run.json")
        doc["outputs"] = self.outputs
        write_run_json(path, doc)
        return doc

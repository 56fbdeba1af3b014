"""A folder of images (PNG, TIFF, JPEG; 8- or 16-bit) as a frame source.

Files are ordered by name with digit runs compared as numbers (``f2.png`` before ``f10.png``). Frame times
come from a sidecar CSV (``times``: columns ``file`` and ``t_ns`` or ``time_s``) or from ``fps``
(``round(index * 1e9 / fps)``).
"""

from __future__ import annotations

import csv
import logging
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from analyzer.errors import VideoError
from analyzer.records import Frame
from analyzer.sources.base import SourceBase
from analyzer.sources.palette import Levels, plain_gray
from analyzer.sources.video import fps_times_ns

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = frozenset({".png", ".tif", ".tiff", ".jpg", ".jpeg"})
_DIGITS = re.compile(r"(\d+)")


def natural_key(name: str) -> tuple[object, ...]:
    return tuple(int(p) if p.isdigit() else p.lower() for p in _DIGITS.split(name))


def list_images(folder: Path) -> list[Path]:
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    return sorted(files, key=lambda p: natural_key(p.name))


def read_image(path: Path, levels: Levels = plain_gray) -> np.ndarray:
    """``(H, W)`` uint8 or uint16 white-hot levels: ``levels`` turns the decoded image (gray or BGR(A)) into
    them (default: colour by luminance). VideoError when it cannot be decoded."""
    import cv2

    data = np.fromfile(str(path), np.uint8) if path.is_file() else None
    image = None if data is None or data.size == 0 else cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise VideoError(path, "cannot be decoded as an image")
    if image.dtype not in (np.uint8, np.uint16):
        raise VideoError(path, f"unsupported pixel type {image.dtype} (expected 8- or 16-bit)")
    return levels(image, path)


def read_sidecar_times(sidecar: Path, files: list[Path]) -> np.ndarray:
    """Times (int64 ns) of ``files`` from a CSV with columns ``file`` and ``t_ns`` or ``time_s``."""
    try:
        with sidecar.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise VideoError(sidecar, f"cannot read: {exc.strerror or exc}") from None
    if not rows:
        raise VideoError(sidecar, "no rows")
    header = {k.strip().lower(): k for k in rows[0]}
    if "file" not in header or not ({"t_ns", "time_s"} & set(header)):
        raise VideoError(sidecar, "needs columns file and t_ns (or time_s)")
    by_name: dict[str, int] = {}
    for line, row in enumerate(rows, start=2):
        name = Path(row[header["file"]].strip()).name
        try:
            if "t_ns" in header:
                by_name[name] = int(row[header["t_ns"]])
            else:
                by_name[name] = round(float(row[header["time_s"]]) * 1e9)
        except (TypeError, ValueError):
            raise VideoError(f"{sidecar}:{line}", "time is not a number") from None
    missing = [p.name for p in files if p.name not in by_name]
    if missing:
        raise VideoError(sidecar, f"no time for {missing[0]} ({len(missing)} images without a time)")
    times = np.array([by_name[p.name] for p in files], np.int64)
    if len(times) > 1 and not np.all(np.diff(times) > 0):
        i = int(np.flatnonzero(np.diff(times) <= 0)[0]) + 1
        raise VideoError(sidecar, f"times not increasing in file-name order at {files[i].name}")
    return times


class ImageSequenceSource(SourceBase):
    """Images of a folder as frames; same interface as :class:`~analyzer.sources.video.VideoSource`."""

    def __init__(
        self, folder: Path, fps: float = 0.0, sidecar: Path | None = None, files: list[Path] | None = None
    ) -> None:
        self.path = Path(folder)
        if not self.path.is_dir():
            raise VideoError(self.path, "cannot be opened as an image sequence (not a folder)")
        self.files = list_images(self.path) if files is None else files
        if not self.files:
            raise VideoError(self.path, "no frames (no PNG, TIFF or JPEG files)")
        first = read_image(self.files[0])
        self.height, self.width = int(first.shape[0]), int(first.shape[1])
        self.bit_depth = 16 if first.dtype == np.uint16 else 8
        self._dtype = first.dtype
        self.frame_count = len(self.files)
        if sidecar is not None:
            self._times = read_sidecar_times(Path(sidecar), self.files)
            span = (self._times[-1] - self._times[0]) / 1e9
            self.fps = (len(self._times) - 1) / span if span > 0 else float(fps)
        elif fps > 0:
            self.fps = float(fps)
            self._times = fps_times_ns(len(self.files), self.fps)
        else:
            raise VideoError(self.path, "an image sequence needs source.fps or a source.times sidecar")

    def __iter__(self) -> Iterator[Frame]:
        for index, path in enumerate(self.files):
            image = read_image(path, self.levels)
            if image.shape != (self.height, self.width) or image.dtype != self._dtype:
                raise VideoError(
                    path,
                    f"is {image.shape[1]}x{image.shape[0]} {image.dtype}, the sequence is "
                    f"{self.width}x{self.height} {self._dtype}",
                )
            yield Frame(index, int(self._times[index]), image)

"""Frame sources: video files, image folders (and, with their own poses, DJI stills and ROS bags).

Every source satisfies :class:`FrameSource`; :func:`open_source` picks one from the path and the ``[source]``
table: a ROS bag / MCAP file or ROS 2 bag folder -> :mod:`analyzer.sources.bag`; a folder whose JPEGs carry
DJI XMP -> :mod:`analyzer.sources.stills`; another folder -> :mod:`analyzer.sources.images`; else a video.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from analyzer.errors import ConfigError, VideoError
from analyzer.params import Params, param
from analyzer.records import Frame, Intrinsics, PoseSeries
from analyzer.registry import Registry
from analyzer.sources.palette import PALETTE_DOC, WHITE_HOT, PaletteDecoder, check_palette

__all__ = ["SOURCES", "FrameSource", "SourceOpener", "SourceParams", "frames_between", "open_source", "source_kind"]

log = logging.getLogger(__name__)


@runtime_checkable
class FrameSource(Protocol):
    """Frames of one video-like input, in order. Use as a context manager; iterate once per ``with``."""

    path: Path
    width: int
    height: int
    fps: float
    frame_count: int
    bit_depth: int
    embedded_poses: PoseSeries | None  # telemetry carried by the input itself (stills, bags), else None
    intrinsics: Intrinsics | None  # calibration carried by the input (bag CameraInfo), else None
    temperature_c: tuple[float, float] | None  # (gain, offset): raw counts -> degrees Celsius, else None
    files: list[Path] | None  # one image file per frame (image folders, stills), in frame order, else None

    def frame_times_ns(self) -> np.ndarray:
        """Presentation time of every frame (int64 ns), available before decoding."""
        ...

    def __iter__(self) -> Iterator[Frame]: ...

    def frames(self, keep: Callable[[int], bool]) -> Iterator[Frame]:
        """The frames whose index ``keep`` accepts, asked once per frame in order (others may go undecoded)."""
        ...

    def __enter__(self) -> FrameSource: ...

    def __exit__(self, *exc: object) -> None: ...


@dataclass(frozen=True)
class SourceParams(Params):
    """``[source]`` keys (docs/formats.md). ``fps``: frame rate of an image folder without a sidecar;
    ``times``: sidecar CSV of an image folder (relative to the folder); ``image_topic``/``camera_info_topic``:
    bag topics; ``temperature_gain``/``temperature_offset_c``: linear radiometric calibration of raw counts,
    ``t_c = gain * counts + offset`` (gain 0 = none); ``palette``: how the pixels encode temperature
    (:mod:`analyzer.sources.palette`)."""

    fps: float = param(0.0, lo=0.0, doc="frame rate of an image folder without a sidecar (0: none)")
    times: str = param("", doc="sidecar CSV of an image folder (relative to the folder)")
    image_topic: str = param("", doc="bag image topic (empty: the only image topic)")
    camera_info_topic: str = param("", doc="bag CameraInfo topic (empty: the one beside the image topic)")
    temperature_gain: float = param(0.0, lo=0.0, doc="degrees Celsius per raw count (0: no calibration)")
    temperature_offset_c: float = param(0.0, doc="degrees Celsius at raw count 0")
    palette: str = param(WHITE_HOT, doc=PALETTE_DOC)

    def check(self, key: str) -> None:
        check_palette(self.palette, f"{key}.palette")

    @property
    def temperature_c(self) -> tuple[float, float] | None:
        return (self.temperature_gain, self.temperature_offset_c) if self.temperature_gain > 0 else None


def open_source(
    path: Path, params: SourceParams | dict[str, Any] | None = None, key: str = "source"
) -> FrameSource:
    """The frame source for ``path`` (see the module docstring); VideoError/InputError if unreadable.
    ``params``: the parsed ``[source]`` params (or the raw table)."""
    cfg = params if isinstance(params, SourceParams) else SourceParams.from_table(dict(params or {}), key)
    path = Path(path)
    if not path.exists():
        raise VideoError(path, "cannot be opened as video (file not found)")
    palette = PaletteDecoder(cfg.palette, f"{key}.palette")
    source = SOURCES.get(source_kind(path, cfg), key)(path, cfg, key)
    source.palette = palette
    if cfg.temperature_c is not None or source.temperature_c is None:  # the user's calibration wins
        source.temperature_c = cfg.temperature_c
    if cfg.temperature_c is not None and source.bit_depth != 16:
        log.warning("%s: radiometric calibration given for an 8-bit source", path)
    return source


SourceOpener = Callable[[Path, SourceParams, str], FrameSource]

SOURCES: Registry[SourceOpener] = Registry("source kind", "source")


def source_kind(path: Path, cfg: SourceParams) -> str:
    """The :data:`SOURCES` kind of ``path``: ``bag`` (ROS 1 bag, MCAP file, ROS 2 bag folder), ``stills``
    (a folder of DJI JPEGs, unless ``times`` names a sidecar), ``images`` (another folder), else ``video``."""
    from analyzer.sources.bag import is_bag

    if is_bag(path):
        return "bag"
    if path.is_dir():
        from analyzer.sources.stills import looks_like_dji_stills

        return "stills" if not cfg.times and looks_like_dji_stills(path) else "images"
    return "video"


def _reject_bag_keys(cfg: SourceParams, key: str) -> None:
    for name in ("image_topic", "camera_info_topic"):
        if getattr(cfg, name):
            raise ConfigError(f"{key}.{name}", "applies to ROS bags and MCAP files only")


@SOURCES.register("bag")
def _open_bag(path: Path, cfg: SourceParams, key: str) -> FrameSource:
    from analyzer.sources.bag import BagSource

    return BagSource(path, cfg.image_topic, cfg.camera_info_topic)


@SOURCES.register("stills")
def _open_stills(path: Path, cfg: SourceParams, key: str) -> FrameSource:
    from analyzer.sources.stills import StillsSource

    _reject_bag_keys(cfg, key)
    return StillsSource(path)


@SOURCES.register("images")
def _open_images(path: Path, cfg: SourceParams, key: str) -> FrameSource:
    from analyzer.sources.images import ImageSequenceSource

    _reject_bag_keys(cfg, key)
    sidecar = None
    if cfg.times:
        sidecar = Path(cfg.times)
        if not sidecar.is_absolute() and not sidecar.exists():
            sidecar = path / sidecar
    return ImageSequenceSource(path, fps=cfg.fps, sidecar=sidecar)


@SOURCES.register("video")
def _open_video(path: Path, cfg: SourceParams, key: str) -> FrameSource:
    from analyzer.sources.video import VideoSource

    _reject_bag_keys(cfg, key)
    if cfg.times:
        raise ConfigError(f"{key}.times", "applies to image folders only")
    return VideoSource(path)


def frames_between(source: FrameSource, first: int, last: int) -> Iterator[Frame]:
    """Frames ``first..last`` (inclusive indices of ``source.frame_times_ns()``) of an open source: read
    directly for one-file-per-frame sources (image folders, stills, in the source's own order), else by a
    pass over the source that stops after ``last``."""
    if last < first:
        return
    files = source.files
    times = source.frame_times_ns()
    if files is not None:
        from analyzer.sources.images import read_image

        for index in range(max(0, first), min(last, len(files) - 1) + 1):
            yield Frame(index, int(times[index]), read_image(files[index], source.levels))
        return
    for frame in source:
        if frame.index > last:
            break
        if frame.index >= first:
            yield frame

"""Frames from an image topic of a ROS 1/2 bag or MCAP file, with the file's own poses and intrinsics.

``sensor_msgs/Image`` encodings mono8/8UC1, mono16/16UC1 (either byte order), bgr8/rgb8/bgra8/rgba8 (to gray);
``sensor_msgs/CompressedImage`` decoded with cv2.imdecode (16-bit PNG kept). Frame times: the images' header
stamps minus the first one; the embedded poses are on the same clock.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.errors import TelemetryError, VideoError
from analyzer.records import Frame, Intrinsics, PoseSeries
from analyzer.sources.base import SourceBase
from analyzer.sources.palette import Levels, plain_gray
from analyzer.telemetry.bag import (
    IMAGE_TYPES,
    find_topic,
    messages,
    open_bag,
    raw_header_stamp_ns,
    raw_messages,
    read_bag_poses,
    read_camera_info,
    stamp_ns,
)
from analyzer.telemetry.params import TelemetryParams

log = logging.getLogger(__name__)

BAG_SUFFIXES = frozenset({".bag", ".mcap", ".db3"})
_GRAY8 = frozenset({"mono8", "8uc1"})
_GRAY16 = frozenset({"mono16", "16uc1"})
_COLOUR = frozenset({"bgr8", "rgb8", "bgra8", "rgba8"})


def is_bag(path: Path) -> bool:
    """A ROS 1 bag, an MCAP file or a ROS 2 bag folder (metadata.yaml)."""
    return path.suffix.lower() in BAG_SUFFIXES or (path.is_dir() and (path / "metadata.yaml").is_file())


def decode_image(msg: Any, msgtype: str, where: str, levels: Levels = plain_gray) -> np.ndarray:
    """One image message -> ``(H, W)`` uint8/uint16 white-hot levels (``levels``: the source's palette; colour
    encodings reach it as BGR(A))."""
    import cv2

    if msgtype == "sensor_msgs/msg/CompressedImage":
        image = cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise VideoError(where, f"compressed image ({msg.format}) cannot be decoded")
        return levels(image, where)
    encoding = str(msg.encoding).lower()
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, np.uint8)
    if data.size < h * step:
        raise VideoError(where, f"image data has {data.size} bytes, {h} rows of {step} need {h * step}")
    rows = data[: h * step].reshape(h, step)
    if encoding in _GRAY8:
        return levels(np.ascontiguousarray(rows[:, :w]), where)
    if encoding in _GRAY16:
        dtype = np.dtype(">u2" if msg.is_bigendian else "<u2")
        return levels(rows[:, : 2 * w].copy().view(dtype).astype(np.uint16), where)
    if encoding in _COLOUR:
        channels = 4 if encoding.endswith("a8") else 3
        pixels = np.ascontiguousarray(rows[:, : channels * w]).reshape(h, w, channels)
        if encoding.startswith("rgb"):
            pixels = pixels[:, :, 2::-1]  # RGB(A) -> BGR
        return levels(pixels, where)
    raise VideoError(where, f"unsupported image encoding {msg.encoding!r} (mono8, mono16, bgr8, rgb8 …)")


class BagSource(SourceBase):
    """An image topic as frames; ``embedded_poses`` and ``intrinsics`` come from the same file."""

    def __init__(self, path: Path, image_topic: str = "", camera_info_topic: str = "") -> None:
        self.path = Path(path)
        self._reader = None
        with open_bag(self.path) as reader:
            conn = find_topic(reader, self.path, IMAGE_TYPES, image_topic or None, "image topic")
            if conn is None:
                raise VideoError(
                    self.path, "no sensor_msgs/Image or CompressedImage topic (set source.image_topic)"
                )
            self.topic = conn.topic
            self._msgtype = conn.msgtype
            where = f"{self.path}:{self.topic}"
            stamps: list[int] = []
            first = None
            for record_ns, raw in raw_messages(reader, self.path, conn):
                if first is None:
                    msg = reader.deserialize(raw, conn.msgtype)
                    first = decode_image(msg, conn.msgtype, where)
                    stamps.append(stamp_ns(msg, record_ns))
                else:
                    stamps.append(raw_header_stamp_ns(raw, reader.is2) or record_ns)
            if first is None:
                raise VideoError(where, "no frames")
            self.intrinsics: Intrinsics | None = read_camera_info(
                reader, self.path, camera_info_topic or None
            )
        t = np.array(stamps, np.int64)
        if len(t) > 1 and not np.all(np.diff(t) > 0):
            k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise VideoError(where, f"image stamps not increasing at message {k}")
        self.origin_ns = int(t[0])
        self._times = t - self.origin_ns
        self.height, self.width = int(first.shape[0]), int(first.shape[1])
        self.bit_depth = 16 if first.dtype == np.uint16 else 8
        self.frame_count = len(t)
        span_s = (t[-1] - t[0]) / 1e9
        self.fps = (len(t) - 1) / span_s if span_s > 0 else 0.0
        if self.intrinsics is not None and (self.intrinsics.width, self.intrinsics.height) != (
            self.width,
            self.height,
        ):
            self.intrinsics = self.intrinsics.scaled_to(self.width, self.height)
        self._default_poses: PoseSeries | None | bool = False  # False: not read yet

    def read_poses(self, cfg: TelemetryParams) -> PoseSeries:
        """The file's poses on the frames' clock, read with the pipeline's ``[telemetry]`` parameters
        (topic overrides, gimbal axes, take-off altitude); TelemetryError saying what is missing."""
        return read_bag_poses(self.path, cfg, self.origin_ns)

    @property
    def embedded_poses(self) -> PoseSeries | None:  # type: ignore[override]
        """The poses read with the default ``[telemetry]`` parameters, None where they cannot be."""
        if self._default_poses is False:
            try:
                self._default_poses = self.read_poses(TelemetryParams())
            except TelemetryError as exc:  # no NavSatFix or height topic: frames without poses
                log.info("%s: no poses in the file (%s)", self.path, exc.problem)
                self._default_poses = None
        return self._default_poses  # type: ignore[return-value]

    def __iter__(self) -> Iterator[Frame]:
        where = f"{self.path}:{self.topic}"
        with open_bag(self.path) as reader:
            conn = next(c for c in reader.connections if c.topic == self.topic)
            for index, (_record_ns, msg) in enumerate(messages(reader, self.path, conn)):
                if index >= len(self._times):
                    break
                image = decode_image(msg, self._msgtype, f"{where}#{index}", self.levels)
                if image.shape != (self.height, self.width):
                    raise VideoError(
                        f"{where}#{index}",
                        f"image is {image.shape[1]}x{image.shape[0]}, "
                        f"the topic started at {self.width}x{self.height}",
                    )
                yield Frame(index, int(self._times[index]), image)

"""Video files decoded with OpenCV's FFmpeg backend.

Frame times are the container's presentation times (``CAP_PROP_POS_MSEC``, relative to the stream start)
rounded to integer ns, listed before decoding by a demux-only pass over the packets (sorted: B-frames).
Variable-frame-rate files (phones, some drone recorders, screen captures) thus get each frame's own time.
When the container gives none usable (not starting within one frame of 0, or not strictly increasing) they
are ``round(index * 1e9 / fps)`` with the container's exact float fps.

Pixels: 16-bit gray streams (FFV1 ``gray16le`` …, recognised by ``CAP_PROP_CODEC_PIXEL_FORMAT``) are
returned as decoded, uint16 ``(H, W)``, through ``CAP_PROP_CONVERT_RGB = 0``; everything else is decoded to
BGR and turned into 8-bit white-hot levels by the source's palette (``[source] palette``,
:mod:`analyzer.sources.palette`; white-hot: ``cv2.cvtColor`` to gray, which returns a gray stream's values exactly).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.errors import VideoError
from analyzer.records import Frame
from analyzer.sources.base import SourceBase

log = logging.getLogger(__name__)

NS_PER_MS = 1_000_000
TIME_MATCH_NS = 1_000  # decoded and demuxed times of one frame agree to the container's ms float rounding
# The header's frame count is an estimate (duration x rate) in some containers: fewer frames than it says are
# reported as lost only beyond this share of it (and more than one frame).
LOST_FRAMES_TOLERANCE = 0.01
VIDEO_SUFFIXES = frozenset(
    {".mp4", ".mov", ".avi", ".mkv", ".m4v", ".mts", ".ts", ".mpg", ".mpeg", ".webm", ".wmv"}
)


def _capture(path: Path, raw: bool) -> Any:
    import cv2

    if raw:  # only for gray16 streams (tested): OpenCV's "BGR conversion turned OFF" warning is noise here
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
        try:
            cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_CONVERT_RGB, 0])
        finally:
            cv2.utils.logging.setLogLevel(level)
    else:
        cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if not cap.isOpened():
        cap.release()
        raise VideoError(path, "cannot be opened as video")
    return cap


def _every_frame(index: int) -> bool:
    return True


def high_bit_depth_gray(pixel_format: int) -> bool:
    """True for FFmpeg's gray pixel formats above 8 bit (codec tag ``Y1`` + 0 + depth, or reversed for BE)."""
    if pixel_format <= 0:
        return False
    tag = pixel_format.to_bytes(4, "little")
    return (tag[:3] == b"Y1\x00" and tag[3] > 8) or (tag[1:] == b"\x001Y" and tag[0] > 8)


def container_times_ns(pos_msec: np.ndarray, fps: float) -> np.ndarray | None:
    """Container times (ms floats) -> int64 ns, or None when they are not usable as frame times."""
    if len(pos_msec) == 0:
        return np.zeros(0, np.int64)
    t = np.round(np.asarray(pos_msec, np.float64) * NS_PER_MS).astype(np.int64)
    frame_ns = 1e9 / fps if fps > 0 else 1e9
    if not np.isfinite(pos_msec).all() or abs(t[0]) > frame_ns or (len(t) > 1 and not np.all(np.diff(t) > 0)):
        return None
    return t


def _variable_rate(times_ns: np.ndarray) -> bool:
    """Frame intervals that differ by more than 1 ms: the header's frame count (duration x nominal rate) is
    then no measure of frames lost."""
    steps = np.diff(times_ns)
    return len(steps) > 1 and int(steps.max() - steps.min()) > NS_PER_MS


def fps_times_ns(count: int, fps: float) -> np.ndarray:
    """``round(index * 1e9 / fps)`` with the exact float fps."""
    return np.round(np.arange(count, dtype=np.float64) * (1e9 / fps)).astype(np.int64)


class VideoSource(SourceBase):
    """A video file as an iterable of :class:`~analyzer.records.Frame` (a context manager).

    ``width``, ``height``, ``fps`` (float, from the container), ``frame_count`` (the container's figure, may
    be an estimate until :meth:`frame_times_ns` has counted the frames), ``bit_depth`` (8 or 16).
    """

    def __init__(self, path: Path) -> None:
        import cv2

        self.path = Path(path)
        if not self.path.is_file():
            raise VideoError(self.path, "cannot be opened as video (file not found)")
        probe = _capture(self.path, raw=False)
        try:
            pixel_format = int(probe.get(cv2.CAP_PROP_CODEC_PIXEL_FORMAT) or 0)
            self.fps = float(probe.get(cv2.CAP_PROP_FPS) or 0.0)
            self.frame_count = int(probe.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
            self.container_frame_count = self.frame_count  # the header's figure; frame_count becomes the real one
            self._raw16 = high_bit_depth_gray(pixel_format)
            if self._raw16:
                probe.release()
                probe = _capture(self.path, raw=True)
            ok, first = probe.read()
        finally:
            probe.release()
        if not ok or first is None:
            raise VideoError(self.path, "no frames")
        self._raw16 = first.dtype == np.uint16
        self.bit_depth = 16 if self._raw16 else 8
        self.height, self.width = int(first.shape[0]), int(first.shape[1])
        if not self.fps > 0:
            log.warning("%s: the container gives no frame rate", self.path)
        self._times: np.ndarray | None = None
        self._container_times = False
        self._cap = None

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _packet_times_msec(self) -> list[float]:
        """Presentation times of all packets, demuxed without decoding (``CAP_PROP_FORMAT = -1``), sorted:
        packets come in decode order, B-frames after the frames they precede."""
        import cv2

        cap = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_FORMAT, -1])
        msec: list[float] = []
        try:
            if cap.isOpened():
                read, get, prop = cap.read, cap.get, cv2.CAP_PROP_POS_MSEC
                while read()[0]:
                    msec.append(get(prop))
        finally:
            cap.release()
        return sorted(msec)

    def _grab_times_msec(self) -> list[float]:
        import cv2

        cap = _capture(self.path, raw=self._raw16)
        msec: list[float] = []
        try:
            grab, get, prop = cap.grab, cap.get, cv2.CAP_PROP_POS_MSEC
            while grab():
                msec.append(get(prop))
        finally:
            cap.release()
        return msec

    def frame_times_ns(self) -> np.ndarray:
        """Presentation time of every frame (int64 ns), from a demux-only pass over the packets (a decoding
        ``grab()`` pass where the container cannot be demuxed on its own)."""
        if self._times is None:
            msec = self._packet_times_msec() or self._grab_times_msec()
            if not msec:
                raise VideoError(self.path, "no frames")
            times = container_times_ns(np.array(msec), self.fps)
            self._container_times = times is not None
            if times is None:
                if not self.fps > 0:
                    raise VideoError(
                        self.path, "the container gives neither usable frame times nor a frame rate"
                    )
                log.warning(
                    "%s: container frame times unusable; using index / fps (fps = %r)", self.path, self.fps
                )
                times = fps_times_ns(len(msec), self.fps)
            self._times = times
            self.frame_count = len(times)
            lost = self.container_frame_count - len(times)
            if lost > max(1, LOST_FRAMES_TOLERANCE * self.container_frame_count) and not _variable_rate(times):
                log.warning(
                    "%s: the container says %d frames, the file holds %d: %d frames lost (a truncated file?)",
                    self.path, self.container_frame_count, len(times), lost,
                )  # fmt: skip
        return self._times

    def __iter__(self) -> Iterator[Frame]:
        """Decoded frames with the index and time of :meth:`frame_times_ns`. A frame the decoder drops is
        missing from the iteration (the others keep their index), found by its container time."""
        return self.frames(_every_frame)

    def frames(self, keep: Callable[[int], bool]) -> Iterator[Frame]:
        """The frames whose index ``keep`` accepts (asked once per frame, in order, for every frame the
        decoder delivers): the others are only grabbed (decoded, not converted to BGR and gray)."""
        import cv2

        times = self.frame_times_ns()
        self.close()
        self._cap = cap = _capture(self.path, raw=self._raw16)
        grab, retrieve, get, pos_msec = cap.grab, cap.retrieve, cap.get, cv2.CAP_PROP_POS_MSEC
        n = len(times)
        levels, path = self.levels, self.path
        check_time = self._container_times
        index = decoded = 0
        try:
            while grab():
                if check_time:
                    t_ns = round(get(pos_msec) * NS_PER_MS)
                    if index >= n or abs(int(times[index]) - t_ns) > TIME_MATCH_NS:
                        index = self._index_of(t_ns, index)
                elif index >= n:
                    raise VideoError(self.path, f"decoded more frames than the {n} counted")
                decoded += 1
                if keep(index):
                    ok, image = retrieve()
                    if not ok:  # as read() = grab() + retrieve() ends the stream
                        break
                    yield Frame(index, int(times[index]), levels(image, path))
                index += 1
        finally:
            self.close()
        if decoded < n:
            log.warning("%s: decoded %d of %d frames", self.path, decoded, n)

    def _index_of(self, t_ns: int, expected: int) -> int:
        times = self._times
        assert times is not None
        j = int(np.searchsorted(times, t_ns - TIME_MATCH_NS))
        if j < len(times) and abs(int(times[j]) - t_ns) <= TIME_MATCH_NS and j >= expected:
            log.warning("%s: decoder skipped frames %d..%d", self.path, expected, j - 1)
            return j
        raise VideoError(self.path, f"decoded a frame at {t_ns / 1e9:.6f} s that the container does not list")


def open_video(path: Path) -> VideoSource:
    """Open a video file; VideoError when it is missing, not a video or has no frames."""
    return VideoSource(path)

"""Video in and out for the report's clips: span reads with verified seeks, and MP4 encoding.

Reading: a video file is opened with OpenCV, sought with ``CAP_PROP_POS_FRAMES`` and read sequentially; the
seek is verified with ``CAP_PROP_POS_MSEC`` against the frame's known time (from the tracks table, else
``index / fps``) and falls back to decoding from the start when it lands elsewhere. Image folders are read by
index.

Encoding, in order of preference (``codec="auto"``): H.264 (libx264, yuv420p, ``+faststart``) through the
ffmpeg binary bundled with the ``imageio-ffmpeg`` package, fed raw yuv420p frames over a pipe (converted by
OpenCV: half the bytes of BGR, and ffmpeg's own BGR conversion shifted gray levels by ~3) — plays in every
common player and browser; OpenCV's own ``avc1`` writer where its FFmpeg build has an H.264 encoder; else
OpenCV ``mp4v`` (MPEG-4 Part 2, which some players refuse) with a logged warning.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import logging
import math
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from fractions import Fraction
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np

from analyzer.errors import OutputError, VideoError

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None  # type: ignore[assignment]

logger = logging.getLogger(__name__)

CODECS = ("auto", "h264", "mp4v")
DEFAULT_CRF = 23  # libx264 quality (lower = better, 18..28 sensible)
DEFAULT_PRESET = "ultrafast"  # libx264: encodes ~3x faster than "veryfast" (~350 vs ~105 frames/s at 640x534
# on this machine) for ~3x the bytes; clips are short, so speed wins. One thread per encoder: the clips of a
# video are encoded at once (see analyzer.report.clips), and x264's own threads cost ~15 % more CPU in total
X264_PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium")
PIPE_FRAMES = 2  # frames the pipe to an ffmpeg encoder should hold ...
PIPE_MAX_BYTES = 1 << 20  # ... up to Linux's default limit for unprivileged processes (fs.pipe-max-size)
PR_SET_PDEATHSIG = 1  # linux/prctl.h
FFMPEG_ERROR_CHARS = 300  # of ffmpeg's last message line, in our one-line error
SEEK_TOLERANCE_FRAMES = 0.5  # a seek is accepted when POS_MSEC is within half a frame of the expected time


@functools.cache
def _prctl() -> Any:
    """libc's ``prctl``, looked up in the parent (a ``dlopen`` between fork and exec could deadlock)."""
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Linux: deliver SIGKILL to this (encoder) process when the thread that started it ends — the analyzer
    killed, even by SIGKILL — so no ffmpeg outlives a killed run. Encoders are started and closed by one call
    of the clip writer, so their thread outlives them; ``close``/``abort`` kill them on every ordinary exit."""
    prctl = _prctl()
    if prctl is not None:
        prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)


def _child_setup() -> Any:
    """The ``preexec_fn`` for an encoder: None where PR_SET_PDEATHSIG does not exist (not Linux)."""
    return _die_with_parent if sys.platform.startswith("linux") and _prctl() is not None else None


@functools.cache
def ffmpeg_exe() -> str | None:
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except RuntimeError:
        return None


@functools.cache
def _opencv_can_write(fourcc: str) -> bool:
    with tempfile.TemporaryDirectory() as tmp:
        writer = cv2.VideoWriter(
            str(Path(tmp) / "probe.mp4"), cv2.VideoWriter_fourcc(*fourcc), 10.0, (64, 64)
        )
        ok = writer.isOpened()
        writer.release()
    return ok


def select_backend(codec: str = "auto") -> str:
    """``"ffmpeg-libx264"``, ``"opencv-avc1"`` or ``"opencv-mp4v"`` for the requested ``codec``."""
    if codec not in CODECS:
        raise ValueError(f"codec must be one of {CODECS}, got {codec!r}")
    if codec in ("auto", "h264"):
        if ffmpeg_exe() is not None:
            return "ffmpeg-libx264"
        if _opencv_can_write("avc1"):
            return "opencv-avc1"
        if codec == "h264":
            raise OutputError(
                "clips", "no H.264 encoder: install imageio-ffmpeg (pip install imageio-ffmpeg)"
            )
        _warn_no_h264()
    return "opencv-mp4v"


@functools.cache
def _warn_no_h264() -> None:  # once per process, not once per clip
    logger.warning(
        "no H.264 encoder (install imageio-ffmpeg); clips are MPEG-4 Part 2, which some players refuse"
    )


def _widen_pipe(stream: Any, nbytes: int) -> None:
    """Let the pipe to ffmpeg hold ``nbytes`` (Linux; elsewhere, or above the system's limit, it stays as it is):
    a frame written then returns at once and the next clip's frame is rendered while ffmpeg encodes this one."""
    setpipe = getattr(fcntl, "F_SETPIPE_SZ", None) if fcntl is not None else None
    if setpipe is None:
        return
    with contextlib.suppress(OSError):
        fcntl.fcntl(stream.fileno(), setpipe, nbytes)


def _rate(fps: float) -> str:
    frac = Fraction(fps).limit_denominator(1001)
    return f"{frac.numerator}/{frac.denominator}"


class ClipEncoder:
    """Writes BGR uint8 frames of one size to an MP4 file; a context manager that deletes a partial file."""

    def __init__(
        self,
        path: Path,
        width: int,
        height: int,
        fps: float,
        codec: str = "auto",
        crf: int = DEFAULT_CRF,
        preset: str = DEFAULT_PRESET,
    ):
        if preset not in X264_PRESETS:
            raise ValueError(f"preset must be one of {X264_PRESETS}, got {preset!r}")
        self.path = Path(path)
        self.width, self.height = width + width % 2, height + height % 2  # yuv420p needs even sizes
        self.backend = select_backend(codec)
        self.frames = 0
        self._proc: subprocess.Popen[bytes] | None = None
        self._writer: Any = None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.backend == "ffmpeg-libx264":
            exe = ffmpeg_exe()
            assert exe is not None
            cmd = [
                exe, "-hide_banner", "-loglevel", "error", "-y",
                "-f", "rawvideo", "-pix_fmt", "yuv420p", "-s", f"{self.width}x{self.height}", "-r", _rate(fps),
                "-i", "-", "-an", "-threads", "1", "-c:v", "libx264", "-preset", preset, "-crf", str(int(crf)),
                "-pix_fmt", "yuv420p", "-movflags", "+faststart", str(self.path),
            ]  # fmt: skip
            self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - lives as long as the encoder; closed in close()
            self._proc = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=self._stderr,
                preexec_fn=_child_setup(),  # noqa: PLW1509 - only a prctl call between fork and exec
            )
            _widen_pipe(self._proc.stdin, min(PIPE_MAX_BYTES, self.width * self.height * 3 // 2 * PIPE_FRAMES))
        else:
            fourcc = self.backend.removeprefix("opencv-")
            self._writer = cv2.VideoWriter(
                str(self.path), cv2.VideoWriter_fourcc(*fourcc), float(fps), (self.width, self.height)
            )
            if not self._writer.isOpened():
                raise OutputError(self.path, f"OpenCV cannot open a {fourcc} writer")

    def write(self, bgr: np.ndarray) -> None:
        h, w = bgr.shape[:2]
        if (w, h) != (self.width, self.height):
            bgr = cv2.copyMakeBorder(bgr, 0, self.height - h, 0, self.width - w, cv2.BORDER_CONSTANT, value=0)
        if self._proc is not None:
            assert self._proc.stdin is not None
            try:
                self._proc.stdin.write(cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420).data)
            except BrokenPipeError:
                self._proc.wait()
                raise OutputError(self.path, f"ffmpeg stopped: {self._ffmpeg_error()}") from None
        else:
            self._writer.write(bgr)
        self.frames += 1

    def _ffmpeg_error(self) -> str:
        """ffmpeg's message as one line: "no space left on device" for a full disk, else its last line."""
        self._stderr.seek(0)
        lines = [ln.strip() for ln in self._stderr.read().decode("utf-8", "replace").splitlines() if ln.strip()]
        if any("No space left on device" in ln for ln in lines):
            return "no space left on device"
        return lines[-1][-FFMPEG_ERROR_CHARS:] if lines else "no message"

    def close(self) -> None:
        if self._proc is not None:
            proc, self._proc = self._proc, None
            assert proc.stdin is not None
            with contextlib.suppress(BrokenPipeError):  # ffmpeg already gone: its exit code says why
                proc.stdin.close()
            try:
                rc = proc.wait()
            finally:
                if proc.poll() is None:  # interrupted while waiting: never leave the encoder running
                    proc.kill()
                    proc.wait()
            message = self._ffmpeg_error()
            self._stderr.close()
            if rc != 0:
                raise OutputError(self.path, f"ffmpeg failed (exit {rc}): {message}")
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self) -> ClipEncoder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def abort(self) -> None:
        """Stop encoding and delete the partial file."""
        if self._proc is not None:
            self._proc.kill()
            self._proc.wait()
            self._proc = None
            self._stderr.close()
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        self.path.unlink(missing_ok=True)


FRAME_SOURCE_SUFFIXES = (".bag", ".mcap", ".db3")


class SpanReader:
    """Random access to frame spans of a video file or an image folder (a context manager).

    ``read_span(first, last)`` yields ``(index, t_s, image)`` with ``image`` BGR uint8 and ``t_s`` the frame's
    time in seconds (NaN when unknown). ``expected_ns`` maps frame index -> known frame time for seek checks.
    """

    def __init__(
        self, path: str | Path, expected_ns: dict[int, int] | None = None, source_params: dict[str, Any] | None = None
    ) -> None:
        self.path = Path(path)
        self.expected_ns = expected_ns or {}
        self.seek_fallbacks = 0
        self._cap: Any = None
        self._start_ms = 0.0
        self._source: Any = None
        if self.path.is_dir() or self.path.suffix.lower() in FRAME_SOURCE_SUFFIXES:
            # Image folders, DJI stills and bags: the project's own sources know their order and decoding.
            from analyzer.sources import open_source

            self._source = open_source(self.path, source_params or {})
            self.frame_count = len(self._source.frame_times_ns())
            self.fps = float(self._source.fps or 0.0)
        elif self.path.is_file():
            self._cap = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG)
            if not self._cap.isOpened():
                raise VideoError(self.path, "cannot be opened as video")
            self.frame_count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
            self.fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
            # The first frame's container time: frame times may be counted from it (index / fps) or not.
            self._start_ms = self._cap.get(cv2.CAP_PROP_POS_MSEC) if self._cap.grab() else 0.0
        else:
            raise VideoError(self.path, "cannot be opened as video (file not found)")

    def __enter__(self) -> SpanReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._source is not None:
            self._source.__exit__(None, None, None)
            self._source = None
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _expected_ms(self, index: int) -> float:
        if index in self.expected_ns:
            return self.expected_ns[index] / 1e6
        return index * 1000.0 / self.fps if self.fps > 0 else math.nan

    def _seek(self, first: int) -> tuple[bool, np.ndarray | None]:
        """Position on ``first`` and read it; verified by its container time, else read from the start."""
        cap = self._cap
        cap.set(cv2.CAP_PROP_POS_FRAMES, first)
        ok, image = cap.read()
        expected = self._expected_ms(first)
        if ok and (math.isnan(expected) or self.fps <= 0):
            return ok, image
        tolerance_ms = SEEK_TOLERANCE_FRAMES * 1000.0 / self.fps
        got_ms = cap.get(cv2.CAP_PROP_POS_MSEC)
        if ok and min(abs(got_ms - expected), abs(got_ms - self._start_ms - expected)) <= tolerance_ms:
            return ok, image
        logger.warning("%s: seek to frame %d missed; decoding from the start", self.path, first)
        self.seek_fallbacks += 1
        cap.release()
        self._cap = cap = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG)
        for _ in range(first):
            if not cap.grab():
                return False, None
        return cap.read()

    def read_span(
        self, first: int, last: int, wanted: Callable[[int], bool] | None = None
    ) -> Iterator[tuple[int, float, np.ndarray]]:
        """The frames ``first..last``; where ``wanted`` says no for an index, the frame is not yielded (in a video
        file it is decoded, the stream needs it, but not converted)."""
        if last < first:
            return
        if self._source is not None:
            from analyzer.sources import frames_between

            stretch: tuple[float, float] | None = None  # one 16-bit display stretch per span: no flicker
            for frame in frames_between(self._source, first, last):
                if wanted is not None and not wanted(frame.index):
                    continue
                if frame.image.dtype == np.uint16 and stretch is None:
                    stretch = display_stretch(frame.image)
                yield frame.index, frame.t_ns / 1e9, to_bgr(frame.image, stretch)
            return
        ok, image = self._seek(first)
        index = first
        while ok and image is not None and index <= last:
            if wanted is None or wanted(index):
                yield index, self._cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0, to_bgr(image)
            index += 1
            while index <= last and wanted is not None and not wanted(index):
                if not self._cap.grab():  # decoded, not converted: a frame nobody asked for
                    return
                index += 1
            if index <= last:
                ok, image = self._cap.read()


STRETCH_PERCENTILES = (1.0, 99.0)  # 16-bit frames are shown with this range mapped to 0..255


def display_stretch(image: np.ndarray) -> tuple[float, float]:
    """The (low, high) raw levels of a 16-bit frame mapped to black and white for display."""
    lo, hi = np.percentile(image, STRETCH_PERCENTILES)
    return float(lo), float(max(hi, lo + 1.0))


def to_bgr(image: np.ndarray, stretch: tuple[float, float] | None = None) -> np.ndarray:
    """A frame as BGR uint8 for drawing; 16-bit frames through ``stretch`` (default: the frame's own)."""
    if image.dtype == np.uint16:
        lo, hi = stretch if stretch is not None else display_stretch(image)
        scaled = (image.astype(np.float32) - lo) * (255.0 / (hi - lo))
        image = np.clip(scaled, 0, 255).astype(np.uint8)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    return image

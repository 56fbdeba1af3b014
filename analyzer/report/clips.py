"""Per-candidate media: ``clips/rank-NN.mp4`` (the padded span, boxes and IDs drawn, a caption) and
``thumbs/rank-NN.png`` (the best frame: annotated full frame beside an enlarged crop around the person).

The clips of one video are written in one sequential read of the spans they need
(:func:`render_video_media`; :class:`~analyzer.report.media_io.SpanReader`, verified seeks): a frame several clips
show is decoded once and rendered into each clip's canvas, and the clips' encoders (H.264 where available,
:class:`~analyzer.report.media_io.ClipEncoder`, each its own process) run at the same time. On the 30 s benchmark
sortie (10 clips, 2,508 clip frames from 900 video frames) that took the clip stage from 14.8 s to 5.1-7.4 s
(measured back to back on the loaded 2-core machine): decoding 900 frames instead of 2,508, no per-frame
allocation, and one x264 thread per encoder.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from analyzer.errors import OutputError, VideoError
from analyzer.records import Candidate

from .atomic import atomic_write_bytes
from .media_io import DEFAULT_CRF, DEFAULT_PRESET, ClipEncoder, SpanReader

logger = logging.getLogger(__name__)

DEFAULT_PAD_S = 2.0  # context before and after the candidate's span
DEFAULT_MIN_WIDTH_PX = 640  # small sensors (160 px Lepton) are enlarged by an integer factor to this width
DEFAULT_THUMB_SIZE_PX = 256  # thumbnail height
THUMB_CONTEXT = 4.0  # crop side = this x the box's larger side ...
THUMB_MIN_CROP_PX = 48  # ... but at least this many source pixels
FALLBACK_FPS = 10.0  # output rate when neither the container nor the table gives one
CAPTION_BAND_PX = 22
DEFAULT_MAX_OPEN_CLIPS = 8  # libx264 encoders running at once while the video is read (~20 MB private memory each)
READ_THROUGH_GAP_S = 2.0  # spans closer than this are read as one, decoding the gap instead of seeking
FONT = cv2.FONT_HERSHEY_SIMPLEX
FONT_SCALE = 0.45
HIGHLIGHT_BGR = (0, 200, 255)  # the candidate's tracks (amber)
OTHER_BGR = (170, 170, 170)  # other live tracks (grey)
TEXT_BGR = (255, 255, 255)


class TrackOverlay:
    """Boxes of the tracks table for a frame span; a processed frame's boxes are held until the next one.

    Drawn: every row of the candidate's tracks (``highlight_ids``), and other tracks only where they are
    confirmed and matched to a detection (tentative and coasting tracks of clutter would hide the scene).
    """

    def __init__(self, tracks: pd.DataFrame, highlight_ids: set[int]) -> None:
        self.highlight_ids = highlight_ids
        processed = np.unique(tracks["frame"].to_numpy(np.int64))
        steps = np.diff(processed)
        self.hold = int(np.median(steps)) if len(steps) else 1  # the pipeline's frame stride
        keep = tracks["track_id"].isin(highlight_ids).to_numpy(bool, copy=True)
        if "confirmed" in tracks and "matched" in tracks:
            keep |= (tracks["confirmed"] & tracks["matched"]).to_numpy(bool)
        else:
            keep[:] = True
        rows = tracks[keep].sort_values(["frame", "track_id"])
        self.frames = np.unique(rows["frame"].to_numpy(np.int64))
        boxes = rows[["x1", "y1", "x2", "y2"]].to_numpy(np.float64)
        ids = rows["track_id"].to_numpy(np.int64)
        matched = rows["matched"].to_numpy(bool) if "matched" in rows else np.ones(len(rows), bool)
        frame_col = rows["frame"].to_numpy(np.int64)
        bounds = np.searchsorted(frame_col, self.frames, side="left")
        ends = np.append(bounds[1:], len(rows))
        self._by_frame = {
            int(f): (boxes[a:b], ids[a:b], matched[a:b])
            for f, a, b in zip(self.frames, bounds, ends, strict=True)
        }

    def at(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        k = int(np.searchsorted(self.frames, index, side="right")) - 1
        if k < 0 or index - self.frames[k] >= self.hold:
            return None
        return self._by_frame[int(self.frames[k])]


def _draw_boxes(image: np.ndarray, overlay: TrackOverlay, index: int, scale: int) -> None:
    drawn = overlay.at(index)
    if drawn is None:
        return
    boxes, ids, matched = drawn
    finite = np.isfinite(boxes).all(axis=1)
    corners = np.round(boxes[finite] * scale).astype(np.int64).tolist()
    for (x1, y1, x2, y2), tid, hit in zip(
        corners, ids[finite].tolist(), matched[finite].tolist(), strict=True
    ):
        mine = tid in overlay.highlight_ids
        colour = HIGHLIGHT_BGR if mine else OTHER_BGR
        cv2.rectangle(image, (x1, y1), (x2, y2), colour, 2 if mine else 1, cv2.LINE_AA)
        label = f"#{tid}" if hit else f"#{tid} ~"  # '~': coasting, no detection this frame
        cv2.putText(image, label, (x1, max(12, y1 - 4)), FONT, FONT_SCALE, colour, 1, cv2.LINE_AA)


def _caption(c: Candidate) -> str:
    where = (
        f"{c.lat_deg:.6f}, {c.lon_deg:.6f}"
        if math.isfinite(c.lat_deg) and math.isfinite(c.lon_deg)
        else "not located"
    )
    unc = f" +/-{c.uncertainty_95_m:.0f} m" if math.isfinite(c.uncertainty_95_m) else ""
    return f"rank {c.rank}  {c.video}  {c.t_start_ns / 1e9:.1f}-{c.t_end_ns / 1e9:.1f} s  {where}{unc}"


class ClipCanvas:
    """One clip's frame buffer: the caption band is drawn once, each frame's (enlarged) image is copied below it
    and annotated in place, so rendering a frame allocates nothing. ``width``/``height`` may exceed the content
    by a pixel (yuv420p needs even sizes); the margin stays black."""

    def __init__(self, image_shape: tuple[int, ...], scale: int, caption: str, width: int, height: int) -> None:
        self.scale = scale
        self.h, self.w = image_shape[0] * scale, image_shape[1] * scale
        self.pixels = np.zeros((height, width, 3), np.uint8)
        band = self.pixels[:CAPTION_BAND_PX, : self.w]
        cv2.putText(band, caption, (4, CAPTION_BAND_PX - 7), FONT, FONT_SCALE, TEXT_BGR, 1, cv2.LINE_AA)
        self.image = self.pixels[CAPTION_BAND_PX : CAPTION_BAND_PX + self.h, : self.w]

    def render(self, image: np.ndarray, overlay: TrackOverlay, index: int, t_s: float) -> np.ndarray:
        """The annotated clip frame (the canvas itself: valid until the next call)."""
        if self.scale > 1:
            self.image[...] = cv2.resize(image, None, fx=self.scale, fy=self.scale, interpolation=cv2.INTER_NEAREST)
        else:
            self.image[...] = image
        _draw_boxes(self.image, overlay, index, self.scale)
        stamp = f"frame {index}" + (f"  {t_s:.2f} s" if math.isfinite(t_s) else "")
        (tw, _), _ = cv2.getTextSize(stamp, FONT, FONT_SCALE, 1)
        cv2.putText(self.image, stamp, (self.w - tw - 4, self.h - 6), FONT, FONT_SCALE, TEXT_BGR, 1, cv2.LINE_AA)
        return self.pixels


def render_thumbnail(image: np.ndarray, box: np.ndarray | None, size_px: int) -> np.ndarray:
    """The annotated full frame (height ``size_px``) beside a ``size_px`` square crop around ``box``."""
    h, w = image.shape[:2]
    full = image.copy()
    if box is not None and np.isfinite(box).all():
        x1, y1, x2, y2 = box
        side = max(THUMB_MIN_CROP_PX, THUMB_CONTEXT * max(x2 - x1, y2 - y1))
        side = int(min(side, w, h))
        cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
        left = int(np.clip(round(cx - side / 2), 0, w - side))
        top = int(np.clip(round(cy - side / 2), 0, h - side))
        crop = image[top : top + side, left : left + side].copy()
        thickness = max(1, round(w / 320))
        cv2.rectangle(full, (int(x1), int(y1)), (int(x2), int(y2)), HIGHLIGHT_BGR, thickness, cv2.LINE_AA)
        cv2.rectangle(full, (left, top), (left + side - 1, top + side - 1), TEXT_BGR, 1)
        k = size_px / side
        crop = cv2.resize(crop, (size_px, size_px), interpolation=cv2.INTER_NEAREST)
        cv2.rectangle(
            crop,
            (int((x1 - left) * k), int((y1 - top) * k)),
            (int((x2 - left) * k), int((y2 - top) * k)),
            HIGHLIGHT_BGR,
            1,
        )
    else:
        side = min(w, h)
        crop = cv2.resize(
            image[(h - side) // 2 : (h + side) // 2, (w - side) // 2 : (w + side) // 2], (size_px, size_px)
        )
    full = cv2.resize(full, (max(1, round(w * size_px / h)), size_px), interpolation=cv2.INTER_AREA)
    gap = np.zeros((size_px, 4, 3), np.uint8)
    return np.hstack([full, gap, crop])


# ------------------------------------------------------------------------------------------------ planning
@dataclass(frozen=True)
class MediaPlan:
    """Frames to decode for one candidate: the clip span, and the best frame with its box (or None)."""

    first: int
    last: int
    best_frame: int
    best_box: np.ndarray | None


def plan_media(
    c: Candidate, tracks: pd.DataFrame, fps: float, frame_count: int, pad_s: float, max_frames: int
) -> MediaPlan:
    """The clip span: the candidate's padded by ``pad_s``, at most ``max_frames`` around the best frame."""
    own = tracks[tracks["track_id"].isin(c.track_ids) & tracks["frame"].between(c.frame_start, c.frame_end)]
    best_box = None
    best = (c.frame_start + c.frame_end) // 2
    if len(own):
        matched = own["matched"].to_numpy(bool) if "matched" in own else np.ones(len(own), bool)
        pool = own[matched] if matched.any() else own
        row = pool.iloc[int(np.argmax(pool["score"].to_numpy(np.float64)))]
        best = int(row["frame"])
        best_box = row[["x1", "y1", "x2", "y2"]].to_numpy(np.float64)
    pad = int(round(pad_s * fps))
    first, last = c.frame_start - pad, c.frame_end + pad
    if max_frames > 0 and last - first + 1 > max_frames:
        first = best - max_frames // 2
        last = first + max_frames - 1
    first = max(0, first)
    if frame_count > 0:
        last = min(last, frame_count - 1)
    return MediaPlan(first, max(first, last), best, best_box)


def clip_frame_step(clip_fps: float, video_fps: float) -> int:
    """Video frames per clip frame for ``[output] clip_fps`` (0: every frame; an unknown video rate: every frame)."""
    if clip_fps <= 0 or video_fps <= 0:
        return 1
    return max(1, round(video_fps / clip_fps))


def _table_fps(tracks: pd.DataFrame) -> float:
    """Frame rate implied by the table's (frame, t_ns) pairs, 0 when it cannot tell."""
    pairs = tracks[["frame", "t_ns"]].drop_duplicates("frame").sort_values("frame").to_numpy(np.int64)
    if len(pairs) < 2 or pairs[-1, 1] <= pairs[0, 1]:
        return 0.0
    return float((pairs[-1, 0] - pairs[0, 0]) * 1e9 / (pairs[-1, 1] - pairs[0, 1]))


# ------------------------------------------------------------------------------------------------ facade
@dataclass(frozen=True)
class MediaResult:
    clip: str | None
    thumbnail: str | None
    frames: int
    seconds: float
    backend: str

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else math.nan


@dataclass(frozen=True)
class _ClipFormat:
    """How a clip is encoded: frame rate, encoder choice and the width below which frames are enlarged."""

    fps: float
    codec: str
    crf: int
    x264_preset: str
    min_width_px: int


@dataclass
class _Job:
    """One candidate's media while the video is read: what to write, and the clip's encoder once open."""

    candidate: Candidate
    plan: MediaPlan
    first: int  # frames this job needs: the clip span, or just the best frame for a thumbnail alone
    last: int
    clip_rel: str | None
    thumb_rel: str | None
    overlay: TrackOverlay | None = None
    encoder: ClipEncoder | None = None
    canvas: ClipCanvas | None = None
    best_image: np.ndarray | None = None
    frames: int = 0
    started: float = 0.0
    seconds: float = 0.0
    done: bool = False


def schedule_waves(spans: list[tuple[int, int]], max_open: int) -> list[list[int]]:
    """Indices of ``spans`` (inclusive frame ranges) grouped into sequential read passes ("waves"), each with at
    most ``max_open`` spans overlapping any frame; greedy in order of first frame (the fewest passes for
    intervals). Within a wave the spans are in order of first frame."""
    order = sorted(range(len(spans)), key=lambda k: spans[k])
    waves: list[list[int]] = []
    while order:
        wave: list[int] = []
        deferred: list[int] = []
        for k in order:
            first = spans[k][0]
            if sum(1 for j in wave if spans[j][1] >= first) < max_open:
                wave.append(k)
            else:
                deferred.append(k)
        waves.append(wave)
        order = deferred
    return waves


def read_segments(spans: list[tuple[int, int]], read_through: int) -> list[tuple[int, int]]:
    """The frame ranges to decode for ``spans`` (sorted by first frame): overlapping spans, and spans separated
    by at most ``read_through`` frames, are read as one (decoding a short gap is cheaper than a seek)."""
    segments: list[tuple[int, int]] = []
    for first, last in spans:
        if segments and first <= segments[-1][1] + 1 + read_through:
            segments[-1] = (segments[-1][0], max(segments[-1][1], last))
        else:
            segments.append((first, last))
    return segments


def render_video_media(
    out_dir: str | Path,
    video_path: str | Path,
    candidates: list[Candidate],
    tracks: pd.DataFrame,
    *,
    clips: bool = True,
    thumbnails: bool = True,
    max_frames: int = 0,
    pad_s: float = DEFAULT_PAD_S,
    codec: str = "auto",
    crf: int = DEFAULT_CRF,
    x264_preset: str = DEFAULT_PRESET,
    min_width_px: int = DEFAULT_MIN_WIDTH_PX,
    thumb_size_px: int = DEFAULT_THUMB_SIZE_PX,
    source_params: dict[str, Any] | None = None,
    max_open_clips: int = DEFAULT_MAX_OPEN_CLIPS,
    frame_step: int = 1,
) -> list[MediaResult]:
    """Write the clips and/or thumbnails of ``candidates`` (all of one video) under ``out_dir``, in one
    sequential read of the video: a frame needed by several clips is decoded once and goes to each clip's
    encoder (up to ``max_open_clips`` encoders run at once, each its own process; more overlapping clips take
    another pass). Paths in the results are relative to ``out_dir``, in the order of ``candidates``.

    ``tracks`` is the tracks table (a DataFrame of ``tracks.parquet`` rows; other videos' rows are ignored).
    ``max_frames`` caps a clip's length (0 = no cap); ``pad_s`` adds context before and after the candidate's
    span; ``codec`` is "auto" | "h264" | "mp4v", ``crf``/``x264_preset`` tune libx264; frames narrower than
    ``min_width_px`` are enlarged by an integer factor; the thumbnail is ``thumb_size_px`` high.
    ``source_params`` is the run's ``[source]`` table, for inputs read through analyzer.sources (image folders,
    stills, bags). ``frame_step`` N > 1: the clips show the frames whose index is a multiple of N, at the video's
    rate / N (a clip at the pipeline's analysis stride shows exactly the frames the detector saw); the frames
    between are decoded but not converted, drawn or encoded.
    """
    if max_open_clips < 1:
        raise ValueError("max_open_clips must be >= 1")
    if frame_step < 1:
        raise ValueError("frame_step must be >= 1")
    out = Path(out_dir)
    if candidates and "video" in tracks.columns:
        tracks = tracks[tracks["video"] == candidates[0].video]
    if not candidates or not (clips or thumbnails):
        return [MediaResult(None, None, 0, 0.0, "") for _ in candidates]
    t0 = time.perf_counter()
    times = tracks[["frame", "t_ns"]].drop_duplicates("frame").sort_values("frame").to_numpy(np.int64)
    with SpanReader(video_path, source_params=source_params) as reader:
        fps = reader.fps if reader.fps > 0 else (_table_fps(tracks) or FALLBACK_FPS)
        jobs = []
        for c in candidates:
            plan = plan_media(c, tracks, fps, reader.frame_count, pad_s, max_frames)
            first, last = (plan.first, plan.last) if clips else (plan.best_frame, plan.best_frame)
            jobs.append(
                _Job(
                    c, plan, first, last,
                    f"clips/rank-{c.rank:02d}.mp4" if clips else None,
                    f"thumbs/rank-{c.rank:02d}.png" if thumbnails else None,
                )
            )  # fmt: skip
        fmt = _ClipFormat(fps / frame_step, codec, crf, x264_preset, min_width_px)
        best_frames = {j.plan.best_frame for j in jobs}

        def wanted(index: int) -> bool:
            return index % frame_step == 0 or index in best_frames
        read_through = int(round(READ_THROUGH_GAP_S * fps))
        waves = schedule_waves([(j.first, j.last) for j in jobs], max_open_clips)
        try:
            for wave in waves:
                members = [jobs[k] for k in wave]
                for first, last in read_segments([(j.first, j.last) for j in members], read_through):
                    k = int(np.searchsorted(times[:, 0], first)) if len(times) else 0
                    if k < len(times) and times[k, 0] == first:
                        reader.expected_ns[first] = int(times[k, 1])  # the seek's check
                    for index, t_s, image in reader.read_span(first, last, wanted if frame_step > 1 else None):
                        for job in members:
                            if job.first <= index <= job.last:
                                _feed(job, index, t_s, image, out, tracks, fmt, index % frame_step == 0)
                    for job in members:  # the segment ended (early, where the video is shorter than its header)
                        if not job.done and job.last <= last:
                            _finish(job, reader, video_path, out, thumb_size_px)
        except BaseException:
            for job in jobs:
                if job.encoder is not None:
                    job.encoder.abort()
            raise
    results = [
        MediaResult(j.clip_rel, j.thumb_rel, j.frames, j.seconds, j.encoder.backend if j.encoder else "")
        for j in jobs
    ]
    seconds = time.perf_counter() - t0
    frames = sum(r.frames for r in results)
    logger.info(
        "%s: %d clip frames of %d candidates in %d pass(es), %.2f s (%.0f frames/s)", Path(video_path).name,
        frames, len(jobs), len(waves), seconds, frames / seconds if seconds > 0 else 0.0,
    )  # fmt: skip
    return results


def _feed(
    job: _Job, index: int, t_s: float, image: np.ndarray, out: Path, tracks: pd.DataFrame, fmt: _ClipFormat,
    in_clip: bool = True,
) -> None:
    """One decoded frame for ``job``: kept when it is the best frame, rendered into the clip when one is asked
    and the frame is one the clip shows (``in_clip``)."""
    if index == job.plan.best_frame:
        job.best_image = image
    if job.clip_rel is None or not in_clip:
        return
    if job.encoder is None:
        job.started = time.perf_counter()
        span = tracks[tracks["frame"].between(job.first, job.last)]
        job.overlay = TrackOverlay(span, {int(t) for t in job.candidate.track_ids})
        scale = max(1, math.ceil(fmt.min_width_px / image.shape[1]))
        width, height = image.shape[1] * scale, image.shape[0] * scale + CAPTION_BAND_PX
        job.encoder = ClipEncoder(
            out / job.clip_rel, width, height, fmt.fps, fmt.codec, fmt.crf, fmt.x264_preset
        )
        job.canvas = ClipCanvas(
            image.shape, scale, _caption(job.candidate), job.encoder.width, job.encoder.height
        )
    assert job.canvas is not None and job.overlay is not None
    job.encoder.write(job.canvas.render(image, job.overlay, index, t_s))
    job.frames += 1


def _finish(job: _Job, reader: SpanReader, video_path: str | Path, out: Path, thumb_size_px: int) -> None:
    """Close the clip and write the thumbnail once the job's frames have all been read."""
    job.done = True
    if job.clip_rel is not None:
        if job.encoder is None:
            raise VideoError(video_path, f"frames {job.first}..{job.last} cannot be decoded")
        job.encoder.close()
        job.seconds = time.perf_counter() - job.started
    if job.thumb_rel is not None:
        if job.best_image is None:  # the clip ended before its best frame (a video shorter than its header)
            plan = job.plan
            job.best_image = next((img for _, _, img in reader.read_span(plan.best_frame, plan.best_frame)), None)
        if job.best_image is None:
            raise VideoError(video_path, f"frame {job.plan.best_frame} cannot be decoded")
        ok, png = cv2.imencode(".png", render_thumbnail(job.best_image, job.plan.best_box, thumb_size_px))
        if not ok:
            raise OutputError(out / job.thumb_rel, "PNG encoding failed")
        atomic_write_bytes(out / job.thumb_rel, png.tobytes())
        job.best_image = None


def render_candidate_media(
    out_dir: str | Path, video_path: str | Path, candidate: Candidate, tracks: pd.DataFrame, **options: Any
) -> MediaResult:
    """The clip and/or thumbnail of one candidate; see :func:`render_video_media` for the options."""
    return render_video_media(out_dir, video_path, [candidate], tracks, **options)[0]


def write_candidate_media(
    out_dir: str | Path,
    video_path: str | Path,
    candidate: Candidate,
    tracks: pd.DataFrame,
    *,
    clips: bool = True,
    thumbnails: bool = True,
    max_frames: int = 0,
    **options: Any,
) -> tuple[str | None, str | None]:
    """(clip, thumbnail) relative paths (None where not asked for); see :func:`render_candidate_media`."""
    result = render_candidate_media(
        out_dir,
        video_path,
        candidate,
        tracks,
        clips=clips,
        thumbnails=thumbnails,
        max_frames=max_frames,
        **options,
    )
    return result.clip, result.thumbnail

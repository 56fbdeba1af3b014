from __future__ import annotations

import subprocess
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from analyzer.errors import VideoError
from analyzer.report.clips import (
    CAPTION_BAND_PX,
    clip_frame_step,
    plan_media,
    render_candidate_media,
    write_candidate_media,
)
from analyzer.report.media_io import ClipEncoder, SpanReader, ffmpeg_exe

from .builders import make_candidate

FPS = 30.0
N_FRAMES = 150
BITS = 8
BLOCK_PX = 20


def frame_with_index(i: int, width: int = 320, height: int = 256) -> np.ndarray:
    """A gray frame carrying its index as white/black blocks along the top, and a warm blob that moves."""
    image = np.full((height, width, 3), 40, np.uint8)
    for b in range(BITS):
        if (i >> b) & 1:
            image[0:16, b * BLOCK_PX : (b + 1) * BLOCK_PX] = 255
    cv2.circle(image, (40 + i, height // 2), 5, (230, 230, 230), -1)
    return image


def read_index(image: np.ndarray, top: int = 0, scale: int = 1) -> int:
    return sum(
        1 << b for b in range(BITS) if image[top + 8 * scale, (b * BLOCK_PX + BLOCK_PX // 2) * scale, 0] > 128
    )


def write_video(path: Path, n: int = N_FRAMES, width: int = 320, height: int = 256) -> Path:
    with ClipEncoder(path, width, height, FPS, codec="mp4v") as enc:
        for i in range(n):
            enc.write(frame_with_index(i, width, height))
    return path


def tracks_table(video: str, frames: range, track_id: int = 3, stride: int = 2) -> pd.DataFrame:
    rows = [
        dict(video=video, frame=i, t_ns=round(i * 1e9 / FPS), track_id=track_id, x1=33.0 + i, y1=121.0,
             x2=47.0 + i, y2=135.0, score=0.5 + 0.01 * (i % 7), matched=True, confirmed=True)
        for i in frames if i % stride == 0
    ]  # fmt: skip
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_video(tmp_path_factory.mktemp("video") / "flight1.mp4")


def clip_frames(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, image = cap.read()
        if not ok:
            break
        frames.append(image)
    cap.release()
    return frames


def test_clip_has_the_padded_span_and_reads_back(tmp_path: Path, video: Path) -> None:
    cand = make_candidate(1, video="flight1.mp4", frame_start=60, frame_end=80, track_ids=(3,))
    tracks = tracks_table("flight1.mp4", range(55, 90))
    result = render_candidate_media(tmp_path, video, cand, tracks, pad_s=0.5, min_width_px=0)
    assert result.clip == "clips/rank-01.mp4" and result.thumbnail == "thumbs/rank-01.png"
    frames = clip_frames(tmp_path / result.clip)
    assert len(frames) == result.frames == (80 + 15) - (60 - 15) + 1
    assert frames[0].shape == (256 + CAPTION_BAND_PX, 320, 3)
    assert [read_index(f, CAPTION_BAND_PX) for f in (frames[0], frames[20], frames[-1])] == [45, 65, 95]
    cap = cv2.VideoCapture(str(tmp_path / result.clip))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(FPS, rel=1e-3)
    thumb = cv2.imread(str(tmp_path / result.thumbnail))
    assert thumb is not None and thumb.shape[0] == 256


def test_a_frame_step_shows_every_nth_frame_at_the_reduced_rate(tmp_path: Path, video: Path) -> None:
    cand = make_candidate(1, video="flight1.mp4", frame_start=61, frame_end=80, track_ids=(3,))
    tracks = tracks_table("flight1.mp4", range(55, 90), stride=3)  # the pipeline analysed every 3rd frame
    result = render_candidate_media(tmp_path, video, cand, tracks, pad_s=0.5, min_width_px=0, frame_step=3)
    frames = clip_frames(tmp_path / result.clip)
    shown = [read_index(f, CAPTION_BAND_PX) for f in frames]
    assert shown == list(range(48, 96, 3)) and result.frames == len(shown)  # span 46..95, multiples of 3
    cap = cv2.VideoCapture(str(tmp_path / result.clip))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(FPS / 3, rel=1e-3)  # plays in real time
    tracks = tracks_table("flight1.mp4", range(55, 90), stride=2)  # best frame 62: not a multiple of 3
    stepped = render_candidate_media(tmp_path / "step", video, cand, tracks, pad_s=0.5, frame_step=3)
    full = render_candidate_media(tmp_path / "full", video, cand, tracks, pad_s=0.5)
    same_best = cv2.imread(str(tmp_path / "step" / stepped.thumbnail)), cv2.imread(str(tmp_path / "full" / full.thumbnail))
    np.testing.assert_array_equal(*same_best)  # the thumbnail's best frame is read whatever the step
    with pytest.raises(ValueError, match="frame_step"):
        render_candidate_media(tmp_path, video, cand, tracks, frame_step=0)


def test_clip_frame_step_from_the_clip_rate() -> None:
    assert clip_frame_step(10.0, 30.0) == 3 and clip_frame_step(10.0, 29.97) == 3
    assert clip_frame_step(0.0, 30.0) == 1 and clip_frame_step(10.0, 0.0) == 1  # every frame; rate unknown
    assert clip_frame_step(10.0, 9.0) == 1 and clip_frame_step(7.5, 30.0) == 4


@pytest.mark.skipif(ffmpeg_exe() is None, reason="imageio-ffmpeg not installed")
def test_auto_codec_is_h264_yuv420p(tmp_path: Path, video: Path) -> None:
    cand = make_candidate(2, video="flight1.mp4", frame_start=10, frame_end=20, track_ids=(3,))
    result = render_candidate_media(
        tmp_path, video, cand, tracks_table("flight1.mp4", range(10, 21)), pad_s=0
    )
    assert result.backend == "ffmpeg-libx264"
    probe = subprocess.run(
        [ffmpeg_exe(), "-hide_banner", "-i", str(tmp_path / result.clip)], capture_output=True, text=True
    )
    assert "Video: h264" in probe.stderr and "yuv420p" in probe.stderr
    assert len(clip_frames(tmp_path / result.clip)) == 11


def test_mp4v_fallback_and_small_sensor_is_enlarged(tmp_path: Path) -> None:
    small = write_video(tmp_path / "lepton.mp4", n=40, width=160, height=120)
    cand = make_candidate(3, video="lepton.mp4", frame_start=5, frame_end=9, track_ids=(3,))
    result = render_candidate_media(
        tmp_path / "out",
        small,
        cand,
        tracks_table("lepton.mp4", range(0, 40)),
        pad_s=0,
        codec="mp4v",
        thumbnails=False,
    )
    assert result.backend == "opencv-mp4v" and result.thumbnail is None
    frames = clip_frames(tmp_path / "out" / result.clip)
    assert len(frames) == 5 and frames[0].shape == (120 * 4 + CAPTION_BAND_PX, 640, 3)
    assert read_index(frames[0], CAPTION_BAND_PX, scale=4) == 5


def test_max_frames_is_centred_on_the_best_frame(video: Path) -> None:
    tracks = tracks_table("flight1.mp4", range(0, N_FRAMES))
    tracks.loc[tracks.frame == 100, "score"] = 0.99
    cand = make_candidate(1, frame_start=20, frame_end=140, track_ids=(3,))
    plan = plan_media(cand, tracks, FPS, N_FRAMES, pad_s=1.0, max_frames=31)
    assert (plan.first, plan.last, plan.best_frame) == (85, 115, 100)
    assert plan.best_box is not None and plan.best_box[0] == 133.0


def test_a_missed_seek_falls_back_to_decoding_from_the_start(video: Path) -> None:
    wrong = {50: round(10 * 1e9 / FPS)}  # claims frame 50 is at the time of frame 10
    with SpanReader(video, wrong) as reader:
        got = [(i, read_index(img)) for i, _, img in reader.read_span(50, 52)]
        assert reader.seek_fallbacks == 1
    assert got == [(50, 50), (51, 51), (52, 52)]
    with SpanReader(video) as reader:
        times = [t for _, t, _ in reader.read_span(90, 91)]
        assert reader.seek_fallbacks == 0
    assert times == pytest.approx([3.0, 3.0 + 1 / FPS])


def test_image_folder_source(tmp_path: Path) -> None:
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(12):
        cv2.imwrite(str(folder / f"img_{i}.png"), cv2.cvtColor(frame_with_index(i), cv2.COLOR_BGR2GRAY))
    cand = make_candidate(1, video="frames", frame_start=3, frame_end=6, track_ids=(3,))
    clip, thumb = write_candidate_media(
        tmp_path / "out", folder, cand, tracks_table("frames", range(12)), pad_s=0.0,
        source_params={"fps": FPS},
    )
    frames = clip_frames(tmp_path / "out" / clip)
    assert len(frames) == 4
    assert [read_index(f, CAPTION_BAND_PX, scale=2) for f in frames] == [3, 4, 5, 6]
    assert (tmp_path / "out" / thumb).is_file()


def test_unreadable_video_leaves_no_clip(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video")
    cand = make_candidate(1, video="bad.mp4", track_ids=(3,))
    with pytest.raises(VideoError):
        render_candidate_media(tmp_path / "out", bad, cand, tracks_table("bad.mp4", range(30, 50)))
    assert not (tmp_path / "out" / "clips" / "rank-01.mp4").exists()
    with pytest.raises(VideoError, match="not found"):
        render_candidate_media(tmp_path / "out", tmp_path / "none.mp4", cand, tracks_table("x", range(3)))


def test_16_bit_frames_are_stretched_once_per_span(tmp_path: Path) -> None:
    folder = tmp_path / "raw16"
    folder.mkdir()
    for i in range(3):
        frame = np.full((64, 80), 30000 + 100 * i, np.uint16)  # the scene warms up frame by frame
        frame[20:30, 20:30] = 31000
        cv2.imwrite(str(folder / f"f{i}.png"), frame)
    with SpanReader(folder, source_params={"fps": 10.0}) as reader:
        images = [img for _, _, img in reader.read_span(0, 2)]
    assert all(img.dtype == np.uint8 and img.shape == (64, 80, 3) for img in images)
    backgrounds = [int(img[0, 0, 0]) for img in images]
    assert backgrounds[0] < backgrounds[1] < backgrounds[2]  # a per-frame stretch would map each to black
    assert int(images[0][25, 25, 0]) == 255


def test_backend_fallback_without_h264(monkeypatch: pytest.MonkeyPatch) -> None:
    from analyzer.errors import OutputError
    from analyzer.report import media_io

    monkeypatch.setattr(media_io, "ffmpeg_exe", lambda: None)
    monkeypatch.setattr(media_io, "_opencv_can_write", lambda fourcc: False)
    assert media_io.select_backend("auto") == "opencv-mp4v"
    assert media_io.select_backend("mp4v") == "opencv-mp4v"
    with pytest.raises(OutputError, match="no H.264 encoder"):
        media_io.select_backend("h264")
    with pytest.raises(ValueError, match="codec must be one of"):
        media_io.select_backend("vp9")


def test_waves_keep_at_most_max_open_spans_at_any_frame() -> None:
    from analyzer.report.clips import schedule_waves

    spans = [(0, 50), (10, 60), (20, 30), (55, 80), (100, 120)]
    assert schedule_waves(spans, 8) == [[0, 1, 2, 3, 4]]
    waves = schedule_waves(spans, 2)
    assert sorted(k for w in waves for k in w) == [0, 1, 2, 3, 4]
    for wave in waves:
        for frame in range(121):
            assert sum(spans[k][0] <= frame <= spans[k][1] for k in wave) <= 2
    assert waves[0] == [0, 1, 3, 4]  # (20, 30) overlaps two open spans: next pass


def test_segments_read_short_gaps_through() -> None:
    from analyzer.report.clips import read_segments

    assert read_segments([(0, 10), (5, 20), (25, 30), (90, 95)], read_through=10) == [(0, 30), (90, 95)]
    assert read_segments([(0, 10), (11, 12)], read_through=0) == [(0, 12)]


@pytest.mark.parametrize("max_open", [1, 8])
def test_clips_of_one_video_in_one_read_match_one_read_each(tmp_path: Path, video: Path, max_open: int) -> None:
    from analyzer.report.clips import render_video_media

    cands = [
        make_candidate(1, video="flight1.mp4", frame_start=60, frame_end=80, track_ids=(3,)),
        make_candidate(2, video="flight1.mp4", frame_start=70, frame_end=100, track_ids=(4,)),  # overlaps rank 1
        make_candidate(3, video="flight1.mp4", frame_start=130, frame_end=140, track_ids=(3,)),  # far apart
    ]
    tracks = pd.concat([tracks_table("flight1.mp4", range(N_FRAMES)), tracks_table("flight1.mp4", range(60, 110), 4)])
    opts = {"pad_s": 0.2, "min_width_px": 0}
    together = render_video_media(tmp_path / "one", video, cands, tracks, max_open_clips=max_open, **opts)
    for cand, got in zip(cands, together, strict=True):
        alone = render_candidate_media(tmp_path / f"alone{cand.rank}", video, cand, tracks, **opts)
        assert (got.clip, got.thumbnail, got.frames) == (alone.clip, alone.thumbnail, alone.frames)
        a, b = clip_frames(tmp_path / "one" / got.clip), clip_frames(tmp_path / f"alone{cand.rank}" / alone.clip)
        assert len(a) == len(b) == got.frames
        assert [read_index(f, CAPTION_BAND_PX) for f in a] == list(range(cand.frame_start - 6, cand.frame_end + 7))
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
        ta = cv2.imread(str(tmp_path / "one" / got.thumbnail))
        tb = cv2.imread(str(tmp_path / f"alone{cand.rank}" / alone.thumbnail))
        assert np.array_equal(ta, tb)


def test_a_failing_encoder_leaves_no_partial_clip(tmp_path: Path, video: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from analyzer.errors import OutputError
    from analyzer.report import clips

    cands = [make_candidate(r, video="flight1.mp4", frame_start=20 * r, frame_end=20 * r + 30, track_ids=(3,))
             for r in (1, 2)]  # fmt: skip
    calls = {"n": 0}
    original = clips.ClipEncoder.write

    def write(self: ClipEncoder, bgr: np.ndarray) -> None:
        calls["n"] += 1
        if calls["n"] == 40:
            raise OutputError(self.path, "disk full")
        original(self, bgr)

    monkeypatch.setattr(clips.ClipEncoder, "write", write)
    with pytest.raises(OutputError, match="disk full"):
        clips.render_video_media(tmp_path, video, cands, tracks_table("flight1.mp4", range(N_FRAMES)), pad_s=0)
    assert not list((tmp_path / "clips").glob("*.mp4"))

"""Video files: container times, gray conversion, 16-bit, errors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from analyzer.errors import VideoError
from analyzer.sources import open_source
from analyzer.sources.video import container_times_ns, fps_times_ns, open_video

W, H = 64, 48


def write_video(path: Path, fourcc: str, fps: float, frames: list[np.ndarray], is_color: bool) -> Path:
    writer = cv2.VideoWriter(
        str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*fourcc), fps, (W, H), is_color
    )
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def ramp(n: int, colour: bool) -> list[np.ndarray]:
    out = []
    for i in range(n):
        gray = np.full((H, W), 10 * i, np.uint8)
        gray[:, : W // 2] = 200 - 10 * i
        out.append(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR) if colour else gray)
    return out


def test_ntsc_rate_times_are_container_times_not_int_fps(tmp_path: Path) -> None:
    path = write_video(tmp_path / "a.avi", "MJPG", 29.97, ramp(12, colour=True), is_color=True)
    with open_video(path) as video:
        assert (video.width, video.height, video.bit_depth) == (W, H, 8)
        assert video.fps == pytest.approx(29.97)
        times = video.frame_times_ns()
        assert video.frame_count == 12
        expected = np.round(np.arange(12) * 1e9 / 29.97)
        assert np.abs(times - expected).max() <= 1_000  # container ms floats -> ns
        assert times[0] == 0
        frames = list(video)
    assert [f.index for f in frames] == list(range(12))
    assert [f.t_ns for f in frames] == list(times)
    img = frames[3].image
    assert img.shape == (H, W) and img.dtype == np.uint8
    assert abs(int(img[H // 2, W - 5]) - 30) <= 3 and abs(int(img[H // 2, 5]) - 170) <= 3  # MJPG is lossy


def test_lossless_gray_video_keeps_values(tmp_path: Path) -> None:
    frames_in = ramp(8, colour=False)
    path = write_video(tmp_path / "g.avi", "FFV1", 25.0, frames_in, is_color=False)
    with open_source(path, {}) as video:
        assert list(video.frame_times_ns()) == [i * 40_000_000 for i in range(8)]
        for frame, expected in zip(video, frames_in, strict=True):
            np.testing.assert_array_equal(frame.image, expected)


def test_16bit_ffv1_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "raw16.mkv"
    writer = cv2.VideoWriter(
        str(path),
        cv2.CAP_FFMPEG,
        cv2.VideoWriter_fourcc(*"FFV1"),
        30.0,
        (W, H),
        [cv2.VIDEOWRITER_PROP_DEPTH, cv2.CV_16U, cv2.VIDEOWRITER_PROP_IS_COLOR, 0],
    )
    assert writer.isOpened()
    rng = np.random.default_rng(0)
    frames_in = [rng.integers(0, 65535, (H, W), dtype=np.uint16) for _ in range(5)]
    for f in frames_in:
        writer.write(f)
    writer.release()
    with open_video(path) as video:
        assert video.bit_depth == 16
        out = list(video)
    assert len(out) == 5
    for frame, expected in zip(out, frames_in, strict=True):
        assert frame.image.dtype == np.uint16
        np.testing.assert_array_equal(frame.image, expected)
    # Matroska stores ms: container times, 0, 33, 67 ms ...
    assert [f.t_ns for f in out][:3] == [0, 33_000_000, 67_000_000]


def test_missing_and_unreadable_video(tmp_path: Path) -> None:
    with pytest.raises(VideoError) as err:
        open_video(tmp_path / "missing.mp4")
    assert err.value.location.endswith("missing.mp4") and "cannot be opened as video" in err.value.problem
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video" * 100)
    with pytest.raises(VideoError, match="cannot be opened as video|no frames"):
        open_video(junk)


def test_container_time_checks() -> None:
    assert list(container_times_ns(np.array([0.0, 33.3667, 66.7334]), 29.97)) == [0, 33_366_700, 66_733_400]
    assert container_times_ns(np.array([0.0, 0.0, 0.0]), 30.0) is None  # not increasing
    assert container_times_ns(np.array([500.0, 533.0]), 30.0) is None  # first frame not at the start
    assert list(fps_times_ns(3, 29.97)) == [0, 33_366_700, 66_733_400]


def test_h264_b_frames_and_variable_frame_rate(tmp_path: Path) -> None:
    """Times listed before decoding (packets sorted) equal the decoded frames' times, also across a pause."""
    import subprocess

    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    path = tmp_path / "vfr.mp4"
    # 30 fps, B-frames, and a 0.5 s pause after frame 20
    cmd = [
        imageio_ffmpeg.get_ffmpeg_exe(),
        "-hide_banner",
        "-loglevel",
        "error",
        "-f",
        "lavfi",
        "-i",
        "testsrc2=size=64x48:rate=30:duration=1.5",
        "-vf",
        "setpts='PTS+if(gte(N,20),0.5/TB,0)'",
        "-fps_mode",
        "passthrough",
        "-c:v",
        "libx264",
        "-bf",
        "2",
        "-pix_fmt",
        "yuv420p",
        str(path),
    ]
    subprocess.run(cmd, check=True, timeout=60)
    with open_video(path) as video:
        times = video.frame_times_ns()
        decoded = []
        cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
        while cap.grab():
            decoded.append(round(cap.get(cv2.CAP_PROP_POS_MSEC) * 1e6))
        cap.release()
        frames = list(video)
    assert len(times) == 45 and np.abs(times - np.array(decoded)).max() <= 1_000
    steps = np.diff(times)
    assert (
        np.abs(steps[19] - (1e9 / 30 + 0.5e9)) < 1e6 and np.abs(np.delete(steps, 19) - 1e9 / 30).max() < 1e6
    )
    assert [f.index for f in frames] == list(range(45)) and [f.t_ns for f in frames] == list(times)


@pytest.mark.parametrize("suffix", [".mkv", ".mp4"])
def test_irregular_frame_times_from_the_container(
    tmp_path: Path, suffix: str, caplog: pytest.LogCaptureFixture
) -> None:
    """A VFR file whose frame intervals all differ (1 ms time base): each frame gets its own container time,
    and the header's nominal frame count does not raise a "frames lost" warning."""
    import logging
    import subprocess

    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    path = tmp_path / f"jitter{suffix}"
    # frame N at 0.1 N s plus 0.0N^2 / 2 s: intervals 100, 101, 102 ... ms; a 0.3 s gap after frame 6
    pts = "(N*0.1+N*N*0.0005+if(gte(N,7),0.3,0))/TB"
    source = "testsrc=size=64x48:rate=10:duration=1.2"
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-f", "lavfi", "-i", source,
           "-vf", f"settb=1/1000,setpts='{pts}'", "-fps_mode", "passthrough", "-enc_time_base:v", "1/1000",
           "-c:v", "libx264", "-bf", "2",
           "-pix_fmt", "yuv420p", str(path)]  # fmt: skip
    subprocess.run(cmd, check=True, timeout=60)
    expected = np.array([round((n * 0.1 + n * n * 0.0005 + (0.3 if n >= 7 else 0.0)) * 1000) for n in range(12)])
    caplog.set_level(logging.WARNING, logger="analyzer.sources.video")
    with open_video(path) as video:
        times = video.frame_times_ns()
        frames = list(video)
    assert np.abs(times / 1e6 - expected).max() <= 1.0  # the muxer's 1 ms rounding
    assert [f.t_ns for f in frames] == list(times) and [f.index for f in frames] == list(range(12))
    assert not any("frames lost" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("fourcc, suffix, colour", [("MJPG", ".avi", True), ("FFV1", ".mkv", False)])
def test_frames_skipped_by_keep_are_not_returned_and_the_kept_equal_a_full_pass(
    tmp_path: Path, fourcc: str, suffix: str, colour: bool
) -> None:
    """``frames(keep)``: keep is asked once per frame, in order; the frames it accepts are the full pass's
    frames (index, time, pixels); the others are only grabbed."""
    path = write_video(tmp_path / f"k{suffix}", fourcc, 30.0, ramp(10, colour=colour), is_color=colour)
    asked: list[int] = []

    def every_third(index: int) -> bool:
        asked.append(index)
        return index % 3 == 0

    with open_video(path) as video:
        full = list(video)
        kept = list(video.frames(every_third))
    assert asked == list(range(10))
    assert [f.index for f in kept] == [0, 3, 6, 9]
    for frame in kept:
        same = full[frame.index]
        assert frame.t_ns == same.t_ns
        np.testing.assert_array_equal(frame.image, same.image)


def test_frames_of_an_image_folder_filter_the_full_pass(tmp_path: Path) -> None:
    folder = tmp_path / "seq"
    folder.mkdir()
    for i, image in enumerate(ramp(5, colour=False)):
        assert cv2.imwrite(str(folder / f"{i}.png"), image)
    with open_source(folder, {"fps": 10.0}) as source:
        kept = list(source.frames(lambda i: i in (1, 4)))
    assert [f.index for f in kept] == [1, 4] and int(kept[1].image[0, -1]) == 40

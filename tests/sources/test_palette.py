"""[source] palette: white-hot, black-hot and colour palettes turned into white-hot levels, on every source."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest

from analyzer.errors import ConfigError, InputError
from analyzer.sources import open_source
from analyzer.sources.palette import OPENCV_PALETTES, PaletteDecoder, carries_colour

HITUAV_SAMPLES = Path(__file__).resolve().parents[1] / "data" / "hit-uav"


def coloured(gray: np.ndarray, name: str) -> np.ndarray:
    return cv2.applyColorMap(gray, getattr(cv2, f"COLORMAP_{name.upper()}"))


def ramp_image() -> np.ndarray:
    return np.tile(np.arange(256, dtype=np.uint8), (8, 1))


@pytest.mark.parametrize("name", OPENCV_PALETTES)
def test_each_named_palette_inverts_to_its_levels(name: str) -> None:
    levels = PaletteDecoder(name)(coloured(ramp_image(), name), "ramp")
    error = np.abs(levels.astype(int) - ramp_image())
    assert error.max() <= 4 and error.mean() <= 1.0  # the lookup table's 64 cells per channel


def test_a_colour_bar_image_defines_a_palette_either_way_up(tmp_path: Path) -> None:
    # a palette OpenCV does not have: blue -> green -> red -> yellow
    keys = np.array([[255, 0, 0], [0, 200, 0], [0, 0, 255], [0, 255, 255]], np.float64)
    at = np.linspace(0, 3, 256)
    bar = np.stack([np.interp(at, np.arange(4), keys[:, c]) for c in range(3)], axis=1).astype(np.uint8)
    horizontal = np.repeat(bar[None], 20, axis=0)
    vertical = horizontal.transpose(1, 0, 2)[::-1]  # hot at the top, as on-screen legends
    frame = bar[ramp_image()]
    for name, image in (("h.png", horizontal), ("v.png", vertical)):
        cv2.imwrite(str(tmp_path / name), image)
        levels = PaletteDecoder(str(tmp_path / name))(frame, "frame")
        assert np.abs(levels.astype(int) - ramp_image()).max() <= 4, name
    cv2.imwrite(str(tmp_path / "flat.png"), np.full((10, 200, 3), 128, np.uint8))
    with pytest.raises(InputError, match="no colour change"):
        PaletteDecoder(str(tmp_path / "flat.png"))


def test_black_hot_inverts_8_bit_and_refuses_raw_counts() -> None:
    gray = ramp_image()
    assert np.array_equal(PaletteDecoder("black-hot")(gray, "f"), 255 - gray)
    as_bgr = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    assert np.array_equal(PaletteDecoder("black-hot")(as_bgr, "f"), 255 - gray)
    with pytest.raises(InputError, match="16-bit raw counts") as err:
        PaletteDecoder("black-hot")(gray.astype(np.uint16) * 100, "x.tiff")
    assert "x.tiff" in str(err.value)


def test_a_colour_palette_refuses_gray_frames_and_warns_off_palette(caplog: pytest.LogCaptureFixture) -> None:
    with pytest.raises(InputError, match="frames are gray") as err:
        PaletteDecoder("jet")(ramp_image(), "sortie.mp4")
    assert str(err.value).startswith("sortie.mp4")
    decoder = PaletteDecoder("inferno")
    with caplog.at_level(logging.WARNING):
        decoder(coloured(ramp_image(), "jet"), "a.mp4")
        decoder(coloured(ramp_image(), "jet"), "a.mp4")
    assert sum("far from every colour" in r.message for r in caplog.records) == 1  # the first frame only
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        PaletteDecoder("jet")(coloured(ramp_image(), "jet"), "b.mp4")
    assert not caplog.records


def test_white_hot_warns_once_when_the_frames_carry_colour(caplog: pytest.LogCaptureFixture) -> None:
    gray_as_bgr = cv2.cvtColor(ramp_image(), cv2.COLOR_GRAY2BGR)
    assert not carries_colour(gray_as_bgr) and carries_colour(coloured(ramp_image(), "jet"))
    decoder = PaletteDecoder()
    with caplog.at_level(logging.WARNING):
        assert np.array_equal(decoder(gray_as_bgr, "g.mp4"), ramp_image())
    assert not caplog.records
    decoder = PaletteDecoder()
    with caplog.at_level(logging.WARNING):
        for _ in range(3):
            decoder(coloured(ramp_image(), "jet"), "c.mp4")
    assert [r.message.startswith("c.mp4: frames are in colour") for r in caplog.records] == [True]
    assert "they match palette 'jet'" in caplog.records[0].message
    caplog.clear()
    custom = cv2.applyColorMap(ramp_image(), cv2.COLORMAP_HSV)  # a palette of no name here
    with caplog.at_level(logging.WARNING):
        PaletteDecoder()(custom, "d.mp4")
    assert "name it" in caplog.records[0].message


def test_unknown_palette_is_a_config_error_naming_the_key(tmp_path: Path) -> None:
    folder = tmp_path / "seq"
    folder.mkdir()
    cv2.imwrite(str(folder / "0.png"), ramp_image())
    with pytest.raises(ConfigError) as err:
        open_source(folder, {"fps": 1.0, "palette": "ironbow-3"})
    assert err.value.key == "source.palette" and "colour-bar image" in str(err.value)


def write_rgb8_bag(path: Path, frames: list[np.ndarray]) -> Path:
    """A ROS 2 bag with one rgb8 image topic (as colourising thermal drivers publish)."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    t = ts.types
    h, w = frames[0].shape[:2]
    with Writer(path, version=9) as writer:
        conn = writer.add_connection("/thermal/color", "sensor_msgs/msg/Image", typestore=ts)
        for k, bgr in enumerate(frames):
            stamp = t["builtin_interfaces/msg/Time"](sec=10, nanosec=k * 100_000_000)
            msg = t["sensor_msgs/msg/Image"](
                header=t["std_msgs/msg/Header"](stamp=stamp, frame_id="cam"), height=h, width=w,
                encoding="rgb8", is_bigendian=0, step=3 * w, data=bgr[:, :, ::-1].reshape(-1).copy(),
            )  # fmt: skip
            writer.write(conn, 10 * 10**9 + k * 100_000_000, ts.serialize_cdr(msg, "sensor_msgs/msg/Image"))
    return path


def test_every_source_kind_applies_the_palette(tmp_path: Path) -> None:
    gray = [np.roll(ramp_image(), 16 * k, axis=1) for k in range(3)]
    folder = tmp_path / "black"
    folder.mkdir()
    for k, g in enumerate(gray):
        cv2.imwrite(str(folder / f"{k}.png"), 255 - g)
    with open_source(folder, {"fps": 10.0, "palette": "black-hot"}) as source:
        assert all(np.array_equal(f.image, g) for f, g in zip(source, gray, strict=True))
    bag = write_rgb8_bag(tmp_path / "bag", [coloured(g, "turbo") for g in gray])
    with open_source(bag, {"palette": "turbo"}) as source:
        assert all(np.abs(f.image.astype(int) - g).max() <= 4 for f, g in zip(source, gray, strict=True))
    video = tmp_path / "jet.avi"
    writer = cv2.VideoWriter(str(video), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), 10.0, (256, 8), True)
    for g in gray:
        writer.write(coloured(g, "jet"))
    writer.release()
    with open_source(video, {"palette": "jet"}) as source:
        assert all(np.abs(f.image.astype(int) - g).max() <= 4 for f, g in zip(source, gray, strict=True))
    with open_source(video, {}) as source:  # read as luminance: far off
        assert max(np.abs(f.image.astype(int) - g).max() for f, g in zip(source, gray, strict=True)) > 60


def test_the_detector_evaluation_reads_real_frames_in_their_palette(tmp_path: Path) -> None:
    """Five real HIT-UAV frames written black-hot and in jet: with the palette named, the shipped model finds
    the white-hot frames' persons (black-hot: exactly); read as plain gray, it loses most of them."""
    from analyzer.detect.registry import build_detector
    from analyzer.evaluation.detector_eval import evaluate_detector

    detector = build_detector({"type": "onnx", "model": "builtin", "score_threshold": 0.2, "threads": 1})

    def person_ap50(folder: Path, annotations: Path, palette: str = "white-hot") -> float:
        return evaluate_detector(detector, folder, annotations, palette=palette)["per_class"]["Person"]["ap50"]

    white = person_ap50(HITUAV_SAMPLES, HITUAV_SAMPLES / "annotations.json")
    assert white > 0.5
    for palette, convert in (("black-hot", lambda g: 255 - g), ("jet", lambda g: coloured(g, "jet"))):
        folder = tmp_path / palette
        folder.mkdir()
        for src in HITUAV_SAMPLES.glob("*.jpg"):  # PNG: the palette's colours as written
            cv2.imwrite(str(folder / f"{src.stem}.png"), convert(cv2.imread(str(src), cv2.IMREAD_GRAYSCALE)))
        annotations = folder / "annotations.json"
        annotations.write_text((HITUAV_SAMPLES / "annotations.json").read_text().replace(".jpg", ".png"))
        decoded = person_ap50(folder, annotations, palette)
        assert decoded == pytest.approx(white, abs=0.0 if palette == "black-hot" else 0.08), palette
        assert person_ap50(folder, annotations) < white - 0.2, palette


def test_a_colour_bar_named_in_a_pipeline_file_is_found_beside_it(tmp_path: Path, monkeypatch) -> None:
    from analyzer.config import load_pipeline

    folder = tmp_path / "mission-config"
    folder.mkdir()
    cv2.imwrite(str(folder / "ironbow-bar.png"), coloured(np.tile(np.arange(256, dtype=np.uint8), (12, 1)), "inferno"))
    (folder / "p.toml").write_text('[pipeline]\nbase = "sar-default"\n\n[source]\npalette = "ironbow-bar.png"\n')
    monkeypatch.chdir(tmp_path)  # not the pipeline file's folder
    cfg = load_pipeline(folder / "p.toml")
    assert cfg.params("source").palette == str(folder / "ironbow-bar.png")
    levels = PaletteDecoder(cfg.params("source").palette)(coloured(ramp_image(), "inferno"), "f")
    assert np.abs(levels.astype(int) - ramp_image()).max() <= 4

"""How recorded pixels encode temperature: white-hot, black-hot or a colour palette (``[source] palette``).

Thermal cameras record their *display*: white-hot gray (the default everywhere in this tool), black-hot gray
(warm = dark) or a false-colour palette (ironbow, rainbow …). Every stage after the source expects white-hot
levels (warm = bright), so the source turns each decoded frame into them here:

* ``"white-hot"``: gray frames as decoded; colour frames by luminance (the behaviour of every earlier version),
  with one warning when the frames really carry colour (a palette read as luminance loses persons: rainbow
  palettes are brightest in the middle of their range).
* ``"black-hot"``: ``255 - level`` of 8-bit frames (16-bit frames are raw counts, warm = high: refused).
* a colour palette: each pixel's colour is mapped to its position on the palette's colour curve (0 = the
  cold end, 255 = the hot end) through a 64 x 64 x 64 lookup table of nearest palette entries, built once per
  palette. Named palettes are OpenCV's colour maps (the ones ROS drivers and many tools colourise with); any
  other palette is given as an image of its colour bar (a legend or screenshot crop: cold at the left of a
  horizontal bar, at the bottom of a vertical one). A colour palette given for gray frames is refused; a first
  frame whose colours lie mostly off the palette gets a warning (a different palette, or overlays burnt in).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from analyzer.errors import ConfigError, InputError

log = logging.getLogger(__name__)

# a decoded image (gray, or BGR(A) as decoded) and where it came from -> white-hot levels (H, W)
Levels = Callable[[np.ndarray, object], np.ndarray]

WHITE_HOT = "white-hot"
BLACK_HOT = "black-hot"
# OpenCV colour maps that run from a cold to a hot end (cyclic ones such as hsv and twilight cannot be inverted)
OPENCV_PALETTES = (
    "inferno", "magma", "plasma", "hot", "jet", "rainbow", "turbo", "bone", "viridis", "cividis", "parula",
)  # fmt: skip
NAMED_PALETTES = (WHITE_HOT, BLACK_HOT, *OPENCV_PALETTES)
PALETTE_DOC = (
    f"how pixels encode temperature: {', '.join(NAMED_PALETTES)}, or the path of an image of the palette's "
    "colour bar (cold at the left / bottom)"
)
LUT_BITS = 6  # bits per channel of the colour lookup table (64^3 entries)
# a frame "carries colour" when this share of its pixels has channels this many levels apart
COLOUR_SPREAD_LEVELS = 12
COLOUR_SHARE = 0.05
OFF_PALETTE_LEVELS = 40.0  # a pixel this far (Euclidean BGR) from every palette colour is off the palette
OFF_PALETTE_SHARE = 0.10
FIT_SHARE = 0.01  # a colour frame this close to one named palette gets that palette suggested


def check_palette(spec: str, key: str = "source.palette") -> None:
    """ConfigError unless ``spec`` names a palette or an image file."""
    if spec in NAMED_PALETTES:
        return
    path = Path(spec)
    if not path.is_file():
        raise ConfigError(key, f"must be one of {', '.join(NAMED_PALETTES)} or a colour-bar image file, got {spec!r}")


def carries_colour(bgr: np.ndarray) -> bool:
    """Whether a decoded 3-channel frame shows colour (not gray stored as BGR)."""
    step = max(1, int(np.sqrt(bgr.shape[0] * bgr.shape[1] / 20_000)))
    sample = bgr[::step, ::step, :3].astype(np.int16)
    spread = sample.max(axis=2) - sample.min(axis=2)
    return bool(np.mean(spread >= COLOUR_SPREAD_LEVELS) >= COLOUR_SHARE)


def opencv_palette(name: str) -> np.ndarray:
    """The 256 BGR colours (cold to hot) of OpenCV's colour map ``name``."""
    import cv2

    ramp = np.arange(256, dtype=np.uint8).reshape(256, 1)
    return cv2.applyColorMap(ramp, getattr(cv2, f"COLORMAP_{name.upper()}")).reshape(256, 3)


def colour_bar_palette(path: Path) -> np.ndarray:
    """The 256 BGR colours (cold to hot) of a colour-bar image: the median colour across the bar's short side
    at each position of its long side, resampled to 256 entries. Cold end: left (horizontal), bottom (vertical)."""
    import cv2

    data = np.fromfile(str(path), np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise InputError(path, "cannot be decoded as a colour-bar image")
    if image.shape[0] > image.shape[1]:  # vertical: hot at the top
        image = image[::-1].transpose(1, 0, 2)
    h, w = image.shape[:2]
    if w < 16:
        raise InputError(path, f"a colour bar needs >= 16 px along its long side, this one has {w}")
    inner = image[h // 4 : max(h // 4 + 1, h - h // 4)]  # away from the bar's border
    along = np.median(inner.astype(np.float64), axis=0)  # (w, 3)
    at = np.linspace(0.0, w - 1.0, 256)
    bar = np.stack([np.interp(at, np.arange(w), along[:, c]) for c in range(3)], axis=1)
    if np.ptp(bar, axis=0).max() < COLOUR_SPREAD_LEVELS:
        raise InputError(path, "the colour bar shows no colour change along its long side")
    return np.rint(bar).astype(np.uint8)


@functools.lru_cache(maxsize=16)
def _lookup(colours: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(level, distance) tables over quantised BGR: the nearest palette entry of each cell's centre."""
    palette = np.frombuffer(colours, np.uint8).reshape(-1, 3).astype(np.float32)
    n = 1 << LUT_BITS
    centre = (np.arange(n, dtype=np.float32) + 0.5) * (256 / n)
    b, g, r = np.meshgrid(centre, centre, centre, indexing="ij")
    cells = np.stack([b.ravel(), g.ravel(), r.ravel()], axis=1)
    level = np.empty(len(cells), np.uint8)
    distance = np.empty(len(cells), np.float32)
    p2 = (palette**2).sum(axis=1)
    for start in range(0, len(cells), 32_768):
        chunk = cells[start : start + 32_768]
        d2 = (chunk**2).sum(axis=1, keepdims=True) - 2.0 * chunk @ palette.T + p2
        nearest = d2.argmin(axis=1)
        level[start : start + len(chunk)] = np.rint(nearest * (255.0 / (len(palette) - 1)))
        distance[start : start + len(chunk)] = np.sqrt(np.maximum(d2[np.arange(len(chunk)), nearest], 0.0))
    return level, distance


def _cells(bgr: np.ndarray) -> np.ndarray:
    """Each pixel's cell of the lookup table (``(H, W)`` int32)."""
    q = bgr >> (8 - LUT_BITS)
    return (q[:, :, 0].astype(np.int32) << (2 * LUT_BITS)) | (q[:, :, 1].astype(np.int32) << LUT_BITS) | q[:, :, 2]


def off_palette_share(bgr: np.ndarray, colours: np.ndarray) -> float:
    """Share of the pixels of a uint8 BGR frame farther than OFF_PALETTE_LEVELS from every palette colour."""
    distance = _lookup(colours.tobytes())[1]
    return float(np.mean(distance[_cells(np.ascontiguousarray(bgr[::2, ::2]))] > OFF_PALETTE_LEVELS))


class PaletteDecoder:
    """Decoded frames -> white-hot levels (see the module docstring); one per open source (it warns once)."""

    def __init__(self, spec: str = WHITE_HOT, key: str = "source.palette") -> None:
        check_palette(spec, key)
        self.spec = spec
        self.colours: np.ndarray | None = None
        if spec in OPENCV_PALETTES:
            self.colours = opencv_palette(spec)
        elif spec not in (WHITE_HOT, BLACK_HOT):
            self.colours = colour_bar_palette(Path(spec))
        self._checked = False
        self._levels: np.ndarray | None = None

    def __call__(self, image: np.ndarray, where: object) -> np.ndarray:
        """``image``: ``(H, W)`` gray (uint8/uint16) or ``(H, W, 3|4)`` BGR(A) uint8, as decoded."""
        if image.ndim == 3:
            bgr = image[:, :, :3]
            if self.colours is not None:
                return self._colour(bgr, where)
            return self._gray(self._luminance(bgr, where), where)
        if self.colours is not None:
            raise InputError(where, f"frames are gray, but [source] palette = {self.spec!r} is a colour palette")
        return self._gray(image, where)

    def _luminance(self, bgr: np.ndarray, where: object) -> np.ndarray:
        import cv2

        if not self._checked:
            self._checked = True
            if bgr.dtype == np.uint8 and carries_colour(bgr):
                fits = [n for n in OPENCV_PALETTES if off_palette_share(bgr, opencv_palette(n)) <= FIT_SHARE]
                hint = f"they match palette {fits[0]!r}" if len(fits) == 1 else "if they show a colour palette, name it"
                log.warning(
                    "%s: frames are in colour, read as %s luminance; %s: [source] palette (docs/formats.md)",
                    where, self.spec, hint,
                )  # fmt: skip
        return cv2.cvtColor(np.ascontiguousarray(bgr), cv2.COLOR_BGR2GRAY)

    def _gray(self, gray: np.ndarray, where: object) -> np.ndarray:
        if self.spec != BLACK_HOT:
            return gray
        if gray.dtype != np.uint8:
            raise InputError(where, "frames are 16-bit raw counts (warm = high): [source] palette = 'black-hot' "
                                    "applies to 8-bit frames only")  # fmt: skip
        return 255 - gray

    def _colour(self, bgr: np.ndarray, where: object) -> np.ndarray:
        assert self.colours is not None
        if bgr.dtype != np.uint8:
            raise InputError(where, f"frames are 16-bit colour: palette {self.spec!r} applies to 8-bit colour")
        if self._levels is None:  # the table once per source, not a cache lookup per frame
            self._levels = _lookup(self.colours.tobytes())[0]
        level = self._levels
        cell = _cells(bgr)
        if not self._checked:
            self._checked = True
            if not carries_colour(bgr):  # gray stored as BGR (every video decodes to BGR)
                raise InputError(where, f"frames are gray, but [source] palette = {self.spec!r} is a colour palette")
            off = off_palette_share(bgr, self.colours)
            if off > OFF_PALETTE_SHARE:
                log.warning(
                    "%s: %.0f %% of the first frame's pixels are far from every colour of palette %r (another "
                    "palette, or overlays burnt into the video?)", where, 100 * off, self.spec,
                )  # fmt: skip
        return level[cell]


def plain_gray(image: np.ndarray, where: object = None) -> np.ndarray:
    """White-hot levels without the colour check: gray as is, BGR(A) by luminance."""
    if image.ndim == 2:
        return image
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(image[:, :, :3]), cv2.COLOR_BGR2GRAY)

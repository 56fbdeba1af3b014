"""DJI stills (JPEG / R-JPEG) with XMP ``drone-dji:`` metadata, processed as a sequence.

Each JPEG's XMP packet (found as the ``<x:xmpmeta … </x:xmpmeta>`` bytes, parsed with xml.etree) gives the
pose: ``GpsLatitude``, ``GpsLongitude`` (or the misspelt ``GpsLongtitude``), ``RelativeAltitude``,
``AbsoluteAltitude``, ``GimbalYawDegree``/``GimbalPitchDegree``/``GimbalRollDegree`` (absolute) and
``FlightYawDegree``/``FlightPitchDegree``/``FlightRollDegree``. The capture time is EXIF ``DateTimeOriginal``
(+ ``SubSecTimeOriginal``), else XMP ``exif:DateTimeOriginal`` / ``xmp:CreateDate``; the stills are ordered by
it (then by name) and frame times are capture time minus the first. Where the first still is an R-JPEG whose
radiometric payload decodes (analyzer.sources.rjpeg: H20T, M30T, H30T class), every frame is that payload's
uint16 counts and ``temperature_c`` is their calibration to uncorrected degrees Celsius, so detection works on
absolute temperature; otherwise frames are the JPEG's 8-bit image in gray.
"""

from __future__ import annotations

import logging
import re
import struct
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from analyzer.errors import InputError, VideoError
from analyzer.records import Frame, PoseSeries
from analyzer.sources.base import SourceBase
from analyzer.sources.images import natural_key, read_image
from analyzer.sources.rjpeg import RAW_GAIN_C, RAW_OFFSET_C, read_radiometric

log = logging.getLogger(__name__)

JPEG_SUFFIXES = frozenset({".jpg", ".jpeg"})
XMP_START, XMP_END = b"<x:xmpmeta", b"</x:xmpmeta>"
DJI_MARKER = b"drone-dji"
SNIFF_BYTES = 256 * 1024
EXIF_IFD_POINTER, DATETIME, DATETIME_ORIGINAL, SUBSEC_ORIGINAL = 0x8769, 0x0132, 0x9003, 0x9291
FORMAT = "dji-xmp"

DJI_FIELDS = {
    "gpslatitude": "lat_deg",
    "gpslongitude": "lon_deg",
    "gpslongtitude": "lon_deg",
    "relativealtitude": "alt_rel_m",
    "absolutealtitude": "alt_msl_m",
    "gimbalrolldegree": "gimbal_roll_deg",
    "gimbalpitchdegree": "gimbal_pitch_deg",
    "gimbalyawdegree": "gimbal_yaw_deg",
    "flightrolldegree": "aircraft_roll_deg",
    "flightpitchdegree": "aircraft_pitch_deg",
    "flightyawdegree": "aircraft_yaw_deg",
}
_TIME_KEYS = ("datetimeoriginal", "createdate", "datecreated")
_TZ = re.compile(r"[+-]\d{2}:\d{2}$|Z$")


@dataclass(frozen=True)
class StillMeta:
    path: Path
    capture_ns: int | None
    values: dict[str, float]


def read_xmp(data: bytes, where: str) -> dict[str, str]:
    """All XMP properties (attributes and simple elements) by lower-case local name."""
    start = data.find(XMP_START)
    if start < 0:
        return {}
    end = data.find(XMP_END, start)
    if end < 0:
        raise InputError(f"{where}@{start}", "XMP packet is truncated (no </x:xmpmeta>)")
    try:
        root = ET.fromstring(data[start : end + len(XMP_END)])
    except ET.ParseError as exc:
        raise InputError(f"{where}@{start}", f"XMP packet is not valid XML: {exc}") from None
    props: dict[str, str] = {}
    for element in root.iter():
        for key, value in element.attrib.items():
            props.setdefault(key.rsplit("}", 1)[-1].lower(), value)
        if len(element) == 0 and element.text and element.text.strip():
            props.setdefault(element.tag.rsplit("}", 1)[-1].lower(), element.text.strip())
    return props


def _exif_segment(data: bytes, where: str) -> bytes | None:
    """The TIFF body of the first APP1 Exif segment, walking the JPEG markers up to the image data."""
    if data[:2] != b"\xff\xd8":
        raise InputError(where, "not a JPEG (no SOI marker)")
    pos = 2
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            raise InputError(f"{where}@{pos}", "corrupt JPEG: expected a marker")
        marker = data[pos + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            pos += 2
            continue
        if marker == 0xDA:  # start of scan: no metadata after this
            return None
        length = struct.unpack(">H", data[pos + 2 : pos + 4])[0]
        if pos + 2 + length > len(data):
            raise InputError(f"{where}@{pos}", "truncated JPEG segment")
        if marker == 0xE1 and data[pos + 4 : pos + 10] == b"Exif\x00\x00":
            return data[pos + 10 : pos + 2 + length]
        pos += 2 + length
    raise InputError(f"{where}@{pos}", "truncated JPEG (no image data)")


def read_exif_times(tiff: bytes, where: str) -> tuple[str | None, str | None]:
    """(DateTimeOriginal or DateTime, SubSecTimeOriginal) from an Exif TIFF body."""
    if len(tiff) < 8 or tiff[:2] not in (b"II", b"MM"):
        raise InputError(where, "corrupt EXIF: bad TIFF header")
    order = "<" if tiff[:2] == b"II" else ">"

    def ifd(offset: int) -> dict[int, tuple[int, int, bytes]]:
        if offset + 2 > len(tiff):
            raise InputError(f"{where}@{offset}", "corrupt EXIF: IFD outside the segment")
        (count,) = struct.unpack(order + "H", tiff[offset : offset + 2])
        entries = {}
        for k in range(count):
            e = offset + 2 + 12 * k
            if e + 12 > len(tiff):
                raise InputError(f"{where}@{e}", "corrupt EXIF: IFD entry outside the segment")
            tag, typ, n = struct.unpack(order + "HHI", tiff[e : e + 8])
            entries[tag] = (typ, n, tiff[e + 8 : e + 12])
        return entries

    def ascii_value(entry: tuple[int, int, bytes] | None) -> str | None:
        if entry is None:
            return None
        _typ, n, raw = entry
        if n <= 4:
            value = raw[:n]
        else:
            (off,) = struct.unpack(order + "I", raw)
            if off + n > len(tiff):
                raise InputError(f"{where}@{off}", "corrupt EXIF: value outside the segment")
            value = tiff[off : off + n]
        return value.split(b"\x00", 1)[0].decode("ascii", errors="replace").strip() or None

    (ifd0_offset,) = struct.unpack(order + "I", tiff[4:8])
    ifd0 = ifd(ifd0_offset)
    original = subsec = None
    if EXIF_IFD_POINTER in ifd0:
        (exif_offset,) = struct.unpack(order + "I", ifd0[EXIF_IFD_POINTER][2])
        exif = ifd(exif_offset)
        original, subsec = ascii_value(exif.get(DATETIME_ORIGINAL)), ascii_value(exif.get(SUBSEC_ORIGINAL))
    return original or ascii_value(ifd0.get(DATETIME)), subsec


def _to_ns(stamp: str, subsec: str | None = None) -> int | None:
    """EXIF ``YYYY:MM:DD HH:MM:SS`` or ISO 8601 (zone ignored: all stills of a sortie share one clock)."""
    text = _TZ.sub("", stamp.strip())
    if re.match(r"^\d{4}:\d{2}:\d{2} ", text):
        text = text.replace(":", "-", 2)
    try:
        moment = datetime.fromisoformat(text.replace(" ", "T")).replace(tzinfo=UTC)
    except ValueError:
        return None
    ns = int(moment.timestamp()) * 1_000_000_000 + moment.microsecond * 1000
    if subsec and subsec.isdigit():
        ns += int(subsec.ljust(9, "0")[:9])
    return ns


def read_still_meta(path: Path) -> StillMeta:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
    where = str(path)
    props = read_xmp(data, where)
    values: dict[str, float] = {}
    for key, name in DJI_FIELDS.items():
        if key in props:
            try:
                values[name] = float(props[key])
            except ValueError:
                raise InputError(where, f"XMP drone-dji:{key}: {props[key]!r} is not a number") from None
    capture = None
    tiff = _exif_segment(data, where)
    if tiff is not None:
        original, subsec = read_exif_times(tiff, where)
        capture = _to_ns(original, subsec) if original else None
    if capture is None:
        for key in _TIME_KEYS:
            if key in props and (capture := _to_ns(props[key])) is not None:
                break
    return StillMeta(path, capture, values)


def looks_like_dji_stills(folder: Path) -> bool:
    """True when the folder's first JPEG (by name) carries DJI XMP metadata."""
    jpegs = sorted(
        (p for p in folder.iterdir() if p.suffix.lower() in JPEG_SUFFIXES), key=lambda p: natural_key(p.name)
    )
    if not jpegs:
        return False
    with jpegs[0].open("rb") as fh:
        return DJI_MARKER in fh.read(SNIFF_BYTES)


class StillsSource(SourceBase):
    """A folder of DJI stills as frames ordered by capture time, with ``embedded_poses`` from their XMP."""

    def __init__(self, folder: Path) -> None:
        self.path = Path(folder)
        files = [p for p in self.path.iterdir() if p.is_file() and p.suffix.lower() in JPEG_SUFFIXES]
        if not files:
            raise VideoError(self.path, "no frames (no JPEG files)")
        metas = [read_still_meta(p) for p in files]
        undated = [m.path.name for m in metas if m.capture_ns is None]
        if undated:
            raise VideoError(
                self.path / undated[0], "no capture time (EXIF DateTimeOriginal or XMP CreateDate)"
            )
        metas.sort(key=lambda m: (m.capture_ns, natural_key(m.path.name)))
        capture = np.array([m.capture_ns for m in metas], np.int64)
        same = np.flatnonzero(np.diff(capture) == 0)
        if len(same):
            a, b = metas[same[0]].path.name, metas[same[0] + 1].path.name
            raise VideoError(self.path / b, f"same capture time as {a}: stills need distinct capture times")
        self.files = [m.path for m in metas]
        self.capture_start_ns = int(capture[0])
        self._times = capture - capture[0]
        self.radiometric = read_radiometric(self.files[0].read_bytes(), str(self.files[0])) is not None
        first = self._image(self.files[0])
        if self.radiometric:
            self.temperature_c = (RAW_GAIN_C, RAW_OFFSET_C)
            log.info("%s: R-JPEG radiometric payload decoded (uncorrected degrees Celsius)", self.path)
        self.height, self.width = int(first.shape[0]), int(first.shape[1])
        self.bit_depth = 16 if first.dtype == np.uint16 else 8
        self.frame_count = len(self.files)
        span_s = self._times[-1] / 1e9
        self.fps = (len(self.files) - 1) / span_s if span_s > 0 else 0.0
        columns = {
            name: np.array([m.values.get(name, np.nan) for m in metas]) for name in set(DJI_FIELDS.values())
        }
        if not np.isfinite(columns["lat_deg"]).any():
            self.embedded_poses: PoseSeries | None = None
            log.warning("%s: the stills carry no DJI GPS metadata", self.path)
        else:
            self.embedded_poses = PoseSeries.from_columns(
                self._times,
                **columns,
                gimbal_frame="earth",
                source=str(self.path),
                format=FORMAT,
                meta={"files": [p.name for p in self.files], "capture_start_ns": self.capture_start_ns},
            )

    def _image(self, path: Path) -> np.ndarray:
        """One still's frame: its radiometric counts (R-JPEG sources), else its 8-bit image in gray."""
        if not self.radiometric:
            return read_image(path, self.levels)
        counts = read_radiometric(path.read_bytes(), str(path))
        if counts is None:
            raise VideoError(path, "no R-JPEG radiometric payload (APP3), the first still has one")
        return counts

    def __iter__(self) -> Iterator[Frame]:
        for index, path in enumerate(self.files):
            image = self._image(path)
            if image.shape != (self.height, self.width):
                raise VideoError(
                    path,
                    f"is {image.shape[1]}x{image.shape[0]}, the first still is {self.width}x{self.height}",
                )
            yield Frame(index, int(self._times[index]), image)

"""Typed records passed between pipeline stages.

Conventions (they hold everywhere in the package):

* Time is integer nanoseconds. ``t_ns`` of a frame is its presentation time from the container, measured
  from the start of its video. Telemetry times are on the same clock once the offset is applied.
* Pixel coordinates (``px``) have their origin at the top-left corner of the top-left pixel, x right, y down.
  Boxes are ``xyxy`` in pixels, float32.
* Angles carry their unit in the name (``_deg``). Attitude follows DJI: yaw clockwise from true north,
  pitch positive nose/camera up (gimbal pitch -90 looks straight down), roll positive right side down.
  Gimbal angles are absolute (earth frame) unless a record says otherwise.
* Local metric coordinates are ENU (east, north, up) in metres about the mission origin (take-off point),
  named ``_enu``. Geographic coordinates are WGS84, named ``lat_deg``/``lon_deg``.
* Missing values are NaN, never 0.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Self

import numpy as np


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded frame.

    ``image`` is ``(H, W)`` uint8 or uint16 in the sensor's own units (colour video is converted to gray at
    the source). ``index`` counts frames from 0 in their source; ``t_ns`` is the container time.
    """

    index: int
    t_ns: int
    image: np.ndarray


@dataclass(frozen=True, slots=True)
class Column:
    """One parallel array of a :class:`ColumnRecord`: its dtype, the shape of one row (``()`` for a scalar)
    and the value of a row where a producer has none (``None``: the column is required)."""

    name: str
    dtype: Any
    row_shape: tuple[int, ...] = ()
    fill: Any = None


class ColumnRecord:
    """Field operations over a record of parallel arrays, written once over the class's ``COLUMNS``.

    A record type lists its columns once; shape checks, ``len``, boolean-mask / index selection
    (``record[mask]``, the same type back), concatenation, the empty record, construction from partial
    columns and the column dict all follow from that list (as supervision's ``Detections`` does over its
    fields). Fields that are not columns (metadata) are carried over unchanged by selection and taken from
    the first part by concatenation.
    """

    COLUMNS: ClassVar[tuple[Column, ...]] = ()

    def _check_columns(self) -> None:
        n = len(self)
        for c in self.COLUMNS:
            shape = np.shape(getattr(self, c.name))
            if shape != (n, *c.row_shape):
                raise ValueError(f"{type(self).__name__}.{c.name} must have shape {(n, *c.row_shape)}, got {shape}")

    def __len__(self) -> int:
        return len(getattr(self, self.COLUMNS[0].name))

    def __getitem__(self, index: Any) -> Self:
        """Rows by boolean mask, integer index array or integer, as the same type."""
        return replace(  # type: ignore[type-var]
            self,
            **{c.name: np.asarray(getattr(self, c.name)[index]).reshape(-1, *c.row_shape) for c in self.COLUMNS},
        )

    def columns(self) -> dict[str, np.ndarray]:
        """The parallel arrays by column name, in ``COLUMNS`` order."""
        return {c.name: getattr(self, c.name) for c in self.COLUMNS}

    @classmethod
    def empty(cls) -> Self:
        return cls(**{c.name: np.zeros((0, *c.row_shape), c.dtype) for c in cls.COLUMNS})

    @classmethod
    def concatenate(cls, parts: Sequence[Self]) -> Self:
        """The rows of ``parts`` in order; the empty record when there are none."""
        if not parts:
            return cls.empty()
        return replace(  # type: ignore[type-var]
            parts[0], **{c.name: np.concatenate([getattr(p, c.name) for p in parts]) for c in cls.COLUMNS}
        )

    @classmethod
    def from_columns(cls, **values: Any) -> Self:
        """Coerce array-likes to the columns' dtypes and row shapes; the first column gives the length, a
        column absent or ``None`` takes its ``fill``; keywords that are not columns pass through."""
        first = cls.COLUMNS[0]
        n = len(np.asarray(values[first.name]).reshape(-1, *first.row_shape))
        kwargs: dict[str, Any] = {}
        for c in cls.COLUMNS:
            value = values.pop(c.name, None)
            if value is None:
                if c.fill is None:
                    raise ValueError(f"{cls.__name__}.{c.name} is required")
                kwargs[c.name] = np.full((n, *c.row_shape), c.fill, c.dtype)
            else:
                kwargs[c.name] = np.asarray(value, c.dtype).reshape(n, *c.row_shape)
        return cls(**kwargs, **values)


@dataclass(frozen=True)
class Detections(ColumnRecord):
    """Detections in one frame as parallel arrays (length N).

    xyxy: ``(N, 4)`` float32 box corners in px; score: ``(N,)`` float32 in 0..1;
    class_id: ``(N,)`` int16 (0 = person; see the pipeline's class map);
    contrast: ``(N,)`` float32 thermal contrast of the blob against its local background, in the units of the
    preprocessed image (8-bit levels), or NaN where a detector does not measure it.
    """

    COLUMNS: ClassVar[tuple[Column, ...]] = (
        Column("xyxy", np.float32, (4,)),
        Column("score", np.float32),
        Column("class_id", np.int16, fill=0),
        Column("contrast", np.float32, fill=np.nan),
    )

    xyxy: np.ndarray
    score: np.ndarray
    class_id: np.ndarray
    contrast: np.ndarray

    def __post_init__(self) -> None:
        self._check_columns()

    @classmethod
    def build(
        cls,
        xyxy: Any,
        score: Any,
        class_id: Any | None = None,
        contrast: Any | None = None,
    ) -> Detections:
        """Coerce array-likes to the record's dtypes; missing class ids are 0, missing contrast NaN."""
        return cls.from_columns(xyxy=xyxy, score=score, class_id=class_id, contrast=contrast)

    @property
    def centers_px(self) -> np.ndarray:
        """``(N, 2)`` box centres."""
        return (self.xyxy[:, :2] + self.xyxy[:, 2:]) * 0.5


class PoseFlag(enum.IntFlag):
    """Per-frame quality flags of an interpolated pose."""

    OK = 0
    GNSS_GAP = 1  # position interpolated across a gap longer than allowed -> position NaN
    ATTITUDE_GAP = 2  # attitude gap longer than allowed -> angles NaN
    GIMBAL_ASSUMED = 4  # the log has no gimbal angles; the pipeline's assumption was used
    OUTSIDE_LOG = 8  # frame time outside the log's span
    AIRCRAFT_ATTITUDE_ASSUMED = 16  # no aircraft attitude in the log (level flight assumed)


ANGLE_FIELDS = (
    "aircraft_roll_deg",
    "aircraft_pitch_deg",
    "aircraft_yaw_deg",
    "gimbal_roll_deg",
    "gimbal_pitch_deg",
    "gimbal_yaw_deg",
)
POSE_FIELDS = ("lat_deg", "lon_deg", "alt_rel_m", "alt_msl_m", *ANGLE_FIELDS)


@dataclass(frozen=True)
class PoseSeries(ColumnRecord):
    """A time series of aircraft/camera poses as parallel arrays (length N).

    Used both for a parsed flight log (samples at log times) and for the poses interpolated at frame times.
    ``t_ns`` int64 (on the video clock once the offset is applied); the POSE_FIELDS are float64, NaN where the
    source has no value; ``flags`` int32 of :class:`PoseFlag`; ``gimbal_frame`` is ``"earth"`` (absolute angles,
    DJI default) or ``"body"`` (relative to the aircraft). ``home_lat_deg``/``home_lon_deg`` give the take-off
    point where the log states it (NaN otherwise). ``source`` names the file it came from, ``format`` the parser.
    """

    COLUMNS: ClassVar[tuple[Column, ...]] = (
        Column("t_ns", np.int64),
        *(Column(name, np.float64, fill=np.nan) for name in POSE_FIELDS),
        Column("flags", np.int32, fill=0),
    )

    t_ns: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_rel_m: np.ndarray
    alt_msl_m: np.ndarray
    aircraft_roll_deg: np.ndarray
    aircraft_pitch_deg: np.ndarray
    aircraft_yaw_deg: np.ndarray
    gimbal_roll_deg: np.ndarray
    gimbal_pitch_deg: np.ndarray
    gimbal_yaw_deg: np.ndarray
    flags: np.ndarray
    gimbal_frame: str = "earth"
    home_lat_deg: float = float("nan")
    home_lon_deg: float = float("nan")
    source: str = ""
    format: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._check_columns()
        if self.gimbal_frame not in ("earth", "body"):
            raise ValueError(f"gimbal_frame must be 'earth' or 'body', got {self.gimbal_frame!r}")

    @classmethod
    def from_columns(cls, t_ns: Any, **columns: Any) -> PoseSeries:  # type: ignore[override]
        """Build from whatever columns a parser has; absent POSE_FIELDS become NaN, flags 0."""
        return super().from_columns(t_ns=t_ns, **columns)

    def select(self, index: Any) -> PoseSeries:
        """Rows by boolean mask or integer indices (``self[index]``)."""
        return self[index]

    def row(self, i: int) -> CameraPose:
        return CameraPose(
            t_ns=int(self.t_ns[i]),
            **{name: float(getattr(self, name)[i]) for name in POSE_FIELDS},
            flags=int(self.flags[i]),
            gimbal_frame=self.gimbal_frame,
        )

    def has(self, name: str) -> bool:
        """True where the field has at least one finite value."""
        return bool(np.isfinite(getattr(self, name)).any())


@dataclass(frozen=True, slots=True)
class CameraPose:
    """The pose of the camera at one frame time (one row of a :class:`PoseSeries`)."""

    t_ns: int
    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    alt_msl_m: float
    aircraft_roll_deg: float
    aircraft_pitch_deg: float
    aircraft_yaw_deg: float
    gimbal_roll_deg: float
    gimbal_pitch_deg: float
    gimbal_yaw_deg: float
    flags: int = 0
    gimbal_frame: str = "earth"

    @property
    def valid(self) -> bool:
        """Position and camera orientation are known."""
        return bool(
            np.isfinite(self.lat_deg)
            and np.isfinite(self.lon_deg)
            and np.isfinite(self.alt_rel_m)
            and np.isfinite(self.gimbal_pitch_deg)
            and np.isfinite(self.gimbal_yaw_deg)
        )


@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Pinhole camera intrinsics in px for an image of ``width`` x ``height``.

    ``dist`` holds OpenCV distortion coefficients (k1, k2, p1, p2[, k3]) or is empty for an ideal pinhole.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = ()
    name: str = ""

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float, name: str = "") -> Intrinsics:
        f = (width / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
        return cls(
            width, height, float(f), float(f), width / 2.0, height / 2.0, (), name or f"hfov={hfov_deg:g}"
        )

    def scaled_to(self, width: int, height: int) -> Intrinsics:
        """The same optics for a frame of another size (resized video)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, self.dist, self.name
        )

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], np.float64)

    @property
    def hfov_deg(self) -> float:
        return float(np.degrees(2 * np.arctan2(self.width / 2.0, self.fx)))


@dataclass(frozen=True)
class TrackStates(ColumnRecord):
    """Tracker output for one frame as parallel arrays (length M): the tracks alive after the update.

    track_id int64 (unique within one video); xyxy (M, 4) float32 px (the filtered box);
    score float32 (the matched detection's score, 0 when coasting); class_id int16;
    confirmed bool (met the confirmation rule); matched bool (a detection was assigned in this frame);
    det_index int32 (index into this frame's Detections, -1 when coasting); contrast float32.
    """

    COLUMNS: ClassVar[tuple[Column, ...]] = (
        Column("track_id", np.int64),
        Column("xyxy", np.float32, (4,)),
        Column("score", np.float32),
        Column("class_id", np.int16),
        Column("confirmed", bool),
        Column("matched", bool),
        Column("det_index", np.int32),
        Column("contrast", np.float32),
    )

    track_id: np.ndarray
    xyxy: np.ndarray
    score: np.ndarray
    class_id: np.ndarray
    confirmed: np.ndarray
    matched: np.ndarray
    det_index: np.ndarray
    contrast: np.ndarray

    def __post_init__(self) -> None:
        self._check_columns()


@dataclass(frozen=True)
class Candidate:
    """A ranked candidate: one place and time span where a person probably is."""

    rank: int
    score: float
    video: str
    t_start_ns: int
    t_end_ns: int
    frame_start: int
    frame_end: int
    lat_deg: float
    lon_deg: float
    east_m: float
    north_m: float
    uncertainty_95_m: float
    track_ids: tuple[int, ...]
    n_frames: int
    n_viewpoints: int
    mean_confidence: float
    mean_contrast: float
    clip: str = ""
    thumbnail: str = ""
    notes: tuple[str, ...] = ()
    # The place's 95 % ellipse (analyzer.geo.uncertainty.place_covariance); uncertainty_95_m is its semi-major axis.
    ellipse_major_95_m: float = float("nan")
    ellipse_minor_95_m: float = float("nan")
    ellipse_orientation_deg: float = float("nan")  # the major axis' bearing, clockwise from north, 0-180

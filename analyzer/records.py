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
from dataclasses import dataclass, field, fields
from typing import Any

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


@dataclass(frozen=True)
class Detections:
    """Detections in one frame as parallel arrays (length N).

    xyxy: ``(N, 4)`` float32 box corners in px; score: ``(N,)`` float32 in 0..1;
    class_id: ``(N,)`` int16 (0 = person; see the pipeline's class map);
    contrast: ``(N,)`` float32 thermal contrast of the blob against its local background, in the units of the
    preprocessed image (8-bit levels), or NaN where a detector does not measure it.
    """

    xyxy: np.ndarray
    score: np.ndarray
    class_id: np.ndarray
    contrast: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.score)
        if self.xyxy.shape != (n, 4):
            raise ValueError(f"xyxy must be (N, 4), got {self.xyxy.shape} for N={n}")
        for name in ("class_id", "contrast"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"{name} must be ({n},), got {getattr(self, name).shape}")

    @classmethod
    def empty(cls) -> Detections:
        return cls(
            xyxy=np.zeros((0, 4), np.float32),
            score=np.zeros(0, np.float32),
            class_id=np.zeros(0, np.int16),
            contrast=np.zeros(0, np.float32),
        )

    @classmethod
    def build(
        cls,
        xyxy: Any,
        score: Any,
        class_id: Any | None = None,
        contrast: Any | None = None,
    ) -> Detections:
        """Coerce array-likes to the record's dtypes; missing class ids are 0, missing contrast NaN."""
        xyxy_a = np.asarray(xyxy, np.float32).reshape(-1, 4)
        n = len(xyxy_a)
        return cls(
            xyxy=xyxy_a,
            score=np.asarray(score, np.float32).reshape(n),
            class_id=(
                np.zeros(n, np.int16) if class_id is None else np.asarray(class_id, np.int16).reshape(n)
            ),
            contrast=(
                np.full(n, np.nan, np.float32)
                if contrast is None
                else np.asarray(contrast, np.float32).reshape(n)
            ),
        )

    def __len__(self) -> int:
        return len(self.score)

    def __getitem__(self, index: Any) -> Detections:
        """Boolean mask or integer index array selection, returning the same type."""
        return Detections(
            xyxy=self.xyxy[index].reshape(-1, 4),
            score=np.atleast_1d(self.score[index]),
            class_id=np.atleast_1d(self.class_id[index]),
            contrast=np.atleast_1d(self.contrast[index]),
        )

    @staticmethod
    def concatenate(parts: list[Detections]) -> Detections:
        if not parts:
            return Detections.empty()
        return Detections(
            xyxy=np.concatenate([p.xyxy for p in parts]),
            score=np.concatenate([p.score for p in parts]),
            class_id=np.concatenate([p.class_id for p in parts]),
            contrast=np.concatenate([p.contrast for p in parts]),
        )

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
class PoseSeries:
    """A time series of aircraft/camera poses as parallel arrays (length N).

    Used both for a parsed flight log (samples at log times) and for the poses interpolated at frame times.
    ``t_ns`` int64 (on the video clock once the offset is applied); the POSE_FIELDS are float64, NaN where the
    source has no value; ``flags`` int32 of :class:`PoseFlag`; ``gimbal_frame`` is ``"earth"`` (absolute angles,
    DJI default) or ``"body"`` (relative to the aircraft). ``home_lat_deg``/``home_lon_deg`` give the take-off
    point where the log states it (NaN otherwise). ``source`` names the file it came from, ``format`` the parser.
    """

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
        n = len(self.t_ns)
        for name in (*POSE_FIELDS, "flags"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"PoseSeries.{name} must have shape ({n},)")
        if self.gimbal_frame not in ("earth", "body"):
            raise ValueError(f"gimbal_frame must be 'earth' or 'body', got {self.gimbal_frame!r}")

    def __len__(self) -> int:
        return len(self.t_ns)

    @classmethod
    def from_columns(cls, t_ns: Any, **columns: Any) -> PoseSeries:
        """Build from whatever columns a parser has; absent POSE_FIELDS become NaN, flags 0."""
        t = np.asarray(t_ns, np.int64)
        n = len(t)
        kwargs: dict[str, Any] = {}
        for name in POSE_FIELDS:
            value = columns.pop(name, None)
            kwargs[name] = np.full(n, np.nan) if value is None else np.asarray(value, np.float64).reshape(n)
        flags = columns.pop("flags", None)
        kwargs["flags"] = np.zeros(n, np.int32) if flags is None else np.asarray(flags, np.int32).reshape(n)
        return cls(t_ns=t, **kwargs, **columns)

    def select(self, index: Any) -> PoseSeries:
        """Rows by boolean mask or integer indices."""
        arrays = {
            f.name: getattr(self, f.name)[index]
            for f in fields(self)
            if f.name in (*POSE_FIELDS, "flags", "t_ns")
        }
        rest = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in arrays}
        return PoseSeries(**arrays, **rest)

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
class TrackStates:
    """Tracker output for one frame as parallel arrays (length M): the tracks alive after the update.

    track_id int64 (unique within one video); xyxy (M, 4) float32 px (the filtered box);
    score float32 (the matched detection's score, 0 when coasting); class_id int16;
    confirmed bool (met the confirmation rule); matched bool (a detection was assigned in this frame);
    det_index int32 (index into this frame's Detections, -1 when coasting); contrast float32.
    """

    track_id: np.ndarray
    xyxy: np.ndarray
    score: np.ndarray
    class_id: np.ndarray
    confirmed: np.ndarray
    matched: np.ndarray
    det_index: np.ndarray
    contrast: np.ndarray

    @classmethod
    def empty(cls) -> TrackStates:
        return cls(
            track_id=np.zeros(0, np.int64),
            xyxy=np.zeros((0, 4), np.float32),
            score=np.zeros(0, np.float32),
            class_id=np.zeros(0, np.int16),
            confirmed=np.zeros(0, bool),
            matched=np.zeros(0, bool),
            det_index=np.zeros(0, np.int32),
            contrast=np.zeros(0, np.float32),
        )

    def __len__(self) -> int:
        return len(self.track_id)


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

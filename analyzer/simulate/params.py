"""Parameters of a simulated sortie: one frozen dataclass with the DEMO mission as its defaults."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from analyzer.errors import ConfigError

KEY_PREFIX = "simulate"  # dotted key prefix used in ConfigError messages

MAX_TOP_EDGE_OFF_NADIR_DEG = 75.0  # the top image row must hit the ground well before the horizon
# DJI Zenmuse H20T thermal: 13.5 mm lens on a 640 x 512, 12 um core -> fx = 1125 px, the camera preset
# "dji-h20t" of the pipeline. (The 40.6 deg often quoted for it is the diagonal field of view.)
H20T_HFOV_DEG = math.degrees(2.0 * math.atan(320.0 / 1125.0))
LEG_SPACING_FOOTPRINT_FRACTION = 0.6  # auto leg spacing: adjacent swaths overlap by 40 %
GROUND_TEXTURES = ("meadow", "measured")
PERSON_CONTRASTS = ("absolute", "measured")
DAYLIGHTS = ("all", "day", "night")  # bins of thermal_stats.json
MAX_CLUTTER_WARMTH = 1.5
MAX_TERRAIN_RELIEF_FRACTION = 0.5  # hills at most half the flight altitude high
MAX_GROUND_RASTER_PX = 40_000_000  # a larger surveyed area coarsens the ground raster to stay under this
# short command-line names -> fields (``mission-analyzer simulate --duration 30 --persons 5``)
CLI_ALIASES = {
    "duration": "duration_s",
    "altitude": "altitude_m",
    "speed": "speed_mps",
    "persons": "n_persons",
    "lat": "origin_lat_deg",
    "lon": "origin_lon_deg",
    "pitch_min": "gimbal_pitch_min_deg",
    "pitch_max": "gimbal_pitch_max_deg",
    "gnss_sigma": "gnss_sigma_m",
    "attitude_sigma": "attitude_sigma_deg",
    "hfov": "hfov_deg",
}


@dataclass(frozen=True)
class SimulationParams:
    """Everything that defines a synthetic sortie; the same params and seed give the same mission bit for bit.

    Units are in the names. Angles follow DJI (yaw clockwise from north, gimbal pitch -90 = straight down).
    The defaults are the DEMO mission: 90 s at 30 fps, 640 x 512 thermal (DJI H20T: 31.75 deg HFOV),
    a lawnmower at 50 m above take-off over a mountain meadow near 46.5 N 8.0 E.
    """

    seed: int = 7
    duration_s: float = 90.0
    fps: float = 30.0
    width: int = 640
    height: int = 512
    hfov_deg: float = H20T_HFOV_DEG

    # flight
    altitude_m: float = 50.0
    speed_mps: float = 5.0
    turn_speed_mps: float = 3.0
    accel_mps2: float = 1.0
    leg_length_m: float = 110.0
    leg_spacing_m: float = 0.0  # 0 = auto: LEG_SPACING_FOOTPRINT_FRACTION of the narrowest swath
    first_leg_heading_deg: float = 90.0  # DJI yaw of the first leg (90 = east)
    gimbal_pitch_min_deg: float = -85.0
    gimbal_pitch_max_deg: float = -60.0
    gimbal_pitch_period_s: float = 50.0  # the gimbal pitch sweeps between min and max with this period
    wind_attitude_sigma_deg: float = 0.8  # gust-driven aircraft roll/pitch (the gimbal is stabilised)

    # flight-log noise (measured = true + slow error + white error)
    gnss_sigma_m: float = 0.4  # horizontal, slowly varying (random walk with mean reversion)
    gnss_white_sigma_m: float = 0.15
    gnss_correlation_s: float = 20.0
    alt_sigma_m: float = 0.4
    attitude_sigma_deg: float = 0.35
    attitude_white_sigma_deg: float = 0.1
    attitude_correlation_s: float = 5.0
    log_rate_hz: float = 10.0
    log_start_s: float = 0.037  # first sample of the 10 Hz log on the video clock (not in step with frames)
    log_clock_offset_s: float = 0.0  # the CSV log's time_s = video time + this (a log on its own clock)

    # place and time
    origin_lat_deg: float = 46.5
    origin_lon_deg: float = 8.0
    origin_alt_msl_m: float = 2000.0
    start_time_utc: str = "2026-06-01T10:00:00"

    # scene
    n_persons: int = 7
    n_under_canopy: int = 2  # persons placed at the edge of a tree crown (intermittently occluded)
    n_walking: int = 2
    n_rocks: int = 30
    n_animals: int = 3
    n_canopy: int = 8
    n_paths: int = 2
    ground_gsd_m: float = 0.05  # the camera's own GSD is 4.4 cm at 50 m, nadir
    ground_texture_gain: float = 1.0  # multiplies every texture amplitude of the ground (1 = the meadow)
    ground_texture: str = "meadow"  # | "measured": adds HIT-UAV's background texture at person scale
    # "measured" ground only: how much of HIT-UAV's variability 1-2 person sizes around a person (its ring's robust
    # std, 13 levels median against 4.5 within a person-size tile) is added at that scale; 0 = none (the
    # simulator before 2026-12-22 and the sorties its figures came from), 1 = as measured
    surround_texture_gain: float = 0.0
    # where warm clutter (rocks, crowns, animals) sits against the persons: 0.5 = the historic ranges; at 1 the
    # warmest rocks are as warm as the warmest persons, 1.5 far warmer; 0 cold (CLUTTER_SHIFT_PER_UNIT)
    clutter_warmth: float = 0.5
    person_contrast: str = "absolute"  # | "measured": local ground + a HIT-UAV person contrast
    # which HIT-UAV frames the "measured" modes draw from: "all" (70 % night), "day" (low contrast, rougher
    # ground: person contrast median 50 levels against 89) or "night"
    daylight: str = "all"
    terrain_relief_m: float = 0.0  # height range of smooth hills over the ground raster (0 = flat)

    # sensor (8-bit levels)
    noise_sigma_levels: float = 1.5
    column_fpn_sigma_levels: float = 1.0
    vignetting_levels: float = 8.0  # darkening at the image corners
    optics_blur_px: float = 0.7
    agc_drift: bool = True
    # domain randomisation of the sensor (all off by default)
    agc_jump_rate_hz: float = 0.0  # sudden AGC gain changes (a hot object enters the view), per second
    agc_jump_gain_max: float = 1.25  # a jump multiplies the gain by a log-uniform factor in [1/this, this]
    motion_blur_px: float = 0.0  # box-kernel length along the image motion (flight direction)
    nuc_drift_levels: float = 0.0  # low-frequency fixed pattern that grows to this amplitude between NUCs
    nuc_interval_s: float = 30.0  # a flat-field correction (NUC) resets the drift this often

    def __post_init__(self) -> None:
        positive = (
            "duration_s",
            "fps",
            "hfov_deg",
            "altitude_m",
            "speed_mps",
            "turn_speed_mps",
            "accel_mps2",
            "leg_length_m",
            "gimbal_pitch_period_s",
            "gnss_correlation_s",
            "attitude_correlation_s",
            "log_rate_hz",
            "ground_gsd_m",
            "agc_jump_gain_max",
            "nuc_interval_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{KEY_PREFIX}.{name}", f"must be a positive number, got {value!r}")
        non_negative = (
            "leg_spacing_m",
            "wind_attitude_sigma_deg",
            "gnss_sigma_m",
            "gnss_white_sigma_m",
            "alt_sigma_m",
            "attitude_sigma_deg",
            "attitude_white_sigma_deg",
            "noise_sigma_levels",
            "column_fpn_sigma_levels",
            "vignetting_levels",
            "optics_blur_px",
            "ground_texture_gain",
            "surround_texture_gain",
            "terrain_relief_m",
            "agc_jump_rate_hz",
            "motion_blur_px",
            "nuc_drift_levels",
        )
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"{KEY_PREFIX}.{name}", f"must be a non-negative number, got {value!r}")
        for name in (
            "seed",
            "n_persons",
            "n_under_canopy",
            "n_walking",
            "n_rocks",
            "n_animals",
            "n_canopy",
            "n_paths",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                raise ConfigError(f"{KEY_PREFIX}.{name}", f"must be a non-negative integer, got {value!r}")
        for name in ("width", "height"):
            if not (isinstance(getattr(self, name), int) and 16 <= getattr(self, name) <= 4096):
                raise ConfigError(
                    f"{KEY_PREFIX}.{name}", f"must be an integer in 16..4096, got {getattr(self, name)!r}"
                )
        if self.width % 2 or self.height % 2:
            raise ConfigError(f"{KEY_PREFIX}.width", "width and height must be even (video encoders need it)")
        if self.hfov_deg >= 120:
            raise ConfigError(f"{KEY_PREFIX}.hfov_deg", "must be below 120 deg (pinhole model)")
        if not -90.0 <= self.gimbal_pitch_min_deg <= self.gimbal_pitch_max_deg < 0.0:
            raise ConfigError(
                f"{KEY_PREFIX}.gimbal_pitch_min_deg",
                "need -90 <= gimbal_pitch_min_deg <= gimbal_pitch_max_deg < 0",
            )
        half_vfov_deg = math.degrees(math.atan((self.height / 2) / self.focal_px))
        top_off_nadir = 90.0 + self.gimbal_pitch_max_deg + half_vfov_deg
        if top_off_nadir > MAX_TOP_EDGE_OFF_NADIR_DEG:
            raise ConfigError(
                f"{KEY_PREFIX}.gimbal_pitch_max_deg",
                f"the image top would look {top_off_nadir:.0f} deg off nadir "
                f"(max {MAX_TOP_EDGE_OFF_NADIR_DEG:g})",
            )
        if self.turn_speed_mps > self.speed_mps:
            raise ConfigError(f"{KEY_PREFIX}.turn_speed_mps", "must not exceed speed_mps")
        if self.n_under_canopy + self.n_walking > self.n_persons:
            raise ConfigError(
                f"{KEY_PREFIX}.n_under_canopy", "n_under_canopy + n_walking must not exceed n_persons"
            )
        if self.n_under_canopy > 0 and self.n_canopy == 0:
            raise ConfigError(f"{KEY_PREFIX}.n_canopy", "persons under canopy need at least one canopy patch")
        if not (-90 < self.origin_lat_deg < 90 and -180 <= self.origin_lon_deg <= 180):
            raise ConfigError(f"{KEY_PREFIX}.origin_lat_deg", "origin must be a valid WGS84 position")
        self._check_realism()
        if not math.isfinite(self.log_clock_offset_s):
            raise ConfigError(f"{KEY_PREFIX}.log_clock_offset_s", "must be a finite number")
        try:
            datetime.fromisoformat(self.start_time_utc)
        except ValueError:
            raise ConfigError(
                f"{KEY_PREFIX}.start_time_utc", "must be an ISO date-time like 2026-06-01T10:00:00"
            ) from None
        if not 0 <= self.log_start_s < 1.0 / self.log_rate_hz:
            raise ConfigError(f"{KEY_PREFIX}.log_start_s", "must be in [0, 1/log_rate_hz)")

    def _check_realism(self) -> None:
        """The domain-randomisation fields: modes, the clutter warmth range and the jump factor."""
        for name, modes in (
            ("ground_texture", GROUND_TEXTURES),
            ("person_contrast", PERSON_CONTRASTS),
            ("daylight", DAYLIGHTS),
        ):
            if getattr(self, name) not in modes:
                raise ConfigError(f"{KEY_PREFIX}.{name}", f"must be one of {'/'.join(modes)}")
        w = self.clutter_warmth
        if not (isinstance(w, (int, float)) and math.isfinite(w) and 0.0 <= w <= MAX_CLUTTER_WARMTH):
            raise ConfigError(f"{KEY_PREFIX}.clutter_warmth", f"must be in 0..{MAX_CLUTTER_WARMTH:g}, got {w!r}")
        if self.agc_jump_gain_max < 1.0:
            raise ConfigError(f"{KEY_PREFIX}.agc_jump_gain_max", "must be >= 1 (a gain factor)")
        if self.terrain_relief_m > MAX_TERRAIN_RELIEF_FRACTION * self.altitude_m:
            raise ConfigError(
                f"{KEY_PREFIX}.terrain_relief_m",
                f"must not exceed {MAX_TERRAIN_RELIEF_FRACTION:g} x altitude_m (the camera would hit a hill)",
            )

    @property
    def focal_px(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def swath_width_m(self) -> float:
        """Cross-track width of the image footprint at its centre row, at the most nadir gimbal pitch."""
        slant_m = self.altitude_m / math.sin(math.radians(-self.gimbal_pitch_min_deg))
        return 2.0 * slant_m * math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def effective_leg_spacing_m(self) -> float:
        """``leg_spacing_m``, or where it is 0 the spacing that makes adjacent swaths overlap."""
        return self.leg_spacing_m or LEG_SPACING_FOOTPRINT_FRACTION * self.swath_width_m

    @property
    def frame_count(self) -> int:
        return int(round(self.duration_s * self.fps))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> SimulationParams:
        """Build from a plain dict (a TOML table or ``vars(argparse_namespace)``) over the DEMO defaults.

        ``None`` values mean "not given" (argparse's default) and keep the default; unknown keys and values
        of the wrong type raise :class:`ConfigError` naming ``simulate.<key>``.
        """
        known = {f.name: f for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in values.items():
            if value is None:
                continue
            if key not in known:
                raise ConfigError(f"{KEY_PREFIX}.{key}", "unknown parameter")
            kwargs[key] = _coerce(key, value, known[key].default)
        return cls(**kwargs)

    @classmethod
    def from_cli_args(cls, args: Mapping[str, Any] | Any) -> SimulationParams:
        """From an argparse namespace (or dict): picks the fields and :data:`CLI_ALIASES` it has, ignores the
        rest (``out``, ``force``, ...) and ``None`` values; validates like :meth:`from_mapping`."""
        values = dict(args) if isinstance(args, Mapping) else dict(vars(args))
        known = {f.name for f in dataclasses.fields(cls)}
        picked: dict[str, Any] = {}
        for key, value in values.items():
            name = CLI_ALIASES.get(key, key)
            if name in known and value is not None:
                if name in picked:
                    raise ConfigError(f"{KEY_PREFIX}.{name}", f"given twice (as {name} and an alias)")
                picked[name] = value
        return cls.from_mapping(picked)

    def replace(self, **changes: Any) -> SimulationParams:
        return self.from_mapping({**self.to_dict(), **changes})


def _coerce(key: str, value: Any, default: Any) -> Any:
    """Coerce ``value`` to the type of the field's default; raise ConfigError when it does not fit."""
    try:
        if isinstance(default, bool):
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
                return value.lower() in ("true", "1", "yes")
            raise TypeError(value)
        if isinstance(default, int):
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise TypeError(value)
            return int(value)
        if isinstance(default, float):
            if isinstance(value, bool):
                raise TypeError(value)
            return float(value)
        if isinstance(default, str):
            if not isinstance(value, str):
                raise TypeError(value)
            return value
    except (TypeError, ValueError):
        raise ConfigError(
            f"{KEY_PREFIX}.{key}", f"expected {type(default).__name__}, got {value!r}"
        ) from None
    return value

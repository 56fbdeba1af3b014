"""The ``[telemetry]`` table: one validated parameter set shared by the parsers and the interpolation."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from analyzer.errors import ConfigError
from analyzer.params import Params, check_keys, param
from analyzer.telemetry.timeparse import MAX_TIME_OFFSET_S

FORMATS = ("auto", "srt", "csv", "airdata", "bag", "mcap", "klv")
COVERAGE_POLICIES = ("error", "skip")
GIMBAL_FRAMES = ("auto", "earth", "body")

NADIR_PITCH_DEG = -90.0
YAW_BIAS_MODES = ("report", "estimate", "off")  # analyzer.telemetry.yaw_bias
MAX_YAW_BIAS_DEG = 180.0


BAG_KEYS = frozenset(
    {
        "navsat_topic",
        "attitude_topic",
        "gimbal_axes",
        "gimbal_topic",
        "camera_info_topic",
        "image_topic",
        "height_topic",
        "tf_world_frame",
        "tf_body_frame",
        "tf_camera_frame",
    }
)
GIMBAL_AXES = ("flu", "optical")


@dataclass(frozen=True)
class GimbalDefault(Params):
    """What to assume for gimbal angles a log lacks. NaN yaw means: the aircraft's yaw where known, else 0.

    In a pipeline: ``gimbal_default = "nadir"`` or a table ``{pitch_deg, yaw_deg, roll_deg}``."""

    pitch_deg: float = param(NADIR_PITCH_DEG, lo=-90.0, hi=90.0)
    yaw_deg: float = param(float("nan"), doc="NaN (not writable in TOML): the aircraft's yaw")
    roll_deg: float = param(0.0)


@dataclass(frozen=True)
class CsvOptions(Params):
    """``[telemetry.csv]``: ``columns`` maps a canonical name to the header in the file."""

    columns: dict[str, str] = param(factory=dict, doc="canonical name -> header in the CSV file")
    delimiter: str = param("", doc="one character; empty: sniffed from the first line")

    def check(self, key: str) -> None:
        from analyzer.records import POSE_FIELDS

        check_keys(self.columns, frozenset((*POSE_FIELDS, "time_s", "timestamp")), f"{key}.columns")
        _non_empty(self.columns, f"{key}.columns")
        if self.delimiter and len(self.delimiter) != 1:
            raise ConfigError(f"{key}.delimiter", "must be one character")


@dataclass(frozen=True)
class TelemetryParams(Params):
    """Validated ``[telemetry]`` keys (see docs/formats.md for their meaning).

    ``csv`` holds the CSV column mapping (canonical name -> header in the file) and delimiter from
    ``[telemetry.csv]``; ``bag`` holds the ``[telemetry.bag]`` topic overrides.
    """

    format: str = param("auto", choices=FORMATS)
    time_offset_s: float = param(
        0.0, lo=-MAX_TIME_OFFSET_S, hi=MAX_TIME_OFFSET_S, doc="seconds added to log times to put them on the video clock (within a day)"
    )
    max_gap_s: float = param(2.0, lo=0.0)
    edge_hold_s: float = param(1.0, lo=0.0)
    smooth_s: float = param(0.0, lo=0.0)
    coverage: str = param("error", choices=COVERAGE_POLICIES, doc="a log that does not cover the video: "
                          "refuse (error) or analyse only covered frames (skip)")  # fmt: skip
    repair_time: bool = param(False)
    video_start: str = param("", doc="ISO 8601 date and time of the first frame")
    gimbal_frame: str = param("auto", choices=GIMBAL_FRAMES)
    gimbal_default: GimbalDefault = param(factory=GimbalDefault)
    csv: CsvOptions = param(factory=CsvOptions)
    bag: dict[str, str] = param(factory=dict, doc="topic overrides")
    takeoff_alt_m: float | None = param(
        None, lo=-500.0, hi=9000.0, doc="altitude of the take-off point on the position's datum (a bag "
        "without a height topic: height above take-off = fix altitude minus this)"
    )  # fmt: skip
    flight_log: str = param(
        "", doc="the aircraft's whole-flight log (a CSV) to combine with each video's SRT, the better source "
        "per field (analyzer.telemetry.combine); empty: none"
    )  # fmt: skip
    yaw_bias: Any = param(
        "report", doc='gimbal-yaw bias of the log against the image motion: "report" (estimate, report in '
        'run.json), "estimate" (estimate and correct), "off", or degrees to subtract from the logged yaw '
        "(analyzer.telemetry.yaw_bias)"
    )  # fmt: skip

    @classmethod
    def from_table(cls, table: Any, key: str = "telemetry") -> TelemetryParams:
        return super().from_table(table, key)

    @classmethod
    def prepare(cls, table: dict[str, Any], key: str) -> dict[str, Any]:
        value = table.get("gimbal_default")
        if value == "nadir":
            table["gimbal_default"] = {}
        elif isinstance(value, str) or ("gimbal_default" in table and not isinstance(value, dict)):
            raise ConfigError(
                f"{key}.gimbal_default", f'must be "nadir" or a table {{pitch_deg, yaw_deg, roll_deg}}, got {value!r}'
            )
        return table

    def check(self, key: str) -> None:
        if self.video_start:
            from analyzer.telemetry.timeparse import parse_iso_ns

            try:
                parse_iso_ns(self.video_start)
            except ValueError:
                raise ConfigError(f"{key}.video_start", "must be an ISO 8601 date and time") from None
        _check_yaw_bias(self.yaw_bias, f"{key}.yaw_bias")
        check_keys(self.bag, BAG_KEYS, f"{key}.bag")
        _non_empty(self.bag, f"{key}.bag")
        axes = self.bag.get("gimbal_axes", "flu")
        if axes not in GIMBAL_AXES:
            raise ConfigError(f"{key}.bag.gimbal_axes", f"must be one of {', '.join(GIMBAL_AXES)}, got {axes!r}")

    @classmethod
    def schema(cls, describe: bool = False) -> dict[str, Any]:
        out = super().schema(describe)
        table = out["properties"]["gimbal_default"]
        out["properties"]["gimbal_default"] = {"oneOf": [{"enum": ["nadir"]}, table]}
        yaw = {"oneOf": [{"enum": list(YAW_BIAS_MODES)}, {"type": "number", "minimum": -MAX_YAW_BIAS_DEG,
                                                            "maximum": MAX_YAW_BIAS_DEG}]}  # fmt: skip
        out["properties"]["yaw_bias"] = out["properties"]["yaw_bias"] | yaw
        return out

    @property
    def columns(self) -> dict[str, str]:
        return self.csv.columns

    @property
    def csv_delimiter(self) -> str:
        return self.csv.delimiter


def _check_yaw_bias(value: Any, where: str) -> None:
    if isinstance(value, str):
        if value not in YAW_BIAS_MODES:
            raise ConfigError(where, f"must be one of {', '.join(YAW_BIAS_MODES)} or degrees, got {value!r}")
    elif isinstance(value, bool) or not isinstance(value, int | float) or not abs(value) <= MAX_YAW_BIAS_DEG:
        raise ConfigError(where, f"must be one of {', '.join(YAW_BIAS_MODES)} or degrees within ±180, got {value!r}")


def _non_empty(table: dict[str, str], where: str) -> None:
    for name, v in table.items():
        if not v:
            raise ConfigError(f"{where}.{name}", "must be a non-empty string")

"""Pipeline configuration: named TOML files in ``pipelines/``, validated against ``schemas/pipeline.schema.json``.

A pipeline file is a set of tables, one per stage, in the order the stages run. A user's file may give only some
tables: each table it gives replaces the same table of ``sar-default`` whole (a stage's own builder supplies the
defaults of keys a table leaves out), so a reader of any file knows exactly what runs. The resolved config — after
the merge and after CLI overrides — is written into every run's ``run.json``.
"""

from __future__ import annotations

import copy
import json
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from analyzer.errors import ConfigError, UsageError
from analyzer.params import Params, param

DEFAULT_PIPELINE = "sar-default"
STAGE_TABLES = (
    "pipeline",
    "camera",
    "source",
    "telemetry",
    "preprocess",
    "detect",
    "track",
    "reid",
    "geolocate",
    "classify",
    "rules",
    "rank",
    "output",
)


REFERENCED_SCHEMAS = ("rules.schema.json",)  # schemas pipeline.schema.json refers to by $ref


def package_dir(name: str) -> Path:
    """A resource folder shipped in the package (``schemas``, ``pipelines``, ``data``)."""
    return Path(str(resources.files("analyzer") / name))


def load_schema(name: str) -> dict[str, Any]:
    path = package_dir("schemas") / name
    with path.open("rb") as fh:
        return json.load(fh)


def available_pipelines() -> list[str]:
    return sorted(p.stem for p in package_dir("pipelines").glob("*.toml"))


@dataclass(frozen=True)
class PipelineParams(Params):
    """``[pipeline]``: the pipeline's name and what every stage shares."""

    name: str = param("", min_length=1, doc="the pipeline's name (default: the file's stem)")
    description: str = param("")
    base: str = param(
        "", doc="a shipped pipeline this file starts from instead of sar-default (`mission-analyzer pipelines`); "
        "each table the file gives still replaces the base's whole, [pipeline] included",
    )
    frame_stride: int = param(1, lo=1, doc="analyse every Nth frame (the tracker steps by the real time between them)")
    analysis_fps: float = param(
        0.0, lo=0.0, hi=1000.0,
        doc="analyse about this many frames per second of video (stride = round(video fps / analysis_fps), at least "
        "1); 0: every frame_stride-th frame",
    )

    def check(self, key: str) -> None:
        if self.analysis_fps > 0 and self.frame_stride != 1:
            raise ConfigError(f"{key}.analysis_fps", "give frame_stride or analysis_fps, not both")

    def stride_for(self, video_fps: float | None) -> int:
        """The frame stride of a video with this frame rate (stills and unknown rates: ``frame_stride``)."""
        if self.analysis_fps <= 0 or not video_fps:
            return self.frame_stride
        return max(1, round(video_fps / self.analysis_fps))


@dataclass(frozen=True)
class CameraParams(Params):
    """``[camera]``: which camera model a video without intrinsics was taken with."""

    preset: str = param("hfov=40.6", doc="a preset name from `mission-analyzer cameras`, or hfov=DEG")


def _stage_readers() -> dict[str, Callable[[Any, str], Any]]:
    """Table name -> its reader (``(table, key) -> params``); imported here, so loading a config stays cheap
    until it is read."""
    from analyzer.classify import ClassifyParams
    from analyzer.detect._params import parse_detector
    from analyzer.geo.geolocate import GeolocationParams
    from analyzer.preprocess import PreprocessParams
    from analyzer.rank import RankParams
    from analyzer.reid import ReidParams
    from analyzer.report.output_params import OutputParams
    from analyzer.sources import SourceParams
    from analyzer.telemetry.params import TelemetryParams
    from analyzer.track.config import TrackerConfig

    return {
        "pipeline": PipelineParams.from_table,
        "camera": CameraParams.from_table,
        "source": SourceParams.from_table,
        "telemetry": TelemetryParams.from_table,
        "preprocess": PreprocessParams.from_table,
        "detect": parse_detector,
        "track": TrackerConfig.from_table,
        "reid": ReidParams.from_table,
        "geolocate": GeolocationParams.from_table,
        "classify": ClassifyParams.from_table,
        "rank": RankParams.from_table,
        "output": OutputParams.from_table,
    }


def parse_tables(tables: dict[str, Any], source: str | Path) -> dict[str, Any]:
    """Every stage table as its parameters object (``rules`` as the list of parsed rules); a ConfigError names
    the pipeline file and the dotted key of the first problem."""
    from analyzer.rules import parse_rules

    parsed: dict[str, Any] = {}
    try:
        for name, read in _stage_readers().items():
            parsed[name] = read(tables.get(name, {}), name)
        parsed["rules"] = tuple(parse_rules(tables.get("rules"), "rules", base_dir=Path(source).parent))
    except ConfigError as exc:
        if exc.source is not None:
            raise
        raise ConfigError(exc.key, exc.reason, source) from None
    return parsed


@dataclass(frozen=True)
class PipelineConfig:
    """A resolved pipeline: ``tables`` maps each stage table name to its (plain) dict; ``parsed`` holds each
    table's parameters object, built once when the pipeline loaded (:meth:`params`)."""

    name: str
    source: str
    tables: dict[str, Any]
    parsed: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def table(self, name: str) -> dict[str, Any]:
        value = self.tables.get(name, {})
        return copy.deepcopy(value)

    def params(self, name: str) -> Any:
        """The parsed parameters of stage table ``name`` (``"track"`` -> TrackerConfig, ``"rules"`` -> the
        tuple of Rule; see :func:`parse_tables`), parsed on first use for a config built without them."""
        if name not in self.parsed:
            if name != "rules" and name not in _stage_readers():
                raise ValueError(f"no stage table {name!r}; one of {', '.join(STAGE_TABLES)}")
            self.parsed.update(parse_tables(self.tables, self.source))
        return self.parsed[name]

    @property
    def rules(self) -> list[dict[str, Any]]:
        return copy.deepcopy(self.tables.get("rules", []))

    def to_dict(self) -> dict[str, Any]:
        return copy.deepcopy(self.tables)


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("pipeline", "file not found", path) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("pipeline", f"invalid TOML: {exc}", path) from None
    except UnicodeDecodeError as exc:
        raise ConfigError("pipeline", f"not UTF-8 text (byte {exc.start}); TOML files are UTF-8", path) from None
    except OSError as exc:
        raise ConfigError("pipeline", f"cannot read: {exc.strerror}", path) from None


def _schema_key(error: Any) -> str:
    parts: list[str] = []
    for p in error.absolute_path:
        if isinstance(p, int):
            parts[-1:] = [f"{parts[-1]}[{p}]"] if parts else [f"[{p}]"]
        else:
            parts.append(str(p))
    return ".".join(parts) or "pipeline"


def validate_tables(tables: dict[str, Any], source: str | Path) -> None:
    """Validate against the pipeline schema; the first problem becomes a ConfigError naming the TOML key."""
    import jsonschema
    from referencing import Registry, Resource

    main = load_schema("pipeline.schema.json")
    registry: Registry = Registry()
    for name in REFERENCED_SCHEMAS:
        schema = load_schema(name)
        registry = registry.with_resource(schema["$id"], Resource.from_contents(schema))
    validator = jsonschema.Draft202012Validator(main, registry=registry)
    # An unknown key first: it is usually a misspelling, and the "required" error it causes says less.
    errors = sorted(
        validator.iter_errors(tables),
        key=lambda e: (e.validator != "additionalProperties", list(map(str, e.absolute_path))),
    )
    if errors:
        err = errors[0]
        key = _schema_key(err)
        if err.validator == "additionalProperties":
            extra = sorted(set(err.instance) - set(err.schema.get("properties", {})))
            key = (
                ".".join([k for k in (key if key != "pipeline" else "",) if k] + [extra[0]]) if extra else key
            )
            raise ConfigError(key, "unknown key", source)
        if err.validator == "required":  # most often a table given without the keys it had in sar-default
            raise ConfigError(key, f"{err.message} (a table in a pipeline file replaces sar-default's whole)", source)
        raise ConfigError(key, err.message, source)


def resolve_pipeline_path(spec: str | Path | None) -> Path:
    """A pipeline name (``sar-default``) or a path to a TOML file."""
    if spec is None:
        spec = DEFAULT_PIPELINE
    path = Path(spec)
    if path.suffix == ".toml" or path.exists() or "/" in str(spec):
        if not path.is_file():
            raise UsageError(f"{spec}: pipeline file not found")
        return path
    named = package_dir("pipelines") / f"{spec}.toml"
    if not named.is_file():
        raise UsageError(f"{spec}: no such pipeline; available: {', '.join(available_pipelines())}")
    return named


def _base_tables(base: str, source: Path) -> dict[str, Any]:
    """The tables of the shipped pipeline ``base`` that a user file names as its starting point."""
    if base not in available_pipelines():
        raise ConfigError("pipeline.base", f"{base!r} is not a shipped pipeline; available: "
                          f"{', '.join(available_pipelines())}", source)  # fmt: skip
    base_path = package_dir("pipelines") / f"{base}.toml"
    tables = _read_toml(base_path)
    validate_tables(tables, base_path)
    if tables.get("pipeline", {}).get("base"):
        raise ConfigError("pipeline.base", f"{base!r} has a base of its own; name that one", source)
    return tables


def _palette_beside(tables: dict[str, Any], folder: Path) -> None:
    """A pipeline file's ``[source] palette`` that names a colour-bar image by a relative path means the image
    beside the file (as ``[rules]`` files); ``--palette`` paths stay relative to the current directory."""
    from analyzer.sources.palette import NAMED_PALETTES

    source = tables.get("source")
    palette = source.get("palette") if isinstance(source, dict) else None
    if isinstance(palette, str) and palette not in NAMED_PALETTES and not Path(palette).is_absolute():
        beside = folder / palette
        if beside.is_file():
            tables["source"] = {**source, "palette": str(beside)}


def load_pipeline(
    spec: str | Path | None = None, overrides: dict[str, dict[str, Any]] | None = None
) -> PipelineConfig:
    """Load, merge over the default pipeline (or ``[pipeline] base``), apply CLI overrides (table -> key -> value),
    validate."""
    path = resolve_pipeline_path(spec)
    default_path = package_dir("pipelines") / f"{DEFAULT_PIPELINE}.toml"
    tables = _read_toml(default_path)
    validate_tables(tables, default_path)
    if path.resolve() != default_path.resolve():
        user = _read_toml(path)
        validate_tables(user, path)
        base = user.get("pipeline", {}).get("base")
        if base:
            tables.update(_base_tables(base, path))
        for name, value in user.items():
            tables[name] = value
        _palette_beside(tables, path.parent)
    for name, values in (overrides or {}).items():
        merged = dict(tables.get(name, {}))
        merged.update(values)
        tables[name] = merged
    validate_tables(tables, path)
    parsed = parse_tables(tables, path)
    name = parsed["pipeline"].name or path.stem
    return PipelineConfig(name=name, source=str(path), tables=tables, parsed=parsed)

"""Check an output directory against the JSON Schemas in ``schemas/`` (shipped as ``analyzer/schemas``).

``validate_output_dir(path)`` returns a list of problems (empty = valid), each ``"<file>: <where>: <what>"``.
Parquet tables are read with pandas (NaN -> null). Column names and order, and each column's type, nulls,
minimum and maximum are checked over every row (vectorised); then rows sampled evenly (``max_rows``) are
validated one by one as JSON objects against the full schema.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analyzer.errors import InputError

DEFAULT_MAX_ROWS = 1000  # rows per table also run through jsonschema (evenly spaced, first and last included)
RUN_MAX_ROWS = 100  # what `run` samples after writing: every row's columns are still checked, vectorised
MAX_PROBLEMS_PER_FILE = 20

# output file -> schema name (schemas/<name>.schema.json)
JSON_FILES = {
    "run.json": "run",
    "metrics.json": "metrics",
    "candidates.geojson": "candidates.geojson",
    "candidates-ellipses.geojson": "candidates-ellipses.geojson",
    "events.geojson": "events.geojson",
    "others.geojson": "others.geojson",
    "coverage.geojson": "coverage",
}
PARQUET_FILES = {
    "detections.parquet": "detections.parquet",
    "tracks.parquet": "tracks.parquet",
    "telemetry.parquet": "telemetry.parquet",
    "reid.parquet": "reid.parquet",
}
CSV_FILES = {"candidates.csv": "candidates.csv"}
TYPED_CSV_FILES = {"others.csv": "others.csv"}  # cells converted by their column's schema type
REQUIRED_FILES = ("run.json",)
# schema -> (array, discriminating property): the array's items are a oneOf of $defs named by the item's
# properties.<key> (each alternative's const): an item is checked against its own alternative only (the same
# verdict as the oneOf, without evaluating every alternative on every item), the others through the oneOf
DISCRIMINATED = {"coverage": ("features", "kind")}
MAX_INLINED_REFS = 16  # nested $refs followed when inlining a definition (deeper: a recursive one)


def schema_dir() -> Path:
    """The folder holding the ``*.schema.json`` files (``analyzer/schemas`` -> top-level ``schemas/``)."""
    return Path(str(resources.files("analyzer") / "schemas"))


@functools.cache
def load_schema(name: str) -> dict[str, Any]:
    """The schema ``schemas/<name>.schema.json`` as a dict."""
    path = schema_dir() / f"{name}.schema.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(path, f"cannot load schema: {exc}") from exc


@functools.cache
def _validator(name: str) -> Any:
    import jsonschema

    schema = load_schema(name)
    cls = jsonschema.validators.validator_for(schema)  # the schemas themselves are checked in tests/test_schemas.py
    try:
        schema = _inlined(schema, schema.get("$defs", {}))
    except _Recursive:
        pass  # resolved by jsonschema as written
    return cls(schema, format_checker=cls.FORMAT_CHECKER)


@functools.cache
def _def_validator(name: str, definition: str) -> Any:
    """A validator for ``$defs/<definition>`` of schema ``name`` (its other $defs resolvable)."""
    import jsonschema

    schema = load_schema(name)
    try:
        sub = {"$schema": schema.get("$schema"), **_inlined(schema["$defs"][definition], schema["$defs"])}
    except _Recursive:
        sub = {"$schema": schema.get("$schema"), "$defs": schema["$defs"], "$ref": f"#/$defs/{definition}"}
    cls = jsonschema.validators.validator_for(schema)
    return cls(sub, format_checker=cls.FORMAT_CHECKER)


class _Recursive(Exception):
    """A schema whose ``$defs`` refer to themselves: not inlined."""


def _inlined(node: Any, defs: dict[str, Any], depth: int = 0) -> Any:
    """``node`` with its local ``{"$ref": "#/$defs/X"}`` replaced by the definitions (resolving a $ref per
    coordinate is most of jsonschema's time on a GeoJSON file); ``_Recursive`` for a recursive definition."""
    if isinstance(node, dict):
        ref = node.get("$ref")
        if isinstance(ref, str) and ref.startswith("#/$defs/") and len(node) == 1:
            if depth >= MAX_INLINED_REFS:
                raise _Recursive(ref)
            return _inlined(defs[ref.removeprefix("#/$defs/")], defs, depth + 1)
        return {k: _inlined(v, defs, depth) for k, v in node.items()}
    if isinstance(node, list):
        return [_inlined(v, defs, depth) for v in node]
    return node


@functools.cache
def _alternatives(name: str) -> dict[str, str]:
    """Discriminator value -> ``$defs`` name, for the ``oneOf`` alternatives of a ``DISCRIMINATED`` schema's
    array items (each alternative's ``properties.<key>`` const)."""
    array, key = DISCRIMINATED[name]
    schema = load_schema(name)
    out = {}
    for alternative in schema["properties"][array]["items"]["oneOf"]:
        definition = alternative["$ref"].rpartition("/")[2]
        out[schema["$defs"][definition]["properties"]["properties"]["properties"][key]["const"]] = definition
    return out


def _discriminated_errors(instance: Any, schema_name: str) -> Iterator[tuple[list[str], str]]:
    """``(json path, message)`` of ``instance``'s errors where ``DISCRIMINATED`` names the schema: the items
    after the first of its array each against the ``$defs`` entry their discriminator names."""
    array, key = DISCRIMINATED[schema_name]
    items = instance.get(array) if isinstance(instance, dict) else None
    if not isinstance(items, list) or len(items) < 2:
        yield from ((list(map(str, e.absolute_path)), e.message) for e in _validator(schema_name).iter_errors(instance))
        return
    alternatives = _alternatives(schema_name)
    head = dict(instance, **{array: items[:1]})  # the collection and its first item as the full schema says
    rest: list[tuple[int, Any]] = []
    for error in _validator(schema_name).iter_errors(head):
        yield list(map(str, error.absolute_path)), error.message
    for i, item in enumerate(items[1:], start=1):
        props = item.get("properties") if isinstance(item, dict) else None
        kind = props.get(key) if isinstance(props, dict) else None
        if isinstance(kind, str) and kind in alternatives:
            for error in _def_validator(schema_name, alternatives[kind]).iter_errors(item):
                yield [array, str(i), *map(str, error.absolute_path)], error.message
        else:
            rest.append((i, item))
    if rest:  # the oneOf's own verdict and message for items no alternative names
        probe = dict(instance, **{array: items[:1] + [item for _, item in rest]})
        for error in _validator(schema_name).iter_errors(probe):
            path = list(map(str, error.absolute_path))
            if len(path) >= 2 and path[0] == array and path[1] != "0":
                path[1] = str(rest[int(path[1]) - 1][0])
                yield path, error.message


def validate_instance(instance: Any, schema_name: str, label: str) -> list[str]:
    """Problems of one JSON value against a schema, as ``"<label>: <json pointer>: <message>"``."""
    if schema_name in DISCRIMINATED:
        errors = list(_discriminated_errors(instance, schema_name))
    else:
        errors = [(list(map(str, e.absolute_path)), e.message) for e in _validator(schema_name).iter_errors(instance)]
    problems = []
    for path, message in sorted(errors, key=lambda e: e[0]):
        problems.append(f"{label}: {'/' + '/'.join(path) if path else '(root)'}: {message}")
        if len(problems) >= MAX_PROBLEMS_PER_FILE:
            problems.append(f"{label}: (more problems not shown)")
            break
    return problems


def _load_json(path: Path) -> Any:
    def no_constants(token: str) -> Any:
        raise ValueError(f"{token} is not valid JSON")

    return json.loads(path.read_text(encoding="utf-8"), parse_constant=no_constants)


def validate_json_file(path: Path, schema_name: str) -> list[str]:
    try:
        instance = _load_json(path)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return [f"{path.name}: not valid JSON: {exc}"]
    return validate_instance(instance, schema_name, path.name)


def _python_value(value: Any) -> Any:
    if isinstance(value, float | np.floating):
        f = float(value)
        return None if math.isnan(f) else f
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if value is None or value is pd.NA:
        return None
    if isinstance(value, np.ndarray):  # a list column (reid.parquet's descriptor)
        return [_python_value(v) for v in value.tolist()]
    return value


def _sample_rows(n: int, max_rows: int | None) -> np.ndarray:
    if max_rows is None or n <= max_rows:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_rows).round().astype(np.int64))


def iter_table_rows(
    df: pd.DataFrame, max_rows: int | None = DEFAULT_MAX_ROWS
) -> Iterator[tuple[int, dict[str, Any]]]:
    """(row number, row as a JSON-like dict) of a table read with pandas, sampled evenly to ``max_rows``."""
    rows = _sample_rows(len(df), max_rows)
    columns = list(df.columns)
    sub = df.iloc[rows]
    values = [sub[c].to_numpy(dtype=object) for c in columns]
    for k, row_no in enumerate(rows):
        yield int(row_no), {c: _python_value(values[j][k]) for j, c in enumerate(columns)}


_KINDS = {"integer": "iu", "number": "iuf", "boolean": "b", "string": "OSUT", "array": "O"}


def column_problems(df: pd.DataFrame, schema: dict[str, Any], label: str) -> list[str]:
    """Vectorised checks of every row for the keywords the table schemas use: type, null, minimum, maximum."""
    problems = []
    for name, prop in schema["properties"].items():
        col = df[name]
        declared = prop.get("type", [])
        types = [declared] if isinstance(declared, str) else list(declared)
        values = col.to_numpy()
        kind = values.dtype.kind
        if str(col.dtype) in ("str", "string"):
            kind = "T"
        base = [t for t in types if t != "null"]
        missing = col.isna().to_numpy()
        if "null" not in types and missing.any():
            problems.append(
                f"{label}: row {int(np.argmax(missing))}: {name}: null/NaN where a value is required"
            )
            continue  # (pandas reads an integer column with nulls as float: the null is the problem)
        if base and not any(kind in _KINDS.get(t, "") for t in base):
            problems.append(f"{label}: column {name}: dtype {col.dtype} is not {' or '.join(base)}")
            continue
        if kind not in "iuf":
            continue
        present = values[~missing].astype(np.float64)
        rows = np.flatnonzero(~missing)
        for keyword, bad in (("minimum", present < prop.get("minimum", -np.inf)),
                             ("maximum", present > prop.get("maximum", np.inf))):  # fmt: skip
            if bad.any():
                k = int(np.argmax(bad))
                problems.append(
                    f"{label}: row {int(rows[k])}: {name}: {present[k]:g} violates {keyword} {prop[keyword]} "
                    f"({int(bad.sum())} rows)"
                )
    return problems


def validate_parquet_file(path: Path, schema_name: str, max_rows: int | None = DEFAULT_MAX_ROWS) -> list[str]:
    """Column names in full, column types/ranges over every row, then sampled rows against the JSON Schema."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    label = path.name
    try:
        names = pq.read_schema(path).names
    except (OSError, pa.ArrowException) as exc:
        return [f"{label}: not a readable Parquet file: {exc}"]
    schema = load_schema(schema_name)
    expected = list(schema["properties"])
    if names != expected:
        return [f"{label}: columns {names} differ from the schema's {expected}"]
    try:
        df = pd.read_parquet(path)
    except (OSError, pa.ArrowException) as exc:
        return [f"{label}: cannot read rows: {exc}"]
    problems = column_problems(df, schema, label)
    if problems:
        return problems[:MAX_PROBLEMS_PER_FILE]
    for row_no, row in iter_table_rows(df, max_rows):
        problems.extend(validate_instance(row, schema_name, f"{label}: row {row_no}"))
        if len(problems) >= MAX_PROBLEMS_PER_FILE:
            problems.append(f"{label}: (more problems not shown)")
            break
    return problems


def validate_candidates_csv(path: Path, schema_name: str = "candidates.csv") -> list[str]:
    from .tables import parse_candidates_csv

    label = path.name
    try:
        header, rows = parse_candidates_csv(path)
    except InputError as exc:
        if exc.location == str(path):
            return [f"{label}: {exc.problem}"]
        return [f"{label}: line {exc.location.rpartition(':')[2]}: {exc.problem}"]
    except UnicodeDecodeError as exc:
        return [f"{label}: not UTF-8: {exc}"]
    expected = load_schema(schema_name)["x-columns"]
    if header != expected:
        return [f"{label}: header {header} differs from the schema's columns {expected}"]
    problems: list[str] = []
    for i, row in enumerate(rows, start=2):
        problems.extend(validate_instance(row, schema_name, f"{label}: line {i}"))
    ranks = [r["rank"] for r in rows]
    if ranks != sorted(ranks):
        problems.append(f"{label}: rows are not in rank order")
    return problems[: MAX_PROBLEMS_PER_FILE + 1]


def _typed_cell(cell: str, prop: dict[str, Any]) -> Any:
    declared = prop.get("type", "string")
    types = [declared] if isinstance(declared, str) else list(declared)
    if "string" in types:
        return cell
    if cell == "":
        return None
    if "integer" in types:
        return int(cell)
    return float(cell)


def validate_typed_csv(path: Path, schema_name: str) -> list[str]:
    """A CSV whose header must be the schema's ``x-columns``; each cell is converted by its column's schema type
    (empty -> null, integer -> int, number -> float, string kept), then each row is validated."""
    import csv

    label = path.name
    schema = load_schema(schema_name)
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            lines = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        return [f"{label}: cannot read: {exc}"]
    header = lines[0] if lines else []
    if header != schema["x-columns"]:
        return [f"{label}: header {header} differs from the schema's columns {schema['x-columns']}"]
    problems: list[str] = []
    for line_no, cells in enumerate(lines[1:], start=2):
        if len(cells) != len(header):
            problems.append(f"{label}: line {line_no}: {len(cells)} cells, expected {len(header)}")
            continue
        try:
            row = {
                name: _typed_cell(cell, schema["properties"][name]) for name, cell in zip(header, cells, strict=True)
            }
        except ValueError as exc:
            problems.append(f"{label}: line {line_no}: {exc}")
            continue
        problems.extend(validate_instance(row, schema_name, f"{label}: line {line_no}"))
        if len(problems) >= MAX_PROBLEMS_PER_FILE:
            break
    return problems[: MAX_PROBLEMS_PER_FILE + 1]


def _referenced_media(out: Path) -> list[str]:
    """Clips/thumbnails named by candidates.geojson that do not exist."""
    path = out / "candidates.geojson"
    try:
        fc = _load_json(path)
        features = fc.get("features", []) if isinstance(fc, dict) else []
    except (OSError, ValueError):
        return []  # already reported by the schema check
    missing = []
    for feature in features:
        props = feature.get("properties") if isinstance(feature, dict) else None
        if not isinstance(props, dict):
            continue
        for key in ("clip", "thumbnail"):
            rel = props.get(key)
            if isinstance(rel, str) and rel and not (out / rel).is_file():
                missing.append(f"candidates.geojson: rank {props.get('rank')}: {key} {rel!r} does not exist")
    return missing


def validate_output_dir(path: str | Path, max_rows: int | None = DEFAULT_MAX_ROWS) -> list[str]:
    """Each known output file in ``path`` checked against its schema; returns the problems (empty = valid)."""
    out = Path(path)
    if not out.is_dir():
        return [f"{out}: not a directory"]
    problems: list[str] = []
    for name in REQUIRED_FILES:
        if not (out / name).is_file():
            problems.append(f"{name}: missing")
    for name, schema in JSON_FILES.items():
        if (out / name).is_file():
            problems.extend(validate_json_file(out / name, schema))
    for name, schema in PARQUET_FILES.items():
        if (out / name).is_file():
            problems.extend(validate_parquet_file(out / name, schema, max_rows))
    for name, schema in CSV_FILES.items():
        if (out / name).is_file():
            problems.extend(validate_candidates_csv(out / name, schema))
    for name, schema in TYPED_CSV_FILES.items():
        if (out / name).is_file():
            problems.extend(validate_typed_csv(out / name, schema))
    problems.extend(_referenced_media(out))
    run_json = out / "run.json"
    if run_json.is_file():
        try:
            listed = _load_json(run_json).get("outputs", [])
            for entry in listed if isinstance(listed, list) else []:
                rel = (
                    entry
                    if isinstance(entry, str)
                    else entry.get("path")
                    if isinstance(entry, dict)
                    else None
                )
                if isinstance(rel, str) and not (out / rel).is_file():
                    problems.append(f"run.json: output {rel!r} is listed but does not exist")
        except (OSError, ValueError, AttributeError):
            pass  # reported by the schema check
    return problems

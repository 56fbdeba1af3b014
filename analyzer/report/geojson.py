"""RFC 7946 GeoJSON: candidates as Points, the flight path of each video as a (Multi)LineString.

Positions are ``[lon, lat]`` (RFC 7946 order, WGS84, no ``crs`` member), rounded to 7 decimals (~1 cm).
The only member beside ``type`` and ``features`` at the top level is ``name`` (QGIS and CalTopo read it as
the layer name). Every feature has a ``kind`` property (``"candidate"``, ``"flight_path"``, ...). NaN values
become ``null``; a feature without a finite position gets ``"geometry": null`` (allowed by RFC 7946 3.2).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.geo.local import LocalFrame
from analyzer.geo.uncertainty import Ellipse95
from analyzer.records import Candidate

from .atomic import atomic_write_text

COORD_DECIMALS = 7  # 1e-7 deg ~ 1.1 cm of latitude
FLIGHT_PATH_TOLERANCE_M = 0.5  # Douglas-Peucker tolerance of the decimated flight path
_EARTH_RADIUS_M = 6_371_008.8  # mean radius; only used for the local projection of the decimation


def _json_safe(value: Any) -> Any:
    """Numpy scalars/arrays and tuples -> JSON types; NaN/inf -> None."""
    if isinstance(value, float | np.floating):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, np.ndarray):
        return [_json_safe(v) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    return value


def _position(lon_deg: float, lat_deg: float) -> list[float]:
    return [round(float(lon_deg), COORD_DECIMALS), round(float(lat_deg), COORD_DECIMALS)]


def point_feature(lat_deg: float, lon_deg: float, properties: Mapping[str, Any]) -> dict[str, Any]:
    """A Point feature (``geometry`` null when the position is not finite)."""
    geometry = None
    if math.isfinite(lat_deg) and math.isfinite(lon_deg):
        geometry = {"type": "Point", "coordinates": _position(lon_deg, lat_deg)}
    return {"type": "Feature", "geometry": geometry, "properties": _json_safe(dict(properties))}


def _metres(value: float) -> float | None:
    return round(float(value), 2) if math.isfinite(value) else None


def candidate_feature(c: Candidate) -> dict[str, Any]:
    """One candidate as a Point feature with the report's properties."""
    return point_feature(
        c.lat_deg,
        c.lon_deg,
        {
            "kind": "candidate",
            "rank": c.rank,
            "score": round(c.score, 4) if math.isfinite(c.score) else None,
            "video": c.video,
            "t_start_s": round(c.t_start_ns / 1e9, 3),
            "t_end_s": round(c.t_end_ns / 1e9, 3),
            "frame_start": c.frame_start,
            "frame_end": c.frame_end,
            "uncertainty_95_m": _metres(c.uncertainty_95_m),
            "ellipse_major_95_m": _metres(c.ellipse_major_95_m),
            "ellipse_minor_95_m": _metres(c.ellipse_minor_95_m),
            "ellipse_orientation_deg": _metres(c.ellipse_orientation_deg),
            "track_ids": list(c.track_ids),
            "n_frames": c.n_frames,
            "n_viewpoints": c.n_viewpoints,
            "mean_confidence": round(c.mean_confidence, 4) if math.isfinite(c.mean_confidence) else None,
            "clip": c.clip,
            "thumbnail": c.thumbnail,
            "notes": list(c.notes),
        },
    )


ELLIPSE_VERTICES = 36  # ring vertices of a candidate's 95 % ellipse (10 degrees apart)


def ellipse_feature(c: Candidate, local: LocalFrame, vertices: int = ELLIPSE_VERTICES) -> dict[str, Any]:
    """A candidate's 95 % ellipse as a Polygon (``geometry`` null without a finite ellipse): the ring of
    :meth:`Ellipse95.polygon_en` about the candidate's (east, north) in the run's local frame, counter-clockwise
    (RFC 7946 3.1.6)."""
    ellipse = Ellipse95(c.ellipse_major_95_m, c.ellipse_minor_95_m, c.ellipse_orientation_deg)
    geometry = None
    values = (ellipse.semi_major_m, ellipse.semi_minor_m, ellipse.orientation_deg, c.east_m, c.north_m)
    if all(math.isfinite(v) for v in values):
        ring_en = ellipse.polygon_en(c.east_m, c.north_m, vertices)[::-1]  # polygon_en runs clockwise
        ring = local.to_wgs84(ring_en[:, 0], ring_en[:, 1])
        geometry = {"type": "Polygon", "coordinates": [[_position(lon, lat) for lat, lon, _ in ring]]}
    properties = {
        "kind": "candidate_ellipse",
        "rank": c.rank,
        "score": round(c.score, 4) if math.isfinite(c.score) else None,
        "video": c.video,
        "track_ids": list(c.track_ids),
        "uncertainty_95_m": _metres(c.uncertainty_95_m),
        "ellipse_major_95_m": _metres(ellipse.semi_major_m),
        "ellipse_minor_95_m": _metres(ellipse.semi_minor_m),
        "ellipse_orientation_deg": _metres(ellipse.orientation_deg),
    }
    return {"type": "Feature", "geometry": geometry, "properties": _json_safe(properties)}


def write_candidate_ellipses(
    path: str | Path, candidates: Iterable[Candidate], local: LocalFrame, name: str = "candidates-ellipses"
) -> None:
    """``candidates-ellipses.geojson``: one Polygon per candidate, in rank order."""
    features = [ellipse_feature(c, local) for c in sorted(candidates, key=lambda c: c.rank)]
    write_feature_collection(path, features, name)


def douglas_peucker(xy: np.ndarray, tolerance: float) -> np.ndarray:
    """Sorted indices of the points of polyline ``xy`` ``(N, 2)`` kept by Douglas-Peucker at ``tolerance``."""
    n = len(xy)
    if n <= 2:
        return np.arange(n)
    keep = np.zeros(n, bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        seg = xy[b] - xy[a]
        rel = xy[a + 1 : b] - xy[a]
        length = float(np.hypot(*seg))
        if length == 0.0:
            dist = np.hypot(rel[:, 0], rel[:, 1])
        else:
            dist = np.abs(seg[0] * rel[:, 1] - seg[1] * rel[:, 0]) / length
        i = int(np.argmax(dist))
        if dist[i] > tolerance:
            mid = a + 1 + i
            keep[mid] = True
            stack.append((a, mid))
            stack.append((mid, b))
    return np.flatnonzero(keep)


def _local_xy_m(lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
    """Equirectangular metres about the first point: centimetres off over a sortie, enough to decimate."""
    lat0 = math.radians(float(lat_deg[0]))
    x = np.radians(lon_deg - lon_deg[0]) * _EARTH_RADIUS_M * math.cos(lat0)
    y = np.radians(lat_deg - lat_deg[0]) * _EARTH_RADIUS_M
    return np.column_stack([x, y])


def flight_path_feature(
    video: str, lat_deg: np.ndarray, lon_deg: np.ndarray, tolerance_m: float = FLIGHT_PATH_TOLERANCE_M
) -> dict[str, Any] | None:
    """The decimated track of one video: a LineString, or a MultiLineString where NaN gaps split it.

    Returns None when fewer than two finite positions remain.
    """
    lat = np.asarray(lat_deg, np.float64)
    lon = np.asarray(lon_deg, np.float64)
    finite = np.isfinite(lat) & np.isfinite(lon)
    # Runs of consecutive finite samples.
    edges = np.diff(np.concatenate([[0], finite.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    lines = []
    n_in = 0
    for s, e in zip(starts, stops, strict=True):
        if e - s < 2:
            continue
        run_lat, run_lon = lat[s:e], lon[s:e]
        n_in += e - s
        kept = douglas_peucker(_local_xy_m(run_lat, run_lon), tolerance_m)
        lines.append([_position(run_lon[k], run_lat[k]) for k in kept])
    if not lines:
        return None
    if len(lines) == 1:
        geometry: dict[str, Any] = {"type": "LineString", "coordinates": lines[0]}
    else:
        geometry = {"type": "MultiLineString", "coordinates": lines}
    properties = {
        "kind": "flight_path",
        "video": video,
        "n_samples": int(n_in),
        "n_vertices": sum(len(line) for line in lines),
        "tolerance_m": tolerance_m,
    }
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def feature_collection(features: Iterable[Mapping[str, Any]], name: str | None = None) -> dict[str, Any]:
    """A FeatureCollection dict (``name`` is the only foreign member, omitted when None)."""
    fc: dict[str, Any] = {"type": "FeatureCollection"}
    if name:
        fc["name"] = name
    fc["features"] = [_json_safe(dict(f)) for f in features]
    return fc


def write_feature_collection(
    path: str | Path, features: Iterable[Mapping[str, Any]], name: str | None = None
) -> None:
    """Write a FeatureCollection atomically (UTF-8, one feature per line, no NaN literals)."""
    fc = feature_collection(features, name)
    feature_lines = ",\n".join(json.dumps(f, ensure_ascii=False, allow_nan=False) for f in fc["features"])
    head = {k: v for k, v in fc.items() if k != "features"}
    head_text = json.dumps(head, ensure_ascii=False, allow_nan=False)[:-1]  # drop the closing brace
    body = (
        f'{head_text}, "features": [\n{feature_lines}\n]}}\n'
        if feature_lines
        else f'{head_text}, "features": []}}\n'
    )
    atomic_write_text(path, body)


def write_candidates_geojson(
    path: str | Path,
    candidates: Iterable[Candidate],
    flight_paths: Mapping[str, np.ndarray | tuple[np.ndarray, np.ndarray]] | None = None,
    name: str = "candidates",
    tolerance_m: float = FLIGHT_PATH_TOLERANCE_M,
) -> None:
    """``candidates.geojson``: candidate Points (in rank order) then one flight path per video.

    ``flight_paths`` maps a video name to its camera positions: an ``(N, 2)`` array of (lat_deg, lon_deg) rows
    or a ``(lat_deg, lon_deg)`` pair of arrays (e.g. the telemetry at frame times).
    """
    features: list[dict[str, Any]] = [candidate_feature(c) for c in sorted(candidates, key=lambda c: c.rank)]
    for video, positions in (flight_paths or {}).items():
        if isinstance(positions, np.ndarray) and positions.ndim == 2:
            if positions.shape[1] != 2:
                raise ValueError(
                    f"flight path of {video!r} must be (N, 2) lat/lon rows, got {positions.shape}"
                )
            lat, lon = positions[:, 0], positions[:, 1]
        else:
            lat, lon = positions
        feature = flight_path_feature(video, lat, lon, tolerance_m)
        if feature is not None:
            features.append(feature)
    write_feature_collection(path, features, name)

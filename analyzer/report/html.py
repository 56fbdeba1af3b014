"""``report.html``: the coordinator's one offline page — map, ranked list with evidence, flight timeline,
settings — built from the run directory's own files.

The page is self-contained: the CSS and JavaScript (Leaflet 1.9.4, BSD-2-Clause, vendored under
``analyzer/data/vendor/leaflet``) are inlined, and the data is embedded as inline JSON, so it opens from
``file://`` with no request at all. Without ``[output] report_tiles`` the map draws in the mission's local ENU
metres (Leaflet's ``CRS.Simple``) over a metric grid with a scale bar; with a tile URL template it draws on
Web-Mercator tiles in WGS84. Thumbnails, clips and links are relative paths, resolved against the report.
The ranked list, the timeline (inline SVG) and the settings are HTML written here, so they read and print
without JavaScript.
"""

from __future__ import annotations

import json
import logging
import math
from html import escape
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analyzer.geo.local import LocalFrame

from .exports import grid_reference

log = logging.getLogger(__name__)

REPORT_NAME = "report.html"
TIMELINE_MAX_TRACKS = 120  # the longest tracks drawn per video (every candidate span is drawn)
TIMELINE_WIDTH_PX = 900
LAYER_FILES = (
    "candidates.geojson",
    "candidates-ellipses.geojson",
    "events.geojson",
    "others.geojson",
    "coverage.geojson",
)


def _asset(*parts: str) -> str:
    return (resources.files("analyzer") / "data").joinpath(*parts).read_text(encoding="utf-8")


def _leaflet_css() -> str:
    """Leaflet's CSS without its image references (the page uses no marker icons: nothing to load)."""
    import re

    return re.sub(r"url\(images/[^)]*\)", "none", _asset("vendor", "leaflet", "leaflet.css"))


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _features(run_dir: Path, name: str) -> list[dict[str, Any]]:
    fc = _read_json(run_dir / name)
    return [f for f in fc.get("features", []) if isinstance(f, dict)] if isinstance(fc, dict) else []


def _with_enu(geometry: dict[str, Any], local: LocalFrame) -> dict[str, Any]:
    """A GeoJSON geometry with ``en``: the same nesting of positions as ``[north_m, east_m]`` (Leaflet's
    ``[y, x]`` in CRS.Simple), beside ``ll``: ``[lat, lon]``."""

    def convert(coords: Any) -> tuple[Any, Any]:
        if coords and isinstance(coords[0], int | float):  # one position
            enu = local.to_enu(np.array([coords[1]], np.float64), np.array([coords[0]], np.float64))[0]
            return [round(float(enu[1]), 2), round(float(enu[0]), 2)], [float(coords[1]), float(coords[0])]
        if coords and coords[0] and isinstance(coords[0][0], int | float):  # a list of positions
            arr = np.asarray([c[:2] for c in coords], np.float64)
            enu = local.to_enu(arr[:, 1], arr[:, 0])
            return np.round(enu[:, [1, 0]], 2).tolist(), arr[:, [1, 0]].tolist()
        pairs = [convert(c) for c in coords]
        return [p[0] for p in pairs], [p[1] for p in pairs]

    en, ll = convert(geometry["coordinates"]) if geometry.get("coordinates") is not None else ([], [])
    return {"type": geometry.get("type"), "en": en, "ll": ll}


def _layer(features: list[dict[str, Any]], local: LocalFrame) -> list[dict[str, Any]]:
    out = []
    for f in features:
        geometry = f.get("geometry")
        if isinstance(geometry, dict) and geometry.get("type") in ("Point", "LineString", "Polygon", "MultiPolygon"):
            out.append({"g": _with_enu(geometry, local), "p": f.get("properties") or {}})
    return out


def _map_data(run_dir: Path, local: LocalFrame, tiles: str) -> dict[str, Any]:
    candidates = _features(run_dir, "candidates.geojson")
    coverage = _features(run_dir, "coverage.geojson")
    return {
        "tiles": tiles,
        "candidates": _layer([f for f in candidates if f.get("properties", {}).get("kind") == "candidate"], local),
        "ellipses": _layer(_features(run_dir, "candidates-ellipses.geojson"), local),  # none: circles are drawn
        "flights": _layer([f for f in candidates if f.get("properties", {}).get("kind") == "flight_path"], local),
        "events": _layer(_features(run_dir, "events.geojson"), local),
        "others": _layer(_features(run_dir, "others.geojson"), local),
        "coverage": _layer([f for f in coverage if f["properties"].get("kind") in ("coverage", "search_area")], local),
        "cells": _layer([f for f in coverage if f["properties"].get("kind") == "cell"], local),
        "gaps": _layer([f for f in coverage if f["properties"].get("kind") == "gap"], local),
    }


def _fmt(value: Any, digits: int = 2) -> str:
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return escape(str(value)) if value is not None else "–"


def _uncertainty(p: dict[str, Any]) -> str:
    """``2.1 m`` (the semi-major axis) and, where the candidate has its ellipse, its axes and orientation."""
    text = f"{_fmt(p.get('uncertainty_95_m'), 1)} m"
    minor, bearing = p.get("ellipse_minor_95_m"), p.get("ellipse_orientation_deg")
    if isinstance(minor, int | float) and isinstance(bearing, int | float):
        text += (
            f" (ellipse {_fmt(float(p.get('ellipse_major_95_m') or 0.0), 1)} × {_fmt(float(minor), 1)} m, "
            f"major axis {float(bearing):.0f}° from north)"
        )
    return text


def _candidate_card(p: dict[str, Any], lat: float, lon: float, events: dict[int, list[str]]) -> str:
    rank = int(p["rank"])
    ref = grid_reference(lat, lon)
    thumb = p.get("thumbnail") or ""
    clip = p.get("clip") or ""
    img = f'<img class="thumb" src="{escape(thumb)}" alt="rank {rank} thumbnail">' if thumb else ""
    video = (
        f'<video controls preload="none" src="{escape(clip)}" poster="{escape(thumb)}"></video>'
        f'<a class="cliplink" href="{escape(clip)}">{escape(clip)}</a>'
        if clip
        else '<span class="muted">no clip</span>'
    )
    rows = [
        ("score", _fmt(p.get("score"), 3)),
        ("video", _fmt(p.get("video"))),
        ("time", f"{_fmt(p.get('t_start_s'), 1)}–{_fmt(p.get('t_end_s'), 1)} s "
                 f"(frames {p.get('frame_start')}–{p.get('frame_end')})"),
        ("lat, lon", f"{lat:.7f}, {lon:.7f}" if math.isfinite(lat) else "no position"),
        ("MGRS", escape(ref.mgrs_spaced) or "–"),
        ("95 % within", _uncertainty(p)),
        ("tracks", escape(", ".join(str(t) for t in p.get("track_ids", [])))),
        ("seen", f"{p.get('n_frames')} frames, {p.get('n_viewpoints')} viewpoints"),
        ("events", escape("; ".join(events.get(rank, []))) or "–"),
        ("notes", escape(" | ".join(p.get("notes", []))) or "–"),
    ]  # fmt: skip
    table = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows)
    return (
        f'<article class="cand" id="cand-{rank}" data-rank="{rank}"><h3>#{rank} '
        f'<span class="score">score {_fmt(p.get("score"), 2)}</span></h3>'
        f'<div class="cand-body">{img}<table>{table}</table><div class="clip">{video}</div></div></article>'
    )


def _events_by_rank(run_dir: Path) -> dict[int, list[str]]:
    out: dict[int, list[str]] = {}
    for f in _features(run_dir, "events.geojson"):
        p = f.get("properties") or {}
        rank = p.get("candidate_rank") or p.get("rank")
        if isinstance(rank, int):
            out.setdefault(rank, []).append(str(p.get("rule") or p.get("kind") or "event"))
    return out


def _ranked_list(run_dir: Path) -> str:
    events = _events_by_rank(run_dir)
    cards = []
    for f in _features(run_dir, "candidates.geojson"):
        p = f.get("properties") or {}
        if p.get("kind") == "candidate":
            point = (f.get("geometry") or {}).get("coordinates") or [math.nan, math.nan]
            cards.append(_candidate_card(p, float(point[1]), float(point[0]), events))
    return "".join(cards) or '<p class="muted">No candidates.</p>'


def _timeline(run_dir: Path, candidates: list[dict[str, Any]]) -> str:
    """One inline SVG per video: detections per second (bars), the longest tracks (lines), candidate spans."""
    path = run_dir / "tracks.parquet"
    if not path.is_file():
        return '<p class="muted">No tracks table.</p>'
    tracks = pd.read_parquet(path, columns=["video", "t_ns", "track_id", "matched"])
    parts = []
    for video, rows in tracks.groupby("video", sort=False):
        parts.append(_video_timeline(str(video), rows, [c for c in candidates if c.get("video") == video]))
    return "".join(parts) or '<p class="muted">No tracks.</p>'


def _video_timeline(video: str, rows: pd.DataFrame, candidates: list[dict[str, Any]]) -> str:
    t_s = rows["t_ns"].to_numpy(np.float64) / 1e9
    t_end = max(float(t_s.max()) if len(t_s) else 1.0, max((c.get("t_end_s") or 0.0 for c in candidates), default=0.0))
    w, bar_h = TIMELINE_WIDTH_PX, 40
    spans = rows.groupby("track_id")["t_ns"].agg(["min", "max"]) / 1e9
    spans = spans.assign(d=spans["max"] - spans["min"]).nlargest(TIMELINE_MAX_TRACKS, "d").sort_values("min")
    h = bar_h + 8 + 3 * len(spans) + 24
    x = lambda s: 40 + (w - 50) * float(s) / max(t_end, 1e-9)  # noqa: E731
    counts = np.bincount(np.floor(t_s[rows["matched"].to_numpy()]).astype(int), minlength=int(t_end) + 1)
    peak = max(int(counts.max()) if len(counts) else 1, 1)
    svg = [f'<svg class="timeline" viewBox="0 0 {w} {h}" width="100%" role="img" '
           f'aria-label="timeline {escape(video)}">']
    for c in candidates:
        x0, x1 = x(c.get("t_start_s") or 0.0), x(c.get("t_end_s") or 0.0)
        svg.append(f'<rect class="span" x="{x0:.1f}" y="0" width="{max(x1 - x0, 1):.1f}" height="{h - 20}"/>'
                   f'<text class="span-label" x="{x0 + 1:.1f}" y="10">#{c["rank"]}</text>')  # fmt: skip
    for sec, n in enumerate(counts):
        if n:
            bh = bar_h * n / peak
            svg.append(f'<rect class="det" x="{x(sec):.1f}" y="{bar_h - bh + 12:.1f}" '
                       f'width="{x(1) - x(0):.2f}" height="{bh:.1f}"/>')
    for k, (_, s) in enumerate(spans.iterrows()):
        y = bar_h + 16 + 3 * k
        svg.append(f'<line class="trk" x1="{x(s["min"]):.1f}" x2="{x(s["max"]) + 0.5:.1f}" y1="{y}" y2="{y}"/>')
    step = next(s for s in (5, 10, 30, 60, 120, 300, 600, 1800, 3600) if t_end / s <= 12)
    for sec in range(0, int(t_end) + 1, step):
        svg.append(f'<text class="tick" x="{x(sec):.1f}" y="{h - 6}">{sec} s</text>')
    svg.append("</svg>")
    legend = (f'<p class="legend">{escape(video)}: matched detections per second (bars, peak {peak}), '
              f'the {len(spans)} longest tracks (lines), candidate spans (shaded).</p>')  # fmt: skip
    return f'<div class="video-timeline"><h3>{escape(video)}</h3>{"".join(svg)}{legend}</div>'


def _dl(items: list[tuple[str, str]]) -> str:
    return "<dl>" + "".join(f"<dt>{escape(k)}</dt><dd>{v}</dd>" for k, v in items) + "</dl>"


def _settings(run_doc: dict[str, Any], coverage: dict[str, Any] | None) -> str:
    pipeline = run_doc.get("pipeline", {})
    items = [
        ("pipeline", escape(f"{pipeline.get('name', '')} ({Path(str(pipeline.get('source', ''))).name})")),
        ("version", escape(str(run_doc.get("version", "")))),
        ("started", escape(str(run_doc.get("started_utc", "")))),
        ("elapsed", f"{_fmt(run_doc.get('elapsed_s'), 1)} s"),
        ("candidates", escape(str(run_doc.get("candidates", "")))),
        ("run document", '<a href="run.json">run.json</a> (every setting, input hash and output)'),
    ]
    if coverage:
        items.append(("searched area", f"{coverage['area_m2']:.0f} m² from {coverage['footprints']} footprints"))
        if "seen_fraction" in coverage:
            items.append(("search area seen", f"{100 * coverage['seen_fraction']:.1f} % of "
                          f"{coverage['search_area_m2']:.0f} m²"
                          f" at GSD ≤ {coverage['max_gsd_m']} m"))  # fmt: skip
    html = [_dl(items)]
    for v in run_doc.get("videos", []):
        cam = v.get("camera", {})
        flags = ", ".join(f"{k} {n}" for k, n in v.get("pose_flags", {}).items() if n) or "none"
        html.append(f"<h3>{escape(str(v.get('video')))}</h3>" + _dl([
            ("frames", f"{v.get('frames_analysed')} of {v.get('frames')} analysed, {_fmt(v.get('duration_s'), 1)} s"),
            ("camera", escape(f"{cam.get('spec')} {cam.get('width')}x{cam.get('height')}, "
                              f"hfov {cam.get('hfov_deg')}°")),
            ("flight log", escape(f"{v.get('log')} ({v.get('log_format')})")),
            ("pose flags", escape(flags)),
            ("assumptions", escape("; ".join(map(str, v.get("assumptions", [])))) or "none"),
        ]))  # fmt: skip
    warnings = run_doc.get("warnings", [])
    html.append("<h3>Warnings</h3>" + ("<ul>" + "".join(f"<li>{escape(str(w))}</li>" for w in warnings) + "</ul>"
                                       if warnings else '<p class="muted">none</p>'))  # fmt: skip
    return "".join(html)


def _metrics(metrics: dict[str, Any] | None) -> str:
    """``evaluate``'s scores (metrics.json) where the run has been evaluated."""
    if not isinstance(metrics, dict):
        return ""
    items = [(k, _fmt(v, 3)) for k, v in metrics.items() if isinstance(v, int | float) and not isinstance(v, bool)]
    for name in ("detection", "tracked_detection"):
        d = metrics.get(name)
        if isinstance(d, dict):
            items.append((name, escape(f"precision {d.get('precision')}, recall {d.get('recall')}, f1 {d.get('f1')}")))
    rows = "".join(
        f"<tr><td>{escape(str(p.get('person_id')))}</td><td>{escape(str(p.get('posture', '')))}</td>"
        f"<td>{'yes' if p.get('found') else 'no'}</td><td>{_fmt(p.get('candidate_rank'))}</td>"
        f"<td>{_fmt(p.get('error_m'))}</td></tr>"
        for p in metrics.get("persons", [])
        if isinstance(p, dict)
    )
    table = (f'<table class="persons"><tr><th>person</th><th>posture</th><th>found</th><th>rank</th>'
             f"<th>error m</th></tr>{rows}</table>") if rows else ""  # fmt: skip
    return f'<section id="metrics"><h2>Evaluation (metrics.json)</h2>{_dl(items)}{table}</section>'


def _json_script(data: Any) -> str:
    text = json.dumps(data, ensure_ascii=False, allow_nan=False, separators=(",", ":"))
    return text.replace("</", "<\\/").replace("<!--", "<\\!--")


def render_report(
    run_dir: Path, run_doc: dict[str, Any], *, tiles: str = "", coverage: dict[str, Any] | None = None
) -> str:
    """The page's HTML for the run directory ``run_dir`` (its files as written so far) and its run document."""
    run_dir = Path(run_dir)
    origin = run_doc.get("origin", {})
    local = LocalFrame(float(origin.get("lat_deg", 0.0)), float(origin.get("lon_deg", 0.0)))
    data = _map_data(run_dir, local, tiles)
    candidates = [c["p"] for c in data["candidates"]]
    if coverage is None:
        kinds = (f["properties"] for f in _features(run_dir, "coverage.geojson"))
        coverage = next((p for p in kinds if p.get("kind") == "coverage"), None)
    title = f"Mission report: {run_doc.get('pipeline', {}).get('name', '')}, {run_doc.get('started_utc', '')}"
    fills = {
        "TITLE": escape(title),
        "LEAFLET_CSS": _leaflet_css(),
        "REPORT_CSS": _asset("report", "report.css"),
        "SUMMARY": escape(f"{len(candidates)} candidates, {len(run_doc.get('videos', []))} video(s)"),
        "CANDIDATES": _ranked_list(run_dir),
        "TIMELINE": _timeline(run_dir, candidates),
        "SETTINGS": _settings(run_doc, coverage),
        "METRICS": _metrics(_read_json(run_dir / "metrics.json")),
        "DATA": _json_script(data),
        "LEAFLET_JS": _asset("vendor", "leaflet", "leaflet.js"),
        "REPORT_JS": _asset("report", "report.js"),
    }
    page = _asset("report", "report.html")
    for key, value in fills.items():
        page = page.replace(f"@@{key}@@", value)
    return page


def write_report(
    path: Path, run_doc: dict[str, Any], *, tiles: str = "", coverage: dict[str, Any] | None = None
) -> None:
    """``report.html`` of the run directory ``path.parent`` (atomically)."""
    from .atomic import atomic_write_text

    atomic_write_text(path, render_report(path.parent, run_doc, tiles=tiles, coverage=coverage))


def rerender_with_metrics(run_dir: Path) -> bool:
    """After ``evaluate``: report.html again with metrics.json in it (an output added later, with its hash
    sidecar, so ``--force`` still knows it); False where the directory has no report or run.json."""
    from .atomic import write_added_output

    run_doc = _read_json(Path(run_dir) / "run.json")
    if not isinstance(run_doc, dict) or not (Path(run_dir) / REPORT_NAME).is_file():
        return False
    tiles = str(run_doc.get("pipeline", {}).get("resolved", {}).get("output", {}).get("report_tiles", ""))
    write_added_output(run_dir, REPORT_NAME, render_report(Path(run_dir), run_doc, tiles=tiles).encode("utf-8"))
    return True

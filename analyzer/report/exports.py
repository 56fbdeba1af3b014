"""Exports for the field: ``candidates.kml`` (Google Earth, CalTopo), ``candidates.gpx`` (handheld GPS units) and
the grid references (UTM, MGRS) of candidates.csv and the report.

Coordinates are written rounded to ``COORD_DECIMALS`` like candidates.geojson, so every export names the same
point to the last digit. Relative links (clips) resolve against the run directory the files sit in.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape
from pathlib import Path

from analyzer.records import Candidate

from .atomic import atomic_write_text

log = logging.getLogger(__name__)

COORD_DECIMALS = 7  # as candidates.geojson: 1e-7 deg is about 1 cm
MGRS_PRECISION = 5  # digits per axis: 1 m squares
UTM_LAT_DEG = (-80.0, 84.0)  # UTM/MGRS latitudes (the poles are UPS)
# KML colours (aabbggrr) by score: the list's first look goes to the red ones
SCORE_STYLES = ((0.8, "ff0000ff", "high"), (0.5, "ff00a5ff", "medium"), (0.0, "ff00ffff", "low"))


@dataclass(frozen=True)
class GridReference:
    """A point in UTM (zone like ``"32N"``, metres) and MGRS (``"32TMS2332950115"``, 1 m)."""

    utm_zone: str
    utm_easting_m: float
    utm_northing_m: float
    mgrs: str

    @property
    def mgrs_spaced(self) -> str:
        """MGRS with its parts apart (``"32T MS 23329 50115"``), as field teams read it aloud."""
        m = self.mgrs
        if len(m) < 5:
            return m
        digits = m[5:]
        half = len(digits) // 2
        return f"{m[:3]} {m[3:5]} {digits[:half]} {digits[half:]}"


@functools.cache
def _utm_transformer(epsg: int):  # type: ignore[no-untyped-def]
    from pyproj import Transformer

    return Transformer.from_crs(4326, epsg, always_xy=True)


def utm_epsg(lat_deg: float, lon_deg: float) -> tuple[int, str]:
    """The WGS84/UTM EPSG code of the point's zone and its name (``32633``, ``"33N"``); Norway/Svalbard's
    exceptions are left out (MGRS below carries them)."""
    zone = min(60, max(1, int((lon_deg + 180.0) // 6) + 1))
    north = lat_deg >= 0
    return (32600 if north else 32700) + zone, f"{zone}{'N' if north else 'S'}"


def grid_reference(lat_deg: float, lon_deg: float) -> GridReference:
    """UTM (pyproj) and MGRS (mgrs) of one WGS84 point; empty names and NaN metres for a point without a
    position (non-finite) or outside UTM's latitudes (-80 to 84 deg)."""
    import mgrs

    if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)) or not UTM_LAT_DEG[0] <= lat_deg < UTM_LAT_DEG[1]:
        return GridReference("", math.nan, math.nan, "")
    epsg, zone = utm_epsg(lat_deg, lon_deg)
    easting, northing = _utm_transformer(epsg).transform(lon_deg, lat_deg)
    text = mgrs.MGRS().toMGRS(lat_deg, lon_deg, MGRSPrecision=MGRS_PRECISION)
    return GridReference(zone, float(easting), float(northing), text if isinstance(text, str) else text.decode())


def _span(c: Candidate) -> str:
    return f"{c.t_start_ns / 1e9:.1f}–{c.t_end_ns / 1e9:.1f} s"


def _uncertainty(c: Candidate) -> str:
    """``95 % within 2.1 m`` and, where the candidate has its ellipse, ``(ellipse 2.1 x 0.9 m, major axis 35 deg)``."""
    text = f"95 % within {c.uncertainty_95_m:.1f} m"
    if math.isfinite(c.ellipse_minor_95_m) and math.isfinite(c.ellipse_orientation_deg):
        text += (
            f" (ellipse {c.ellipse_major_95_m:.1f} x {c.ellipse_minor_95_m:.1f} m, "
            f"major axis {c.ellipse_orientation_deg:.0f} deg)"
        )
    return text


def _description(c: Candidate) -> str:
    """The placemark's balloon: score, video and time span, uncertainty, MGRS, the clip (relative link)."""
    ref = grid_reference(c.lat_deg, c.lon_deg)
    lines = [
        f"score {c.score:.2f}",
        f"{escape(c.video)} {_span(c)}",
        _uncertainty(c),
        f"MGRS {ref.mgrs_spaced}",
    ]
    if c.clip:
        lines.append(f'<a href="{escape(c.clip)}">clip {escape(c.clip)}</a>')
    return "<br/>".join(lines)


def style_of(score: float) -> tuple[str, str]:
    """(KML colour, label) of a score."""
    for low, colour, label in SCORE_STYLES:
        if score >= low:
            return colour, label
    return SCORE_STYLES[-1][1], SCORE_STYLES[-1][2]


def kml_text(candidates: Sequence[Candidate]) -> str:
    """``candidates.kml``: one placemark per candidate, named by its rank, styled by score."""
    import simplekml
    import simplekml.base

    # simplekml numbers its elements with a class-level counter: restart it so the file is the same whichever
    # run of this process writes it (a batch worker runs many missions; the ids a fresh process gives)
    simplekml.base.Kmlable._globalid = 0
    kml = simplekml.Kml(name="candidates")
    styles = {}
    for _, colour, label in SCORE_STYLES:
        style = simplekml.Style()
        style.iconstyle.color = colour
        style.iconstyle.scale = 1.2
        style.labelstyle.scale = 1.1
        styles[label] = style
    for c in candidates:
        point = kml.newpoint(
            name=str(c.rank),
            coords=[(round(c.lon_deg, COORD_DECIMALS), round(c.lat_deg, COORD_DECIMALS))],
        )
        point.description = _description(c)
        point.style = styles[style_of(c.score)[1]]
    return str(kml.kml())


def gpx_text(candidates: Sequence[Candidate]) -> str:
    """``candidates.gpx``: one waypoint per candidate (name ``C01`` .. for small GPS screens)."""
    import gpxpy.gpx

    gpx = gpxpy.gpx.GPX()
    gpx.creator = "mission-analyzer"
    gpx.name = "candidates"
    for c in candidates:
        gpx.waypoints.append(
            gpxpy.gpx.GPXWaypoint(
                latitude=round(c.lat_deg, COORD_DECIMALS),
                longitude=round(c.lon_deg, COORD_DECIMALS),
                name=f"C{c.rank:02d}",
                description=f"rank {c.rank}, score {c.score:.2f}, {c.video} {_span(c)}, "
                f"{_uncertainty(c)}",
                symbol="Flag, Red" if c.score >= SCORE_STYLES[0][0] else "Flag, Blue",
            )
        )
    return str(gpx.to_xml(version="1.1"))


def write_exports(out_dir: Path, candidates: Sequence[Candidate]) -> list[str]:
    """``candidates.kml`` and ``candidates.gpx`` in ``out_dir``; returns the names written."""
    written = []
    for name, text in (("candidates.kml", kml_text(candidates)), ("candidates.gpx", gpx_text(candidates))):
        atomic_write_text(Path(out_dir) / name, text)
        written.append(name)
    log.debug("exports: %d candidates -> %s", len(candidates), ", ".join(written))
    return written

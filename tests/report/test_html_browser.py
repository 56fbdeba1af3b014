"""report.html in a real headless Chromium with the network blocked (every proxy a dead port): no console
errors, every candidate of candidates.geojson listed, the map drawn, images/clips/links resolved relative to the
report, nothing requested but the report's own files, a screenshot taken. Skipped without a chromium binary
(.ci/run installs Debian's `chromium`)."""

from __future__ import annotations

import json
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

from .cdp import chromium_binary, load_page
from .report_fixture import write_report_dir

pytestmark = pytest.mark.skipif(
    chromium_binary() is None, reason="no chromium binary (apt-get install -y chromium; .ci/run does)"
)
pytest.importorskip("websocket", reason="websocket-client (the test extra) drives Chromium over DevTools")

EXPRESSIONS = {
    "listed": "[...document.querySelectorAll('article.cand')].map(a => Number(a.dataset.rank))",
    "drawn": "document.getElementById('map').getAttribute('data-drawn')",
    "ellipses": "document.getElementById('map').getAttribute('data-ellipses')",
    "paths": "document.querySelectorAll('#map path.leaflet-interactive').length",
    "labels": "[...document.querySelectorAll('.rank-label')].map(e => e.textContent)",
    "scale": "(document.querySelector('.leaflet-control-scale-line') || {}).textContent || null",
    "images": "[...document.images].map(i => [i.getAttribute('src'), i.src, i.complete && i.naturalWidth > 0])",
    "videos": "[...document.querySelectorAll('video')].map(v => [v.getAttribute('src'), v.src])",
    "links": "[...document.querySelectorAll('a[href]')].map(a => [a.getAttribute('href'), a.href])",
}


@pytest.fixture(scope="module")
def loaded(tmp_path_factory: pytest.TempPathFactory):
    run = write_report_dir(tmp_path_factory.mktemp("browser") / "run")
    return run, load_page((run / "report.html").as_uri(), EXPRESSIONS)


def test_loads_without_errors_and_lists_every_candidate(loaded) -> None:
    run, page = loaded
    assert page.errors == []
    fc = json.loads((run / "candidates.geojson").read_text())
    ranks = [f["properties"]["rank"] for f in fc["features"] if f["properties"]["kind"] == "candidate"]
    assert page.values["listed"] == ranks


def test_map_is_drawn_with_labels_and_scale(loaded) -> None:
    _, page = loaded
    assert page.values["drawn"] == "2"  # the two candidates with a position
    assert page.values["ellipses"] == "1"  # rank 1's ellipse polygon; rank 2 (no ellipse) keeps its circle
    assert sorted(page.values["labels"]) == ["1", "2"]
    assert page.values["paths"] >= 2 + 2 + 1 + 1  # ellipse + circle, markers, flight path, area
    assert page.values["scale"] and page.values["scale"].strip().endswith("m")
    assert page.screenshot_png.startswith(b"\x89PNG") and len(page.screenshot_png) > 10_000


def test_media_and_links_resolve_relative_to_the_report(loaded) -> None:
    run, page = loaded
    assert page.values["images"] and all(ok for _, _, ok in page.values["images"])  # decoded from disk
    pairs = [(a, r) for a, r, _ in page.values["images"]] + [tuple(v) for v in page.values["videos"]]
    assert len(pairs) == 6
    for attr, resolved in pairs:
        assert Path(unquote(urlparse(resolved).path)) == run / attr and (run / attr).is_file()
    targets = {attr: resolved for attr, resolved in page.values["links"]}
    assert Path(unquote(urlparse(targets["run.json"]).path)) == run / "run.json"
    for attr, resolved in targets.items():
        if not attr.startswith("#"):
            assert Path(unquote(urlparse(resolved).path)).is_file(), attr


def test_nothing_requested_from_outside(loaded) -> None:
    run, page = loaded
    outside = [u for u in page.requested if not (u.startswith(("file://", "data:", "about:")))]
    assert outside == []
    assert any(u.endswith("report.html") for u in page.requested)
    local = [Path(unquote(urlparse(u).path)) for u in page.requested if u.startswith("file://")]
    assert all(p == run / "report.html" or run in p.parents for p in local)


def test_the_harness_sees_errors_and_outside_requests(tmp_path: Path) -> None:
    bad = tmp_path / "bad.html"
    bad.write_text('<img src="http://example.com/x.png"><script>console.error("boom"); nosuch();</script>')
    page = load_page(bad.as_uri(), {})
    assert any("boom" in e for e in page.errors) and any("nosuch" in e for e in page.errors)
    assert "http://example.com/x.png" in page.requested  # asked for, and failed: the proxy is dead
    assert any(e.startswith("load failed") for e in page.errors)

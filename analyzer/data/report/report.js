// report.html's map: Leaflet over the run's own layers (inline JSON #report-data). No request is made unless
// [output] report_tiles names a tile server: then WGS84 on Web-Mercator tiles, else local ENU metres (CRS.Simple)
// over a metric grid.
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("report-data").textContent);
  var useTiles = !!data.tiles;
  var key = useTiles ? "ll" : "en";
  var map = L.map("map", {
    crs: useTiles ? L.CRS.EPSG3857 : L.CRS.Simple,
    minZoom: useTiles ? 3 : -6,
    maxZoom: useTiles ? 22 : 6,
    zoomSnap: 0.25,
    attributionControl: useTiles
  });
  if (useTiles) {
    L.tileLayer(data.tiles, { maxZoom: 22, attribution: "tiles: " + data.tiles.split("/")[2] }).addTo(map);
  }

  function polygons(g) {
    return g.type === "MultiPolygon" ? g[key] : [g[key]];
  }
  function esc(s) {
    return String(s).replace(/[&<>"]/g, function (c) { return { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]; });
  }

  var bounds = L.latLngBounds([]);
  var overlays = {};

  var flights = L.layerGroup();
  data.flights.forEach(function (f) {
    var line = L.polyline(f.g[key], { color: "#2b6cb0", weight: 2 }).bindTooltip("flight " + esc(f.p.video));
    line.addTo(flights);
    bounds.extend(line.getBounds());
  });
  overlays["Flight path"] = flights.addTo(map);

  var coverage = L.layerGroup();
  data.coverage.forEach(function (f) {
    var area = f.p.kind === "search_area";
    polygons(f.g).forEach(function (rings) {
      var poly = L.polygon(rings, area ? { color: "#6b46c1", weight: 2, fill: false, dashArray: "6 4" }
        : { color: "#2f855a", weight: 1, fillColor: "#68d391", fillOpacity: 0.25 });
      poly.bindTooltip(area ? "search area " + Math.round(f.p.area_m2) + " m², seen " + (100 * f.p.seen_fraction).toFixed(1) + " %"
        : "searched " + Math.round(f.p.area_m2) + " m²");
      poly.addTo(coverage);
      bounds.extend(poly.getBounds());
    });
  });
  overlays["Searched area"] = coverage.addTo(map);

  if (data.gaps.length) {
    var gaps = L.layerGroup();
    data.gaps.forEach(function (f) {
      L.polygon(f.g[key], { color: "#c53030", weight: 1, fillColor: "#fc8181", fillOpacity: 0.45 })
        .bindTooltip("gap " + Math.round(f.p.area_m2) + " m²").addTo(gaps);
    });
    overlays["Gaps (not seen well)"] = gaps.addTo(map);
  }

  if (data.cells.length) {
    var cells = L.layerGroup();
    var most = Math.max.apply(null, data.cells.map(function (f) { return f.p.looks; }));
    data.cells.forEach(function (f) {
      L.polygon(f.g[key], { stroke: false, fillColor: "#2c5282", fillOpacity: 0.08 + 0.5 * f.p.looks / most })
        .bindTooltip(f.p.looks + " looks, best GSD " + f.p.best_gsd_m + " m").addTo(cells);
    });
    overlays["Looks per cell"] = cells;
  }

  var others = L.layerGroup();
  data.others.forEach(function (f) {
    if (f.g.type !== "Point") { return; }
    L.circleMarker(f.g[key], { radius: 4, color: "#718096", weight: 1, fillOpacity: 0.6 })
      .bindTooltip("other: " + esc(f.p.label) + " (" + esc(f.p.video) + " track " + f.p.track_id + ")").addTo(others);
  });
  overlays["Others (" + data.others.length + ")"] = others;

  var events = L.layerGroup();
  data.events.forEach(function (f) {
    if (f.g.type !== "Point") { return; }
    L.circleMarker(f.g[key], { radius: 6, color: "#d69e2e", weight: 2, fill: false })
      .bindTooltip("event: " + esc(f.p.rule || f.p.kind || "")).addTo(events);
  });
  overlays["Events (" + data.events.length + ")"] = events.addTo(map);

  var cands = L.layerGroup();
  var ellipses = {};  // rank -> the 95 % ellipse's Polygon (candidates-ellipses.geojson); else a circle is drawn
  (data.ellipses || []).forEach(function (f) {
    if (f.g.type === "Polygon" && f.g[key].length) { ellipses[f.p.rank] = f.g[key]; }
  });
  var uncStyle = { color: "#c53030", weight: 1, fillOpacity: 0.15 };
  data.candidates.forEach(function (f) {
    var p = f.p;
    if (ellipses[p.rank]) {
      L.polygon(ellipses[p.rank], uncStyle).addTo(cands);
    } else if (p.uncertainty_95_m !== null) {
      L.circle(f.g[key], L.extend({ radius: p.uncertainty_95_m }, uncStyle)).addTo(cands);
    }
    var m = L.circleMarker(f.g[key], { radius: 5, color: "#c53030", weight: 2, fillColor: "#fff", fillOpacity: 1 });
    m.bindTooltip(String(p.rank), { permanent: true, direction: "right", className: "rank-label", offset: [6, 0] });
    m.bindPopup('<a href="#cand-' + p.rank + '">#' + p.rank + "</a> score " + p.score.toFixed(2) + "<br>" +
      p.t_start_s.toFixed(1) + "–" + p.t_end_s.toFixed(1) + " s, 95 % " + (p.ellipse_minor_95_m !== null &&
        p.ellipse_minor_95_m !== undefined ? p.ellipse_major_95_m.toFixed(1) + " × " + p.ellipse_minor_95_m.toFixed(1) +
        " m ellipse" : "±" + (p.uncertainty_95_m === null ? "?" : p.uncertainty_95_m.toFixed(1)) + " m"));
    m.addTo(cands);
    bounds.extend(m.getLatLng());
  });
  overlays["Candidates (" + data.candidates.length + ")"] = cands.addTo(map);

  if (!bounds.isValid()) { bounds = L.latLngBounds([[-50, -50], [50, 50]]); }
  map.fitBounds(bounds.pad(0.1));

  if (!useTiles) {  // the metric grid: lines every 'step' metres over the data's extent
    var grid = L.layerGroup();
    var sw = bounds.pad(0.6).getSouthWest(), ne = bounds.pad(0.6).getNorthEast();
    var span = Math.max(ne.lat - sw.lat, ne.lng - sw.lng);
    var step = [1, 2, 5, 10, 20, 25, 50, 100, 200, 250, 500, 1000, 2000, 5000, 10000].find(function (s) { return span / s <= 16; }) || 20000;
    var style = { color: "#bbb", weight: 0.6, interactive: false };
    for (var e = Math.floor(sw.lng / step) * step; e <= ne.lng; e += step) {
      L.polyline([[sw.lat, e], [ne.lat, e]], style).addTo(grid);
    }
    for (var n = Math.floor(sw.lat / step) * step; n <= ne.lat; n += step) {
      L.polyline([[n, sw.lng], [n, ne.lng]], style).addTo(grid);
    }
    grid.addTo(map);
    overlays["Grid " + step + " m"] = grid;
    document.getElementById("map-note").textContent = "Local metres east/north of the take-off point (no map tiles: " +
      "set [output] report_tiles for a background). Grid " + step + " m.";
  }
  L.control.scale({ imperial: false, metric: true, maxWidth: 200 }).addTo(map);
  L.control.layers(null, overlays, { collapsed: false }).addTo(map);
  document.getElementById("map").setAttribute("data-drawn", String(data.candidates.length));
  document.getElementById("map").setAttribute("data-ellipses", String(Object.keys(ellipses).length));
  window.addEventListener("beforeprint", function () { map.invalidateSize(); map.fitBounds(bounds.pad(0.1)); });
})();

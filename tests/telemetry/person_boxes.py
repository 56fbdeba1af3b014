"""Truth boxes of a simulated sortie's still, fully visible persons: pixels whose ground point is known."""

from __future__ import annotations

import csv
from pathlib import Path


def static_person_boxes(mission: Path) -> list[tuple[int, float, float, float, float]]:
    """(frame 0-based, box centre u, v, true lat, lon) of fully visible sitting or lying persons."""
    with (mission / "truth" / "persons.csv").open(newline="") as fh:
        persons = {
            int(r["person_id"]): (float(r["lat_deg"]), float(r["lon_deg"]))
            for r in csv.DictReader(fh)
            if r["moving"] == "0" and r["posture"] in ("sitting", "lying")
        }
    out = []
    for line in (mission / "truth" / "gt.txt").read_text().splitlines():
        frame, pid, x, y, w, h, _conf, _cls, vis = line.split(",")
        if int(pid) in persons and float(vis) >= 0.99:
            u, v = float(x) + float(w) / 2, float(y) + float(h) / 2
            out.append((int(frame) - 1, u, v, *persons[int(pid)]))
    return out

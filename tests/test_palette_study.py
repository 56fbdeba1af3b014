"""benchmarks/palette_study.py: the sorties it writes in a palette decode back to the white-hot video."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from analyzer.simulate import SimulationParams, simulate_mission
from analyzer.sources import open_source


def test_a_sortie_rewritten_in_each_palette_decodes_to_its_white_hot_frames(load_benchmark, tmp_path: Path) -> None:
    study = load_benchmark("palette_study")
    src = tmp_path / "m"
    simulate_mission(src, SimulationParams(seed=3, duration_s=2.0, fps=5.0), force=True)
    with open_source(src / "sortie.mp4", {}) as source:
        white = [f.image.astype(int) for f in source]
    for palette in ("black-hot", "jet"):
        dst = study.write_sortie(src, tmp_path / palette / "m", palette)
        assert (dst / "truth" / "persons.csv").is_file() and (dst / "sortie.SRT").is_file()
        with open_source(dst / "sortie.mp4", {"palette": palette}) as source:
            decoded = [f.image.astype(int) for f in source]
        assert len(decoded) == len(white)
        # a second lossy encoding (mp4v) of the painted frames: close, not exact
        assert all(np.median(np.abs(d - w)) <= 3 for d, w in zip(decoded, white, strict=True)), palette
        with open_source(dst / "sortie.mp4", {}) as source:  # read as plain gray: far off for both
            plain = [f.image.astype(int) for f in source]
        assert np.median(np.abs(plain[0] - white[0])) > 20, palette
    assert np.array_equal(study.paint(np.full((2, 2), 7, np.uint8), "white-hot"), np.full((2, 2, 3), 7, np.uint8))


def test_the_summary_pools_the_sorties_per_reading(load_benchmark) -> None:
    study = load_benchmark("palette_study")
    sortie = {"recorded": "black-hot", "read": "as is", "flight_min": 0.5}
    rows = pd.DataFrame([
        {**sortie, "sortie": "a", "found": 1, "eligible": 7, "false": 3},
        {**sortie, "sortie": "b", "found": 0, "eligible": 6, "false": 1},
    ])
    text = study.summary(rows, pd.DataFrame([{"recorded": "jet", "read": "as is", "person_ap50": 0.0871}]))
    assert "| black-hot | as is | 1/13 | 4 (4.0) |" in text, text
    assert "| jet | as is | 0.087 |" in text, text

"""Test helper: mission folders of several simulated sorties, written with the project's own simulator."""

from __future__ import annotations

import shutil
from pathlib import Path

from analyzer.simulate import SimulationParams, simulate_mission


def two_sortie_mission(root: Path, duration_s: float, garbled_log: str) -> Path:
    """``root/mission`` with sorties ``a`` (seed 5) and ``b`` (seed 6) at 10 fps, each video with its SRT; the log
    ``garbled_log`` ("a" or "b") gets a Latin-1 byte and a dropped cue appended, so parsing it warns."""
    folder = root / "mission"
    folder.mkdir()
    for name, seed in (("a", 5), ("b", 6)):
        one = root / name
        simulate_mission(one, SimulationParams(seed=seed, duration_s=duration_s, fps=10.0), force=True)
        shutil.copy(one / "sortie.mp4", folder / f"{name}.mp4")
        shutil.copy(one / "sortie.SRT", folder / f"{name}.SRT")
    with (folder / f"{garbled_log}.SRT").open("ab") as fh:
        fh.write(b"\n\xe9\n")
    return folder

"""``locate RUN_OR_MISSION --time T --pixel U V``: a pixel of a mission's frame through the pipeline's own
preparation lands on the simulated person it shows; errors are one line naming the file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from analyzer.errors import InputError, UsageError
from analyzer.geo.local import geodesic_distance_m
from analyzer.locate import locate_in_mission, mission_target
from analyzer.simulate import SimulationParams, simulate_mission
from person_boxes import static_person_boxes

FPS = 10.0


@pytest.fixture(scope="module")
def sortie(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("locate") / "mission"
    simulate_mission(root, SimulationParams(seed=3, duration_s=6.0, fps=FPS), force=True)
    return root


def test_a_persons_box_centre_lands_within_a_metre_of_the_person(sortie: Path) -> None:
    boxes = static_person_boxes(sortie)
    assert len(boxes) >= 10
    target = mission_target(sortie)
    errors = []
    for frame, u, v, lat, lon in boxes[:: max(1, len(boxes) // 12)]:
        out = locate_in_mission(target, frame / FPS, (u, v))
        assert out["frame"] == frame and out["pixel"] == [u, v]
        errors.append(geodesic_distance_m(out["lat_deg"], out["lon_deg"], lat, lon))
    assert np.median(errors) < 1.0 and max(errors) < 1.5, errors
    json.dumps(out)
    assert out["ground_msl_m"] == pytest.approx(2000.0, abs=1.0)  # the simulator's take-off height
    assert 40 < out["slant_range_m"] < 80 and 0.02 < out["gsd_m"] < 0.1
    assert out["pose"]["gimbal_pitch_deg"] < -50


def test_a_run_folder_locates_as_its_mission_does(sortie: Path, tmp_path: Path, capsys) -> None:
    from analyzer.cli import main

    run = tmp_path / "run"
    assert main(["-q", "run", str(sortie), "--out", str(run), "--time-offset", "0.2"]) == 0
    capsys.readouterr()
    assert main(["locate", str(run), "--time", "2.5", "--pixel", "100", "400"]) == 0
    from_run = json.loads(capsys.readouterr().out)
    from_mission = locate_in_mission(mission_target(sortie, time_offset_s=0.2), 2.5, (100.0, 400.0))
    assert from_run["time_offset_s"] == 0.2  # the run's own offset, from its run.json
    for key in ("lat_deg", "lon_deg", "slant_range_m", "gsd_m", "pose", "frame"):
        assert from_run[key] == from_mission[key], key
    without = locate_in_mission(mission_target(sortie), 2.5, (100.0, 400.0))
    assert without["pose"] != from_run["pose"]  # the offset mattered
    with pytest.raises(UsageError, match="carries its pipeline"):
        mission_target(run, pipeline="sar-strict")


def test_errors_name_the_file(sortie: Path) -> None:
    target = mission_target(sortie)
    video = str(sortie / "sortie.mp4")
    with pytest.raises(InputError, match="outside the video") as exc:
        locate_in_mission(target, 60.0, (320.0, 256.0))
    assert video in str(exc.value)
    with pytest.raises(InputError, match="outside the 640x512 frame"):
        locate_in_mission(target, 1.0, (641.0, 10.0))
    with pytest.raises(InputError, match="no video named 'other'"):
        locate_in_mission(target, 1.0, (320.0, 256.0), video="other")

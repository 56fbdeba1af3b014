"""The command line end to end: a short simulated sortie through `run` and `evaluate`, and bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from analyzer.cli import main
from analyzer.report.validate import validate_output_dir
from analyzer.simulate import SimulationParams, simulate_mission

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def sortie(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("mission") / "m"
    simulate_mission(folder, SimulationParams(seed=5, duration_s=12.0, fps=10.0), force=True)
    return folder


@pytest.fixture(scope="module")
def run_dir(sortie: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "run"
    assert main(["-q", "run", str(sortie / "sortie.mp4"), "--out", str(out)]) == 0
    return out


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    errors = [line for line in err if line.startswith("ERROR: ")]
    assert len(errors) == 1, err
    return errors[0]


def test_run_writes_a_valid_output_directory(run_dir: Path) -> None:
    for name in (
        "candidates.geojson",
        "candidates.csv",
        "events.geojson",
        "detections.parquet",
        "tracks.parquet",
        "telemetry.parquet",
        "reid.parquet",
        "run.json",
    ):
        assert (run_dir / name).is_file(), name
    assert validate_output_dir(run_dir) == []
    doc = json.loads((run_dir / "run.json").read_text())
    assert doc["pipeline"]["name"] == "sar-default"
    assert doc["pipeline"]["resolved"]["detect"]["type"]
    assert {i["path"].rsplit("/", 1)[-1] for i in doc["inputs"]} == {"sortie.mp4", "sortie.SRT"}
    assert all(len(i["sha256"]) == 64 for i in doc["inputs"])
    assert doc["videos"][0]["frames"] == 120


def test_evaluate_writes_metrics(run_dir: Path, sortie: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", str(run_dir), "--truth", str(sortie / "truth")]) == 0
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["persons_total"] > 0
    assert 0.0 <= metrics["detection"]["f1"] <= 1.0
    assert metrics["tracked_detection"]["iou_threshold"] == 0.2
    reid = metrics["reid"]  # sar-default relinks tracks into persons
    assert reid["identities"] > 0 and reid["person_ids_per_identity"] <= reid["track_ids_per_identity"]
    retrieval = reid["retrieval"]  # from the run's reid.parquet
    assert set(retrieval) == {"tracks", "distractors", "appearance", "appearance_ground"}
    assert {"rank1", "rank5", "map", "queries"} <= set(retrieval["appearance"])
    after = metrics["tracking_after_reid"]
    assert after["identity"] == "person_id" and 0.0 <= after["idf1"] <= 1.0
    assert after["num_pred_ids"] <= metrics["tracking"]["num_pred_ids"]
    assert "persons found" in capsys.readouterr().out
    from analyzer.report.validate import validate_json_file

    assert validate_json_file(run_dir / "metrics.json", "metrics") == []


def test_existing_output_is_refused_then_replaced_with_force(
    run_dir: Path, sortie: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "again"
    shutil.copytree(run_dir, out)
    assert main(["run", str(sortie / "sortie.mp4"), "--out", str(out)]) == 1
    assert "exists" in _one_error_line(capsys)
    before = (out / "run.json").read_text()
    assert main(["-q", "run", str(sortie / "sortie.mp4"), "--out", str(out), "--force"]) == 0
    assert (out / "run.json").read_text() != before


def test_missing_video(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(tmp_path / "nope.mp4"), "--out", str(tmp_path / "o")]) == 1
    line = _one_error_line(capsys)
    assert "nope.mp4" in line
    assert not (tmp_path / "o").exists()


def test_unreadable_video(tmp_path: Path, sortie: Path, capsys: pytest.CaptureFixture[str]) -> None:
    video = tmp_path / "broken.mp4"
    video.write_bytes(b"\x00\x01 this is not a video" * 100)
    shutil.copy(sortie / "sortie.SRT", tmp_path / "broken.SRT")
    assert main(["run", str(video), "--out", str(tmp_path / "o")]) == 1
    assert "broken.mp4" in _one_error_line(capsys)
    assert not (tmp_path / "o").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("o")] == []  # no temp dir left either


@pytest.mark.parametrize("sample", ["broken_empty.SRT", "broken_incomplete2.SRT"])
def test_broken_srt_samples(
    sample: str, tmp_path: Path, sortie: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    shutil.copy(sortie / "sortie.mp4", tmp_path / "v.mp4")
    log = tmp_path / "v.SRT"
    shutil.copy(DATA / "dji-srt" / sample, log)
    assert (
        main(["run", "--video", str(tmp_path / "v.mp4"), "--log", str(log), "--out", str(tmp_path / "o")])
        == 1
    )
    assert "v.SRT" in _one_error_line(capsys)
    assert not (tmp_path / "o").exists()


def test_log_that_does_not_cover_the_video(
    tmp_path: Path, sortie: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    shutil.copy(sortie / "sortie.mp4", tmp_path / "v.mp4")
    text = (sortie / "sortie.SRT").read_text().split("\n\n")
    (tmp_path / "v.SRT").write_text("\n\n".join(text[: len(text) // 2]) + "\n")
    assert main(["run", str(tmp_path / "v.mp4"), "--out", str(tmp_path / "o")]) == 1
    line = _one_error_line(capsys)
    assert "v.SRT" in line and "cover" in line
    assert not (tmp_path / "o").exists()


def test_usage_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run"]) == 2
    assert main(["frobnicate"]) == 2
    assert main(["run", "x.mp4", "--out", str(tmp_path / "o"), "--pipeline", "no-such-pipeline"]) == 2


def test_usage_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "x.mp4", "--workers", "0", "--out", str(tmp_path / "o")]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("ERROR: argument --workers: must be >= 1"), err


@pytest.mark.parametrize("spec", ["hfov=abc", "hfov=0", "hfov=200", "no-such-camera", "fov=40"])
def test_bad_camera_is_a_usage_error_before_any_work(
    spec: str, sortie: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", str(sortie / "sortie.mp4"), "--out", str(tmp_path / "o"), "--camera", spec]) == 2
    assert _one_error_line(capsys).startswith("ERROR: --camera: ")
    assert list(tmp_path.iterdir()) == []


def test_pipeline_file_problems_name_the_file(
    sortie: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00bin")
    stage_key = tmp_path / "stage-key.toml"  # known to the schema's table, refused by the stage
    stage_key.write_text('[track]\nalgorithm = "sort"\nno_such_key = 1\n')
    for path, problem in ((binary, "not UTF-8"), (stage_key, "no_such_key")):
        out = tmp_path / "o"
        assert main(["run", str(sortie / "sortie.mp4"), "--out", str(out), "--pipeline", str(path)]) == 2
        line = _one_error_line(capsys)
        assert str(path) in line and problem in line, line
        assert not out.exists()


def test_sigterm_leaves_no_partial_output(sortie: Path, tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "analyzer.cli", "-q", "run", str(sortie / "sortie.mp4"), "--out", str(out)]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60.0
    while not any(p.name.startswith(".o.partial-") for p in tmp_path.iterdir()):
        assert proc.poll() is None and time.monotonic() < deadline, "the run ended before it began writing"
        time.sleep(0.005)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.strip().splitlines() == ["ERROR: stopped by SIGTERM"]
    assert list(tmp_path.iterdir()) == []  # neither the output nor its temporary directory


def test_listing_commands(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["cameras"]) == 0
    assert "dji-m30t" in capsys.readouterr().out
    assert main(["pipelines"]) == 0
    assert "sar-default" in capsys.readouterr().out


def test_framerate_study_runs_every_combination(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "study"
    args = ["-q", "study", "framerate", "--out", str(out), "--duration", "8", "--fps", "10", "30"]
    assert main([*args, "--trackers", "sort", "--cmc", "none", "pose-homography"]) == 0
    import pandas as pd

    table = pd.read_csv(out / "study.csv")
    assert len(table) == 4
    assert set(table["cmc"]) == {"none", "pose-homography"} and set(table["fps"]) == {10.0, 30.0}
    assert table["f1"].between(0, 1).all() and table["hota"].notna().all()


def test_study_on_several_seeds_reports_mean_and_spread(tmp_path: Path) -> None:
    out = tmp_path / "study"
    args = ["-q", "study", "framerate", "--out", str(out), "--duration", "8", "--fps", "10", "--seeds", "3", "4"]
    assert main([*args, "--trackers", "sort", "--cmc", "pose-homography"]) == 0
    import pandas as pd

    per_seed = pd.read_csv(out / "study-seeds.csv")
    assert sorted(per_seed["seed"]) == [3, 4]
    (row,) = pd.read_csv(out / "study.csv").to_dict("records")
    assert row["seeds"] == 2 and row["f1"] == pytest.approx(per_seed["f1"].mean())
    assert row["f1_sd"] == pytest.approx(per_seed["f1"].std(ddof=1))


def test_folder_of_sorties_is_one_mission(sortie: Path, tmp_path: Path) -> None:
    folder = tmp_path / "mission"
    folder.mkdir()
    for name in ("a", "b"):  # the same flight twice: every place is seen in both videos
        shutil.copy(sortie / "sortie.mp4", folder / f"{name}.mp4")
        shutil.copy(sortie / "sortie.SRT", folder / f"{name}.SRT")
    out = tmp_path / "out"
    assert main(["-q", "run", str(folder), "--out", str(out)]) == 0
    doc = json.loads((out / "run.json").read_text())
    assert [v["video"] for v in doc["videos"]] == ["a", "b"]
    import csv

    with (out / "candidates.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows, "the simulated persons give candidates"
    assert all("also seen as b#" in row["notes"] for row in rows)  # one candidate per place, not one per video


def test_quiet_terminal_still_records_warnings_for_run_json(capsys: pytest.CaptureFixture[str]) -> None:
    import logging

    from analyzer.cli import configure_logging
    from analyzer.run import _collect_warnings

    configure_logging(verbose=0, quiet=True)
    with _collect_warnings() as warnings:
        logging.getLogger("analyzer.telemetry").warning("log has no gimbal angles: nadir assumed")
    assert warnings == ["log has no gimbal angles: nadir assumed"]
    assert "nadir" not in capsys.readouterr().err  # -q: the terminal shows errors only


def test_run_json_records_the_hash_of_every_output(run_dir: Path) -> None:
    from analyzer.report.runinfo import sha256_file

    doc = json.loads((run_dir / "run.json").read_text())
    listed = {p for p in doc["outputs"] if p != "run.json"}
    assert set(doc["output_sha256"]) == listed
    from analyzer.report.atomic import ADDED_LATER

    # report.html: `evaluate` (run on this directory above) renders it again, its hash then in report.html.sha256
    later = {p for p in ADDED_LATER if (run_dir / f"{p}.sha256").is_file()}
    assert all(doc["output_sha256"][p] == sha256_file(run_dir / p) for p in listed - later)
    for p in later & listed:
        assert (run_dir / f"{p}.sha256").read_text().split()[0] == sha256_file(run_dir / p)


def test_force_refuses_outputs_edited_in_place(
    run_dir: Path, sortie: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "reviewed"
    shutil.copytree(run_dir, out)
    with (out / "candidates.csv").open("a") as fh:
        fh.write("reviewer: rank 1 checked, nothing there\n")
    edited = (out / "candidates.csv").read_bytes()
    assert main(["run", str(sortie / "sortie.mp4"), "--out", str(out), "--force"]) == 1
    line = _one_error_line(capsys)
    assert "candidates.csv" in line and "changed since" in line, line
    assert (out / "candidates.csv").read_bytes() == edited
    assert [p.name for p in tmp_path.iterdir()] == ["reviewed"]


@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "1e300", "86401", "abc"])
def test_time_offset_out_of_bounds_is_a_usage_error_naming_the_option(
    value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", "x.mp4", "--out", str(tmp_path / "o"), f"--time-offset={value}"]) == 2
    assert _one_error_line(capsys).startswith("ERROR: argument --time-offset: ")


def test_double_dash_and_dot_slash_take_leading_dash_paths(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from analyzer.cli import build_parser

    args = build_parser().parse_args(["run", "--out", "./-out", "--", "-v.mp4"])
    assert args.mission == Path("-v.mp4") and args.out == Path("./-out")
    assert main(["run", "--out", str(tmp_path / "-out"), "--", str(tmp_path / "-v.mp4")]) == 1
    assert "-v.mp4" in _one_error_line(capsys)  # read as the input (missing), not as an option
    assert main(["run", "--out", "-out", "x.mp4"]) == 2  # without ./ it is an option: refused, not a path
    assert "--out" in _one_error_line(capsys)


def test_an_os_error_below_is_one_line_naming_the_file(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import errno

    from analyzer import cli

    def full_disk(args: object) -> int:
        raise OSError(errno.ENOSPC, "No space left on device", "/mnt/usb/out/tracks.parquet")

    monkeypatch.setitem(cli.COMMANDS, "cameras", full_disk)
    assert main(["cameras"]) == 1
    assert _one_error_line(capsys) == "ERROR: /mnt/usb/out/tracks.parquet: No space left on device"


def test_a_black_hot_recording_with_palette_gives_the_white_hot_result(
    sortie: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The same frames written white-hot and black-hot (lossless FFV1): `--palette black-hot` reproduces the
    white-hot run's candidates exactly; read as they are, the black-hot frames give other candidates."""
    import cv2
    import pandas as pd

    cap = cv2.VideoCapture(str(sortie / "sortie.mp4"))
    fps = cap.get(cv2.CAP_PROP_FPS)
    writers = {}
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        for name, image in (("white", gray), ("black", 255 - gray)):
            if name not in writers:
                fourcc = cv2.VideoWriter_fourcc(*"FFV1")
                path = str(tmp_path / f"{name}.mkv")
                writers[name] = cv2.VideoWriter(path, cv2.CAP_FFMPEG, fourcc, fps, gray.shape[::-1], False)
                shutil.copy(sortie / "sortie.SRT", tmp_path / f"{name}.SRT")
            writers[name].write(image)
    for writer in writers.values():
        writer.release()

    def candidates(name: str, *extra: str) -> pd.DataFrame:
        out = tmp_path / f"run-{name}-{len(extra)}"
        assert main(["-q", "run", str(tmp_path / f"{name}.mkv"), "--out", str(out), *extra]) == 0
        return pd.read_csv(out / "candidates.csv")[["lat_deg", "lon_deg", "score"]]

    white = candidates("white")
    assert len(white) > 0
    pd.testing.assert_frame_equal(candidates("black", "--palette", "black-hot"), white)
    as_is = candidates("black")
    assert len(as_is) != len(white) or not as_is.equals(white)
    assert main(["run", str(tmp_path / "white.mkv"), "--out", str(tmp_path / "o"), "--palette", "jet"]) == 1
    assert "frames are gray" in _one_error_line(capsys)
    assert not (tmp_path / "o").exists()

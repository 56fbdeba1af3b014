"""Gimbal-yaw bias between the log and the image motion: estimated on a simulated sortie whose SRT carries a
known added bias, reported, applied only when asked (a written value always), and its effect on locate."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from analyzer.cameras import resolve_camera
from analyzer.config import load_pipeline
from analyzer.errors import ConfigError
from analyzer.records import Frame, PoseSeries
from analyzer.simulate import SimulationParams, simulate_mission
from analyzer.sources import open_source
from analyzer.telemetry import load_flight_log
from analyzer.telemetry.params import TelemetryParams
from analyzer.telemetry.yaw_bias import resolve_yaw_bias
from person_boxes import static_person_boxes

BIAS_DEG = 6.0


def _add_yaw(text: str, deg: float) -> str:
    return re.sub(
        r"gb_yaw: (-?[\d.]+)", lambda m: f"gb_yaw: {(float(m.group(1)) + deg + 180) % 360 - 180:.1f}", text
    )


@pytest.fixture(scope="module")
def missions(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 20 s sortie (its first leg) and the same with +6 deg on every SRT gimbal yaw."""
    root = tmp_path_factory.mktemp("yaw")
    clean, biased = root / "clean", root / "biased"
    simulate_mission(clean, SimulationParams(seed=5, duration_s=20.0, fps=10.0), force=True)
    biased.mkdir()
    shutil.copy(clean / "sortie.mp4", biased / "sortie.mp4")
    (biased / "sortie.SRT").write_text(_add_yaw((clean / "sortie.SRT").read_text(), BIAS_DEG))
    shutil.copytree(clean / "truth", biased / "truth")
    return clean, biased


def _resolve(mission: Path, setting: object) -> tuple[PoseSeries, PoseSeries, object]:
    cfg = TelemetryParams.from_table({"yaw_bias": setting})
    log = load_flight_log(mission / "sortie.SRT", cfg)
    with open_source(mission / "sortie.mp4") as source:
        intrinsics = resolve_camera("dji-h20t", source.width, source.height)
        times = np.asarray(source.frame_times_ns())
        used, estimate, _ = resolve_yaw_bias(log, source, times, cfg, intrinsics)
    return log, used, estimate


def test_the_bias_is_estimated_within_a_degree_and_a_half(missions) -> None:
    clean, biased = missions
    for mission, truth in ((biased, BIAS_DEG), (clean, 0.0)):
        log, used, est = _resolve(mission, "report")
        assert abs(est.bias_deg - truth) < 1.5, est
        assert est.observable and 0 < est.sigma_deg < 1.5 and est.pairs >= 40
        assert used is log and est.applied_deg == 0.0  # report only: the log is used as it is
        assert "reported only" in est.note()


def test_estimate_corrects_the_gimbal_yaw_and_a_written_value_is_applied_as_given(missions) -> None:
    _, biased = missions
    log, used, est = _resolve(biased, "estimate")
    assert est.field == "gimbal_yaw_deg" and est.applied_deg == est.bias_deg
    np.testing.assert_allclose(used.gimbal_yaw_deg, (log.gimbal_yaw_deg - est.bias_deg + 180) % 360 - 180)
    log, used, est = _resolve(biased, 4.5)
    assert est.mode == "given" and "as given" in est.note()
    np.testing.assert_allclose(used.gimbal_yaw_deg, (log.gimbal_yaw_deg - 4.5 + 180) % 360 - 180)
    log, used, est = _resolve(biased, "off")
    assert est is None and used is log


def test_the_corrected_yaw_puts_persons_back_where_they_are(missions) -> None:
    from analyzer.geo.local import geodesic_distance_m
    from analyzer.locate import MissionTarget, locate_in_mission
    from analyzer.mission import discover_sorties

    _, biased = missions
    boxes = static_person_boxes(biased)[::10]
    assert len(boxes) >= 5
    sorties = tuple(discover_sorties(biased))
    errors = {}
    for mode in ("report", "estimate"):
        target = MissionTarget(sorties, load_pipeline(None, {"telemetry": {"yaw_bias": mode}}), (None,), "m")
        found = [locate_in_mission(target, f / 10, (u, v)) for f, u, v, _, _ in boxes]
        errors[mode] = [geodesic_distance_m(o["lat_deg"], o["lon_deg"], b[3], b[4]) for o, b in zip(found, boxes)]
        assert any("gimbal yaw bias" in a for a in locate_in_mission(target, 1.0, (320, 256))["assumptions"])
    assert np.median(errors["estimate"]) < 1.0 < 2.0 < np.median(errors["report"]), errors


class _Still:
    """A frame source whose image never moves: no usable pair."""

    def frames(self, keep):
        image = np.random.default_rng(0).integers(0, 255, (128, 160), dtype=np.uint8)
        return (Frame(i, i * 100_000_000, image) for i in range(60) if keep(i))


def test_without_image_motion_estimate_leaves_the_yaw_as_logged(missions) -> None:
    clean, _ = missions
    cfg = TelemetryParams.from_table({"yaw_bias": "estimate"})
    log = load_flight_log(clean / "sortie.SRT", cfg)
    times = np.arange(60, dtype=np.int64) * 100_000_000
    used, est, _ = resolve_yaw_bias(log, _Still(), times, cfg, resolve_camera("dji-h20t", 160, 128))
    assert used is log and not est.observable and np.isnan(est.bias_deg)
    assert "not observable" in est.note() and est.applied_deg == 0.0


def test_bad_settings_and_a_log_without_yaw_are_refused(missions) -> None:
    for bad in ("guess", True, 200.0):
        with pytest.raises(ConfigError, match="telemetry.yaw_bias"):
            TelemetryParams.from_table({"yaw_bias": bad})
    clean, _ = missions
    cfg = TelemetryParams.from_table({"yaw_bias": 3.0})
    log = load_flight_log(clean / "sortie.SRT", cfg)
    nan = np.full(len(log), np.nan)
    no_yaw = PoseSeries.from_columns(log.t_ns, lat_deg=log.lat_deg, lon_deg=log.lon_deg, gimbal_yaw_deg=nan)
    with pytest.raises(ConfigError, match="no yaw to correct"):
        resolve_yaw_bias(no_yaw, _Still(), log.t_ns, cfg, resolve_camera("dji-h20t", 160, 128))


def test_a_long_video_is_measured_in_seeked_runs_with_the_frames_of_a_full_pass(missions, monkeypatch) -> None:
    from analyzer.telemetry import yaw_bias

    clean, _ = missions
    monkeypatch.setattr(yaw_bias, "MAX_PAIRS", 24)
    monkeypatch.setattr(yaw_bias, "SEGMENTS", 4)
    with open_source(clean / "sortie.mp4") as source:
        times = np.asarray(source.frame_times_ns())
        wanted = yaw_bias.pair_frames(len(times), 3)  # 10 fps: 0.3 s apart
        assert len(wanted) == 4 * 7 and np.all(np.diff(wanted)[:6] == 3) and wanted[-1] > len(times) - 4
        seeked = list(yaw_bias._seek_frames(source, wanted, times))
        chosen = set(wanted.tolist())
        full = [f for f in source.frames(lambda i: i in chosen)]
        assert [f.index for f in seeked] == [f.index for f in full] == wanted.tolist()
        assert all(a.t_ns == b.t_ns and np.array_equal(a.image, b.image) for a, b in zip(seeked, full))
        pairs = yaw_bias.measure_pairs(source, times)
    assert len(pairs.t0_ns) == 24 and np.all(pairs.t1_ns - pairs.t0_ns == times[3] - times[0])


def _freeze(text: str, start_s: float, end_s: float) -> str:
    """The SRT with every cue from start_s to end_s carrying the pose of the first of them (a stale log)."""
    blocks, frozen = text.split("\n\n"), None
    for i, block in enumerate(blocks):
        lines = block.split("\n")
        if len(lines) < 3:
            continue
        h, m, rest = lines[1].split(" --> ")[0].split(":")
        t = int(h) * 3600 + int(m) * 60 + float(rest.replace(",", "."))
        if start_s <= t <= end_s:
            pose = next(k for k, line in enumerate(lines) if line.startswith("[iso"))
            frozen = frozen or lines[pose]
            lines[pose] = frozen
            blocks[i] = "\n".join(lines)
    return "\n\n".join(blocks)


def test_a_stale_log_while_the_image_moves_is_flagged(missions, tmp_path) -> None:
    clean, _ = missions
    stale = tmp_path / "stale"
    stale.mkdir()
    shutil.copy(clean / "sortie.mp4", stale / "sortie.mp4")
    (stale / "sortie.SRT").write_text(_freeze((clean / "sortie.SRT").read_text(), 6.0, 13.0))
    cfg = TelemetryParams.from_table({})
    for mission, expected in ((clean, 0), (stale, 1)):
        log = load_flight_log(mission / "sortie.SRT", cfg)
        with open_source(mission / "sortie.mp4") as source:
            intrinsics = resolve_camera("dji-h20t", source.width, source.height)
            _, _, faults = resolve_yaw_bias(log, source, np.asarray(source.frame_times_ns()), cfg, intrinsics)
        assert [f.kind for f in faults] == ["stale_log"] * expected, (mission.name, faults)
    (fault,) = faults
    assert 5.5 <= fault.start_s <= 7.5 and 11.5 <= fault.end_s <= 13.5, fault

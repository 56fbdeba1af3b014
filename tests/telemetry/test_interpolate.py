"""poses_at and coverage_check."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from analyzer.errors import ConfigError, TelemetryError
from analyzer.records import PoseFlag, PoseSeries
from analyzer.telemetry.interpolate import coverage_check, poses_at

S = 1_000_000_000


def series(t_s: list[float], **columns: list[float]) -> PoseSeries:
    return PoseSeries.from_columns(np.round(np.array(t_s) * S).astype(np.int64), **columns, source="log.csv")


def test_positions_linear_and_yaw_across_north() -> None:
    log = series(
        [0, 1, 2],
        lat_deg=[47.0, 47.1, 47.2],
        lon_deg=[8.0, 8.2, 8.4],
        alt_rel_m=[10, 20, 30],
        aircraft_yaw_deg=[350.0, 10.0, 30.0],
        gimbal_pitch_deg=[-90, -90, -90],
        gimbal_yaw_deg=[179.0, -179.0, -177.0],
        gimbal_roll_deg=[0, 0, 0],
    )
    p = poses_at(log, np.array([0, S // 2, S, 3 * S // 2]), {})
    assert p.lat_deg == pytest.approx([47.0, 47.05, 47.1, 47.15])
    assert p.alt_rel_m == pytest.approx([10, 15, 20, 25])
    assert p.aircraft_yaw_deg == pytest.approx([-10.0, 0.0, 10.0, 20.0])
    assert np.abs(p.gimbal_yaw_deg[1]) == pytest.approx(180.0)
    assert np.all(p.flags == 0)


def test_gimbal_slerp_matches_scipy() -> None:
    ypr = np.array([[10.0, -30.0, 5.0], [80.0, -60.0, -10.0]])
    log = series(
        [0, 1],
        lat_deg=[1, 1],
        lon_deg=[2, 2],
        gimbal_yaw_deg=ypr[:, 0],
        gimbal_pitch_deg=ypr[:, 1],
        gimbal_roll_deg=ypr[:, 2],
    )
    t = np.array([0.25, 0.5, 0.9])
    p = poses_at(log, np.round(t * S).astype(np.int64), {})
    expected = Slerp([0, 1], Rotation.from_euler("ZYX", ypr, degrees=True))(t)
    got = Rotation.from_euler(
        "ZYX", np.column_stack([p.gimbal_yaw_deg, p.gimbal_pitch_deg, p.gimbal_roll_deg]), degrees=True
    )
    assert np.degrees((expected.inv() * got).magnitude()).max() < 1e-6
    # not the same as interpolating the angles one by one
    assert abs(p.gimbal_yaw_deg[1] - 45.0) > 0.5


def test_nadir_gimbal_keeps_its_angles() -> None:
    log = series(
        [0, 1],
        lat_deg=[1, 1],
        lon_deg=[2, 2],
        gimbal_yaw_deg=[30, 40],
        gimbal_pitch_deg=[-90, -90],
        gimbal_roll_deg=[0, 0],
    )
    p = poses_at(log, np.array([S // 2]), {})
    assert (p.gimbal_yaw_deg[0], p.gimbal_pitch_deg[0], p.gimbal_roll_deg[0]) == pytest.approx((35, -90, 0))


def test_long_gaps_are_not_filled() -> None:
    log = series(
        [0, 1, 5, 6], lat_deg=[1, 1, 2, 2], lon_deg=[2, 2, 3, 3], gimbal_pitch_deg=[-90, -90, -80, -80]
    )
    p = poses_at(log, np.array([S // 2, 3 * S, 11 * S // 2]), {"max_gap_s": 2.0})
    assert np.isfinite(p.lat_deg[[0, 2]]).all() and np.isnan(p.lat_deg[1])
    assert p.flags[1] & PoseFlag.GNSS_GAP and p.flags[1] & PoseFlag.ATTITUDE_GAP
    assert not p.flags[0] & (PoseFlag.GNSS_GAP | PoseFlag.ATTITUDE_GAP)
    p = poses_at(log, np.array([3 * S]), {"max_gap_s": 5.0})
    assert p.lat_deg[0] == pytest.approx(1.5) and not p.flags[0] & PoseFlag.GNSS_GAP


def test_gnss_dropout_at_start_inside_the_log() -> None:
    nan = float("nan")
    log = series([0, 1, 2, 3, 4, 5], lat_deg=[nan, nan, nan, nan, 1, 1], lon_deg=[nan, nan, nan, nan, 2, 2])
    p = poses_at(log, np.array([0, 4 * S]), {})
    assert np.isnan(p.lat_deg[0]) and p.flags[0] & PoseFlag.GNSS_GAP and not p.flags[0] & PoseFlag.OUTSIDE_LOG
    assert p.lat_deg[1] == 1
    no_fix = series([0, 1], lat_deg=[nan, nan], lon_deg=[nan, nan])
    p = poses_at(no_fix, np.array([0, 5 * S]), {}, check_gnss=False)
    assert p.flags[0] & PoseFlag.GNSS_GAP and p.flags[1] == PoseFlag.OUTSIDE_LOG


def test_outside_log_edge_hold_and_offset() -> None:
    log = series([1, 2, 3], lat_deg=[1, 2, 3], lon_deg=[1, 2, 3])
    t = np.array([0, 1, 3, 4, 5]) * S
    p = poses_at(log, t, {"edge_hold_s": 1.0})
    assert p.lat_deg[:4] == pytest.approx([1, 1, 3, 3]) and np.isnan(p.lat_deg[4])
    assert [bool(f & PoseFlag.OUTSIDE_LOG) for f in p.flags] == [False, False, False, False, True]
    p = poses_at(log, t, {"edge_hold_s": 0.0, "time_offset_s": -1.0})  # log time - 1 s = video time
    assert p.lat_deg[:3] == pytest.approx([1, 2, float("nan")], nan_ok=True)
    assert p.flags[2] & PoseFlag.OUTSIDE_LOG


def test_srt_last_cue_holds_until_its_end() -> None:
    log = PoseSeries.from_columns(
        np.array([0, S]), lat_deg=[1, 2], lon_deg=[1, 2], meta={"span_end_ns": 3 * S}
    )
    p = poses_at(log, np.array([S, 5 * S // 2, 7 * S // 2]), {"edge_hold_s": 0.0})
    assert p.lat_deg[:2] == pytest.approx([2, 2]) and np.isnan(p.lat_deg[2])


def test_gimbal_default_nadir_uses_aircraft_yaw_else_zero() -> None:
    log = series([0, 1], lat_deg=[1, 1], lon_deg=[2, 2], aircraft_yaw_deg=[90, 100])
    p = poses_at(log, np.array([S // 2]), {})
    assert (p.gimbal_pitch_deg[0], p.gimbal_yaw_deg[0], p.gimbal_roll_deg[0]) == (-90.0, 95.0, 0.0)
    assert p.flags[0] & PoseFlag.GIMBAL_ASSUMED
    p = poses_at(series([0, 1], lat_deg=[1, 1], lon_deg=[2, 2]), np.array([S // 2]), {})
    assert p.gimbal_yaw_deg[0] == 0.0
    p = poses_at(log, np.array([S // 2]), {"gimbal_default": {"pitch_deg": -45.0, "yaw_deg": 10.0}})
    assert (p.gimbal_pitch_deg[0], p.gimbal_yaw_deg[0]) == (-45.0, 10.0)
    with pytest.raises(ConfigError):
        poses_at(log, np.array([0]), {"gimbal_default": "forward"})


def test_body_frame_without_aircraft_attitude_is_flagged() -> None:
    log = PoseSeries.from_columns(
        np.array([0, S]), lat_deg=[1, 1], lon_deg=[2, 2], gimbal_pitch_deg=[-90, -90], gimbal_frame="body"
    )
    p = poses_at(log, np.array([0]), {})
    assert p.flags[0] & PoseFlag.AIRCRAFT_ATTITUDE_ASSUMED and p.gimbal_frame == "body"


def test_coverage_check() -> None:
    log = series([0, 41.2], lat_deg=[1, 1], lon_deg=[2, 2])
    with pytest.raises(TelemetryError) as err:
        coverage_check(log, 0, 60 * S, {"edge_hold_s": 0.0})
    assert err.value.location == "log.csv"
    assert "log samples span 0.0–41.2 s, video runs 0.0–60.0 s" in err.value.problem
    cover = coverage_check(log, 0, 60 * S, {"edge_hold_s": 0.0, "coverage": "skip"})
    assert cover.uncovered_s == ((41.2, 60.0),) and not cover.complete
    assert coverage_check(log, 0, 41 * S, {}).complete


def test_many_frames_in_one_call_equal_frame_by_frame() -> None:
    """The vectorised lookup over many frames gives what one call per frame gives (its speed is a benchmark's)."""
    n_log, n_frames = 20_000, 200_000
    t = np.arange(n_log) * (S // 10)
    rng = np.random.default_rng(1)
    log = PoseSeries.from_columns(
        t,
        lat_deg=47 + rng.random(n_log) * 1e-3,
        lon_deg=8 + rng.random(n_log) * 1e-3,
        alt_rel_m=rng.random(n_log),
        aircraft_yaw_deg=rng.uniform(-180, 180, n_log),
        gimbal_yaw_deg=rng.uniform(-180, 180, n_log),
        gimbal_pitch_deg=rng.uniform(-89, 0, n_log),
        gimbal_roll_deg=np.zeros(n_log),
    )
    frames = np.linspace(0, t[-1], n_frames).astype(np.int64)
    p = poses_at(log, frames, {})
    assert len(p) == n_frames and np.isfinite(p.gimbal_pitch_deg).all()
    for k in rng.choice(n_frames, 5, replace=False):
        one = poses_at(log, frames[k : k + 1], {})
        for name in ("lat_deg", "lon_deg", "alt_rel_m", "gimbal_pitch_deg", "gimbal_yaw_deg"):
            np.testing.assert_allclose(getattr(p, name)[k], getattr(one, name)[0], rtol=0, atol=1e-9)


def test_no_frame_with_a_position_is_refused() -> None:
    nan = float("nan")
    log = series(
        [0, 1, 2, 3, 4, 5, 6, 7],
        lat_deg=[1, 1, nan, nan, nan, nan, 1, 1],
        lon_deg=[2, 2, nan, nan, nan, nan, 2, 2],
        alt_rel_m=[10] * 8,
    )
    frames = np.arange(10) * S // 10  # a 0.9 s video at log time 2.5-3.4 s: inside the GNSS outage
    with pytest.raises(TelemetryError) as err:
        poses_at(log, frames, {"time_offset_s": -2.5})
    assert err.value.location == "log.csv"
    problem = err.value.problem
    assert problem.startswith("no valid GNSS position during the video (video 0.0–0.9 s, log time 2.5–3.4 s")
    assert "last before it at log time 1.0 s" in problem and "first after it at log time 6.0 s" in problem
    with pytest.raises(TelemetryError, match="no valid GNSS position during the video"):
        poses_at(log, frames + 60 * S, {})  # the video after the log: nothing to place either


def test_frames_without_a_position_are_counted_in_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    nan = float("nan")
    log = series([0, 1, 4, 5], lat_deg=[1, 1, nan, 1], lon_deg=[2, 2, nan, 2], alt_rel_m=[10] * 4)
    frames = np.arange(51) * S // 10  # 0-5 s at 10 Hz; the fixes at 1 s and 5 s are 4 s apart
    with caplog.at_level("WARNING", logger="analyzer.telemetry.interpolate"):
        p = poses_at(log, frames, {"max_gap_s": 2.0})
    n = int(np.sum(np.isnan(p.lat_deg)))
    assert n == 40  # 1.0-4.9 s (a frame at the fix before a long gap is not bridged either)
    assert f"log.csv: {n} of 51 frames (about 4.0 s of video, between 1.0 and 4.9 s)" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="analyzer.telemetry.interpolate"):
        poses_at(log, frames[:10], {"max_gap_s": 2.0})
    assert "GNSS" not in caplog.text


def test_coverage_message_states_the_sample_times_not_the_hold(tmp_path: Path) -> None:
    from analyzer.telemetry.srt import parse_srt

    path = tmp_path / "short.srt"  # last cue starts at 0.5 s and holds to 1.0 s
    path.write_text(
        "1\n00:00:00,000 --> 00:00:00,500\n[latitude: 47.0] [longitude: 8.0] [rel_alt: 50.0]\n\n"
        "2\n00:00:00,500 --> 00:00:01,000\n[latitude: 47.0] [longitude: 8.0] [rel_alt: 50.0]\n"
    )
    log = parse_srt(path)
    with pytest.raises(TelemetryError) as err:
        coverage_check(log, 0, 10 * S, {"edge_hold_s": 0.0})
    assert "log samples span 0.0–0.5 s (held to 0.0–1.0 s), video runs 0.0–10.0 s" in err.value.problem
    cover = coverage_check(log, 0, 10 * S, {"edge_hold_s": 0.0, "coverage": "skip"})
    assert (cover.log_start_s, cover.log_end_s) == (0.0, 0.5) and cover.uncovered_s == ((1.0, 10.0),)

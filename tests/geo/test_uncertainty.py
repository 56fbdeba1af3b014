"""Linearised geolocation covariance: shifts per error source, the track covariance and its 95 % ellipse."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analyzer.geo.camera import ENU_FROM_NED, FRD_FROM_CAM, CameraView, ypr_matrix
from analyzer.geo.uncertainty import (
    SOURCES,
    ErrorBudget,
    Ellipse95,
    ground_shifts,
    inside_95,
    observation_covariance,
    track_covariance,
    track_ellipse,
    view_columns,
)
from analyzer.records import Intrinsics

K = Intrinsics(640, 512, 600.0, 600.0, 320.0, 256.0)


def _view(pitch: float, yaw: float = 0.0, center=(0.0, 0.0, 50.0)) -> CameraView:
    return CameraView(K, ENU_FROM_NED @ ypr_matrix(yaw, pitch, 0.0) @ FRD_FROM_CAM, np.array(center))


def test_ellipse_axes_and_bearing_from_a_covariance() -> None:
    e = Ellipse95.of(np.diag([4.0, 1.0]))  # sigma 2 m east, 1 m north
    assert e.semi_major_m == pytest.approx(2.4477 * 2, rel=1e-3)
    assert e.semi_minor_m == pytest.approx(2.4477, rel=1e-3)
    assert e.orientation_deg == pytest.approx(90.0)
    ring = e.polygon_en(10.0, 20.0, vertices=8)
    assert ring.shape == (9, 2) and np.allclose(ring[0], ring[-1])
    assert np.max(np.abs(ring[:, 0] - 10.0)) == pytest.approx(e.semi_major_m)


def test_the_95_ellipse_holds_95_percent_of_normal_draws() -> None:
    cov = np.array([[2.0, 0.8], [0.8, 1.0]])
    draws = np.random.default_rng(0).multivariate_normal([0, 0], cov, 20_000)
    assert inside_95(draws, cov).mean() == pytest.approx(0.95, abs=0.006)


def test_shifts_match_the_geometry_at_nadir_and_oblique() -> None:
    budget = ErrorBudget(gnss_sigma_m=0.3, gnss_vertical_sigma_m=1.0, attitude_sigma_deg=1.0, dem_sigma_m=2.0)
    for pitch in (-90.0, -45.0):
        view = _view(pitch)
        target = view.pixels_to_ground_enu(np.array([[320.0, 256.0]]))
        s = ground_shifts(view.center_enu[None], target, view.rotation[None], np.array([600.0]), np.zeros((1, 3)),
                          budget)[0]
        assert np.allclose(s[:, SOURCES.index("gnss_east")], [0.3, 0.0], atol=1e-9)  # a shifted camera, same ray
        slant = np.linalg.norm(target[0] - view.center_enu)
        off_nadir = np.radians(90 + pitch)
        tilt = np.hypot(*s[:, SOURCES.index("attitude_pitch")])  # tilt about the camera's x: along the look
        assert tilt == pytest.approx(slant * np.radians(1.0) / np.cos(off_nadir), rel=0.01)
        up = np.hypot(*s[:, SOURCES.index("gnss_up")])
        assert up == pytest.approx(1.0 * np.tan(off_nadir), abs=1e-6)  # nadir: a height error moves nothing


def test_constant_biases_do_not_average_and_decorrelating_ones_do() -> None:
    shifts = np.zeros((50, 2, len(SOURCES)))
    shifts[:, 0, SOURCES.index("gnss_east")] = 0.5
    shifts[:, 1, SOURCES.index("attitude_pitch")] = 0.4
    t = np.arange(50) * 200_000_000  # 10 s
    pts = np.zeros((50, 2))
    fixed = track_covariance(shifts, pts, t, ErrorBudget(), 1.0)
    assert np.allclose(fixed, np.diag([0.25, 0.16]))
    avg = track_covariance(shifts, pts, t, ErrorBudget(attitude_correlation_s=1.0), 1.0)
    assert avg[0, 0] == pytest.approx(0.25) and avg[1, 1] == pytest.approx(0.16 / (1 + 9.8 / 2))


def test_a_track_ellipse_from_the_run_tables_stretches_along_the_oblique_look() -> None:
    views = [_view(-40.0, yaw=0.0, center=(0.0, -5.0 + 0.5 * i, 50.0)) for i in range(20)]
    cams = pd.DataFrame(
        np.array([v.center_enu for v in views]), columns=["east_m", "north_m", "up_m"]
    ).assign(**view_columns(views))
    ground = np.array([v.pixels_to_ground(np.array([[320.0, 300.0]]))[0] for v in views])
    obs = pd.DataFrame({"frame": np.arange(20), "x1": 310.0, "y1": 290.0, "x2": 330.0, "y2": 310.0})
    t = np.arange(20) * 100_000_000

    class Geo:
        gnss_sigma_m, gnss_vertical_sigma_m, attitude_sigma_deg = 0.1, 0.2, 0.5
        time_offset_sigma_s = lens_sigma_px = dem_sigma_m = gnss_correlation_s = attitude_correlation_s = 0.0
        independent_look_s = 1.0

    out = track_ellipse(obs, cams, ground, t, Geo, 9.9)
    assert out["uncertainty_95_m"] == out["ellipse_major_95_m"] > 1.5 * out["ellipse_minor_95_m"]
    assert min(out["ellipse_orientation_deg"], 180 - out["ellipse_orientation_deg"]) < 5  # along north (the look)
    legacy = track_ellipse(obs, cams[["east_m", "north_m", "up_m"]], ground, t, Geo, 9.9)
    assert legacy["uncertainty_95_m"] == 9.9 and np.isnan(legacy["ellipse_orientation_deg"])
    direct = observation_covariance(
        cams[["east_m", "north_m", "up_m"]].to_numpy(), cams.iloc[:, 3:].to_numpy(), np.full((20, 2), [320.0, 300.0]),
        ground, t, ErrorBudget.from_params(Geo), 1.0,
    )
    assert Ellipse95.of(direct).semi_major_m == pytest.approx(out["ellipse_major_95_m"])


def test_attitude_errors_are_errors_of_the_logged_angles() -> None:
    budget = ErrorBudget(gnss_sigma_m=0.0, gnss_vertical_sigma_m=0.0, attitude_sigma_deg=1.0)
    view = _view(-90.0)
    target = view.pixels_to_ground_enu(np.array([[320.0, 256.0]]))
    s = ground_shifts(view.center_enu[None], target, view.rotation[None], np.array([600.0]), np.zeros((1, 3)), budget)
    assert np.hypot(*s[0, :, SOURCES.index("attitude_yaw")]) < 1e-9  # the image centre at nadir: yaw turns in place
    assert np.hypot(*s[0, :, SOURCES.index("attitude_roll")]) < 1e-9  # and so does roll about the optical axis
    assert np.hypot(*s[0, :, SOURCES.index("attitude_pitch")]) == pytest.approx(50 * np.radians(1.0), rel=1e-3)


def test_a_place_averages_independent_parts_and_bounds_shared_ones() -> None:
    from analyzer.geo.uncertainty import place_covariance

    def place(weights, xy, cov, shared, rho=1.0):  # one shared group
        m = len(weights)
        return place_covariance(np.asarray(weights, float), xy, cov, shared[None], np.full((1, m, m), rho))

    cov = np.array([np.diag([1.0, 4.0]), np.diag([1.0, 4.0])])
    assert np.allclose(place([1.0], np.zeros((1, 2)), cov[:1], 0.25 * cov[:1]), cov[0])  # one member: its own
    xy = np.zeros((2, 2))
    assert np.allclose(place([1, 1], xy, cov, np.zeros_like(cov)), cov[0] / 2)  # independent: averaged
    assert np.allclose(place([1, 1], xy, cov, cov), cov[0])  # one shared bias: no averaging
    assert np.allclose(place([1, 1], xy, cov, cov, rho=np.eye(2)), cov[0] / 2)  # a bias decorrelated since
    # Any correlation of the shared parts: the bound holds in every direction (here fully correlated draws).
    rng = np.random.default_rng(1)
    shared = np.array([np.diag([1.0, 0.2]), np.array([[0.5, 0.3], [0.3, 0.9]])])
    z = rng.standard_normal((40_000, 2))
    draws = 0.25 * z @ np.linalg.cholesky(shared[0]).T + 0.75 * z @ np.linalg.cholesky(shared[1]).T
    bound = place([1.0, 3.0], xy, shared, shared)
    for u in np.array([[1, 0], [0, 1], [0.6, 0.8], [0.8, -0.6]]):
        assert np.var(draws @ u) <= u @ bound @ u + 1e-3
    near = place([1, 1], np.array([[-1.0, 0.0], [1.0, 0.0]]), cov, np.zeros_like(cov))
    assert np.allclose(near, cov[0] / 2)  # 1 m off, within their ellipses: their errors, already counted
    far = place([1, 1], np.array([[-4.0, 0.0], [4.0, 0.0]]), cov, np.zeros_like(cov))
    assert np.allclose(far, cov[0] / 2 + np.diag([16.0, 0.0]))  # 8 m apart: the model misses it, spread added


def test_shared_biases_decorrelate_with_the_time_between_tracks() -> None:
    from analyzer.geo.uncertainty import pair_correlation

    s, e = np.array([0, 10, 0]) * 10**9, np.array([5, 20, 5]) * 10**9
    rho = pair_correlation(s, e, np.array(["a", "a", "b"]), 5.0)
    assert rho[0, 1] == pytest.approx(np.exp(-1.0)) and rho[0, 0] == 1.0 and rho[0, 2] == 0.0
    assert np.all(pair_correlation(s, e, np.array(["a", "a", "b"]), 0.0) == 1.0)  # 0: never decorrelates


def test_a_candidate_merged_from_two_tracks_carries_the_place_ellipse() -> None:
    from analyzer.geo.uncertainty import SHARED_COLUMNS
    from analyzer.rank import place_estimate

    members = pd.DataFrame(
        {
            "video": ["v", "v"], "t_start_ns": [0, 60 * 10**9], "t_end_ns": [10**10, 70 * 10**9],
            "east_m": [0.0, 0.0], "north_m": [0.0, 0.0], "isotropic_95_m": [2.0, 2.0],
            "cov_ee_m2": [0.5, 0.5], "cov_en_m2": [0.0, 0.0], "cov_nn_m2": [0.2, 0.2],
            **dict.fromkeys(SHARED_COLUMNS, [0.0, 0.0]),
            "cov_fixed_nn_m2": [0.1, 0.1],  # never averages
            "cov_attitude_nn_m2": [0.1, 0.1],  # decorrelates in 5 s: 50 s apart, independent
            "gnss_correlation_s": [0.0, 0.0], "attitude_correlation_s": [5.0, 5.0],
        }
    )
    center, cov = place_estimate(members)
    assert np.allclose(center, 0.0) and np.allclose(cov, np.diag([0.25, 0.1 + 0.05]), atol=1e-6)
    legacy = place_estimate(members[["video", "t_start_ns", "t_end_ns", "east_m", "north_m", "isotropic_95_m"]])[1]
    assert np.allclose(legacy, (2.0 / 2.4477) ** 2 * np.eye(2), rtol=1e-4)  # no ellipses: the circles, shared

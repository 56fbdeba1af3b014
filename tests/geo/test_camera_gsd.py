"""ground_sample_distance_m casts its three corner sets at once on flat ground: the same bytes as one
pixels_to_ground call per corner set, with and without lens distortion, for any number of pixels."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from analyzer.cameras import resolve_camera
from analyzer.geo.camera import ENU_FROM_NED, FRD_FROM_CAM, CameraView, ypr_matrix


def _per_corner_set(view: CameraView, px: np.ndarray) -> np.ndarray:
    g0 = view.pixels_to_ground(px - 0.5)
    gx = view.pixels_to_ground(px + np.array([0.5, -0.5]))
    gy = view.pixels_to_ground(px + np.array([-0.5, 0.5]))
    ax, ay = gx - g0, gy - g0
    return np.sqrt(np.abs(ax[:, 0] * ay[:, 1] - ax[:, 1] * ay[:, 0]))


@pytest.mark.parametrize("distorted", [False, True])
def test_the_stacked_cast_gives_the_per_set_bytes(distorted: bool) -> None:
    rng = np.random.default_rng(3)
    intrinsics = resolve_camera("dji-h20t", 640, 512)
    intrinsics = dataclasses.replace(intrinsics, dist=(-0.3, 0.1, 0.001, -0.001, 0.0) if distorted else ())
    for _ in range(400):
        rotation = ENU_FROM_NED @ ypr_matrix(*rng.uniform([-180, -90, -5], [180, -20, 5])) @ FRD_FROM_CAM
        view = CameraView(intrinsics, rotation, [*rng.uniform(-500, 500, 2), rng.uniform(10, 150)], 1.5)
        px = rng.uniform([-50, -50], [690, 562], (int(rng.integers(1, 90)), 2))  # some beyond the horizon
        assert view.ground_sample_distance_m(px).tobytes() == _per_corner_set(view, px).tobytes()
    if not distorted:  # (OpenCV's undistortion takes no empty point set, in either version)
        assert view.ground_sample_distance_m(np.zeros((0, 2))).shape == (0,)

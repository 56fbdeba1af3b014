"""Camera model: pose -> rotation, pixel <-> ground plane, pose-to-pose homographies.

Frames (all right-handed):

* ``cam``: OpenCV camera frame, x right, y down, z along the optical axis.
* ``frd``: the gimbal's forward-right-down frame; the optical axis is forward.
* ``ned``: local north-east-down; ``enu``: local east-north-up (the package's metric frame).

The gimbal orientation is the aerospace yaw-pitch-roll sequence (z-y-x, intrinsic) from ``ned`` to ``frd``:
``R_ned_from_frd = Rz(yaw) @ Ry(pitch) @ Rx(roll)``, DJI's conventions (yaw clockwise from north, pitch -90
looks down; at nadir with yaw 0 the top of the image points north). Gimbal angles relative to the aircraft
(``gimbal_frame == "body"``) are composed with the aircraft attitude first.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from analyzer.records import CameraPose, Intrinsics

if TYPE_CHECKING:
    from analyzer.geo.terrain import TerrainGrid

# Columns are the images of cam x, y, z in frd: cam x (right) = frd y, cam y (down) = frd z, cam z = frd x.
FRD_FROM_CAM = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
UNDISTORT_ITERATIONS = 100
ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def ypr_matrix(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (degrees), mapping body/gimbal frd vectors into ned."""
    y, p, r = np.radians([yaw_deg, pitch_deg, roll_deg])
    cy, sy, cp, sp, cr, sr = np.cos(y), np.sin(y), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def rotation_enu_from_cam(pose: CameraPose) -> np.ndarray:
    """``(3, 3)`` rotation taking camera-frame vectors to ENU for this pose's gimbal orientation."""
    roll = pose.gimbal_roll_deg if np.isfinite(pose.gimbal_roll_deg) else 0.0
    r_ned_from_frd = ypr_matrix(pose.gimbal_yaw_deg, pose.gimbal_pitch_deg, roll)
    if pose.gimbal_frame == "body":
        a_roll = pose.aircraft_roll_deg if np.isfinite(pose.aircraft_roll_deg) else 0.0
        a_pitch = pose.aircraft_pitch_deg if np.isfinite(pose.aircraft_pitch_deg) else 0.0
        r_ned_from_frd = ypr_matrix(pose.aircraft_yaw_deg, a_pitch, a_roll) @ r_ned_from_frd
    return ENU_FROM_NED @ r_ned_from_frd @ FRD_FROM_CAM


def normalized_rays(px: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Pixel coordinates ``(N, 2)`` -> camera-frame ray directions ``(N, 3)`` (z = 1), undistorting if needed."""
    px = np.asarray(px, np.float64).reshape(-1, 2)
    if intrinsics.dist and any(intrinsics.dist):
        import cv2

        und = cv2.undistortPointsIter(  # iterated to convergence: strong thermal-lens distortion (k1 ~ -0.3)
            px.reshape(-1, 1, 2),
            intrinsics.matrix,
            np.asarray(intrinsics.dist, np.float64),
            None,
            None,
            (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, UNDISTORT_ITERATIONS, 1e-10),
        )
        xy = und.reshape(-1, 2)
    else:
        xy = np.empty_like(px)
        xy[:, 0] = (px[:, 0] - intrinsics.cx) / intrinsics.fx
        xy[:, 1] = (px[:, 1] - intrinsics.cy) / intrinsics.fy
    return np.column_stack([xy, np.ones(len(xy))])


class CameraView:
    """A camera at one instant: intrinsics, rotation ``R_enu_from_cam`` and centre ``C_enu`` (metres).

    ``ground_up_m`` is the height of the flat ground plane in the ENU frame (0 = take-off altitude); with a
    ``terrain`` grid (a DEM, :mod:`analyzer.geo.terrain`) rays meet the terrain instead, and the plane serves
    only the pose-to-pose homographies (camera-motion compensation needs a plane, not the exact ground).
    """

    __slots__ = ("intrinsics", "rotation", "center_enu", "ground_up_m", "terrain")

    def __init__(
        self,
        intrinsics: Intrinsics,
        rotation: np.ndarray,
        center_enu: np.ndarray,
        ground_up_m: float = 0.0,
        terrain: TerrainGrid | None = None,
    ):
        self.intrinsics = intrinsics
        self.rotation = np.asarray(rotation, np.float64)
        self.center_enu = np.asarray(center_enu, np.float64).reshape(3)
        self.ground_up_m = float(ground_up_m)
        self.terrain = terrain

    def pixels_to_ground(self, px: np.ndarray, above_ground_m: float = 0.0) -> np.ndarray:
        """Pixels ``(N, 2)`` -> points ``(N, 2)`` (east, north) in metres where each pixel's ray meets the
        surface ``above_ground_m`` over the ground; NaN where the ray misses (at or above the horizon, or off
        the terrain grid)."""
        return self.pixels_to_ground_enu(px, above_ground_m)[:, :2]

    def rays_enu(self, px: np.ndarray) -> np.ndarray:
        """Pixels ``(N, 2)`` -> their rays' directions ``(N, 3)`` in ENU (camera z = 1, lens undistorted)."""
        return normalized_rays(px, self.intrinsics) @ self.rotation.T

    def pixels_to_ground_enu(self, px: np.ndarray, above_ground_m: float = 0.0) -> np.ndarray:
        """Like :meth:`pixels_to_ground`, with the height: ENU points ``(N, 3)`` (up: of the ground point)."""
        rays = self.rays_enu(px)
        if self.terrain is not None:
            out = self.terrain.intersect(self.center_enu, rays, above_ground_m)
            out[:, 2] -= above_ground_m
            return out
        return self._plane_hits(rays, above_ground_m)

    def _plane_hits(self, rays: np.ndarray, above_ground_m: float) -> np.ndarray:
        """ENU rays ``(N, 3)`` from the centre -> where they meet the plane ``above_ground_m`` over the flat
        ground ``(N, 3)`` (up: the ground's), NaN rows where they miss; row by row independent."""
        dz = rays[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.ground_up_m + above_ground_m - self.center_enu[2]) / dz
        hit = np.isfinite(t) & (t > 0)
        out = np.column_stack([self.center_enu[:2] + rays[:, :2] * t[:, None], np.full(len(t), self.ground_up_m)])
        out[~hit] = np.nan
        return out

    def world_to_pixels(self, points_enu: np.ndarray) -> np.ndarray:
        """ENU points ``(N, 3)`` -> pixels ``(N, 2)`` (ideal pinhole); NaN for points behind the camera."""
        p = (np.asarray(points_enu, np.float64).reshape(-1, 3) - self.center_enu) @ self.rotation  # cam frame
        k = self.intrinsics
        with np.errstate(divide="ignore", invalid="ignore"):
            u = k.fx * p[:, 0] / p[:, 2] + k.cx
            v = k.fy * p[:, 1] / p[:, 2] + k.cy
        out = np.column_stack([u, v])
        out[p[:, 2] <= 1e-6] = np.nan
        return out

    def ground_to_pixels(self, ground_en: np.ndarray) -> np.ndarray:
        """Ground points ``(N, 2)`` (east, north) on the ground (the terrain where there is one) -> pixels."""
        g = np.asarray(ground_en, np.float64).reshape(-1, 2)
        up = np.full(len(g), self.ground_up_m)
        if self.terrain is not None:
            up = self.terrain.height_up_m(g[:, 0], g[:, 1])
        return self.world_to_pixels(np.column_stack([g, up]))

    def ground_homography(self) -> np.ndarray:
        """``(3, 3)`` homography mapping ground ``(east, north, 1)`` to homogeneous pixels (ideal pinhole)."""
        r_cam_from_enu = self.rotation.T
        offset = np.array([0.0, 0.0, self.ground_up_m]) - self.center_enu
        basis = np.column_stack([r_cam_from_enu[:, 0], r_cam_from_enu[:, 1], r_cam_from_enu @ offset])
        return self.intrinsics.matrix @ basis

    def ground_sample_distance_m(self, px: np.ndarray) -> np.ndarray:
        """Metres on the ground spanned by one pixel at each pixel ``(N, 2)``: sqrt of the pixel's ground area."""
        px = np.asarray(px, np.float64).reshape(-1, 2)
        corners = (px - 0.5, px + np.array([0.5, -0.5]), px + np.array([-0.5, 0.5]))
        if self.terrain is None:  # the three corner sets undistorted and intersected at once (row by row)
            n = len(px)
            cam = normalized_rays(np.concatenate(corners), self.intrinsics)
            # rotated set by set, each in its own array: BLAS's rounding may depend on the row count/alignment,
            # and these are the rays pixels_to_ground casts for each set
            rays = np.concatenate([cam[k * n : (k + 1) * n].copy() @ self.rotation.T for k in range(3)])
            g = self._plane_hits(rays, 0.0)[:, :2]
            g0, gx, gy = g[:n], g[n : 2 * n], g[2 * n :]
        else:  # the terrain march's step count depends on the batch's longest ray: one batch per corner set
            g0, gx, gy = (self.pixels_to_ground(c) for c in corners)
        ax, ay = gx - g0, gy - g0
        area = np.abs(ax[:, 0] * ay[:, 1] - ax[:, 1] * ay[:, 0])
        return np.sqrt(area)


def depression_sin(view: CameraView, px: np.ndarray) -> np.ndarray:
    """Sine of the angle below the horizon of the line of sight through each pixel ``(N, 2)`` (1 = straight down)."""
    rays_enu = normalized_rays(np.asarray(px, np.float64).reshape(-1, 2), view.intrinsics) @ view.rotation.T
    return np.clip(-rays_enu[:, 2] / np.linalg.norm(rays_enu, axis=1), 0.0, 1.0)


def slant_sample_distance_m(view: CameraView, px: np.ndarray) -> np.ndarray:
    """A pixel's size across the line of sight at the ground (m): the ground sample distance times
    sqrt(sin(depression)), what a standing person fills in an oblique view (equal to the GSD at nadir)."""
    return view.ground_sample_distance_m(px) * np.sqrt(depression_sin(view, px))


def frame_to_frame_homography(view_a: CameraView, view_b: CameraView) -> np.ndarray:
    """Homography mapping pixels of view A to pixels of view B for points on the ground plane."""
    h = view_b.ground_homography() @ np.linalg.inv(view_a.ground_homography())
    return h / h[2, 2]


def apply_homography(h: np.ndarray, px: np.ndarray) -> np.ndarray:
    """Apply a ``(3, 3)`` homography to points ``(N, 2)``."""
    px = np.asarray(px, np.float64).reshape(-1, 2)
    q = np.column_stack([px, np.ones(len(px))]) @ h.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, 2:3]

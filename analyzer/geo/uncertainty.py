"""Geolocation uncertainty per track and per place: a 2x2 (east, north) covariance and its 95 % ellipse.

Linearised error propagation. For every located frame of a track the ground point is recomputed with each error
source moved by +-1 sigma (a central numeric Jacobian, all frames at once): the aircraft position (GNSS east,
north, up), the camera attitude as errors of the logged angles (pitch: about the camera's x axis; yaw: about the
vertical; roll: about the optical axis), the time offset between video and log (the camera displaced along its
velocity), the lens (a residual pointing error of ``lens_sigma_px`` about the camera's x and y axes) and the
terrain height (``dem_sigma_m``). Each perturbed ray is intersected with the horizontal plane through the
frame's body point (the terrain's slope over a metre-scale shift is ignored: a linearisation at the point).

The track's fused point is a median over its frames; a source's bias term is the mean over the frames of
``J J^T`` (not ``J_mean J_mean^T``: passes from opposite sides would cancel there, their errors do not),
divided by ``1 + span / (2 correlation)`` for the sources that decorrelate (GNSS and attitude,
``*_correlation_s``; 0 = never). The bias terms are kept by group (:data:`SHARED_GROUPS`) because tracks of one
place share them; the frames' own scatter adds an independent term (the robust covariance of the points over
the number of independent looks). A place (:func:`place_covariance`) averages the independent terms and
correlates the shared ones by the time between its tracks. The 95 % ellipse has semi-axes
``sqrt(chi2_2(0.95) * lambda)`` (2.4477 sigma) along the covariance's eigenvectors; orientation is the major
axis' bearing from north, clockwise, in [0, 180).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

R95_PER_SIGMA = float(np.sqrt(-2.0 * np.log(0.05)))  # 2.4477: sqrt of chi-square(2 dof) at 0.95
CHI2_2_95 = -2.0 * float(np.log(0.05))  # 5.991
CHI2_2_99 = -2.0 * float(np.log(0.01))  # 9.210: a member outside its 99 % ellipse disagrees with the model
MAD_TO_SIGMA = 1.4826
SOURCES = (
    "gnss_east",
    "gnss_north",
    "gnss_up",
    "attitude_pitch",
    "attitude_yaw",
    "attitude_roll",
    "time_offset",
    "lens_x",
    "lens_y",
    "dem",
)
GNSS_SOURCES = (0, 1, 2)
ATTITUDE_SOURCES = (3, 4, 5)
# The shared (bias) part of a track's covariance, by how it decorrelates between tracks: "fixed" never does
# (time offset, lens, ground height), "gnss" and "attitude" with their correlation times (0 = never).
SHARED_GROUPS = ("fixed", "gnss", "attitude")
_GROUP_SOURCES = ((6, 7, 8, 9), GNSS_SOURCES, ATTITUDE_SOURCES)
ROTATION_COLUMNS = tuple(f"r{i}{j}" for i in range(3) for j in range(3))  # R_enu_from_cam, row-major


@dataclass(frozen=True)
class ErrorBudget:
    """1-sigma sizes of the error sources (``[geolocate]``'s keys of the same names)."""

    gnss_sigma_m: float = 0.5
    gnss_vertical_sigma_m: float = 1.0
    attitude_sigma_deg: float = 0.5
    time_offset_sigma_s: float = 0.0
    lens_sigma_px: float = 0.0
    dem_sigma_m: float = 0.0
    gnss_correlation_s: float = 0.0  # 0: the error never decorrelates within a track
    attitude_correlation_s: float = 0.0

    @classmethod
    def from_params(cls, geo: Any) -> ErrorBudget:
        return cls(**{name: float(getattr(geo, name)) for name in cls.__dataclass_fields__})

    def sigmas(self, focal_px: np.ndarray) -> np.ndarray:
        """``(K, S)`` the perturbation of each source (metres, radians, seconds) for frames of focal ``(K,)``."""
        k = len(focal_px)
        lens_rad = self.lens_sigma_px / np.maximum(np.asarray(focal_px, np.float64), 1e-9)
        att = np.radians(self.attitude_sigma_deg)
        fixed = [self.gnss_sigma_m, self.gnss_sigma_m, self.gnss_vertical_sigma_m, att, att, att]
        return np.column_stack(
            [np.full(k, s) for s in fixed] + [np.full(k, self.time_offset_sigma_s), lens_rad, lens_rad]
            + [np.full(k, self.dem_sigma_m)]
        )


@dataclass(frozen=True)
class Ellipse95:
    """A 95 % confidence ellipse: semi-axes (m) and the major axis' bearing (deg from north, clockwise)."""

    semi_major_m: float
    semi_minor_m: float
    orientation_deg: float

    @classmethod
    def of(cls, cov: np.ndarray) -> Ellipse95:
        cov = np.asarray(cov, np.float64).reshape(2, 2)
        if not np.isfinite(cov).all():
            return cls(float("nan"), float("nan"), float("nan"))
        vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
        vals = np.maximum(vals, 0.0)
        major = vecs[:, 1]  # (east, north) of the larger eigenvalue
        bearing = float(np.degrees(np.arctan2(major[0], major[1])) % 180.0)
        return cls(float(R95_PER_SIGMA * np.sqrt(vals[1])), float(R95_PER_SIGMA * np.sqrt(vals[0])), bearing)

    def polygon_en(self, east_m: float, north_m: float, vertices: int = 36) -> np.ndarray:
        """The ellipse as a closed ring ``(vertices + 1, 2)`` of (east, north) metres about its centre."""
        a = np.linspace(0.0, 2.0 * np.pi, vertices + 1)
        b = np.radians(self.orientation_deg)
        major = np.array([np.sin(b), np.cos(b)])
        minor = np.array([np.cos(b), -np.sin(b)])
        ring = np.outer(self.semi_major_m * np.cos(a), major) + np.outer(self.semi_minor_m * np.sin(a), minor)
        ring[-1] = ring[0]
        return ring + np.array([east_m, north_m])


def inside_95(offset_en: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Whether offsets ``(N, 2)`` from the estimate lie inside the 95 % ellipse of ``cov (2, 2)``."""
    d = np.asarray(offset_en, np.float64).reshape(-1, 2)
    m = np.einsum("ni,ij,nj->n", d, np.linalg.pinv(cov), d)
    return m <= CHI2_2_95


def _rotate(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: vectors ``(K, 3)`` rotated about unit ``axis (K, 3)`` by ``angle (K,)`` radians."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, axis=1, keepdims=True) * (1 - c)


def _plane_hit(centers: np.ndarray, rays: np.ndarray, up: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (up - centers[:, 2]) / rays[:, 2]
    t = np.where(t > 0, t, np.nan)
    return centers[:, :2] + rays[:, :2] * t[:, None]


def ground_shifts(
    cams: np.ndarray,
    targets: np.ndarray,
    rotations: np.ndarray,
    focal_px: np.ndarray,
    velocity: np.ndarray,
    budget: ErrorBudget,
) -> np.ndarray:
    """``(K, 2, S)``: the ground shift (east, north) a 1-sigma error of each of :data:`SOURCES` makes.

    ``cams (K, 3)`` camera centres, ``targets (K, 3)`` the located body points (ENU), ``rotations (K, 3, 3)``
    ``R_enu_from_cam``, ``focal_px (K,)``, ``velocity (K, 3)`` of the camera (m/s).
    """
    k = len(cams)
    sig = budget.sigmas(focal_px)
    rays = targets - cams
    up = targets[:, 2]
    # The log's attitude error is an error of its angles: pitch tilts about the camera's x (right) axis, yaw turns
    # about the vertical, roll about the optical axis (z). Near nadir a yaw error moves the ground point little;
    # a rotation about the camera's y axis (a pan, range x angle across the look) is no error a log's angles make.
    vertical = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (k, 3))
    axes = [rotations[:, :, 0], vertical, rotations[:, :, 2]]
    lens_axes = [rotations[:, :, 0], rotations[:, :, 1]]
    out = np.zeros((k, 2, len(SOURCES)))
    for s in range(len(SOURCES)):
        hits = []
        for sign in (1.0, -1.0):
            delta = sign * sig[:, s]
            c, r, u = cams, rays, up
            if s < 3:
                c = cams + np.eye(3)[s] * delta[:, None]
            elif s < 6:
                r = _rotate(rays, axes[s - 3], delta)
            elif s == 6:
                c = cams + velocity * delta[:, None]
            elif s < 9:
                r = _rotate(rays, lens_axes[s - 7], delta)
            else:
                u = up + delta
            hits.append(_plane_hit(c, r, u))
        out[:, :, s] = 0.5 * (hits[0] - hits[1])
    return out


def covariance_parts(
    shifts: np.ndarray, points_en: np.ndarray, t_ns: np.ndarray, budget: ErrorBudget, independent_look_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(shared (G, 2, 2), independent (2, 2))``: the parts of the covariance of a track's fused (median) point,
    from its frames' ``shifts (K, 2, S)``, per-frame points ``(K, 2)`` and times ``(K,)``.

    ``shared`` is the bias term of each of :data:`SHARED_GROUPS` (errors the track's frames have in common,
    which other tracks of the same place may share too); ``independent`` is the frames' own scatter over the
    number of independent looks (it averages out over tracks)."""
    ok = np.isfinite(shifts).all(axis=(1, 2)) & np.isfinite(points_en).all(axis=1)
    if not ok.any():
        return np.full((len(SHARED_GROUPS), 2, 2), np.nan), np.full((2, 2), np.nan)
    shifts, pts, t = shifts[ok], points_en[ok], np.asarray(t_ns, np.float64)[ok]
    span_s = float(t.max() - t.min()) / 1e9
    n_eff = np.ones(len(SOURCES))
    for group, tau in ((GNSS_SOURCES, budget.gnss_correlation_s), (ATTITUDE_SOURCES, budget.attitude_correlation_s)):
        if tau > 0:
            n_eff[list(group)] = 1.0 + span_s / (2.0 * tau)  # the mean of an OU process over T >> tau
    # The mean over frames of each frame's J J^T, not J_mean J_mean^T: passes that look from opposite sides
    # would cancel in J_mean, while their errors (minutes apart) do not.
    per_source = np.einsum("kis,kjs->sij", shifts / n_eff, shifts) / len(shifts)
    shared = np.stack([per_source[list(g)].sum(axis=0) for g in _GROUP_SOURCES])
    independent = np.zeros((2, 2))
    if len(pts) >= 2:
        center = np.median(pts, axis=0)
        sd = MAD_TO_SIGMA * np.median(np.abs(pts - center), axis=0)
        corr = np.corrcoef(pts.T) if np.all(np.std(pts, axis=0) > 0) else np.eye(2)
        looks = max(1, len(np.unique(np.floor((t - t.min()) / max(independent_look_s * 1e9, 1.0)))))
        independent = (np.outer(sd, sd) * np.nan_to_num(corr)) / looks
    return shared, independent


def track_covariance(
    shifts: np.ndarray, points_en: np.ndarray, t_ns: np.ndarray, budget: ErrorBudget, independent_look_s: float
) -> np.ndarray:
    """The ``(2, 2)`` covariance of a track's fused point: the sum of :func:`covariance_parts`."""
    shared, independent = covariance_parts(shifts, points_en, t_ns, budget, independent_look_s)
    return shared.sum(axis=0) + independent


NADIR_RAY_HORIZONTAL = 0.02  # rays closer to straight down (~1 deg) take the track's median body-point height
INTRINSIC_COLUMNS = ("fx_px", "fy_px", "cx_px", "cy_px")


def view_columns(views: list[Any]) -> dict[str, np.ndarray]:
    """Per frame, the camera's rotation (:data:`ROTATION_COLUMNS`) and pinhole intrinsics
    (:data:`INTRINSIC_COLUMNS`), NaN where there is no view: what :func:`observation_covariance` reads back."""
    n = len(views)
    cols = np.full((n, 13), np.nan)
    for i, v in enumerate(views):
        if v is not None:
            k = v.intrinsics
            cols[i, :9] = v.rotation.ravel()
            cols[i, 9:] = (k.fx, k.fy, k.cx, k.cy)
    return {name: cols[:, i] for i, name in enumerate(ROTATION_COLUMNS + INTRINSIC_COLUMNS)}


def observation_covariance_parts(
    cams: np.ndarray,
    view_cols: np.ndarray,
    centers_px: np.ndarray,
    ground_en: np.ndarray,
    t_ns: np.ndarray,
    budget: ErrorBudget,
    independent_look_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``(shared (G, 2, 2), independent)`` parts (:func:`covariance_parts`) of one track's covariance from
    its frames: cameras ``(K, 3)``, :func:`view_columns` rows ``(K, 13)``, box centres ``(K, 2)`` px, located
    points ``(K, 2)``, times ``(K,)``. The body point's height is where the pixel's (pinhole) ray reaches the
    located point, so flat ground and a DEM are treated alike."""
    rotations = view_cols[:, :9].reshape(-1, 3, 3)
    fx, fy, cx, cy = view_cols[:, 9:].T
    cam_rays = np.column_stack([(centers_px[:, 0] - cx) / fx, (centers_px[:, 1] - cy) / fy, np.ones(len(fx))])
    rays = np.einsum("kij,kj->ki", rotations, cam_rays)
    horiz = np.sum(rays[:, :2] ** 2, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        reach = np.sum((ground_en - cams[:, :2]) * rays[:, :2], axis=1) / horiz
    height = cams[:, 2] + reach * rays[:, 2]
    height[horiz < NADIR_RAY_HORIZONTAL**2] = np.nan  # straight down: the height is not in the geometry
    fill = np.nanmedian(height) if np.isfinite(height).any() else 0.0
    targets = np.column_stack([ground_en, np.where(np.isfinite(height), height, fill)])
    t = np.asarray(t_ns, np.float64) / 1e9
    velocity = np.zeros_like(cams)
    if len(t) > 1 and np.all(np.diff(t) > 0):
        velocity = np.gradient(cams, t, axis=0)
    shifts = ground_shifts(cams, targets, rotations, 0.5 * (fx + fy), velocity, budget)
    return covariance_parts(shifts, ground_en, t_ns, budget, independent_look_s)


def observation_covariance(*args: Any) -> np.ndarray:
    """The covariance of one track (:func:`observation_covariance_parts`' arguments): shared + independent."""
    shared, independent = observation_covariance_parts(*args)
    return shared.sum(axis=0) + independent


_COV_PARTS = ("ee", "en", "nn")
SHARED_COLUMNS = tuple(f"cov_{g}_{c}_m2" for g in SHARED_GROUPS for c in _COV_PARTS)  # covariance_parts' shared
ELLIPSE_COLUMNS = (
    "ellipse_major_95_m",
    "ellipse_minor_95_m",
    "ellipse_orientation_deg",
    "cov_ee_m2",
    "cov_en_m2",
    "cov_nn_m2",
    *SHARED_COLUMNS,
    "gnss_correlation_s",  # the budget's, with which the shared gnss/attitude parts decorrelate between tracks
    "attitude_correlation_s",
)


def covariance_matrices(table: Any, prefix: str) -> np.ndarray:
    """``(N, 2, 2)`` covariances from a table's ``<prefix>_ee_m2``, ``_en_m2``, ``_nn_m2`` columns."""
    ee, en, nn = (np.asarray(table[f"{prefix}_{c}_m2"], np.float64) for c in _COV_PARTS)
    return np.stack([np.stack([ee, en], axis=-1), np.stack([en, nn], axis=-1)], axis=-2)


def pair_correlation(t_start_ns: np.ndarray, t_end_ns: np.ndarray, video: np.ndarray, tau_s: float) -> np.ndarray:
    """``(M, M)`` correlation of a decorrelating (Ornstein-Uhlenbeck) bias between tracks' spans:
    ``exp(-gap / tau)`` with the time between the spans (0 where they overlap); 1 everywhere for ``tau`` 0
    (a bias that never decorrelates); 0 between different videos when ``tau`` > 0 (their clocks are not one)."""
    m = len(t_start_ns)
    if tau_s <= 0:
        return np.ones((m, m))
    s, e = np.asarray(t_start_ns, np.float64), np.asarray(t_end_ns, np.float64)
    gap = np.maximum(0.0, np.maximum(s[:, None], s[None, :]) - np.minimum(e[:, None], e[None, :])) / 1e9
    video = np.asarray(video)
    return np.where(video[:, None] == video[None, :], np.exp(-gap / tau_s), 0.0)


def place_covariance(
    weights: np.ndarray, xy: np.ndarray, cov: np.ndarray, shared: np.ndarray, rho: np.ndarray
) -> np.ndarray:
    """The ``(2, 2)`` covariance of a place: the mean of its member tracks' points ``xy (M, 2)`` with weights
    ``(M,)``, from their covariances ``cov (M, 2, 2)``, the shared parts ``shared (G, M, 2, 2)`` of each and the
    correlation ``rho (G, M, M)`` of each shared part between members (:func:`pair_correlation`).

    With normalised weights ``a``, the independent parts (``cov - sum_g shared_g``) average as in any weighted
    mean, ``sum a_i^2 C_i``. The cross-covariance of two members' shared parts is unknown beyond their
    correlation; it is taken as ``rho_ij (S_i + S_j) / 2``: the members' own for ``i = j``, nothing between
    independent ones, and for ``rho = 1`` (one bias: fragments of one sighting, or a bias that never averages)
    ``sum a_i S_i``, which bounds the mean's variance in every direction whatever the members' bias directions
    (``var(u . sum a_i e_i) <= (sum a_i sd_i(u))^2 <= sum a_i var_i(u)``).

    The members' scatter about the place is what these errors make, so it is not added again (on the
    calibration benchmark it pushed the places to 100 %) -- unless a member lies outside its own 99 % ellipse
    about the place (``cov_i`` + the place's): then the members disagree by more than the model explains (a
    group, a mislocated fragment) and their population covariance is added, widening the place."""
    w = np.asarray(weights, np.float64)
    a = w / w.sum()
    out = np.einsum("m,mij->ij", a**2, cov - shared.sum(axis=0))
    for s_g, r_g in zip(shared, rho, strict=True):
        pair = a[:, None] * a[None, :] * r_g  # (M, M) weights of (S_i + S_j) / 2
        out = out + np.einsum("m,mij->ij", pair.sum(axis=1), s_g)  # symmetric: the two halves are equal
    xy = np.asarray(xy, np.float64)
    if len(xy) > 1:
        d = xy - a @ xy
        m2 = np.einsum("mi,mij,mj->m", d, np.linalg.pinv(cov + out), d)
        if np.any(m2 > CHI2_2_99):
            out = out + np.cov(xy.T, bias=True)
    return out


def track_ellipse(
    obs: Any, cameras: Any, ground_en: np.ndarray, t_ns: np.ndarray, geo: Any, fallback_r95_m: float
) -> dict[str, float]:
    """A track's ``uncertainty_95_m`` (the ellipse's semi-major axis) and :data:`ELLIPSE_COLUMNS`.

    ``obs``: the track's rows of tracks.parquet (box ``x1..y2``, ``frame``); ``cameras``: its video's
    frame-indexed camera table (east_m, north_m, up_m and :func:`view_columns`). Without the view columns
    (a table from elsewhere), the isotropic ``fallback_r95_m`` stands, as a circle.
    """
    names = ROTATION_COLUMNS + INTRINSIC_COLUMNS
    nan = float("nan")
    circle = {"uncertainty_95_m": fallback_r95_m} | dict.fromkeys(ELLIPSE_COLUMNS, nan)
    if not np.isfinite(fallback_r95_m) or not set(names) <= set(cameras.columns):
        if np.isfinite(fallback_r95_m):
            circle |= {"ellipse_major_95_m": fallback_r95_m, "ellipse_minor_95_m": fallback_r95_m}
        return circle
    rows = cameras.reindex(obs["frame"].to_numpy())
    cams = rows[["east_m", "north_m", "up_m"]].to_numpy(np.float64)
    cols = rows[list(names)].to_numpy(np.float64)
    box = obs[["x1", "y1", "x2", "y2"]].to_numpy(np.float64)
    centers = 0.5 * (box[:, :2] + box[:, 2:])
    ok = np.isfinite(cams).all(axis=1) & np.isfinite(cols).all(axis=1) & np.isfinite(ground_en).all(axis=1)
    if ok.sum() < 1:
        return circle
    budget = ErrorBudget.from_params(geo)
    shared, independent = observation_covariance_parts(
        cams[ok], cols[ok], centers[ok], ground_en[ok], t_ns[ok], budget, geo.independent_look_s
    )
    cov = shared.sum(axis=0) + independent
    e = Ellipse95.of(cov)
    if not np.isfinite(e.semi_major_m):
        return circle
    return {
        "uncertainty_95_m": e.semi_major_m,
        "ellipse_major_95_m": e.semi_major_m,
        "ellipse_minor_95_m": e.semi_minor_m,
        "ellipse_orientation_deg": e.orientation_deg,
        "cov_ee_m2": float(cov[0, 0]),
        "cov_en_m2": float(cov[0, 1]),
        "cov_nn_m2": float(cov[1, 1]),
        **dict(zip(SHARED_COLUMNS, shared[:, [0, 0, 1], [0, 1, 1]].ravel().tolist(), strict=True)),
        "gnss_correlation_s": budget.gnss_correlation_s,
        "attitude_correlation_s": budget.attitude_correlation_s,
    }

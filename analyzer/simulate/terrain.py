"""Thermal radiance rasters of the ground and of tree crowns, in 8-bit sensor levels before the sensor model.

A raster's pixel ``(col, row)`` centre lies at ``east = east0_m + col * gsd_m``, ``north = north0_m - row *
gsd_m`` (north up), so :meth:`Raster.enu_from_px` is the affine that, composed with
``CameraView.ground_homography``, maps raster pixels to image pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

# radiance levels (8-bit, before AGC/noise) of the surface types
MEADOW_LEVEL = 84.0
MEADOW_LARGE_SCALE_M, MEADOW_LARGE_AMPLITUDE = 40.0, 3.0  # slow warm/cool undulation
MEADOW_SMALL_SCALE_M, MEADOW_SMALL_AMPLITUDE = 8.0, 1.2
MEADOW_GRASS_AMPLITUDE = 0.25  # almost no texture: image-based motion estimation has nothing to hold on to
SNOW_LEVEL, SNOW_SCALE_M, SNOW_THRESHOLD = 58.0, 25.0, 1.0
SCREE_LEVEL, SCREE_SCALE_M, SCREE_THRESHOLD = 96.0, 20.0, 1.2
SCREE_STONE_SCALE_M, SCREE_STONE_AMPLITUDE = 0.25, 9.0
SCREE_BLOCK_SCALE_M, SCREE_BLOCK_AMPLITUDE = 1.0, 4.0
PATH_WIDTH_M, PATH_CONTRAST, PATH_TEXTURE = 1.2, 7.0, 2.0
EDGE_FEATHER_M = 0.8  # transition width between surface types
CROWN_LEVEL_RANGE = (118.0, 140.0)  # sun-heated foliage
CROWN_TEXTURE_SCALE_M, CROWN_TEXTURE_AMPLITUDE = 0.3, 6.0
CROWN_GAP_SCALE_M = 0.4  # foliage gaps through which the ground shows
CROWN_SHADOW_CONTRAST = 6.0  # the ground under a crown is cooler
MEASURED_PATCH_SCALE_M = 12.0  # measured texture: patches of one roughness ...
MEASURED_GRAIN_SCALE_M = 0.25  # ... of grain this fine
MEASURED_TILE_FACTOR = 1.0  # unit grain noise -> robust std in a person-size tile (calibrated in tests)
MEASURED_SURROUND_SCALE_M = 1.0  # surround texture: correlated over a few person sizes (0.5-1.7 m) ...
MEASURED_SURROUND_FACTOR = 1.5  # ... unit noise x this -> the ring's robust std (calibrated in tests)
TERRAIN_HILLS = 6
TERRAIN_HILL_SIGMA_FRACTION = (0.15, 0.4)  # of the surveyed area's shorter side
SUN_SHADOW_OFFSET_PER_M = (-0.35, 0.25)  # shadow displacement (east, north) per metre of crown height


@dataclass(frozen=True)
class Raster:
    """A north-up raster over the ENU plane: ``image`` (rows, cols) float32, optional ``alpha`` in 0..1."""

    image: np.ndarray
    east0_m: float
    north0_m: float
    gsd_m: float
    alpha: np.ndarray | None = None

    @property
    def enu_from_px(self) -> np.ndarray:
        g = self.gsd_m
        return np.array([[g, 0.0, self.east0_m], [0.0, -g, self.north0_m], [0.0, 0.0, 1.0]])

    def px_of(self, east_m: float, north_m: float) -> tuple[float, float]:
        return (east_m - self.east0_m) / self.gsd_m, (self.north0_m - north_m) / self.gsd_m


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], scale_px: float) -> np.ndarray:
    """Unit-variance Gaussian random field, ``shape`` float32, correlated over about ``scale_px`` pixels."""
    rows, cols = shape
    if scale_px <= 1.0:
        return rng.standard_normal(shape, dtype=np.float32)
    low = rng.standard_normal(
        (int(math.ceil(rows / scale_px)) + 3, int(math.ceil(cols / scale_px)) + 3), dtype=np.float32
    )
    low = np.asarray(cv2.GaussianBlur(low, (0, 0), 0.7), np.float32)
    # resize so that a low-res cell spans scale_px pixels, then crop: the scale is independent of shape
    big = cv2.resize(
        low, (int(low.shape[1] * scale_px), int(low.shape[0] * scale_px)), interpolation=cv2.INTER_CUBIC
    )
    out = big[:rows, :cols]
    std = float(out.std())
    return (out - float(out.mean())) / (std if std > 0 else 1.0)


def _feathered(mask: np.ndarray, feather_px: float) -> np.ndarray:
    m = mask.astype(np.float32)
    if feather_px > 0.5:
        m = np.asarray(cv2.GaussianBlur(m, (0, 0), feather_px / 2), np.float32)
    return m


def make_ground(
    rng: np.random.Generator,
    bounds_en: tuple[float, float, float, float],
    gsd_m: float,
    n_paths: int,
    texture_gain: float = 1.0,
) -> Raster:
    """The ground radiance over ``bounds_en = (east_min, north_min, east_max, north_max)``.

    Mostly smooth meadow with cold snow fields, textured scree patches and trampled paths; every texture
    amplitude times ``texture_gain``.
    """
    g = float(texture_gain)
    e_min, n_min, e_max, n_max = bounds_en
    cols = int(math.ceil((e_max - e_min) / gsd_m)) + 1
    rows = int(math.ceil((n_max - n_min) / gsd_m)) + 1
    shape = (rows, cols)
    m = 1.0 / gsd_m  # px per metre
    feather = EDGE_FEATHER_M * m

    ground = np.full(shape, MEADOW_LEVEL, np.float32)
    ground += (MEADOW_LARGE_AMPLITUDE * g) * smooth_noise(rng, shape, MEADOW_LARGE_SCALE_M * m)
    ground += (MEADOW_SMALL_AMPLITUDE * g) * smooth_noise(rng, shape, MEADOW_SMALL_SCALE_M * m)
    ground += (MEADOW_GRASS_AMPLITUDE * g) * rng.standard_normal(shape, dtype=np.float32)

    snow = _feathered(smooth_noise(rng, shape, SNOW_SCALE_M * m) > SNOW_THRESHOLD, feather)
    ground += snow * (SNOW_LEVEL - ground)
    del snow

    scree = _feathered(smooth_noise(rng, shape, SCREE_SCALE_M * m) > SCREE_THRESHOLD, feather)
    stones = SCREE_LEVEL + (SCREE_STONE_AMPLITUDE * g) * smooth_noise(rng, shape, SCREE_STONE_SCALE_M * m)
    stones += (SCREE_BLOCK_AMPLITUDE * g) * smooth_noise(rng, shape, SCREE_BLOCK_SCALE_M * m)
    ground += scree * (stones - ground)
    del scree, stones

    if n_paths:
        path_mask = np.zeros(shape, np.uint8)
        for _ in range(n_paths):
            pts = _wandering_line(rng, shape)
            cv2.polylines(path_mask, [pts], False, 255, max(1, int(round(PATH_WIDTH_M * m))), cv2.LINE_AA)
        path = _feathered(path_mask > 127, feather / 2)
        texture = (PATH_TEXTURE * g) * smooth_noise(rng, shape, 0.15 * m)
        ground += path * (PATH_CONTRAST + texture)
    return Raster(ground, e_min, n_max, gsd_m)


def add_measured_texture(
    rng: np.random.Generator, ground: Raster, gain: float, daylight: str = "all", surround_gain: float = 0.0
) -> None:
    """Add texture at person scale whose local robust std follows HIT-UAV's background texture, in place.

    A smooth field over ``MEASURED_PATCH_SCALE_M`` chooses each patch's rank in the measured distribution
    (``measured.TEXTURE_KEY``, of the HIT-UAV bin ``daylight``), which scales fine noise correlated over
    ``MEASURED_GRAIN_SCALE_M``. With ``surround_gain`` > 0, texture correlated over ``MEASURED_SURROUND_SCALE_M``
    (a few person sizes) is added too, its amplitude at the same rank of the measured ring std around persons
    (``measured.RING_STD_KEY``) less the grain's share: in real frames the ground 1-2 person sizes away varies
    about three times as much as within a person-size tile. Its noise comes from a child generator, so every
    other draw of ``rng`` (and with it the layout and the persons) is the same with or without it.
    """
    from scipy.special import ndtr

    from analyzer.simulate import measured

    m = 1.0 / ground.gsd_m
    shape = ground.image.shape
    surround_rng = rng.spawn(1)[0] if surround_gain > 0 else None
    ranks = ndtr(smooth_noise(rng, shape, MEASURED_PATCH_SCALE_M * m))
    sigma = measured.to_distribution(measured.TEXTURE_KEY, ranks, daylight)
    if surround_rng is not None:
        ring = measured.to_distribution(measured.RING_STD_KEY, ranks, daylight)
        amplitude = np.sqrt(np.maximum(ring**2 - sigma**2, 0.0)) * np.float32(surround_gain * MEASURED_SURROUND_FACTOR)
        ground.image[...] += amplitude * smooth_noise(surround_rng, shape, MEASURED_SURROUND_SCALE_M * m)
        del amplitude, ring
    sigma *= np.float32(gain * MEASURED_TILE_FACTOR)
    ground.image[...] += sigma * smooth_noise(rng, shape, MEASURED_GRAIN_SCALE_M * m)


@dataclass(frozen=True)
class Terrain:
    """Smooth hills: ``up_m = scale * (sum_k a_k exp(-r_k^2 / 2 s_k^2) - value at the origin)``.

    Analytic, so heights are defined everywhere; :meth:`dem` samples it on a raster (the truth DEM and the
    renderer's lookup table). The take-off point (the ENU origin) is at height 0.
    """

    centers_en: np.ndarray  # (K, 2)
    sigmas_m: np.ndarray  # (K,)
    amplitudes: np.ndarray  # (K,)
    offset: float  # the hill sum at the origin
    scale: float  # metres per unit of the hill sum

    def up_m(self, east_m: np.ndarray, north_m: np.ndarray) -> np.ndarray:
        e = np.asarray(east_m, np.float64)[..., None]
        n = np.asarray(north_m, np.float64)[..., None]
        r2 = (e - self.centers_en[:, 0]) ** 2 + (n - self.centers_en[:, 1]) ** 2
        hills = (self.amplitudes * np.exp(-0.5 * r2 / self.sigmas_m**2)).sum(axis=-1)
        return self.scale * (hills - self.offset)

    @property
    def lowest_up_m(self) -> float:
        """A bound on the lowest height anywhere (the hill sum is >= 0)."""
        return -self.scale * self.offset

    def dem(self, bounds_en: tuple[float, float, float, float], gsd_m: float) -> Raster:
        e_min, n_min, e_max, n_max = bounds_en
        cols = int(math.ceil((e_max - e_min) / gsd_m)) + 1
        rows = int(math.ceil((n_max - n_min) / gsd_m)) + 1
        east = e_min + gsd_m * np.arange(cols)
        heights = np.empty((rows, cols), np.float32)
        for r in range(rows):  # row by row: (cols, K) at a time
            heights[r] = self.up_m(east, np.full(cols, n_max - r * gsd_m))
        return Raster(heights, e_min, n_max, gsd_m)


def make_terrain(
    rng: np.random.Generator, bounds_en: tuple[float, float, float, float], relief_m: float
) -> Terrain:
    """Hills over ``bounds_en`` whose heights there span ``relief_m`` (max - min on a coarse grid)."""
    e_min, n_min, e_max, n_max = bounds_en
    side = min(e_max - e_min, n_max - n_min)
    k = TERRAIN_HILLS
    centers = np.column_stack([rng.uniform(e_min, e_max, k), rng.uniform(n_min, n_max, k)])
    sigmas = rng.uniform(*TERRAIN_HILL_SIGMA_FRACTION, k) * max(side, 1.0)
    amplitudes = rng.uniform(0.3, 1.0, k)
    unit = Terrain(centers, sigmas, amplitudes, 0.0, 1.0)
    offset = float(unit.up_m(np.zeros(1), np.zeros(1))[0])
    grid = unit.dem(bounds_en, max(e_max - e_min, n_max - n_min) / 100.0).image
    span = float(grid.max() - grid.min())
    return Terrain(centers, sigmas, amplitudes, offset, relief_m / span if span > 0 else 0.0)


def _wandering_line(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """A gently curving polyline across the raster, ``(K, 1, 2)`` int32 px."""
    rows, cols = shape
    if rng.random() < 0.5:
        start, heading = np.array([0.0, rng.uniform(0, rows)]), rng.uniform(-0.5, 0.5)
    else:
        start, heading = np.array([rng.uniform(0, cols), 0.0]), math.pi / 2 + rng.uniform(-0.5, 0.5)
    step = max(rows, cols) / 200.0
    pts = [start]
    for _ in range(400):
        heading += rng.normal(0.0, 0.06)
        nxt = pts[-1] + step * np.array([math.cos(heading), math.sin(heading)])
        pts.append(nxt)
        if not (-step <= nxt[0] <= cols + step and -step <= nxt[1] <= rows + step):
            break
    return np.round(np.array(pts)).astype(np.int32).reshape(-1, 1, 2)


def make_crown(
    rng: np.random.Generator, center_en: tuple[float, float], radius_m: float, gsd_m: float
) -> Raster:
    """A sun-heated tree crown: a lumpy disc of warm foliage with gaps (alpha < 1) and a soft edge."""
    half_px = int(math.ceil(radius_m * 1.3 / gsd_m)) + 2
    size = 2 * half_px + 1
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    xx -= half_px
    yy -= half_px
    mask = np.zeros((size, size), np.float32)
    n_lobes = int(rng.integers(3, 7))
    for k in range(n_lobes):
        if k == 0:
            ox, oy, r = 0.0, 0.0, radius_m * 0.75
        else:
            ang = rng.uniform(0, 2 * math.pi)
            dist = rng.uniform(0.2, 0.5) * radius_m
            ox, oy, r = dist * math.cos(ang), dist * math.sin(ang), radius_m * rng.uniform(0.4, 0.55)
        d = np.hypot(xx - ox / gsd_m, yy - oy / gsd_m)
        mask = np.maximum(mask, (d < r / gsd_m).astype(np.float32))
    mask = np.asarray(cv2.GaussianBlur(mask, (0, 0), 0.25 / gsd_m), np.float32)
    gaps = smooth_noise(rng, mask.shape, CROWN_GAP_SCALE_M / gsd_m)
    alpha = np.clip(mask * (0.95 + 0.35 * gaps), 0.0, 1.0).astype(np.float32)
    level = rng.uniform(*CROWN_LEVEL_RANGE)
    image = level + CROWN_TEXTURE_AMPLITUDE * smooth_noise(rng, mask.shape, CROWN_TEXTURE_SCALE_M / gsd_m)
    e0 = center_en[0] - half_px * gsd_m
    n0 = center_en[1] + half_px * gsd_m
    return Raster(image.astype(np.float32), e0, n0, gsd_m, alpha)


def add_crown_shadow(ground: Raster, crown: Raster, height_m: float) -> None:
    """Cool the ground under a crown (its shadow, displaced by the sun) in place."""
    de = SUN_SHADOW_OFFSET_PER_M[0] * height_m
    dn = SUN_SHADOW_OFFSET_PER_M[1] * height_m
    c0, r0 = ground.px_of(crown.east0_m + de, crown.north0_m + dn)
    c0, r0 = int(round(c0)), int(round(r0))
    assert crown.alpha is not None
    h, w = crown.alpha.shape
    rows, cols = ground.image.shape
    ra, rb = max(r0, 0), min(r0 + h, rows)
    ca, cb = max(c0, 0), min(c0 + w, cols)
    if ra >= rb or ca >= cb:
        return
    shade = cv2.GaussianBlur(crown.alpha, (0, 0), 0.5 / ground.gsd_m)[ra - r0 : rb - r0, ca - c0 : cb - c0]
    ground.image[ra:rb, ca:cb] -= CROWN_SHADOW_CONTRAST * shade

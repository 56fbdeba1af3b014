"""Where things go: persons, crowns, animals and rocks placed over the ground the flight covers.

Persons go where the camera looks on at least ``MIN_PERSON_PASSES`` separate passes (a sortie too short
for that: one pass), apart from each other and from clutter; some sit at the edge of a tree crown (hidden
from some viewpoints), some walk back and forth along a path. Everything follows the seed's generator.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from analyzer.errors import ConfigError
from analyzer.records import Intrinsics
from analyzer.simulate.flight import Trajectory
from analyzer.simulate.params import MAX_GROUND_RASTER_PX, SimulationParams
from analyzer.simulate.scene import (
    Coverage,
    Crown,
    Scene,
    SceneObject,
    Track,
    deer_parts,
    person_parts,
    rock_parts,
)
from analyzer.simulate import measured
from analyzer.simulate.terrain import (
    Raster,
    Terrain,
    add_crown_shadow,
    add_measured_texture,
    make_crown,
    make_ground,
    make_terrain,
)

logger = logging.getLogger(__name__)

MIN_PERSON_PASSES = 2
GROUND_MARGIN_M = 8.0  # ground raster beyond the union of footprints
N_CANDIDATES = 4000  # random ground points whose passes are counted once
MIN_GOOD_CANDIDATE_FRACTION = 0.03  # below this share of twice-seen ground, persons need only one pass
PICK_TRIES = 400  # candidates tried before a placement gives up
PLACE_ATTEMPTS = 200  # tries of a crown+person or a walking path before the scene is refused
TRACK_STEP_S = 0.1
REALISM_STREAM = 9  # the default stream of the realism draws (terrain, measured texture and contrast)

PERSON_LEVEL_RANGE = (165.0, 210.0)  # clothed body; always warmer than any rock
ANIMAL_LEVEL_RANGE = (155.0, 185.0)  # fur: overlaps the persons (the classic false alarm)
ROCK_LEVEL_RANGE = (105.0, 158.0)  # sun-warmed stone, cooler than a person
PERSON_CLEARANCE_M = 3.0
STATIC_POSTURES = ("standing", "sitting", "lying")
WALK_SPEED_RANGE_MPS = (1.0, 1.4)
WALK_LENGTH_RANGE_M = (16.0, 28.0)
WALK_SHRINK_ATTEMPTS = 250  # the path shrinks linearly to 1 - PLACE_ATTEMPTS / this of its length
WALK_MAX_AREA_FRACTION = 0.4  # of the smaller side of the covered area
WALK_CLEARANCE_M = 2.0  # nothing else is placed this close to a walking person's path
ANIMAL_SPEED_MPS = 0.3
ANIMAL_HOME_RADIUS_M = 6.0
ANIMAL_SCALE_RANGE = (0.8, 1.0)  # x 1.4 m body length
CROWN_RADIUS_RANGE_M = (2.5, 5.5)
CROWN_HEIGHT_RANGE_M = (3.0, 8.0)
CROWN_CLEARANCE_M = 1.0
UNDER_CROWN_FRACTION = (0.3, 0.7)  # a hosted person sits this far from the crown centre (x radius)
ROCK_LENGTH_RANGE_M = (0.3, 1.8)
ROCK_WIDTH_FRACTION = (0.5, 1.0)
ROCK_HEIGHT_RANGE_M = (0.2, 0.7)
CANDIDATE_UP_M = 0.5  # the height at which a candidate point must be in view
# clutter_warmth: levels of rocks, animals and crowns move by (warmth - DEFAULT) / (1 - DEFAULT) x the gap between
# the warmest person and the warmest rock, so that at 1 the warmest rock matches the warmest person
DEFAULT_CLUTTER_WARMTH = 0.5
TERRAIN_MARGIN_PER_M = 4.0  # ground raster margin per metre below take-off (rays up to 76 deg off nadir)
LOCAL_GROUND_RADIUS_M = 2.0  # "measured" persons: their level is the ground median within this + a contrast


class _Placer:
    """Greedy non-overlapping placement of discs (east, north, radius)."""

    def __init__(self) -> None:
        self.discs: list[tuple[float, float, float]] = []

    def fits(self, en: np.ndarray, radius_m: float, ignore: int | None = None) -> bool:
        for k, (e, n, r) in enumerate(self.discs):
            if k != ignore and math.hypot(en[0] - e, en[1] - n) < r + radius_m:
                return False
        return True

    def add(self, en: np.ndarray, radius_m: float) -> int:
        self.discs.append((float(en[0]), float(en[1]), float(radius_m)))
        return len(self.discs) - 1


def _static_track(en: np.ndarray, heading_deg: float) -> Track:
    return np.zeros(1), np.asarray(en, np.float64).reshape(1, 2), np.array([heading_deg])


def _walking_track(
    start_en: np.ndarray, end_en: np.ndarray, speed_mps: float, phase: float, t_end_s: float
) -> Track:
    """Back and forth along a straight segment at constant speed (turning on the spot at each end)."""
    t = np.arange(0.0, t_end_s + TRACK_STEP_S, TRACK_STEP_S)
    length = float(np.linalg.norm(end_en - start_en))
    cycle = speed_mps * t / length + phase  # one unit = one segment length walked
    frac = np.abs(((cycle + 1.0) % 2.0) - 1.0)  # triangle wave in 0..1
    en = start_en + frac[:, None] * (end_en - start_en)
    d = end_en - start_en
    out_heading = math.degrees(math.atan2(d[0], d[1]))
    going_out = (cycle % 2.0) < 1.0
    heading = np.where(going_out, out_heading, out_heading + 180.0)
    return t, en, heading


def _wander_track(rng: np.random.Generator, home_en: np.ndarray, t_end_s: float) -> Track:
    """A grazing animal: slow walk with random turns and stops, pulled back towards its home."""
    t = np.arange(0.0, t_end_s + TRACK_STEP_S, TRACK_STEP_S)
    en = np.empty((len(t), 2))
    heading = np.empty(len(t))
    pos, h, speed = home_en.astype(np.float64).copy(), rng.uniform(0, 2 * math.pi), ANIMAL_SPEED_MPS
    for i in range(len(t)):
        en[i], heading[i] = pos, h
        to_home = home_en - pos
        if np.linalg.norm(to_home) > ANIMAL_HOME_RADIUS_M:
            target = math.atan2(to_home[0], to_home[1])
            h += 0.1 * math.remainder(target - h, 2 * math.pi)
        h += rng.normal(0.0, 0.05)
        speed = float(np.clip(speed + rng.normal(0.0, 0.03), 0.0, 2 * ANIMAL_SPEED_MPS))
        pos = pos + speed * TRACK_STEP_S * np.array([math.sin(h), math.cos(h)])
    return t, en, np.degrees(heading)


class _Layout:
    """Greedy placement state for one scene."""

    def __init__(
        self,
        params: SimulationParams,
        coverage: Coverage,
        ground: Raster,
        rng: np.random.Generator,
        rng_realism: np.random.Generator,
        terrain: Terrain | None,
    ) -> None:
        self.params, self.coverage, self.gsd_m, self.rng = params, coverage, ground.gsd_m, rng
        self.ground, self.rng_realism, self.terrain = ground, rng_realism, terrain
        self.placer = _Placer()
        self.crowns: list[Crown] = []
        self.persons: list[SceneObject] = []
        self.clutter: list[SceneObject] = []
        self.end_s = params.duration_s + 1.0
        inner = coverage.bounds_en(-2.0)
        # a short sortie covers a small area: walking paths at most this long
        self.max_walk_m = WALK_MAX_AREA_FRACTION * min(inner[2] - inner[0], inner[3] - inner[1])
        cand = np.column_stack(
            [
                rng.uniform(inner[0], inner[2], N_CANDIDATES),
                rng.uniform(inner[1], inner[3], N_CANDIDATES),
                np.full(N_CANDIDATES, CANDIDATE_UP_M),
            ]
        )
        cand[:, 2] += self.up_m(cand[:, :2])
        passes = coverage.passes(cand)
        self.min_passes = MIN_PERSON_PASSES
        if np.count_nonzero(passes >= self.min_passes) < MIN_GOOD_CANDIDATE_FRACTION * N_CANDIDATES:
            logger.warning("the flight sees too little ground twice; persons are placed where it looks once")
            self.min_passes = 1
        self.good = cand[passes >= self.min_passes, :2]  # where persons may go
        self.seen = cand[passes >= 1, :2]  # where clutter may go
        if len(self.seen) < params.n_persons:
            raise ConfigError("simulate.duration_s", "the flight covers too little ground to place the scene")

    def pick(self, pool: np.ndarray, radius_m: float) -> np.ndarray | None:
        for idx in self.rng.permutation(len(pool))[:PICK_TRIES]:
            if self.placer.fits(pool[idx], radius_m):
                return pool[idx]
        return None

    def up_m(self, points_en: np.ndarray) -> np.ndarray:
        if self.terrain is None:
            return np.zeros(len(points_en))
        return self.terrain.up_m(points_en[:, 0], points_en[:, 1])

    def seen_enough(self, points_en: np.ndarray) -> bool:
        p = np.column_stack([points_en, CANDIDATE_UP_M + self.up_m(points_en)])
        return bool((self.coverage.passes(p) >= self.min_passes).all())

    def add_person(self, posture: str, track: Track, under_canopy: bool) -> None:
        parts, size = person_parts(posture)
        level = self.rng.uniform(*PERSON_LEVEL_RANGE)
        if self.params.person_contrast == "measured":
            drawn = measured.draw(self.rng_realism, measured.PERSON_CONTRAST_KEY, 1, self.params.daylight)
            contrast = float(drawn[0])
            level = self.local_ground(track[1].mean(axis=0)) + contrast
        self.persons.append(
            SceneObject(
                "person",
                len(self.persons) + 1,
                posture,
                level,
                parts,
                size,
                *track,
                under_canopy=under_canopy,
            )
        )

    def local_ground(self, en: np.ndarray) -> float:
        """Median ground radiance within ``LOCAL_GROUND_RADIUS_M`` of ``en``."""
        g = self.ground
        c, r = g.px_of(float(en[0]), float(en[1]))
        k = max(1, int(round(LOCAL_GROUND_RADIUS_M / g.gsd_m)))
        rows, cols = g.image.shape
        r0, c0 = int(np.clip(round(r) - k, 0, rows - 1)), int(np.clip(round(c) - k, 0, cols - 1))
        return float(np.median(g.image[r0 : r0 + 2 * k + 1, c0 : c0 + 2 * k + 1]))

    def add_crown(self, center: np.ndarray, radius_m: float, height_m: float) -> None:
        self.placer.add(center, radius_m + CROWN_CLEARANCE_M)
        en = (float(center[0]), float(center[1]))
        self.crowns.append(
            Crown(
                len(self.crowns) + 1, en, radius_m, height_m, make_crown(self.rng, en, radius_m, self.gsd_m)
            )
        )

    def person_under_crown(self, posture: str) -> None:
        """A crown and a person at its edge, both where the flight looks enough."""
        rng = self.rng
        for _ in range(PLACE_ATTEMPTS):
            radius = rng.uniform(*CROWN_RADIUS_RANGE_M)
            center = self.pick(self.good, radius + CROWN_CLEARANCE_M)
            if center is None:
                break
            ang = rng.uniform(0, 2 * math.pi)
            offset = rng.uniform(*UNDER_CROWN_FRACTION) * radius * np.array([math.cos(ang), math.sin(ang)])
            if self.seen_enough((center + offset)[None]):
                self.add_crown(center, radius, rng.uniform(*CROWN_HEIGHT_RANGE_M))
                self.add_person(posture, _static_track(center + offset, rng.uniform(0, 360)), True)
                return
        raise ConfigError("simulate.n_under_canopy", "no room for a person under a crown in the covered area")

    def walking_person(self) -> None:
        rng = self.rng
        for attempt in range(PLACE_ATTEMPTS):
            # a short sortie covers little ground: walk shorter paths when the long ones do not fit
            length = min(rng.uniform(*WALK_LENGTH_RANGE_M), self.max_walk_m)
            length *= 1.0 - attempt / WALK_SHRINK_ATTEMPTS
            mid = self.pick(self.good, WALK_CLEARANCE_M)
            if mid is None:
                continue
            ang = rng.uniform(0, 2 * math.pi)
            half = 0.5 * length * np.array([math.sin(ang), math.cos(ang)])
            along = mid + np.linspace(-1.0, 1.0, int(length / WALK_CLEARANCE_M) + 2)[:, None] * half
            if all(self.placer.fits(p, WALK_CLEARANCE_M) for p in along) and self.seen_enough(along[[0, -1]]):
                for p in along:
                    self.placer.add(p, WALK_CLEARANCE_M)
                speed = rng.uniform(*WALK_SPEED_RANGE_MPS)
                self.add_person(
                    "walking",
                    _walking_track(mid - half, mid + half, speed, rng.uniform(0, 2), self.end_s),
                    False,
                )
                return
        raise ConfigError("simulate.n_walking", "no room for a walking person in the covered area")

    def static_person(self, posture: str) -> None:
        en = self.pick(self.good, PERSON_CLEARANCE_M)
        if en is None:
            raise ConfigError("simulate.n_persons", "no room for the persons in the covered area")
        self.placer.add(en, PERSON_CLEARANCE_M)
        self.add_person(posture, _static_track(en, self.rng.uniform(0, 360)), False)

    def free_crown(self) -> bool:
        radius = self.rng.uniform(*CROWN_RADIUS_RANGE_M)
        center = self.pick(self.seen, radius + CROWN_CLEARANCE_M)
        if center is None:
            return False
        self.add_crown(center, radius, self.rng.uniform(*CROWN_HEIGHT_RANGE_M))
        return True

    def animal(self, index: int) -> bool:
        home = self.pick(self.good, ANIMAL_HOME_RADIUS_M + 2.0)
        if home is None:
            return False
        self.placer.add(home, ANIMAL_HOME_RADIUS_M + 2.0)
        parts, size = deer_parts(self.rng.uniform(*ANIMAL_SCALE_RANGE))
        level = self.rng.uniform(*ANIMAL_LEVEL_RANGE)
        self.clutter.append(
            SceneObject(
                "animal", 1001 + index, "deer", level, parts, size, *_wander_track(self.rng, home, self.end_s)
            )
        )
        return True

    def rock(self, index: int) -> bool:
        rng = self.rng
        length = rng.uniform(*ROCK_LENGTH_RANGE_M)
        width = length * rng.uniform(*ROCK_WIDTH_FRACTION)
        height = rng.uniform(*ROCK_HEIGHT_RANGE_M)
        clearance = 0.6 * length + 0.5
        en = self.pick(self.seen, clearance)
        if en is None:
            return False
        self.placer.add(en, clearance)
        self.clutter.append(
            SceneObject(
                "rock",
                2001 + index,
                "rock",
                rng.uniform(*ROCK_LEVEL_RANGE),
                rock_parts(length, width, height),
                (length, width, height),
                *_static_track(en, rng.uniform(0, 360)),
            )
        )
        return True


def build_scene(
    params: SimulationParams,
    trajectory: Trajectory,
    intrinsics: Intrinsics,
    rng: np.random.Generator,
    rng_realism: np.random.Generator | None = None,
) -> Scene:
    """Lay out the scene for ``params`` over the area the flight covers (ConfigError if it cannot)."""
    coverage = Coverage(trajectory, intrinsics, params.duration_s)
    bounds = coverage.bounds_en(GROUND_MARGIN_M)
    if rng_realism is None:
        rng_realism = np.random.default_rng([params.seed, REALISM_STREAM])
    terrain = None
    if params.terrain_relief_m > 0:
        terrain = make_terrain(rng_realism, bounds, params.terrain_relief_m)
        extra = TERRAIN_MARGIN_PER_M * max(0.0, -terrain.lowest_up_m)  # valleys below take-off look further
        bounds = (bounds[0] - extra, bounds[1] - extra, bounds[2] + extra, bounds[3] + extra)
    area_m2 = (bounds[2] - bounds[0]) * (bounds[3] - bounds[1])
    gsd = max(params.ground_gsd_m, math.sqrt(area_m2 / MAX_GROUND_RASTER_PX))
    ground: Raster = make_ground(rng, bounds, gsd, params.n_paths, params.ground_texture_gain)
    if params.ground_texture == "measured":
        add_measured_texture(
            rng_realism, ground, params.ground_texture_gain, params.daylight, params.surround_texture_gain
        )
    layout = _Layout(params, coverage, ground, rng, rng_realism, terrain)
    postures = [STATIC_POSTURES[i % 3] for i in rng.permutation(params.n_persons - params.n_walking)]
    for _ in range(params.n_under_canopy):
        layout.person_under_crown(postures.pop())
    for _ in range(params.n_walking):
        layout.walking_person()
    while postures:
        layout.static_person(postures.pop())
    for _ in range(params.n_canopy - params.n_under_canopy):
        if not layout.free_crown():
            break
    for crown in layout.crowns:
        add_crown_shadow(ground, crown.raster, crown.height_m)
    for k in range(params.n_animals):
        if not layout.animal(k):
            break
    for k in range(params.n_rocks):
        if not layout.rock(k):
            break
    clutter = _warmed(params, layout)
    return Scene(ground, tuple(layout.crowns), tuple(layout.persons), clutter, terrain)


def clutter_shift_levels(params: SimulationParams, persons: list[SceneObject]) -> float:
    """Levels by which ``clutter_warmth`` moves rocks, animals and crowns (0 at the default warmth)."""
    if params.clutter_warmth == DEFAULT_CLUTTER_WARMTH:
        return 0.0
    warmest = PERSON_LEVEL_RANGE[1]
    if params.person_contrast == "measured" and persons:
        warmest = max(p.level for p in persons)
    per_unit = (warmest - ROCK_LEVEL_RANGE[1]) / (1.0 - DEFAULT_CLUTTER_WARMTH)
    return (params.clutter_warmth - DEFAULT_CLUTTER_WARMTH) * per_unit


def _warmed(params: SimulationParams, layout: _Layout) -> tuple[SceneObject, ...]:
    shift = clutter_shift_levels(params, layout.persons)
    if shift == 0.0:
        return tuple(layout.clutter)
    for crown in layout.crowns:
        crown.raster.image[...] += np.float32(shift)
    return tuple(dataclasses.replace(c, level=c.level + shift) for c in layout.clutter)

"""The simulator against real statistics (HIT-UAV, measured by tools/measure_thermal_stats.py), its clutter
warmth, its sensor effects, its hilly terrain and truth DEM, and domain randomisation."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from analyzer.errors import ConfigError
from analyzer.simulate import DOMAIN_RANGES, SimulationParams, domain_randomized, measured, simulate_mission
from analyzer.simulate.layout import PERSON_LEVEL_RANGE, ROCK_LEVEL_RANGE, clutter_shift_levels
from analyzer.simulate.render import Renderer, SensorEffects

from realism_sample import build, measure

# HIT-UAV-like conditions: 60 m, the tool's assumed 25 deg HFOV, gimbal -60..-85, 5 s, 15 frames measured
HITUAV_LIKE = {
    "seed": 3,
    "duration_s": 5.0,
    "altitude_m": 60.0,
    "hfov_deg": 25.0,
    "gimbal_pitch_min_deg": -85.0,
    "gimbal_pitch_max_deg": -60.0,
    "gimbal_pitch_period_s": 5.0,
    "n_persons": 5,
    "n_under_canopy": 0,
    "n_walking": 1,
}
MEASURED = {"person_contrast": "measured", "ground_texture": "measured"}
FACTOR = 1.5  # a simulated median is within this factor of HIT-UAV's


def within_factor(value: float, reference: float, factor: float = FACTOR) -> bool:
    return reference / factor <= value <= reference * factor


@pytest.fixture(scope="module")
def measured_sample() -> dict[str, object]:
    return measure(SimulationParams(**HITUAV_LIKE, **MEASURED, clutter_warmth=1.0), every=10)


def test_measured_modes_match_hit_uav_medians(measured_sample: dict[str, object]) -> None:
    s = measured_sample
    assert s["frames"] >= 10 and len(s["contrast"]) >= 20
    assert within_factor(np.median(s["width_px"]), measured.median("person_box_px.width"))
    assert within_factor(np.median(s["height_px"]), measured.median("person_box_px.height"))
    assert within_factor(np.median(s["contrast"]), measured.median(measured.PERSON_CONTRAST_KEY))
    assert within_factor(np.median(s["texture"]), measured.median(measured.TEXTURE_KEY))
    # the spread too: the contrast's interquartile range within the factor of the measured one
    p, v = measured.quantile_points(measured.PERSON_CONTRAST_KEY)
    iqr = np.subtract(*np.percentile(s["contrast"], [75, 25]))
    assert within_factor(iqr, v[4] - v[2])


def test_daylight_draws_the_day_frames_contrast_and_texture(measured_sample: dict[str, object]) -> None:
    """HIT-UAV by day: persons half as far above their ground (median 50 levels, not 89), rougher ground."""
    day = measure(SimulationParams(**HITUAV_LIKE, **MEASURED, clutter_warmth=1.0, daylight="day"), every=10)
    assert len(day["contrast"]) >= 20
    assert within_factor(np.median(day["contrast"]), measured.median(measured.PERSON_CONTRAST_KEY, "day"))
    assert within_factor(np.median(day["texture"]), measured.median(measured.TEXTURE_KEY, "day"))
    # and it is a different sortie from the all-frames one: fainter persons, same layout otherwise
    assert np.median(day["contrast"]) < np.median(measured_sample["contrast"]) / FACTOR
    assert measured.median(measured.PERSON_CONTRAST_KEY, "day") < measured.median(measured.PERSON_CONTRAST_KEY)


@pytest.mark.parametrize("daylight", ["all", "day"])
def test_surround_texture_gives_hit_uavs_local_snr(measured_sample: dict[str, object], daylight: str) -> None:
    """Real ground varies 1-2 person sizes around a person about three times as much as within a person-size tile
    (HIT-UAV ring std median 13 levels, tile 4.5): without the surround texture the simulator's persons stand out
    about three times as clearly (local SNR); with it the ring, the SNR, the tile texture and the contrast all
    sit within the factor of HIT-UAV's, by day too."""
    base = measured_sample if daylight == "all" else None
    if base is None:
        base = measure(SimulationParams(**HITUAV_LIKE, **MEASURED, clutter_warmth=1.0, daylight=daylight), every=10)
    snr_real = measured.median(measured.LOCAL_SNR_KEY, daylight)
    assert np.median(base["local_snr"]) > 2.0 * snr_real  # the historic sample: persons far too salient
    s = measure(
        SimulationParams(**HITUAV_LIKE, **MEASURED, clutter_warmth=1.0, daylight=daylight, surround_texture_gain=1.0),
        every=10,
    )
    assert within_factor(np.median(s["local_snr"]), snr_real)
    assert within_factor(np.median(s["ring_std"]), measured.median(measured.RING_STD_KEY, daylight))
    assert within_factor(np.median(s["texture"]), measured.median(measured.TEXTURE_KEY, daylight))
    assert within_factor(np.median(s["contrast"]), measured.median(measured.PERSON_CONTRAST_KEY, daylight))


def test_warm_clutter_beats_the_persons_only_when_asked(measured_sample: dict[str, object]) -> None:
    assert measured_sample["clutter_hotter_fraction"] >= 0.3  # clutter_warmth 1: often a warmer non-person
    historic = measure(SimulationParams(**HITUAV_LIKE), every=10)
    assert historic["clutter_hotter_fraction"] == 0.0  # the old ranges: persons are the warmest thing
    # ... and the meadow is far smoother than real ground at person scale: the test above can fail
    assert np.median(historic["texture"]) < measured.median(measured.TEXTURE_KEY) / FACTOR


def test_clutter_warmth_moves_rocks_to_the_warmest_person() -> None:
    base = SimulationParams()
    assert clutter_shift_levels(base, []) == 0.0  # the default keeps the historic ranges
    at_one = clutter_shift_levels(base.replace(clutter_warmth=1.0), [])
    assert ROCK_LEVEL_RANGE[1] + at_one == pytest.approx(PERSON_LEVEL_RANGE[1])
    assert clutter_shift_levels(base.replace(clutter_warmth=0.0), []) == pytest.approx(-at_one)
    with pytest.raises(ConfigError) as info:
        base.replace(clutter_warmth=1.6)
    assert info.value.key == "simulate.clutter_warmth"


@pytest.mark.parametrize(
    ("values", "key"),
    [
        ({"ground_texture": "grass"}, "simulate.ground_texture"),
        ({"daylight": "dusk"}, "simulate.daylight"),
        ({"person_contrast": "relative"}, "simulate.person_contrast"),
        ({"ground_texture_gain": -1.0}, "simulate.ground_texture_gain"),
        ({"agc_jump_gain_max": 0.9}, "simulate.agc_jump_gain_max"),
        ({"motion_blur_px": -1.0}, "simulate.motion_blur_px"),
        ({"terrain_relief_m": 40.0}, "simulate.terrain_relief_m"),
        ({"nuc_interval_s": 0.0}, "simulate.nuc_interval_s"),
    ],
)
def test_bad_realism_values_name_their_key(values: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError) as info:
        SimulationParams.from_mapping(values)
    assert info.value.key == key


def test_motion_blur_smears_along_the_image_motion() -> None:
    fx = SensorEffects(SimulationParams(duration_s=1.0, motion_blur_px=6.0), np.random.default_rng(0))
    img = np.zeros((41, 41), np.float32)
    img[20, 20] = 100.0
    along_x = fx.motion_blur(img.copy(), (3.0, 0.0))
    assert along_x.sum() == pytest.approx(100.0, rel=1e-4)
    cols = np.flatnonzero(along_x.sum(axis=0) > 1.0)
    rows = np.flatnonzero(along_x.sum(axis=1) > 1.0)
    assert np.ptp(cols) >= 5 and np.ptp(rows) <= 1
    off = SensorEffects(SimulationParams(duration_s=1.0), np.random.default_rng(0))
    assert off.motion_blur(img, (3.0, 0.0)) is img  # off by default


def test_agc_jumps_and_nuc_drift() -> None:
    p = SimulationParams(duration_s=20.0, agc_jump_rate_hz=0.5, agc_jump_gain_max=1.3, nuc_drift_levels=5.0,
                         nuc_interval_s=4.0)  # fmt: skip
    fx = SensorEffects(p, np.random.default_rng(1))
    gains = np.array([fx.gain_factor(i) for i in range(p.frame_count)])
    assert gains.min() < 0.97 or gains.max() > 1.03  # some jumps ...
    assert np.all((gains > 1 / 1.3**3) & (gains < 1.3**3))  # ... of bounded size
    assert np.abs(np.diff(gains)).max() > 10 * np.median(np.abs(np.diff(gains)))  # sudden, then settling
    drift = []
    for i in (0, 59, 119, 120):  # 0 s, ~2 s, ~4 s (just before the NUC), 4 s (just after)
        img = np.zeros((64, 80), np.float32)
        fx.add_nuc_drift(img, i)
        drift.append(float(np.abs(img).max()))
    assert drift[0] == 0.0 and drift[1] < drift[2] and drift[3] == 0.0
    quiet = SensorEffects(SimulationParams(duration_s=2.0), np.random.default_rng(1))
    assert quiet.gain_factor(10) == 1.0


def test_domain_randomized_is_deterministic_and_within_its_ranges() -> None:
    drawn = [domain_randomized(s) for s in range(12)]
    assert domain_randomized(5) == drawn[5]
    assert len({p.altitude_m for p in drawn}) == len(drawn)
    for p in drawn:
        for key in ("altitude_m", "hfov_deg", "ground_texture_gain", "clutter_warmth", "motion_blur_px",
                    "nuc_drift_levels", "noise_sigma_levels", "agc_jump_rate_hz"):  # fmt: skip
            lo, hi = DOMAIN_RANGES[key]
            assert lo <= getattr(p, key) <= hi, key
        lo, hi = DOMAIN_RANGES["gimbal_pitch_deg"]
        assert lo <= p.gimbal_pitch_min_deg <= p.gimbal_pitch_max_deg <= hi
        assert 0 <= p.terrain_relief_m <= DOMAIN_RANGES["terrain_relief_m"][1]
        assert p.ground_texture in DOMAIN_RANGES["ground_texture"]
    with pytest.raises(ConfigError) as info:
        domain_randomized(1, {"altitude": (30.0, 40.0)})
    assert info.value.key == "simulate.altitude"


RELIEF = {"seed": 2, "duration_s": 4.0, "width": 320, "height": 256, "terrain_relief_m": 12.0, "n_persons": 3,
          "n_under_canopy": 0, "n_walking": 1, "n_rocks": 10, "n_canopy": 2, "n_animals": 1}  # fmt: skip


def test_relief_dem_reads_back_at_the_rendered_heights(tmp_path: Path) -> None:
    rasterio = pytest.importorskip("rasterio")
    params = SimulationParams(**RELIEF)
    manifest = simulate_mission(tmp_path / "hilly", params)
    _, _, scene, _ = build(params)
    renderer = Renderer(scene, manifest.intrinsics)
    persons = [g for g in renderer._geometry if g.obj.kind == "person"]
    with rasterio.open(manifest.truth_dir / "dem.tif") as ds:
        heights, inverse = ds.read(1).astype(np.float64), ~ds.transform
        assert ds.crs.is_projected and ds.res[0] == pytest.approx(0.25)
        for geo in persons:
            e, n = geo.obj.mean_en
            col, row = inverse @ (float(e), float(n))  # fractional pixel, corner-based
            c0, r0 = int(math.floor(col - 0.5)), int(math.floor(row - 0.5))
            fc, fr = col - 0.5 - c0, row - 0.5 - r0
            patch = heights[r0 : r0 + 2, c0 : c0 + 2]
            dem_up = (patch * np.outer([1 - fr, fr], [1 - fc, fc])).sum() - params.origin_alt_msl_m
            assert dem_up == pytest.approx(geo.ground_up_m(e, n), abs=0.1)
    ups = [geo.ground_up_m(*geo.obj.mean_en) for geo in persons]
    assert np.ptp(heights) == pytest.approx(12.0, abs=1.0) and max(abs(u) for u in ups) > 0.3  # not flat


def test_the_ground_and_a_person_sit_on_the_hill_where_the_camera_sees_them() -> None:
    from analyzer.geo.camera import CameraView, rotation_enu_from_cam
    from analyzer.records import CameraPose, Intrinsics
    from analyzer.simulate.scene import Scene, SceneObject, person_parts
    from analyzer.simulate.terrain import Raster, Terrain

    gsd, half = 0.05, 60.0
    n = int(2 * half / gsd) + 1
    image = np.full((n, n), 80.0, np.float32)
    ground = Raster(image, -half, half, gsd)
    marker_en, person_en = (10.0, 5.0), (-6.0, 2.0)
    c, r = ground.px_of(*marker_en)
    image[int(r) - 4 : int(r) + 5, int(c) - 4 : int(c) + 5] = 200.0  # a 0.45 m hot square
    hill = Terrain(np.array([[10.0, 5.0]]), np.array([15.0]), np.array([1.0]), 0.0, 8.0)  # 8 m at the marker
    parts, size = person_parts("standing")
    body = SceneObject("person", 1, "standing", 200.0, parts, size, np.zeros(1), np.array([person_en]),
                       np.zeros(1))  # fmt: skip
    k = Intrinsics.from_hfov(320, 256, 40.0)
    pose = CameraPose(0, math.nan, math.nan, 50.0, math.nan, 0.0, 0.0, 0.0, 0.0, -60.0, 270.0)
    view = CameraView(k, rotation_enu_from_cam(pose), np.array([35.0, 3.0, 50.0]))
    for terrain in (hill, None):
        scene = Scene(ground, (), (body,), (), terrain)
        frame, persons, _ = Renderer(scene, k).render(view, 0.0)
        up = float(scene.up_m(np.array([marker_en[0]]), np.array([marker_en[1]]))[0])
        expected = view.world_to_pixels(np.array([[*marker_en, up]]))[0]
        rows, cols = np.nonzero(frame > 140.0)
        near = np.hypot(cols + 0.5 - expected[0], rows + 0.5 - expected[1]) < 15
        centroid = np.array([cols[near].mean() + 0.5, rows[near].mean() + 0.5])
        assert np.linalg.norm(centroid - expected) < 1.0
        feet_up = float(scene.up_m(np.array([person_en[0]]), np.array([person_en[1]]))[0])
        feet = view.world_to_pixels(np.array([[*person_en, feet_up]]))[0]
        (box,) = persons
        assert abs(box.xyxy[3] - feet[1]) < 2.0 and box.xyxy[0] - 1 < feet[0] < box.xyxy[2] + 1
    flat = view.world_to_pixels(np.array([[*marker_en, 0.0]]))[0]
    assert np.linalg.norm(flat - view.world_to_pixels(np.array([[*marker_en, 8.0]]))[0]) > 10  # it matters


def test_every_generalization_benchmark_cell_is_a_valid_sortie(load_benchmark) -> None:
    bench = load_benchmark("generalization")
    cells = bench.grid()
    assert len(cells) >= 32 and sum(c.daylight == "day" for c in cells) == 8
    assert len({c.name for c in cells}) == len(cells)
    for split in ("fit", "test"):
        for index, cell in enumerate(cells):
            params = bench.simulation_params(cell, split, index, 30.0)  # raises ConfigError if invalid
            assert params.ground_texture_gain == bench.GROUNDS[cell.ground]["ground_texture_gain"]
            assert params.clutter_warmth == bench.CLUTTER[cell.clutter]["clutter_warmth"]

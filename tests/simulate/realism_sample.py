"""Render a short simulated sortie's frames with truth boxes, and measure them as HIT-UAV was measured."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

from analyzer.records import Intrinsics
from analyzer.simulate import SimulationParams
from analyzer.simulate.flight import plan_trajectory
from analyzer.simulate.layout import build_scene
from analyzer.simulate.render import Renderer, SensorModel

TOOLS = Path(__file__).resolve().parents[2] / "tools"


def load_measure_tool():
    spec = importlib.util.spec_from_file_location("measure_thermal_stats", TOOLS / "measure_thermal_stats.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def build(params: SimulationParams):
    """(intrinsics, trajectory, scene, sensor) exactly as ``simulate_mission`` builds them for ``params``."""
    seeds = np.random.SeedSequence(params.seed).spawn(6)
    rng_flight, rng_scene, _, rng_sensor, rng_realism, rng_effects = (np.random.default_rng(s) for s in seeds)
    intrinsics = Intrinsics.from_hfov(params.width, params.height, params.hfov_deg)
    trajectory = plan_trajectory(params, rng_flight)
    scene = build_scene(params, trajectory, intrinsics, rng_scene, rng_realism)
    return intrinsics, trajectory, scene, SensorModel(params, rng_sensor, rng_effects)


def render_frames(params: SimulationParams, every: int = 10):
    """Yield (frame uint8, person boxes (N, 4), clutter boxes (M, 4)) of every ``every``-th frame.

    Only those frames are rendered and passed through the sensor (its AGC then follows fewer frames).
    """
    intrinsics, trajectory, scene, sensor = build(params)
    renderer = Renderer(scene, intrinsics)
    t = np.arange(params.frame_count) / params.fps
    poses = trajectory.at(t)
    boxes = lambda bs: np.array([b.xyxy for b in bs], np.float32).reshape(-1, 4)  # noqa: E731
    for i in range(0, params.frame_count, every):
        radiance, persons, clutter = renderer.render(poses.camera_view(i, intrinsics), float(t[i]))
        yield sensor.apply(radiance, i), boxes(persons), boxes(clutter)


def measure(params: SimulationParams, every: int = 10) -> dict[str, object]:
    """Person box sizes, person contrast (and the ring std and local SNR it implies), background texture and
    'clutter hotter than persons' of a sample."""
    tool = load_measure_tool()
    widths, heights, contrasts, rings, textures, hotter, frames = [], [], [], [], [], [], 0
    for image, persons, clutter in render_frames(params, every):
        if not len(persons):
            continue
        frames += 1
        objects = tool.box_mask(np.concatenate([persons, clutter]), image.shape)
        measured_contrast = tool.person_contrast(image, persons, objects)  # (contrast, ring std, peak, ...)
        c, ring, peak = measured_contrast[0], measured_contrast[1], measured_contrast[2]
        widths.append(persons[:, 2] - persons[:, 0])
        heights.append(persons[:, 3] - persons[:, 1])
        contrasts.append(c[np.isfinite(c)])
        rings.append(ring[np.isfinite(c)])
        size = float(np.median(np.maximum(widths[-1], heights[-1])))
        window = int(np.clip(round(size), tool.MIN_WINDOW_PX, tool.MAX_WINDOW_PX))
        textures.append(tool.texture(image, objects, window)[1])
        if len(clutter):
            cpeak = max(float(image[sl].max()) for sl in tool._box_slices(clutter, image.shape))
            hotter.append(cpeak > float(peak.max()))
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    return {
        "frames": frames,
        "width_px": cat(widths),
        "height_px": cat(heights),
        "contrast": cat(contrasts),
        "texture": cat(textures),
        "ring_std": cat(rings),  # the robust std 1-2 box sizes around each person
        "local_snr": cat(contrasts) / np.maximum(cat(rings), tool.NOISE_FLOOR_LEVELS),
        "clutter_hotter_fraction": float(np.mean(hotter)) if hotter else 0.0,
    }

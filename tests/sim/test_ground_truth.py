"""Ground truth is exact: ray casts, projections and distances agree with each other and with renders."""

import numpy as np
import pytest

from sim import geometry
from sim.simulator import EyeSim


def _visible_retina_points(sim: EyeSim, n: int, seed: int) -> np.ndarray:
    """Random retina points (world) whose pixels lie well inside the frame."""
    rng = np.random.default_rng(seed)
    c, ax = sim.eye_center, sim.semi_axes
    pts = []
    while len(pts) < n:
        d = rng.normal(size=3)
        d[2] = -abs(d[2]) - 1.5  # the posterior bowl the microscope sees
        q = d / np.linalg.norm(d / ax)  # on the ellipsoid
        p = c + q
        uv = sim.project(p[None])[0]
        if 10 < uv[0] < sim.cfg.camera.width - 10 and 10 < uv[1] < sim.cfg.camera.height - 10:
            pts.append(p)
    return np.array(pts)


def test_point_to_pixel_to_point_round_trip_with_distortion(random_sim: EyeSim) -> None:
    assert random_sim.episode.lens.k1 != 0 and random_sim.episode.lens.shift != (0.0, 0.0)
    pts = _visible_retina_points(random_sim, 300, 0)
    back = random_sim.pixel_to_retina(random_sim.project(pts))
    assert np.max(np.linalg.norm(back - pts, axis=1)) < 0.01


def test_lens_inverse_and_that_it_distorts(random_sim: EyeSim) -> None:
    rng = np.random.default_rng(1)
    uv = rng.uniform([0, 0], [640, 480], size=(500, 2))
    lens = random_sim.lens
    assert np.max(np.abs(lens.to_display(lens.to_pinhole(uv)) - uv)) < 1e-6
    assert np.max(np.abs(lens.to_pinhole(uv) - uv)) > 5.0  # the lens moves pixels visibly


def test_ray_cast_matches_the_rendered_depth(random_sim: EyeSim) -> None:
    """The analytic retina under a pinhole pixel is where MuJoCo's depth buffer puts the mesh."""
    sim = random_sim
    sim.insert_tool(sim.port + 0.5 * (sim.eye_center - sim.port) / np.linalg.norm(sim.eye_center - sim.port))
    r = sim.renderer
    r.enable_depth_rendering()
    try:
        r.update_scene(sim.data, camera="microscope")
        depth = r.render().copy()
    finally:
        r.disable_depth_rendering()
    rng = np.random.default_rng(2)
    uv = rng.integers([40, 40], [600, 440], size=(200, 2)).astype(float)
    rays = sim.pinhole.rays(uv)
    pts = geometry.ray_retina(np.asarray(sim.pinhole.position), rays, sim.eye_center, sim.semi_axes, 0.0)
    z_true = sim.pinhole.position[2] - pts[:, 2]  # depth along the optical axis (−z)
    z_rendered = depth[uv[:, 1].astype(int), uv[:, 0].astype(int)]
    assert np.median(np.abs(z_rendered - z_true)) < 0.01
    assert np.max(np.abs(z_rendered - z_true)) < 0.02  # mesh chords lie ≤ 4 µm inside the sphere


def _needle_offsets(sim: EyeSim, seg: np.ndarray, tip: np.ndarray, back: np.ndarray) -> tuple[float, float]:
    """Mean offset of the shaft's pixels across the projected axis, and the last covered pixel along it."""
    vs, us = np.nonzero(np.isin(seg, list(sim.tool_geoms)))
    pts = np.stack([us, vs], -1).astype(float)
    d = (tip - back) / np.linalg.norm(tip - back)
    along = (pts - tip) @ d
    across = (pts - tip) @ np.array([-d[1], d[0]])
    shaft = (along < -4) & (along > -12)  # just behind the cone, where the lens bends it least
    return float(across[shaft].mean()), float(along.max())


def test_rendered_needle_is_where_the_projection_puts_it(random_sim: EyeSim) -> None:
    """The needle's centre line passes through the projected tip to a fraction of a pixel (finer in the
    pinhole render; the lens's remap quantizes the segmentation to whole pixels), and its last covered
    pixel lies just behind the apex (the cone's point is thinner than a pixel)."""
    sim = random_sim
    for uv in ([250.0, 200.0], [400.0, 300.0], [330.0, 180.0], [200.0, 330.0]):
        sim.place_tip_above(np.array(uv), 0.5)
        back_pt = (sim.state.p - 0.5 * sim.state.axis)[None]
        across, apex = _needle_offsets(sim, sim.segmentation(), sim.tip_pixel(), sim.project(back_pt)[0])
        assert abs(across) < 0.6 and -2.5 < apex <= 0.75, (uv, across, apex)
        across, apex = _needle_offsets(
            sim,
            sim.segmentation(lens=False),
            sim.pinhole.project(sim.state.p[None])[0],
            sim.pinhole.project(back_pt)[0],
        )
        assert abs(across) < 0.3 and -2.5 < apex <= 0.75, (uv, across, apex)


def test_clearance_penetration_and_sclera_error(nominal_sim: EyeSim) -> None:
    sim = nominal_sim
    g = sim.place_tip_above(np.array([320.0, 240.0]), 0.3)
    assert sim.tip_clearance() == pytest.approx(0.3, abs=1e-9)
    assert sim.penetration() == 0.0
    assert sim.sclera_error() < 1e-9
    sim.insert_tool(g - 0.04 * sim.inward_normal(g))  # 40 µm into the wall
    assert sim.penetration() == pytest.approx(0.04, abs=1e-9)
    # Shift the tool sideways without turning it: the port is now off the axis by that much.
    axis = sim.state.axis
    side = np.cross(axis, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    sim.set_tool_pose(sim.state.p + 0.25 * side, sim.state.R)
    assert sim.sclera_error() == pytest.approx(0.25, abs=1e-9)


def test_ellipsoid_distance_matches_brute_force() -> None:
    ax = np.array([12.2, 12.9, 11.8])
    c = np.array([0.3, -0.2, 0.1])
    th, ph = np.meshgrid(np.linspace(0, np.pi, 700), np.linspace(0, 2 * np.pi, 1400))
    surf = c + np.stack(
        [ax[0] * np.sin(th) * np.cos(ph), ax[1] * np.sin(th) * np.sin(ph), ax[2] * np.cos(th)], -1
    ).reshape(-1, 3)
    rng = np.random.default_rng(3)
    for _ in range(8):
        p = c + rng.normal(size=3) * 5
        p = c + (p - c) / np.linalg.norm((p - c) / ax) * rng.uniform(0.7, 1.05)
        brute = np.min(np.linalg.norm(surf - p, axis=1))
        d = geometry.retina_clearance(p, c, ax)
        inside = np.sum(((p - c) / ax) ** 2) < 1
        assert abs(abs(d) - brute) < 0.02 and (d > 0) == inside
        assert abs(d) <= brute + 1e-9  # the solver's point is at least as close as any sample


def test_pixels_off_the_retina_are_nan(nominal_sim: EyeSim) -> None:
    far = nominal_sim.pixel_to_retina(np.array([[-5000.0, -5000.0]]))
    assert np.all(np.isnan(far))

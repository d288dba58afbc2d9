"""The shadow's gap and the contact height it fits: on drawn images, fitted lines and rendered frames."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from autonomy.robot import SimRobot
from autonomy.shadow import ShadowConfig, ShadowWatch
from autonomy.tasks import TaskConfig
from autonomy.tasks.contact import ShadowContact
from sim.config import EyeConfig, SimConfig
from sim.simulator import EyeSim

TIP = np.array([100.0, 90.0])
ALONG = np.array([-1.0, -1.0]) / np.sqrt(2.0)  # the shaft's image direction, toward the tip


def drawn(gap_px: float | None, seed: int = 0) -> np.ndarray:
    """A textured red retina with a grey needle ending at TIP and, ``gap_px`` from it to the right, the
    needle's shadow: a dark band (None: no shadow in view)."""
    rng = np.random.default_rng(seed)
    red = 150 + 30 * cv2.GaussianBlur(rng.standard_normal((200, 200)), (0, 0), 4)
    img = np.stack([red, 0.35 * red, 0.2 * red], -1)
    if gap_px is not None:
        shadow = np.zeros((200, 200), np.uint8)
        x0 = int(round(TIP[0] + gap_px))
        cv2.rectangle(shadow, (x0, int(TIP[1]) - 4), (x0 + 40, int(TIP[1]) + 4), 1, -1)
        img[shadow > 0] *= 0.3
    back = TIP - 60 * ALONG
    cv2.line(img, tuple(int(v) for v in back), tuple(int(v) for v in TIP), (200, 200, 200), 5)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_the_gap_is_measured_from_the_needle_the_image_shows_to_the_new_shadow() -> None:
    w = ShadowWatch()
    assert np.isnan(w.see(drawn(None), TIP, TIP, ALONG, 1.0))  # the reference: no shadow yet
    near = TIP + np.array([3.0, -2.0])  # the calibration's tip, a few pixels off the image's
    for gap in (20.0, 12.0, 6.0):
        measured = w.see(drawn(gap), TIP, near, ALONG, 0.5)
        assert abs(measured - gap) <= 1.5, (gap, measured)


def test_darker_retina_seen_so_from_the_start_is_not_shadow() -> None:
    """A vessel or pigment is dark in every frame: only what darkens against what was seen lit counts."""
    w = ShadowWatch()
    for _ in range(3):
        assert np.isnan(w.see(drawn(10.0), TIP, TIP, ALONG, 1.0))


def _fed(heights: np.ndarray, gaps: np.ndarray) -> ShadowWatch:
    w = ShadowWatch()
    w.heights, w.gaps = list(map(float, heights)), list(map(float, gaps))
    return w


def test_the_contact_is_where_the_fitted_line_meets_the_gap_at_contact() -> None:
    cfg = ShadowConfig()
    z = -11.0 + np.array([1.0, 0.8, 0.6, 0.45, 0.35, 0.25, 0.21, 0.12, 0.08, 0.04])
    gaps = 25.0 * (z + 11.0) + cfg.offset_px + np.random.default_rng(1).normal(0, 0.3, len(z))
    gaps[-3:] = 2.2  # under the needle: the gap stops falling (not fitted)
    fit = _fed(z, gaps).contact()
    assert fit is not None
    assert abs(fit[0] + 11.0) <= 0.02 and cfg.floor_mm <= fit[1] < 0.05


@pytest.mark.parametrize(
    "gaps, why",
    [
        (np.full(10, 20.0), "a stalled shadow: no line"),
        (20.0 + 2.0 * np.arange(10.0), "the gap grows as the tip descends"),
        (np.r_[np.full(7, np.nan), 9.0, 7.0, 5.0], "too few frames"),
    ],
)
def test_no_contact_from_what_a_descending_shadow_does_not_do(gaps: np.ndarray, why: str) -> None:
    z = -11.0 + np.linspace(1.0, 0.1, 10)
    assert _fed(z, gaps).contact() is None, why


def test_a_fast_approach_s_few_frames_are_fitted_for_the_check_from_nearer_contact() -> None:
    """Three frames above 5 px and one at 4.3: too few for the depth fused, enough for the check."""
    cfg = ShadowConfig()
    z = -11.0 + np.array([0.6, 0.45, 0.3, 0.15, 0.05])
    gaps = 25.0 * (z + 11.0) + cfg.offset_px
    gaps[-1] = 2.0  # under the needle
    w = _fed(z, gaps)
    assert w.contact() is None
    fit = w.contact(cfg.check_gap_px)
    assert fit is not None and abs(fit[0] + 11.0) <= 0.01


def test_no_contact_far_below_a_shadow_that_stalled_short_of_the_tip() -> None:
    z = -11.0 + np.linspace(0.8, 0.1, 8)
    gaps = 15.0 * (z + 11.0) + 18.0  # falls like a shadow, but meets the tip 1.2 mm below the last frame
    assert _fed(z, gaps).contact() is None


class _Run:
    """What ``ShadowContact`` reads of a runner, beyond the frame: its settings."""

    cfg = TaskConfig()


def test_a_landing_moves_in_depth_to_the_depths_fused() -> None:
    c = ShadowContact(_Run())  # type: ignore[arg-type]
    aim, none = np.array([0.3, -0.2, -11.0]), np.zeros(3)
    assert np.array_equal(c.aim(aim, 0.05, none), aim)  # nothing fitted
    c.fit = (-11.05, 0.03)  # the shadow: 0.05 mm deeper
    moved = c.aim(aim, 0.05, none)
    w = 0.05**2 / (0.05**2 + 0.03**2)
    assert moved[2] == pytest.approx(-11.0 - 0.05 * w)
    assert np.array_equal(moved[:2], aim[:2])  # across, the network's
    assert c.aim(aim, 0.0, none)[2] == pytest.approx(-11.0)  # exact perception keeps its own depth
    travel = np.array([0.0, 0.0, 0.2])  # the eye rose 0.2 mm since the click: so did the contact
    assert c.aim(aim + travel, 1.0, travel)[2] == pytest.approx(-11.05 + 0.2, abs=1e-3)
    assert c.apart(-11.0, 0.04) == 0.0  # checked against the fit from more frames, none yet
    c.check = c.fit
    assert c.apart(-11.0, 0.04) == pytest.approx(0.05 / 0.05)
    assert c.apart(-11.0, 0.0) == 0.0  # an exact depth is not checked against the shadow
    c.fit = (-10.8, 0.03)  # shallower: fused alike
    assert c.aim(aim, 0.05, none)[2] == pytest.approx(-11.0 + 0.2 * w)


@pytest.fixture(scope="module")
def robot() -> SimRobot:
    sim = EyeSim(dataclasses.replace(SimConfig(), eye=EyeConfig()))
    r = SimRobot(sim)
    r.reset(2000, 20_000, False)
    return r


@pytest.mark.parametrize("uv", [(200.0, 240.0), (400.0, 180.0)])
@pytest.mark.parametrize("above", [0.0, 0.1])
def test_a_rendered_descent_fits_the_retina_beneath_the_tip(robot: SimRobot, uv: tuple, above: float) -> None:
    """The tip descends straight onto the retina point at uv, braking evenly, and stops ``above`` it: the
    shadow's contact lies within 0.06 mm of the retina, with the calibration's tip, not the true one."""
    sim = robot.sim
    g = sim.pixel_to_retina(np.array([uv]))[0]
    w = ShadowWatch()
    for h in np.arange(14, -1, -1) ** 2 / 196.0 + above:
        p = g + np.array([0.0, 0.0, h])
        sim.insert_tool(p)
        tip, port = robot.project(np.stack([p, robot.sclera_point()]))
        w.see(sim.render(), np.array(uv), tip, (tip - port) / np.linalg.norm(tip - port), float(p[2]))
    fit = w.contact()
    assert fit is not None
    assert abs(fit[0] - g[2]) <= 0.06

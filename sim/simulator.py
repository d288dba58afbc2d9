"""EyeSim: the simulator owns its state and exposes named accessors; task logic lives outside it.

One episode = one eye seed (the retina texture) + one episode seed (all domain randomization).
Faults are loud: a non-finite state or any MuJoCo warning raises ``SimFault``; nothing resets quietly.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np
from numpy.typing import NDArray

from sim import geometry, tool
from sim.camera import Lens, Pinhole
from sim.config import EyeConfig, LensConfig, SimConfig
from sim.fundus import FundusLayout, make_fundus
from sim.scene import PARKED, build_spec, camera_fovy_deg, scene_option
from sim.tool import RobotState
from sim.view import View, distort, draw, open_renderer

Array = NDArray[np.float64]


class SimFault(RuntimeError):
    """The simulation reached a state it must not continue from (NaN, MuJoCo warning)."""


@dataclass(frozen=True)
class Episode:
    """Everything random about one episode, drawn from its seed, so the episode can be re-rendered."""

    eye_seed: int
    episode_seed: int
    eye_offset: tuple[float, float, float]  # eye stage position relative to the nominal (origin)
    lens: LensConfig
    light_pos: tuple[float, float, float]  # eye frame
    light_dir: tuple[float, float, float]  # eye frame, unit
    port_azimuth: float
    port_elevation: float
    distractor: bool
    forceps_pos: tuple[float, float, float]  # eye frame; the tip of the closed jaws
    forceps_axis: tuple[float, float, float]


def _vec3(x: Array | tuple[float, ...]) -> tuple[float, float, float]:
    return (float(x[0]), float(x[1]), float(x[2]))


def _rot(axis: int, ang: float) -> Array:
    c, s = math.cos(ang), math.sin(ang)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def sample_eye(cfg: SimConfig, eye_seed: int) -> EyeConfig:
    """The eye of ``eye_seed``: its size, shape and wall drawn from ``cfg.anatomy`` (the nominal ``cfg.eye``
    where that is None)."""
    an = cfg.anatomy
    if an is None:
        return cfg.eye
    rng = np.random.default_rng([int(eye_seed), 0xA7A7])
    c = 0.5 * float(rng.uniform(*an.axial_length_mm))
    a, b = (c * float(rng.uniform(*an.equatorial_ratio)) for _ in range(2))
    return replace(cfg.eye, semi_axes=(a, b, c), wall_mm=float(rng.uniform(*an.wall_mm)))


def sample_episode(
    cfg: SimConfig,
    eye_seed: int,
    episode_seed: int,
    distractor: bool = False,
    randomize: bool = True,
    eye: EyeConfig | None = None,
) -> Episode:
    """Draw an episode's randomization (the paper's appendix ranges) from ``episode_seed``, for ``eye`` (the
    eye seed's, ``sample_eye``, by default)."""
    rng = np.random.default_rng([episode_seed, 0xE915])
    rc = cfg.randomization
    ax = np.asarray((eye or sample_eye(cfg, eye_seed)).semi_axes)
    u = (lambda lo, hi: float(rng.uniform(lo, hi))) if randomize else (lambda lo, hi: 0.0)  # noqa: E731
    sym = lambda half: u(-half, half)  # noqa: E731

    eye_offset = (sym(rc.eye_xyz_mm), sym(rc.eye_xyz_mm), sym(rc.eye_xyz_mm))
    mm_to_norm = 1.0 / (cfg.camera.mm_per_px_at_pole * cfg.camera.width / 2)
    deg = math.radians
    lens = replace(
        cfg.lens,
        shift=(sym(rc.lens_xyz_mm) * mm_to_norm, sym(rc.lens_xyz_mm) * mm_to_norm),
        scale=cfg.lens.scale * (1.0 + 0.02 * sym(rc.lens_xyz_mm)),  # lens height changes magnification
        rotation=cfg.lens.rotation + deg(sym(rc.lens_rot_deg)),
        p1=cfg.lens.p1 + 0.002 * sym(rc.lens_rot_deg),  # a tilted lens decentres: tangential terms
        p2=cfg.lens.p2 + 0.002 * sym(rc.lens_rot_deg),
        k1=u(*rc.radial_k1_range) if randomize else cfg.lens.k1,
    )

    lc = cfg.light
    wall = geometry.wall_point(ax, lc.azimuth, lc.elevation)
    nominal = wall * (1.0 - lc.inset_mm / np.linalg.norm(wall))
    light_pos = nominal + np.array([sym(rc.light_xy_mm), sym(rc.light_xy_mm), sym(rc.light_z_mm)])
    d = np.asarray(lc.target) - nominal
    d = (
        _rot(0, deg(sym(rc.light_rot_x_deg)))
        @ _rot(1, deg(sym(rc.light_rot_yz_deg)))
        @ _rot(2, deg(sym(rc.light_rot_yz_deg)))
        @ (d / np.linalg.norm(d))
    )

    if randomize:  # keep the port out of the light's sector so the shaft does not hide its own shadow
        side = 1.0 if rng.random() < 0.5 else -1.0
        port_az = lc.azimuth + side * math.radians(u(*rc.port_light_gap_deg))
        port_el = u(*rc.port_elevation_range)
    else:
        port_az, port_el = cfg.tool.port_azimuth, cfg.tool.port_elevation

    f_az = port_az + float(rng.uniform(1.2, 2.4)) * (1 if rng.random() < 0.5 else -1)
    f_port = geometry.wall_point(ax, f_az, -0.3)
    f_tip = np.array(
        [float(rng.uniform(-5, 5)), float(rng.uniform(-4, 4)), -ax[2] + float(rng.uniform(2.5, 5))]
    )
    f_axis = (f_tip - f_port) / np.linalg.norm(f_tip - f_port)
    return Episode(
        eye_seed=int(eye_seed),
        episode_seed=int(episode_seed),
        eye_offset=_vec3(eye_offset),
        lens=lens,
        light_pos=_vec3(light_pos),
        light_dir=_vec3(d),
        port_azimuth=float(port_az),
        port_elevation=float(port_el),
        distractor=bool(distractor),
        forceps_pos=_vec3(f_tip),
        forceps_axis=_vec3(f_axis),
    )


class EyeSim:
    """The simulated operating field. Lengths in mm; ``world`` is the robot base."""

    def __init__(
        self,
        cfg: SimConfig | None = None,
        eye_seed: int = 3000,
        episode_seed: int = 0,
        distractor: bool = False,
        randomize: bool = True,
    ) -> None:
        self.cfg = cfg or SimConfig()
        self._randomize = randomize
        self._eye_seed = -1  # no retina yet: reset() paints the eye's texture into the compiled model
        self._renderer: mujoco.Renderer | None = None
        self._texture_version = 0  # the fundus texture's pixels: counted up as each eye paints its own
        self.eye_R = np.eye(3)  # the eye's orientation in world (it rotates about its centre)
        self.pinhole = Pinhole.from_config(self.cfg.camera, camera_fovy_deg(self.cfg.camera, self.cfg.eye))
        self._build(sample_eye(self.cfg, eye_seed))
        self.reset(eye_seed, episode_seed, distractor)

    def _build(self, eye: EyeConfig) -> None:
        """Compile the scene for ``eye`` (its retina and sclera meshes); the renderer is made anew on use."""
        self.eye = eye
        n = eye.texture_px
        self.spec = build_spec(self.cfg, np.zeros((n, n, 3), np.uint8), eye)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._ids = {
            n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, n)
            for n in ("eye_stage", "tool", "forceps")
        }
        self._mocap = {n: int(self.model.body_mocapid[i]) for n, i in self._ids.items()}
        self._light = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_LIGHT, "chandelier")
        self._tex = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_TEXTURE, "fundus")
        self.tool_geoms = {
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("needle_shaft", "needle_tip")
        }
        # The retina left out of the chandelier's shadow map when ``shell_shadows`` is off (its acne goes).
        retina = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "retina")
        self._unshadowed = set() if self.cfg.render.shell_shadows else {retina}
        self._scene_option = scene_option()  # the microscope's view: the sclera not drawn

    # ----------------------------------------------------------------- episode
    def reset(
        self, eye_seed: int | None = None, episode_seed: int | None = None, distractor: bool | None = None
    ) -> Episode:
        """Start a new episode: new randomization, tool inserted at the port, at rest."""
        ep_prev = getattr(self, "episode", None)
        eye_seed = self._eye_seed if eye_seed is None else int(eye_seed)
        episode_seed = (ep_prev.episode_seed if ep_prev else 0) if episode_seed is None else int(episode_seed)
        distractor = (ep_prev.distractor if ep_prev else False) if distractor is None else bool(distractor)
        if eye_seed != self._eye_seed:
            eye = sample_eye(self.cfg, eye_seed)
            if eye != self.eye:
                self._build(eye)
            tex, layout = make_fundus(eye_seed, eye.texture_px, 2 * max(eye.semi_axes[:2]))
            self._set_texture(eye_seed, tex, layout)
        self.episode = sample_episode(self.cfg, eye_seed, episode_seed, distractor, self._randomize, self.eye)
        ep = self.episode
        mujoco.mj_resetData(self.model, self.data)
        self.eye_R = np.eye(3)
        self.time = 0.0
        self.lens = Lens(ep.lens, self.cfg.camera.width, self.cfg.camera.height)
        self._remap = self.lens.remap_grids()
        self.model.light_pos[self._light] = ep.light_pos
        self.model.light_dir[self._light] = ep.light_dir
        f = self._mocap["forceps"]
        self.data.mocap_pos[f] = PARKED
        self.data.mocap_quat[f] = np.array([1.0, 0.0, 0.0, 0.0])
        if ep.distractor:
            self.data.mocap_quat[f] = _quat(geometry.look_rotation(np.asarray(ep.forceps_axis)))
        self.set_stage(np.asarray(ep.eye_offset))  # the forceps, in view, goes with the eye
        self.place_tip_at_start()
        return ep

    def _set_texture(self, eye_seed: int, tex: NDArray[np.uint8], layout: FundusLayout) -> None:
        adr, n = int(self.model.tex_adr[self._tex]), tex.size
        self.model.tex_data[adr : adr + n] = tex.reshape(-1)
        if self._renderer is not None:
            ctx = getattr(self._renderer, "_mjr_context", None)
            if ctx is None:  # no handle to re-upload: rebuild the renderer (slower, same result)
                self._renderer.close()
                self._renderer = None
            else:
                gl = getattr(self._renderer, "_gl_context", None)
                if gl is not None:  # another simulator in this process may hold the current context
                    gl.make_current()
                mujoco.mjr_uploadTexture(self.model, ctx, self._tex)
        self._eye_seed = int(eye_seed)
        self._texture_version += 1
        self.texture = tex
        self.layout = layout

    # ----------------------------------------------------------------- state and motion
    @property
    def eye_center(self) -> Array:
        return self.data.mocap_pos[self._mocap["eye_stage"]].copy()

    @property
    def semi_axes(self) -> Array:
        return np.asarray(self.eye.semi_axes, float)

    def to_eye(self, p: Array) -> Array:
        """World points (…, 3) → the eye frame (origin at its centre, axes turned with it)."""
        return np.asarray((np.asarray(p, float) - self.eye_center) @ self.eye_R, float)

    def from_eye(self, q: Array) -> Array:
        """Eye-frame points (…, 3) → world."""
        return np.asarray(self.eye_center + np.asarray(q, float) @ self.eye_R.T, float)

    @property
    def radius(self) -> float:
        """The sphere's radius (mean semi-axis for an ellipsoid)."""
        return float(np.mean(self.semi_axes))

    @property
    def port(self) -> Array:
        """The sclera entry point in world: on the wall's outer surface, ``wall_mm`` outside the retina; it
        moves with the eye."""
        ep = self.episode
        outer = self.semi_axes + self.eye.wall_mm
        return self.from_eye(geometry.wall_point(outer, ep.port_azimuth, ep.port_elevation))

    @property
    def forceps(self) -> tuple[Array, Array] | None:
        """The forceps' jaw tip and shaft axis (toward the tip) in world, when it is in view; else None."""
        ep = self.episode
        if not ep.distractor:
            return None
        return self.from_eye(np.asarray(ep.forceps_pos)), self.eye_R @ np.asarray(ep.forceps_axis, float)

    def set_stage(self, position: Array, rotation: Array | None = None) -> None:
        """Place the eye stage (eye centre) in world, turned by ``rotation`` (3, 3) about its centre (kept
        where None); the port, light and retina move with it, and so does the forceps in view: a second
        instrument through its own port in the sclera, as the needle is."""
        pos = np.asarray(position, float)
        R = self.eye_R if rotation is None else np.asarray(rotation, float)
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(R))):
            raise SimFault(f"non-finite stage pose {pos}, {R}")
        self.eye_R = R.copy()
        self.data.mocap_pos[self._mocap["eye_stage"]] = pos
        self.data.mocap_quat[self._mocap["eye_stage"]] = _quat(R)
        forceps = self.forceps
        if forceps is not None:
            self.data.mocap_pos[self._mocap["forceps"]] = forceps[0]
            self.data.mocap_quat[self._mocap["forceps"]] = _quat(geometry.look_rotation(forceps[1]))
        self._forward()

    def insert_tool(self, tip: Array) -> None:
        """Put the tip at ``tip`` (world) with the shaft through the sclera port, at rest."""
        axis = np.asarray(tip, float) - self.port
        self.set_tool_pose(np.asarray(tip, float), geometry.look_rotation(axis))

    def place_tip_at_start(self, height_mm: float | None = None) -> None:
        """The episode's start: the tool at rest through the port, its tip ``height_mm`` (default: the tool
        config's start height) above the retina point below the eye centre."""
        height = self.cfg.tool.start_height_mm if height_mm is None else float(height_mm)
        self.insert_tool(self.from_eye(np.array([0.0, 0.0, -self.semi_axes[2] + height])))

    def place_tip_above(self, uv: Array, height_mm: float) -> Array:
        """Tip ``height_mm`` above the retina point seen at displayed pixel ``uv``, along the inward
        normal, shaft through the port; returns that retina point (world)."""
        g = self.pixel_to_retina(np.asarray(uv, float)[None])[0]
        if not np.all(np.isfinite(g)):
            raise ValueError(f"pixel {uv} does not see the retina")
        self.insert_tool(g + height_mm * self.inward_normal(g))
        return g

    def place_tip_short_of(self, uv: Array, px: float, height_mm: float, turn: float = 0.0) -> Array:
        """Tip ``height_mm`` above the retina seen ``px`` pixels from ``uv`` toward the port's image (turned
        by ``turn`` rad about uv): the needle then points at uv with its shaft trailing away, hiding nothing
        ahead of it. Returns the retina point under the tip."""
        uv = np.asarray(uv, float)
        to_port = self.project(self.port[None])[0] - uv
        a = math.atan2(to_port[1], to_port[0]) + turn
        return self.place_tip_above(uv + px * np.array([math.cos(a), math.sin(a)]), height_mm)

    def inward_normal(self, point: Array) -> Array:
        """Unit normal of the retina at a surface point (world), pointing into the eye."""
        q = self.to_eye(point) / self.semi_axes**2
        return np.asarray(self.eye_R @ (-q / np.linalg.norm(q)), float)

    def set_tool_pose(self, p: Array, R: Array) -> None:
        """Direct pose setting (data collection, tests): velocity zero."""
        self.state = RobotState(np.asarray(p, float).copy(), np.asarray(R, float).copy())
        self._check_state()
        self._apply_tool()

    def step(self, u: Array, push_world: Array | None = None) -> RobotState:
        """Advance one control step with body wrench ``u`` (6,) and an optional world-frame push force."""
        u = np.asarray(u, float)
        if u.shape != (6,) or not np.all(np.isfinite(u)):
            raise SimFault(f"bad control {u}")
        if push_world is not None:
            u = u + tool.world_wrench_to_body(self.state, np.asarray(push_world, float))
        self.state = tool.step(self.cfg.robot, self.state, u)
        self._check_state()
        self._apply_tool()
        mujoco.mj_step(self.model, self.data)
        self._check_warnings()
        self.time += self.cfg.robot.dt
        return self.state

    def _check_state(self) -> None:
        if not self.state.is_finite():
            raise SimFault("tool state became non-finite")
        if abs(np.linalg.det(self.state.R) - 1.0) > 1e-6:
            raise SimFault("tool orientation is not a rotation")

    def _apply_tool(self) -> None:
        self.data.mocap_pos[self._mocap["tool"]] = self.state.p
        self.data.mocap_quat[self._mocap["tool"]] = _quat(self.state.R)
        self._forward()

    def _forward(self) -> None:
        mujoco.mj_forward(self.model, self.data)
        self._check_warnings()

    def _check_warnings(self) -> None:
        counts = self.data.warning.number  # one array read: a loop over the structs costs 0.1 ms a step
        if counts.any():
            names = [mujoco.mjtWarning(i).name for i, c in enumerate(counts) if c]
            raise SimFault(f"MuJoCo warning(s): {', '.join(names)}")
        if not np.all(np.isfinite(self.data.mocap_pos)):
            raise SimFault("non-finite mocap state")

    # ----------------------------------------------------------------- rendering
    @property
    def renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            self._renderer = open_renderer(self.model, self.cfg.camera.height, self.cfg.camera.width)
        return self._renderer

    def render_pinhole(self, ghost_tool: bool = False) -> NDArray[np.uint8]:
        """The undistorted render (H, W, 3) uint8, before the lens.

        ``ghost_tool`` draws the needle fully transparent: MuJoCo still puts it in the shadow map,
        so the frame shows its whole shadow with nothing hiding it (for measurements).
        """
        ghosts = self.tool_geoms if ghost_tool else set()
        return draw(self.renderer, self.data, self._scene_option, self._unshadowed, ghosts)

    def render(self, ghost_tool: bool = False) -> NDArray[np.uint8]:
        """The microscope frame (H, W, 3) uint8 RGB, through the lens."""
        return self.distort(self.render_pinhole(ghost_tool))

    def distort(self, img: NDArray, nearest: bool = False) -> NDArray:
        return distort(img, self._remap, nearest)

    def view(self) -> View:
        """A copy of what this frame needs, for a ``ViewRenderer`` on another thread."""
        return View(
            self.model,
            copy.copy(self.data),
            self._scene_option,
            frozenset(self._unshadowed),
            self._remap,
            self._tex,
            self._texture_version,
            self.time,
            np.array([self.state.p, self.port]),
            self.lens,
            self.pinhole,
        )

    def segmentation(self, lens: bool = True) -> NDArray[np.int32]:
        """Geom id per pixel (H, W), −1 where nothing is seen; through the lens unless ``lens`` is False."""
        r = self.renderer
        r.enable_segmentation_rendering()
        try:
            r.update_scene(self.data, camera="microscope", scene_option=self._scene_option)
            seg = r.render()[..., 0].astype(np.int32)
        finally:
            r.disable_segmentation_rendering()
        return self.distort(seg, nearest=True) if lens else seg

    def render_without_tool(self) -> NDArray[np.uint8]:
        """The same frame with the needle (and so its shadow) removed: a reference for measurements."""
        mid = self._mocap["tool"]
        keep = self.data.mocap_pos[mid].copy()
        self.data.mocap_pos[mid] = PARKED
        self._forward()
        try:
            return self.render()
        finally:
            self.data.mocap_pos[mid] = keep
            self._forward()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ----------------------------------------------------------------- ground truth
    def pixel_to_retina(self, uv: Array) -> Array:
        """Displayed pixels (N, 2) → retina points in world (N, 3), through the lens; NaN on a miss."""
        uv = np.atleast_2d(np.asarray(uv, float))
        rays = self.pinhole.rays(self.lens.to_pinhole(uv))
        return self._cast(np.asarray(self.pinhole.position, float), rays)

    def _cast(self, origin: Array, dirs: Array) -> Array:
        """Rays (N, 3) from ``origin`` (world) onto the retina, cast in the eye frame; NaN on a miss."""
        q = geometry.ray_retina(
            self.to_eye(origin), dirs @ self.eye_R, np.zeros(3), self.semi_axes, self.eye.rim_z
        )
        return self.from_eye(q)

    def project(self, pts: Array) -> Array:
        """World points (N, 3) → displayed pixels (N, 2), through the lens."""
        return self.lens.to_display(self.pinhole.project(np.atleast_2d(np.asarray(pts, float))))

    def tip_clearance(self) -> float:
        """Signed tip-to-retina distance [mm]: positive inside the eye."""
        return geometry.retina_clearance(self.to_eye(self.state.p), np.zeros(3), self.semi_axes)

    def penetration(self) -> float:
        return max(0.0, -self.tip_clearance())

    def sclera_error(self) -> float:
        return geometry.sclera_error(self.state.p, self.state.axis, self.port)

    def light_world(self) -> Array:
        return self.from_eye(np.asarray(self.episode.light_pos))

    def shadow_point(self, p: Array) -> Array:
        """Where the chandelier casts the shadow of point ``p`` (world) on the retina."""
        L = self.light_world()
        return self._cast(L, (np.asarray(p, float) - L)[None, :])[0]

    def tip_pixel(self) -> Array:
        return self.project(self.state.p[None])[0]

    def tip_and_port_pixels(self) -> tuple[Array, Array]:
        """The tip's and the sclera port's displayed pixels (the port often off the image: where the shaft
        comes from), in one call (the lens inverse is iterative)."""
        tip, port = self.project(np.array([self.state.p, self.port]))
        return tip, port

    def shadow_tip_pixel(self) -> Array:
        return self.project(self.shadow_point(self.state.p)[None])[0]


def _quat(R: Array) -> Array:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q

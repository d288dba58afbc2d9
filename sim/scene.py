"""The MJCF scene, built through MjSpec: eye on its stage, chandelier, needle, forceps, microscope.

Everything is in mm. Bodies that the simulator moves (eye stage, tool, forceps) are mocap bodies:
the tool's dynamics are integrated by ``sim.tool`` (the model the planner shares), and MuJoCo
renders, checks the model and reports warnings. The retina is a textured shell whose faces are
wound to face the eye centre (the other side is culled, so the camera sees only the inside).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from sim.config import CameraConfig, EyeConfig, SimConfig, ToolConfig

PARKED = np.array([0.0, 0.0, -500.0])  # where hidden bodies (the forceps when off) wait, out of view
FORCEPS_JAW_MM = 3.0  # the forceps: jaws ending at its body's origin (the tip), a shaft behind them
FORCEPS_SHAFT_MM = 30.0
# Geom group the microscope's render leaves out (MuJoCo's default scene option shows groups 0–2 only).
# The sclera is in it: the microscope never sees it (it is behind the retina and outside the view) and,
# seen from the chandelier inside the eye, it lies wholly behind the retina, so it casts no shadow:
# the frames are the same to the pixel without it (tests/sim/test_shadow.py), ~10 ms sooner.
UNRENDERED_GROUP = 3


def scene_option(every_geom: bool = False) -> mujoco.MjvOption:
    """The microscope's scene option: UNRENDERED_GROUP off; ``every_geom``: every group on (a reference
    render with the sclera drawn, for tests and benchmarks)."""
    opt = mujoco.MjvOption()
    if every_geom:
        opt.geomgroup[:] = 1
    else:
        opt.geomgroup[UNRENDERED_GROUP] = 0
    return opt


def camera_fovy_deg(cam: CameraConfig, eye: EyeConfig) -> float:
    """Vertical field of view that gives ``mm_per_px_at_pole`` at the nominal posterior pole."""
    depth = cam.distance_mm + eye.semi_axes[2]
    return math.degrees(2.0 * math.atan(0.5 * cam.height * cam.mm_per_px_at_pole / depth))


def retina_mesh(eye: EyeConfig) -> tuple[NDArray[np.float64], NDArray[np.int32], NDArray[np.float64]]:
    """Vertices (V, 3), inward-facing triangles (F, 3) and texcoords (V, 2) of the retina shell."""
    a, b, c = eye.semi_axes
    th_rim = math.acos(float(np.clip(-eye.rim_z / c, -1.0, 1.0)))
    na, npol = eye.mesh_azimuth, eye.mesh_polar
    th = np.linspace(0.0, th_rim, npol + 1)[1:]
    ph = np.linspace(0.0, 2 * np.pi, na, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")  # (npol, na)
    ring = np.stack([a * np.sin(T) * np.cos(P), b * np.sin(T) * np.sin(P), -c * np.cos(T)], -1).reshape(-1, 3)
    verts = np.vstack([[0.0, 0.0, -c], ring])
    idx = lambda i, j: 1 + i * na + (j % na)  # noqa: E731  (ring i, azimuth j)
    faces = []
    for j in range(na):  # fan around the pole
        faces.append((0, idx(0, j + 1), idx(0, j)))
    for i in range(npol - 1):
        for j in range(na):
            faces.append((idx(i, j), idx(i, j + 1), idx(i + 1, j + 1)))
            faces.append((idx(i, j), idx(i + 1, j + 1), idx(i + 1, j)))
    half = max(a, b)
    tex = np.stack([verts[:, 0] / (2 * half) + 0.5, 0.5 - verts[:, 1] / (2 * half)], -1)
    # Reversed so that the counter-clockwise side (the one OpenGL keeps) faces the eye centre.
    return verts, np.asarray(faces, np.int32)[:, ::-1].copy(), tex


def _cone(tool: ToolConfig, n: int = 24) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """Closed cone with its apex at the origin, opening along −x (the tool's tip)."""
    r = tool.diameter_mm / 2
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    base = np.stack([np.full(n, -tool.cone_mm), r * np.cos(ang), r * np.sin(ang)], -1)
    verts = np.vstack([[0.0, 0.0, 0.0], [-tool.cone_mm, 0.0, 0.0], base])
    faces = [(0, 2 + (j + 1) % n, 2 + j) for j in range(n)] + [(1, 2 + j, 2 + (j + 1) % n) for j in range(n)]
    return verts, np.asarray(faces, np.int32)


_Z_TO_X = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]  # quat turning a geom's z axis onto x


def build_spec(cfg: SimConfig, texture: NDArray[np.uint8], eye: EyeConfig | None = None) -> mujoco.MjSpec:
    """The scene for ``cfg`` with ``texture`` (H, W, 3) as the fundus (swappable later, per eye seed), of
    ``eye`` (default ``cfg.eye``); the microscope is set for the nominal ``cfg.eye`` whatever the eye."""
    eye = eye or cfg.eye
    spec = mujoco.MjSpec()
    spec.modelname = "retinav_eye"
    spec.compiler.degree = False
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.timestep = cfg.robot.dt
    spec.stat.extent = 30.0
    spec.stat.center = [0.0, 0.0, -6.0]
    vis = spec.visual
    vis.global_.offwidth = cfg.camera.width
    vis.global_.offheight = cfg.camera.height
    vis.quality.shadowsize = cfg.render.shadow_size
    vis.quality.offsamples = cfg.render.samples
    vis.headlight.ambient = [0.06, 0.06, 0.06]
    vis.headlight.diffuse = [cfg.light.headlight] * 3
    vis.headlight.specular = [0.05, 0.05, 0.05]
    # Near/far planes sized to this scene (camera 150 mm up, light ~2 mm from the wall): a tight
    # depth range keeps the spot light's shadow map precise. Some acne remains on the wall just
    # below the chandelier, where its light grazes the retina, at the edge of the field.
    vis.map.znear = 0.03
    vis.map.zfar = 7.0

    h, w = texture.shape[:2]
    tex = spec.add_texture(name="fundus", type=mujoco.mjtTexture.mjTEXTURE_2D, width=w, height=h, nchannel=3)
    tex.data = np.ascontiguousarray(texture).tobytes()
    spec.add_material(
        name="retina", textures=["", "fundus"], specular=0.05, shininess=0.05, rgba=[1, 1, 1, 1]
    )
    spec.add_material(name="sclera", rgba=[0.93, 0.9, 0.86, 1.0], specular=0.1)
    spec.add_material(
        name="steel", rgba=[0.78, 0.79, 0.82, 1.0], specular=0.9, shininess=0.8, reflectance=0.0
    )
    spec.add_material(name="forceps", rgba=[0.55, 0.56, 0.6, 1.0], specular=0.7, shininess=0.6)

    verts, faces, tex = retina_mesh(eye)
    spec.add_mesh(
        name="retina",
        uservert=verts.ravel().tolist(),
        userface=faces.ravel().tolist(),
        usertexcoord=tex.ravel().tolist(),
        inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL,
    )
    ax = np.asarray(eye.semi_axes, float)
    outer = verts * ((ax + eye.wall_mm) / ax)  # the sclera's outer surface, where the port is
    spec.add_mesh(
        name="sclera",
        uservert=outer.ravel().tolist(),
        userface=faces[:, ::-1].ravel().tolist(),
        inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL,
    )
    cone_v, cone_f = _cone(cfg.tool)
    spec.add_mesh(name="needle_tip", uservert=cone_v.ravel().tolist(), userface=cone_f.ravel().tolist())

    dflt = spec.default
    dflt.geom.contype = 0
    dflt.geom.conaffinity = 0
    dflt.geom.group = 0

    wb = spec.worldbody
    wb.add_camera(
        name="microscope",
        pos=[0.0, 0.0, cfg.camera.distance_mm],
        quat=[1, 0, 0, 0],
        fovy=camera_fovy_deg(cfg.camera, cfg.eye),
    )

    stage = wb.add_body(name="eye_stage", mocap=True, pos=[0.0, 0.0, 0.0])
    stage.add_geom(name="retina", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="retina", material="retina")
    stage.add_geom(
        name="sclera",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname="sclera",
        material="sclera",
        group=UNRENDERED_GROUP,
    )
    stage.add_light(
        name="chandelier",
        type=mujoco.mjtLightType.mjLIGHT_SPOT,
        castshadow=True,
        pos=[0.0, 0.0, -6.0],
        dir=[0.0, 0.0, -1.0],
        cutoff=cfg.light.cutoff_deg,
        exponent=2.0,
        diffuse=[cfg.light.diffuse, cfg.light.diffuse * 0.97, cfg.light.diffuse * 0.9],
        specular=[0.3, 0.3, 0.3],
        ambient=[0.0, 0.0, 0.0],
        attenuation=[1.0, 0.0, 0.0],
    )

    r = cfg.tool.diameter_mm / 2
    tool = wb.add_body(name="tool", mocap=True, pos=[0.0, 0.0, 0.0])
    half = cfg.tool.length_mm / 2
    tool.add_geom(
        name="needle_shaft",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[r, half, 0.0],
        pos=[-(cfg.tool.cone_mm + half), 0.0, 0.0],
        quat=_Z_TO_X,
        material="steel",
    )
    tool.add_geom(name="needle_tip", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="needle_tip", material="steel")
    tool.add_site(name="tip", size=[0.02, 0.0, 0.0], rgba=[0, 0, 0, 0])

    forceps = wb.add_body(name="forceps", mocap=True, pos=PARKED.tolist())
    forceps.add_geom(
        name="forceps_shaft",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.3, FORCEPS_SHAFT_MM / 2, 0.0],
        pos=[-(FORCEPS_JAW_MM + FORCEPS_SHAFT_MM / 2), 0.0, 0.0],
        quat=_Z_TO_X,
        material="forceps",
    )
    for side in (-1.0, 1.0):  # two jaws opening by ±8°, ending at the body origin
        ang = side * math.radians(8.0)
        q = [math.cos(ang / 2), 0.0, 0.0, math.sin(ang / 2)]
        jaw = forceps.add_body(name=f"forceps_jaw{'lr'[side > 0]}", pos=[-FORCEPS_JAW_MM, 0.0, 0.0], quat=q)
        jaw.add_geom(
            name=f"forceps_jaw{'lr'[side > 0]}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[0.12, FORCEPS_JAW_MM / 2, 0.0],
            pos=[FORCEPS_JAW_MM / 2, 0.0, 0.0],
            quat=_Z_TO_X,
            material="forceps",
        )
    return spec

"""Drawing the microscope's frame: one function for every renderer, and frames drawn on another thread.

``draw`` is how a frame is rendered (``EyeSim.render`` uses it). A ``View`` is a copy of what one frame of
the simulator needs, taken between control steps; a ``ViewRenderer`` (its own GL context, bound to the
thread that uses it) draws a ``View`` exactly as ``EyeSim.render`` draws the state it was taken from.
"""

from __future__ import annotations

import atexit
import weakref
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from sim.camera import Lens, Pinhole

Array = NDArray[np.float64]
Remap = tuple[NDArray[np.float32], NDArray[np.float32]]  # cv2.remap's maps: the lens (Lens.remap_grids)


def draw(
    renderer: mujoco.Renderer,
    data: mujoco.MjData,
    option: mujoco.MjvOption,
    unshadowed: frozenset[int] | set[int],
    ghosts: frozenset[int] | set[int] = frozenset(),
) -> NDArray[np.uint8]:
    """The undistorted render (H, W, 3) uint8 of ``data`` from the microscope camera: ``unshadowed`` geoms
    left out of the shadow map, ``ghosts`` drawn fully transparent (MuJoCo still puts them in the map)."""
    renderer.update_scene(data, camera="microscope", scene_option=option)
    scn = renderer.scene
    for i in range(scn.ngeom if ghosts or unshadowed else 0):
        g = scn.geoms[i]
        if g.objtype != mujoco.mjtObj.mjOBJ_GEOM:
            continue
        if g.objid in ghosts:
            g.rgba[3] = 0.0
        if g.objid in unshadowed:
            g.category = mujoco.mjtCatBit.mjCAT_DECOR  # MuJoCo leaves decor out of the shadow map
    return renderer.render().copy()


def distort(img: NDArray, remap: Remap, nearest: bool = False) -> NDArray:
    """The pinhole render through the lens (``Lens.remap_grids``)."""
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.remap(img, remap[0], remap[1], interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


@dataclass(frozen=True)
class View:
    """What one frame of the simulator needs, copied at a time between control steps."""

    model: mujoco.MjModel  # the simulator's (shared: only a reset changes it, never while a view is drawn)
    data: mujoco.MjData  # a copy
    option: mujoco.MjvOption
    unshadowed: frozenset[int]
    remap: Remap  # the episode's lens
    texture: int  # the fundus texture's id, and the version of its pixels (a new eye paints new ones)
    texture_version: int
    time: float  # simulator time [s]
    # where the tip and the sclera port are, and the episode's projection: their pixels, for clients
    points: Array  # (2, 3) world
    lens: Lens
    pinhole: Pinhole

    def pixels(self) -> Array:
        """The tip's and the port's displayed pixels (2, 2), as ``EyeSim.tip_and_port_pixels`` gives them."""
        return self.lens.to_display(self.pinhole.project(self.points))


class ViewRenderer:
    """Draws ``View``s with a renderer of its own, made on first use on the calling thread (a GL context is
    bound to the thread that made it): use it from one thread, and close it there."""

    def __init__(self, height: int, width: int) -> None:
        self.height, self.width = height, width
        self._renderer: mujoco.Renderer | None = None
        self._model: mujoco.MjModel | None = None
        self._texture_version = -1

    def render(self, view: View) -> NDArray[np.uint8]:
        if self._renderer is None or self._model is not view.model:  # a new eye compiles a new model
            self.close()
            self._renderer = open_renderer(view.model, self.height, self.width)
            self._model, self._texture_version = view.model, view.texture_version
        elif self._texture_version != view.texture_version:  # the model's texture has been repainted
            gl = getattr(self._renderer, "_gl_context", None)
            if gl is not None:
                gl.make_current()
            mujoco.mjr_uploadTexture(view.model, self._renderer._mjr_context, view.texture)
            self._texture_version = view.texture_version
        return distort(draw(self._renderer, view.data, view.option, view.unshadowed), view.remap)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer, self._model = None, None


# Renderers still open (their simulator neither closed nor collected), closed at interpreter exit.
_OPEN_RENDERERS: weakref.WeakSet[mujoco.Renderer] = weakref.WeakSet()


def _close_open_renderers() -> None:
    for r in list(_OPEN_RENDERERS):
        r.close()
    _OPEN_RENDERERS.clear()


def open_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A renderer that is closed at exit while its GL display still exists. MuJoCo's EGL backend registers
    ``eglTerminate`` with atexit when it makes its first context; atexit runs the last registered first, so
    the close is registered again after every new context, to run before it (a renderer freed after it
    prints EGL errors at exit)."""
    r = mujoco.Renderer(model, height, width)
    _OPEN_RENDERERS.add(r)
    atexit.unregister(_close_open_renderers)
    atexit.register(_close_open_renderers)
    return r

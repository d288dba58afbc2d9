"""The viser 3-D view: the eye (true sphere translucent, the fitted one as a wireframe), the retina points
localization predicted, the points the tasks have seen sharply with the running sphere fitted to them, the
needle and its axis, the sclera port, the goal, the plan and the executed path.
Scene units are mm, as everywhere."""

from __future__ import annotations

from typing import Any

import numpy as np

from planning.lie import Array
from sim.scene import FORCEPS_JAW_MM, FORCEPS_SHAFT_MM


def _no_share(*_: Any, **__: Any) -> None:
    """What the 3-D view answers a request to share it: nothing (no relay is opened)."""
    return None


class Scene3D:
    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        import viser  # only the service needs it

        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = int(self.server.get_port())
        self.scene = self.server.scene
        # dark as the page; the controls minimized (a bar), as the page's frame is ~700×350; no sharing: it
        # would send a surgical view through viser's public relay. Hiding the button is not enough: any
        # client of this port may still ask for a share URL, and viser looks this method up per request
        self.server.gui.configure_theme(dark_mode=True, control_width="small", show_share_button=False)
        self.server.request_share_url = _no_share  # type: ignore[method-assign]
        self.server.gui.main_panel.minimize()
        # look down into the eye from above and to the side, as the microscope does, close enough that the
        # eye fills the page's frame (units: mm)
        self.server.initial_camera.position = (0.0, -26.0, 20.0)
        self.server.initial_camera.look_at = (0.0, 0.0, -8.0)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self._eye: tuple[Any, Any] | None = None  # the true eye's and the port's handles
        self._tool: Array | None = None  # the (tip, axis) last drawn
        # what rides on the eye, by group: its nodes with their positions as drawn, and where the port was
        # then; each moves by the port's travel since (on a moving eye it stays where it was drawn on it)
        self._riders: dict[str, tuple[list[tuple[Any, Array]], Array]] = {}
        self._task = self.scene.add_frame("/task", show_axes=False)  # the task's goal, plan and path

    def close(self) -> None:
        self.server.stop()

    def eye(
        self, centre: Array, radius: float, port: Array, forceps: tuple[Array, Array] | None = None
    ) -> None:
        """A new eye: the true sphere, translucent, and its sclera port; the last eye's fit and tasks go.
        ``forceps`` (its tip and axis), when in view: drawn as the simulator has it (jaws and shaft as one
        line), riding on the eye as it does there."""
        gone = ("/eye/fit", "/eye/points", "/eye/known", "/eye/running", "/eye/forceps")
        for name in (*gone, "/task/goal", "/task/plan", "/task/path"):
            self.scene.remove_by_name(name)
        self._riders.clear()
        if forceps is not None:
            tip, axis = (np.asarray(v, float) for v in forceps)
            seg = np.array([[tip - (FORCEPS_JAW_MM + FORCEPS_SHAFT_MM) * axis, tip]], np.float32)
            line = self.scene.add_line_segments("/eye/forceps", seg, (140, 143, 155), thickness=0.5)
            self._ride("forceps", [line], port)
        self._task.position = (0.0, 0.0, 0.0)
        self._eye = (
            self.scene.add_icosphere(
                "/eye/true",
                radius=radius,
                color=(230, 120, 70),
                subdivisions=4,
                opacity=0.25,
                position=tuple(centre),
            ),
            self.scene.add_icosphere("/eye/port", radius=0.4, color=(255, 255, 0), position=tuple(port)),
        )

    def _ride(self, group: str, nodes: list[Any], port: Array) -> None:
        """``nodes`` ride on the eye from here, drawn with the port at ``port``."""
        self._riders[group] = ([(h, np.array(h.position, float)) for h in nodes], np.array(port, float))

    def eye_at(self, centre: Array, port: Array) -> None:
        """The eye where it is now: a moving eye's sphere and port move in the view as in the simulator, and
        all that rides on it (the fit and its points, the last task's goal, plan and path) as the port has
        since it was drawn."""
        if self._eye is not None:
            self._eye[0].position, self._eye[1].position = tuple(centre), tuple(port)
        for nodes, port0 in self._riders.values():
            travel = np.asarray(port, float) - port0
            for h, drawn in nodes:
                h.position = tuple(drawn + travel)

    def shown(self) -> dict[str, Array | None]:
        """Where the view shows the true eye's centre and the tool's tip (None before the first)."""
        eye = None if self._eye is None else np.array(self._eye[0].position, float)  # a copy: viser
        return {"eye": eye, "tip": None if self._tool is None else self._tool[0:3].copy()}  # updates in place

    def fit(self, centre: Array, radius: float, points: Array, inliers: Array, port: Array) -> None:
        """The fitted sphere, with the survey's points (inliers blue) where there are any (a vessel task's
        own localization does not keep them), as fitted with the port at ``port``."""
        sphere = self.scene.add_icosphere(
            "/eye/fit",
            radius=radius,
            color=(200, 60, 255),
            subdivisions=3,
            wireframe=True,
            position=tuple(centre),
        )
        P = np.asarray(points, np.float32).reshape(-1, 3)
        cloud = None
        if len(P):
            colors = np.where(np.asarray(inliers, bool)[:, None], [[40, 120, 255]], [[255, 40, 40]])
            cloud = self.scene.add_point_cloud("/eye/points", P, colors.astype(np.uint8), point_size=0.3)
        else:
            self.scene.remove_by_name("/eye/points")
        self._ride("fit", [sphere] if cloud is None else [sphere, cloud], port)

    def known(self, points: Array, running: tuple[Array, float] | None, port: Array) -> None:
        """The retina points the tasks have seen sharply (orange) and the running sphere fitted to them (a
        grey wireframe; None: too few yet, or the eye localized), as they are with the port at ``port``."""
        nodes: list[Any] = []
        P = np.asarray(points, np.float32).reshape(-1, 3)
        if len(P):
            colors = np.tile(np.array([[255, 150, 30]], np.uint8), (len(P), 1))
            nodes.append(self.scene.add_point_cloud("/eye/known", P, colors, point_size=0.35))
        else:
            self.scene.remove_by_name("/eye/known")
        if running is not None:
            nodes.append(
                self.scene.add_icosphere(
                    "/eye/running",
                    radius=float(running[1]),
                    color=(150, 150, 150),
                    subdivisions=2,
                    wireframe=True,
                    position=tuple(running[0]),
                )
            )
        else:
            self.scene.remove_by_name("/eye/running")
        self._ride("known", nodes, port)

    def tool(self, tip: Array, axis: Array, shaft_mm: float = 14.0) -> None:
        pose = np.concatenate([tip, axis]).astype(float)
        if self._tool is not None and np.allclose(pose, self._tool, rtol=0.0, atol=1e-4):
            return  # at rest: nothing to send (the idle ticks call this at their rate)
        self._tool = pose
        seg = np.array([[tip - shaft_mm * axis, tip]], np.float32)
        self.scene.add_line_segments("/tool/needle", seg, (200, 200, 210), thickness=0.32)
        self.scene.add_icosphere("/tool/tip", radius=0.2, color=(0, 220, 255), position=tuple(tip))

    def goal(self, p: Array | None) -> None:
        if p is None:
            self.scene.remove_by_name("/task/goal")
            return
        self.scene.add_icosphere("/task/goal", radius=0.15, color=(0, 255, 0), position=tuple(p))

    def polyline(self, name: str, pts: Array, color: tuple[int, int, int]) -> None:
        P = np.asarray(pts, np.float32)
        if len(P) < 2:
            return
        seg = np.stack([P[:-1], P[1:]], axis=1)
        self.scene.add_line_segments(name, seg, color, thickness=0.08)

    def task(self, record: dict[str, Any], goal: Array | None, port: Array) -> None:
        """A task's goal, last plan and flown path, in the world as they are with the port at ``port``;
        what it has none of yet, the last task's goes."""
        self._task.position = (0.0, 0.0, 0.0)
        self._ride("task", [self._task], port)
        self.goal(goal)
        plans = record.get("plans") or []
        path = record.get("path") or []
        if plans:
            self.polyline("/task/plan", np.array(plans[-1]["tip"]), (255, 200, 0))
        else:
            self.scene.remove_by_name("/task/plan")
        if len(path) > 1:
            self.polyline("/task/path", np.array(path)[:, 1:4], (0, 255, 120))
        else:
            self.scene.remove_by_name("/task/path")

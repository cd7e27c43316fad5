"""meshcat playback of a gait: the robot's visual geometry, contact-force arrows, the COM path; live or as one page.

``GaitViewer`` starts its own meshcat server (a subprocess that outlives its parent unless killed, so ``close`` kills
it and the viewer is a context manager). ``play`` loops the motion in real time until Ctrl-C (frames are chosen by
the wall clock, so a slow connection drops frames instead of slowing the gait down); ``html`` stores the same motion
as a meshcat animation and returns the server's self-contained static page (three.js and every mesh inlined), which
a browser plays without any server.

Animations in meshcat carry position, quaternion and scale per node, never a whole matrix, so everything animated
is placed with a rigid transform and sized with the ``scale`` property: an arrow is a unit cylinder hung under a
node whose y axis points along the force and whose y scale is the force's length.
"""

from __future__ import annotations

import time
from types import TracebackType

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from meshcat.animation import Animation
from pinocchio.visualize import MeshcatVisualizer

from hybridopt.model.robot import Robot
from hybridopt.viz.playback import Playback, base_x_index

ROOT = "gait"
FORCE_SCALE = 0.5  # arrow length in m per body weight of force
ARROW_RADIUS = 0.012
_TINY = 1e-6  # the scale of a hidden arrow (zero would make three.js's matrix singular)


def visual_model(robot: Robot) -> pin.GeometryModel:
    """The robot's visual geometry (meshes for the G1, primitive cylinders for RABBIT) from its URDF."""
    return pin.buildGeomFromUrdf(
        robot.model,
        str(robot.spec.urdf),
        pin.GeometryType.VISUAL,
        package_dirs=[str(p) for p in robot.spec.package_dirs],
    )


def _rotation_y_to(direction: np.ndarray) -> np.ndarray:
    """A rotation taking the y axis (meshcat's cylinder axis) to ``direction`` (any unit vector)."""
    return pin.Quaternion.FromTwoVectors(np.array([0.0, 1.0, 0.0]), direction).toRotationMatrix()


def arrow_pose(point: np.ndarray, force: np.ndarray, weight: float) -> tuple[np.ndarray, float]:
    """(4×4 rigid transform at ``point`` with y along ``force``, arrow length in m); length 0 for no force."""
    T = np.eye(4)
    T[:3, 3] = point
    norm = float(np.linalg.norm(force))
    if norm < 1e-9:
        return T, 0.0
    T[:3, :3] = _rotation_y_to(force / norm)
    return T, FORCE_SCALE * norm / weight


class GaitViewer:
    """A meshcat scene of one robot; draw a :class:`Playback` live (``play``) or into a page (``html``)."""

    def __init__(self, robot: Robot, zmq_url: str | None = None) -> None:
        self.robot = robot
        self.vis = meshcat.Visualizer(zmq_url=zmq_url)
        self.server_proc = getattr(self.vis.window, "server_proc", None)
        try:
            self.geom = visual_model(robot)
            self.viz = MeshcatVisualizer(robot.model, self.geom, self.geom)
            self.viz.initViewer(viewer=self.vis[ROOT])
            self.viz.loadViewerModel(rootNodeName="robot")
            self.vis["/Grid"].set_property("visible", False)
            self.vis["/Axes"].set_property("visible", False)
        except BaseException:
            self.close()
            raise
        self._contacts: list[str] = []

    # -------------------------------------------------------------------------------------------- scene
    @property
    def url(self) -> str:
        return self.vis.url()

    def _node(self, *parts: str) -> meshcat.Visualizer:
        return self.vis[ROOT + "/" + "/".join(parts)]

    def load(self, playback: Playback) -> None:
        """Static parts for this motion: ground, COM path, one arrow per contact, the camera; then frame 0."""
        com, base_x = playback.com, playback.q[:, base_x_index(self.robot)]
        x0, x1 = min(float(base_x.min()), float(com[:, 0].min())), max(float(base_x.max()), float(com[:, 0].max()))
        ground = self._node("ground")
        ground.set_object(mg.Box([x1 - x0 + 1.5, 1.0, 0.01]), mg.MeshLambertMaterial(color=0xB0B0B0))
        ground.set_transform(pin.SE3(np.eye(3), np.array([(x0 + x1) / 2, 0.0, -0.005])).homogeneous)
        self._node("com_path").set_object(
            mg.Line(mg.PointsGeometry(com.T.astype(np.float32)), mg.LineBasicMaterial(color=0xE08000, linewidth=2))
        )
        self._node("com").set_object(mg.Sphere(0.025), mg.MeshLambertMaterial(color=0xE08000))
        self._contacts = list(playback.contact_names)
        cylinder = pin.SE3(np.eye(3), np.array([0.0, 0.5, 0.0])).homogeneous  # unit cylinder from 0 to 1 along y
        for name in self._contacts:
            shaft = self._node("forces", name, "shaft")
            shaft.set_object(mg.Cylinder(1.0, ARROW_RADIUS), mg.MeshLambertMaterial(color=0xD02020))
            shaft.set_transform(cylinder)
        self.set_camera(
            target=np.array([(x0 + x1) / 2, 0.0, float(com[:, 2].mean())]), distance=max(1.8, 0.8 * (x1 - x0))
        )
        self.show_frame(playback, 0)

    def set_camera(self, target: np.ndarray, distance: float) -> None:
        """Look at ``target`` from the robot's right side, slightly from above (a side view of a sagittal gait).

        meshcat's orbit controls always aim at the world origin, so the scene is moved instead (``target`` to the
        origin), and the camera's position is in a y-up frame (``rotated``): offset (dx, dy, dz) is (dx, dz, -dy)."""
        self.vis[ROOT].set_transform(pin.SE3(np.eye(3), -np.asarray(target, dtype=float)).homogeneous)
        offset = np.array([0.1 * distance, -distance, 0.15 * distance])
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", [offset[0], offset[2], -offset[1]])

    def _frame_commands(self, playback: Playback, i: int):
        """(node path parts, rigid transform, scale or None) for everything that moves in frame ``i``."""
        data, model = self.viz.visual_data, self.robot.model
        pin.forwardKinematics(model, self.viz.data, playback.q[i])
        pin.updateGeometryPlacements(model, self.viz.data, self.geom, data)
        for k, obj in enumerate(self.geom.geometryObjects):
            name = self.viz.getViewerNodeName(obj, pin.GeometryType.VISUAL)  # "robot/visuals/<geometry>"
            scale = None if np.allclose(obj.meshScale, 1.0) else [float(c) for c in obj.meshScale]
            yield tuple(name.split("/")), data.oMg[k].homogeneous, scale
        T = np.eye(4)
        T[:3, 3] = playback.com[i]
        yield ("com",), T, None
        weight = self.robot.mass * 9.81
        for j, name in enumerate(self._contacts):
            T, length = arrow_pose(playback.points[i, j], playback.forces[i, j], weight)
            yield ("forces", name), T, [1.0, max(length, _TINY), 1.0] if length > 0 else [_TINY] * 3

    def show_frame(self, playback: Playback, i: int) -> None:
        """Place everything for frame ``i``. The scale goes into the matrix (meshcat decomposes it): a separate
        ``scale`` property would be undone by the transform when a static page replays properties first."""
        for parts, T, scale in self._frame_commands(playback, i):
            self._node(*parts).set_transform(T if scale is None else T @ np.diag([*scale, 1.0]))

    def animation(self, playback: Playback) -> Animation:
        """The whole motion as a meshcat animation at the playback's frame rate (real time in the browser)."""
        anim = Animation(default_framerate=playback.fps)
        for i in range(len(playback.t)):
            with anim.at_frame(self.vis[ROOT], i) as frame:
                for parts, T, scale in self._frame_commands(playback, i):
                    node = frame["/".join(parts)]
                    node.set_transform(T)
                    if scale is not None:
                        node.set_property("scale", "vector3", scale)
        return anim

    def html(self, playback: Playback, repetitions: int = 10_000) -> str:
        """A self-contained page that plays the motion in a loop (``repetitions`` times) without a server."""
        self.load(playback)
        self.vis.set_animation(self.animation(playback), play=True, repetitions=repetitions)
        return self.vis.static_html()

    def play(self, playback: Playback, loops: int | None = None) -> int:
        """Loop the motion in real time until Ctrl-C (or ``loops`` times); returns the number of frames sent."""
        self.load(playback)
        sent, start, n = 0, time.perf_counter(), len(playback.t)
        try:
            while True:
                elapsed = time.perf_counter() - start
                if loops is not None and elapsed >= loops * playback.duration:
                    break
                i = min(int((elapsed % playback.duration) * playback.fps), n - 1)
                self.show_frame(playback, i)
                sent += 1
                wait = start + (elapsed // (1 / playback.fps) + 1) / playback.fps - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
        except KeyboardInterrupt:
            pass
        return sent

    # ------------------------------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Stop the meshcat server this viewer started (it would outlive this process otherwise)."""
        proc, self.server_proc = self.server_proc, None
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)

    def __enter__(self) -> GaitViewer:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

"""meshcat playback of a gait: the robot's visual geometry, contact-force arrows, the COM path; live or as one page.

``GaitViewer`` starts its own meshcat server (:mod:`hybridopt.viz.meshcat_server`: its web port on 127.0.0.1 unless
another host is asked for; a subprocess that dies with the viewer's process however that ends, and that ``close``
kills, the viewer being a context manager). ``play`` loops the motion in real time until Ctrl-C (frames are chosen
by the wall clock, so a slow connection drops frames instead of slowing the gait down). ``GaitViewer(serve=False)``
starts no server at all: its scene is recorded in this process, and ``html`` returns the self-contained static
page of the same motion as a meshcat animation (three.js and every mesh inlined), made by meshcat's own code,
which a browser plays without any server.

Animations in meshcat carry position, quaternion and scale per node, never a whole matrix, so everything animated
is placed with a rigid transform and sized with the ``scale`` property: an arrow is a unit cylinder hung under a
node whose y axis points along the force and whose y scale is the force's length.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from types import TracebackType
from typing import Any

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.animation import Animation
from meshcat.servers.tree import SceneTree
from meshcat.servers.zmqserver import ZMQWebSocketBridge
from pinocchio.visualize import MeshcatVisualizer

from hybridopt.errors import HybridoptError
from hybridopt.model.robot import Robot
from hybridopt.viz.meshcat_server import DEFAULT_HOST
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


class ViewerError(HybridoptError, RuntimeError):
    """The meshcat server could not be started (the message says why)."""


def start_server(host: str = DEFAULT_HOST) -> tuple[subprocess.Popen, str]:
    """Start :mod:`hybridopt.viz.meshcat_server` on ``host``: (the process, its ZMQ URL). It dies with this process."""
    try:
        socket.getaddrinfo(host, None)
    except OSError as e:
        raise ViewerError(f"--host {host!r}: not an address ({e})") from None
    command = [sys.executable, "-u", "-m", "hybridopt.viz.meshcat_server", "--host", host, "--parent", str(os.getpid())]
    # the server's later output goes to a file: a pipe nobody reads would fill up and stop it
    with tempfile.TemporaryFile() as errors:
        proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=errors)
        try:
            for line in proc.stdout:  # type: ignore[union-attr]  # until its URLs, or its end
                text = line.decode("utf-8", "replace").strip()
                if text.startswith("zmq_url="):
                    return proc, text.removeprefix("zmq_url=")
            proc.wait()
            errors.seek(0)
            tail = " ".join(errors.read().decode("utf-8", "replace").strip().splitlines()[-3:])
            raise ViewerError(f"the meshcat server did not start (exit code {proc.returncode}): {tail}")
        except BaseException:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            raise


class _Reply:
    """Where meshcat's bridge sends its replies when it runs in this process: the last one is kept."""

    last = b""

    def send(self, data: bytes) -> None:
        self.last = data


class PageWindow:
    """A meshcat window without a server: every command is kept in the scene tree as meshcat's server keeps it
    (its own bridge, run in this process on the command frames it would receive), and :meth:`get_scene` returns
    the static page that server would return. No process, no port."""

    server_proc = None
    web_url = None

    def __init__(self) -> None:
        bridge = ZMQWebSocketBridge.__new__(ZMQWebSocketBridge)  # its command handling only: no sockets
        bridge.tree, bridge.websocket_pool, bridge.zmq_socket = SceneTree(), set(), _Reply()
        self._bridge = bridge

    def send(self, command: Any) -> None:
        data = command.lower()
        self._bridge.handle_zmq([data["type"].encode("utf-8"), data["path"].encode("utf-8"), umsgpack.packb(data)])

    def get_scene(self) -> str:
        self._bridge.handle_zmq([b"get_scene"])
        return self._bridge.zmq_socket.last.decode("utf-8")


class GaitViewer:
    """A meshcat scene of one robot; draw a :class:`Playback` live (``play``) or into a page (``html``).

    ``serve``: start a meshcat server for ``play``, its web page on ``host`` (loopback unless asked) and its
    command socket on loopback whatever the host; without it nothing listens and ``html`` is what there is to use.
    ``zmq_url``: use a meshcat server that is already running instead."""

    def __init__(self, robot: Robot, zmq_url: str | None = None, host: str = DEFAULT_HOST, serve: bool = True) -> None:
        self.robot = robot
        self.server_proc: subprocess.Popen | None = None
        if not serve:
            self.vis = meshcat.Visualizer(window=PageWindow())
        else:
            if zmq_url is None:
                self.server_proc, zmq_url = start_server(host)
            try:
                self.vis = meshcat.Visualizer(zmq_url=zmq_url)
            except BaseException:
                self.close()
                raise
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
    def url(self) -> str | None:
        """The page of the live viewer (None without a server)."""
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

"""Offscreen video of environment 0 (MuJoCo Renderer; headless: MUJOCO_GL=osmesa, set before mujoco is
imported, with Debian's libosmesa6; play.py sets it when there is no display).

Frames are collected during evaluation and written as an animated GIF with Pillow (no ffmpeg here). The
Renderer is closed explicitly: leaving it to the garbage collector crashes OSMesa at interpreter exit.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from rl_consumer.env import G1RunEnv


class VideoRecorder:
    def __init__(self, env: G1RunEnv, width: int = 320, height: int = 240, every: int = 2) -> None:
        # env 0's state, shown on the model with the link meshes (the simulated one may have capsules)
        self.model = env.task.render_model()
        self.data = mujoco.MjData(self.model)
        try:
            self.renderer = mujoco.Renderer(self.model, height=height, width=width)
        except Exception as err:  # no GL context: name what is missing instead of a GL backtrace
            raise RuntimeError(
                f"offscreen rendering is unavailable ({err}); without a display MuJoCo needs OSMesa "
                "(Debian: apt install libosmesa6; play.py then sets MUJOCO_GL=osmesa)"
            ) from err
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = int(self.model.jnt_bodyid[0])
        self.camera.distance, self.camera.elevation, self.camera.azimuth = 3.0, -15.0, 90.0
        self.every, self.count = every, 0
        self.frames: list[np.ndarray] = []

    def __call__(self, env: G1RunEnv) -> None:
        self.count += 1
        if self.count % self.every == 0:
            raw = env.backend.raw()  # the copied-out state, without assembling the whole batch's SimState
            self.data.qpos[:], self.data.qvel[:] = raw.qpos[0].numpy(), raw.qvel[0].numpy()
            mujoco.mj_forward(self.model, self.data)
            self.renderer.update_scene(self.data, camera=self.camera)
            self.frames.append(self.renderer.render().copy())

    def save(self, path: str | Path, fps: float) -> Path:
        from PIL import Image

        path = Path(path)
        images = [Image.fromarray(f) for f in self.frames]
        if not images:
            raise RuntimeError("no frames recorded")
        images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
        return path

    def close(self) -> None:
        self.renderer.close()

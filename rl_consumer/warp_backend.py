"""mujoco-warp behind the same interface as :class:`rl_consumer.backend.MujocoCpuBackend`: every environment a
world of one batched Data (``nworld = num_envs``), stepped by warp kernels on a GPU or on warp's CPU device.

The policy step is the CPU backend's, stage for stage: ``decimation`` calls to ``step`` (each runs the whole
forward pass at its state, then integrates), then the position and velocity stages and their sensors at the new
state (``step1``). Positions, velocities and kinematic sensors describe the new state; contact sensors and actuator
forces stay those of the last step's solve, as in C MuJoCo. On a CUDA device the step and the reset's forward pass
are captured once as CUDA graphs and replayed.

Per-environment parameters are the model's batched fields (``put_model(batch_sizes=...)``: one row per world),
written through torch views and propagated to the derived constants by ``set_const``. State, controls and
sensors are zero-copy torch views of warp's arrays (``wp.to_torch``). mujoco-warp computes in float32:
:meth:`MujocoWarpBackend.assemble` hands the env float64, as the CPU backend does.

mujoco-warp resets and runs the forward pass on all worlds at once: a reset or push keeps the outputs that the
other environments' next read must still see (their contact forces and actuator forces) by restoring their rows.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import mujoco
import numpy as np
import torch

try:
    import mujoco_warp as mjw
    import warp as wp
except ImportError as err:  # the optional extra: pip install -e ".[warp]"
    raise ImportError('the warp backend needs mujoco-warp and warp-lang: pip install -e ".[warp]"') from err

from rl_consumer.backend import ParamTargets, PhysicsParams, RawState, SensorLayout, SimState, assemble_state

# contacts and constraint rows allocated per world: the feet's boxes on the floor (pyramidal cones, four rows a
# contact), a fallen robot's links, joint limits and the joints' friction loss, with room to spare; a world that
# needs more loses the excess (mujoco-warp warns), so these are generous
NCONMAX = 64
NJMAX = 320


class MujocoWarpBackend:
    """mujoco-warp's batched simulation (one world per environment) on warp device `device`."""

    RANDOMIZED_FIELDS = (
        "actuator_gainprm",
        "actuator_biasprm",
        "body_ipos",
        "body_mass",
        "geom_solref",
        "geom_friction",
        "dof_frictionloss",
        "dof_armature",
    )
    # what set_const derives from them, per world too: left shared, every world would get the last world's
    DERIVED_FIELDS = ("body_subtreemass", "body_invweight0", "dof_invweight0", "actuator_acc0")

    def __init__(
        self,
        model: mujoco.MjModel,
        num_envs: int,
        decimation: int,
        torso_body: int,
        randomized: bool = True,
        max_speed: float = 1e3,
        device: str = "cpu",
        nconmax: int = NCONMAX,
        njmax: int = NJMAX,
    ) -> None:
        self.num_envs, self.decimation, self.randomized = num_envs, decimation, randomized
        self.mj_model = model
        self.device = wp.get_device(device)
        self.torch_device = torch.device(wp.device_to_torch(self.device))
        batch = dict.fromkeys(self.RANDOMIZED_FIELDS + self.DERIVED_FIELDS, num_envs) if randomized else None
        with wp.ScopedDevice(self.device):
            self.m = mjw.put_model(model, batch_sizes=batch)
            self.d = mjw.make_data(model, nworld=num_envs, nconmax=nconmax, njmax=njmax)
            self._reset_mask = wp.zeros(num_envs, dtype=bool)
        # a world that outgrows its constraint rows is flagged unstable (and reset), not printed about every step
        self.m.opt.warn_overflow = 0
        self._njmax = njmax
        self.layout = _to(SensorLayout.of(model, max_speed), self.torch_device)
        self.targets = ParamTargets(model, torso_body)
        v = wp.to_torch
        d = self.d
        self._qpos, self._qvel, self._ctrl = v(d.qpos), v(d.qvel), v(d.ctrl)
        self._sensors, self._force, self._qacc = v(d.sensordata), v(d.actuator_force), v(d.qacc)
        self._nefc = v(d.nefc)
        self._mask = v(self._reset_mask)
        self.params = {name: v(getattr(self.m, name)) for name in self.RANDOMIZED_FIELDS} if randomized else {}
        self._flagged = torch.zeros(num_envs, dtype=torch.bool, device=self.torch_device)
        # on a GPU the env's tensor work reads a host copy (it runs on the CPU); on warp's CPU device the views
        self._host = self.torch_device.type != "cpu"
        live = RawState(self._qpos, self._qvel, self._sensors, self._force, self._flagged)
        self._raw = _pinned_like(live) if self._host else live
        self._live = live
        # the sensor columns on the device of the tensors the env assembles
        self._read_layout = _to(self.layout, torch.device("cpu")) if self._host else self.layout
        self._graphs: dict[str, object] = {}
        self._seen: set[str] = set()
        self._state: SimState | None = None

    # ------------------------------------------------------------------------------------------ interface
    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        ids = self._ids(env_ids)
        if not len(ids):
            return
        self._mask.zero_()
        self._mask[ids] = True
        keep = ~self._mask
        sensors, force = self._sensors.clone(), self._force.clone()
        with self._engine():
            mjw.reset_data(self.m, self.d, reset=self._reset_mask)
        self._qpos[ids] = self._tensor(qpos)
        self._qvel[ids] = self._tensor(qvel)
        self._ctrl[ids] = self._tensor(np.asarray(qpos)[:, 7:])  # hold the reset pose until the first action
        self._launch("forward", self._forward)
        # the forward pass ran on every world: the others keep their last step's contact and actuator forces
        self._sensors[keep], self._force[keep] = sensors[keep], force[keep]
        self._flagged[ids] = False  # their new state is not a divergence
        self._read()

    def step(self, ctrl: np.ndarray) -> None:
        self._ctrl.copy_(self._tensor(ctrl))
        self._launch("step", self._step)
        torch.logical_not(torch.isfinite(self._qacc).all(dim=1), out=self._flagged)
        self._flagged |= self._nefc >= self._njmax  # rows were dropped: its solve is not the model's
        self._read()

    def raw(self) -> RawState:
        return self._raw

    def assemble(self, raw: RawState) -> SimState:
        """:func:`assemble_state` of the read-out in float64 (mujoco-warp's float32 state, widened)."""
        f64 = torch.float64
        wide = RawState(raw.qpos.to(f64), raw.qvel.to(f64), raw.sensors.to(f64), raw.actuator_force.to(f64),
                        raw.flagged)  # fmt: skip
        return assemble_state(wide, self._read_layout)

    def state(self) -> SimState:
        """:meth:`assemble` of :meth:`raw`, once per step, reset or push."""
        if self._state is None:
            self._state = self.assemble(self._raw)
        return self._state

    def set_params(self, env_ids: np.ndarray, params: PhysicsParams) -> None:
        if not self.randomized:
            raise RuntimeError("physics parameters need a randomized backend (randomized=True)")
        ids = self._ids(env_ids)
        if not len(ids):
            return
        self.targets.write(self.params, ids, params, self._convert)
        # mass, armature and gains enter the derived constants; computed for every world, the others' unchanged
        with self._engine():
            mjw.set_const(self.m, self.d)

    def add_base_velocity(self, env_ids: np.ndarray, dv: np.ndarray) -> None:
        ids = self._ids(env_ids)
        if not len(ids):
            return
        self._qvel[ids, 0:3] += self._tensor(dv)
        # kinematic sensors of the pushed state; the others' are recomputed at their unchanged state, and contact
        # sensors and actuator forces (stages not run here) stay the last solve's
        with self._engine():
            mjw.step1(self.m, self.d)
        self._read()

    def get_data(self, env: int) -> mujoco.MjData:
        """Environment `env`'s state as a C MuJoCo MjData (to render it, or to check it with plain MuJoCo)."""
        data = mujoco.MjData(self.mj_model)
        mjw.get_data_into(data, self.mj_model, self.d, world_id=env)
        return data

    def close(self) -> None:
        """The captured graphs and warp's arrays are freed with the backend (kept for the interface)."""
        self._graphs.clear()

    # ------------------------------------------------------------------------------------------ internals
    def _step(self) -> None:
        for _ in range(self.decimation):
            mjw.step(self.m, self.d)
        mjw.step1(self.m, self.d)  # the new state's positions, velocities and their sensors

    def _forward(self) -> None:
        mjw.forward(self.m, self.d)

    @contextlib.contextmanager
    def _engine(self) -> Iterator[None]:
        """Warp work on this backend's device (warp launches on its current device), ordered after the torch writes
        into its arrays before it and before the torch reads after it: torch and warp keep streams of their own."""
        with wp.ScopedDevice(self.device):
            if self.device.is_cuda:
                torch.cuda.current_stream(self.torch_device).synchronize()
            yield
            if self.device.is_cuda:
                wp.synchronize_device(self.device)

    def _launch(self, name: str, work: Callable[[], None]) -> None:
        """Run `work` (warp launches only): replayed as a CUDA graph on a GPU, captured at its second call (the
        first loads and compiles its kernels, which a capture cannot); directly on the CPU."""
        with self._engine():
            graph = self._graphs.get(name)
            if graph is not None:
                wp.capture_launch(graph)
            elif self.device.is_cuda and name in self._seen:
                with wp.ScopedCapture() as capture:
                    work()
                self._graphs[name] = capture.graph
                wp.capture_launch(capture.graph)
            else:
                self._seen.add(name)
                work()

    def _read(self) -> None:
        self._state = None
        if self._host:
            for dst, src in zip(_fields(self._raw), _fields(self._live), strict=True):
                dst.copy_(src)

    def _ids(self, env_ids: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.asarray(env_ids, dtype=np.int64), device=self.torch_device)

    def _convert(self, values: np.ndarray) -> torch.Tensor:
        """A parameter value or index for the model's torch views: floats in warp's float32."""
        return torch.as_tensor(values, dtype=torch.float32 if values.dtype.kind == "f" else None,
                               device=self.torch_device)  # fmt: skip

    def _tensor(self, values: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(values, dtype=torch.float32, device=self.torch_device)


def _fields(raw: RawState) -> tuple[torch.Tensor, ...]:
    return raw.qpos, raw.qvel, raw.sensors, raw.actuator_force, raw.flagged


def _pinned_like(raw: RawState) -> RawState:
    """Host buffers for a device read-out, pinned so that the copy after each step is one DMA per field."""
    return RawState(*(torch.empty(t.shape, dtype=t.dtype, pin_memory=True) for t in _fields(raw)))


def _to(layout: SensorLayout, device: torch.device) -> SensorLayout:
    return SensorLayout(
        pos=layout.pos.to(device),
        quat=layout.quat.to(device),
        vel=layout.vel.to(device),
        com=layout.com.to(device),
        com_vel=layout.com_vel.to(device),
        foot_force=layout.foot_force.to(device),
        foot_found=layout.foot_found.to(device),
        robot_found=layout.robot_found,
        max_speed=layout.max_speed,
    )

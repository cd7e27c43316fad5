"""Policy steps per second of the G1 running environment against raw MuJoCo stepping, measured in the same run.

For 1, 16, 64 and 128 environments: `env.step` (physics + state read + reference, outputs, CLF rewards, observations,
resets; under inference mode, as rsl-rl's runner calls it) beside a twin MuJoCo batch of the same model, the same
per-environment parameters and the same threads, stepped with nothing but `mj_step` (decimation 4, 200 Hz: one
`Batch.step(nstep=4)` call, no outputs bound). Every env step is followed by the twin replaying it (the batch's state
rows before the step and its controls, copied in untimed), so both simulate the same contacts under the same machine
load: on a shared machine the speed drifts by tens of percent within a second, which alternating blocks of many steps
each did not cancel. The twin's step runs right after the env's (its caches then as cold as they are after any other
work; measured ~2% slower than back to back). Steps are summed in blocks, each block's env time is divided by its raw
time, and the block with the median ratio is reported. Overhead = env time / raw time - 1 (target ≤ 25%); "read" is
the backend's share beyond mj_step (the new state's kinematics and sensors, copying them out), "torch" the rest
(reference, outputs, rewards, observations, resets). Two regimes: episodes never end (steady state), and falls end
them (zero actions: the robots fall within a second, so the env pays for resets, randomization draws and reset-state
evaluation every step). The env's own work per step hardly depends on the batch size, so its share falls as the batch
grows: one environment is all overhead, a training batch much less.

Links collide as fitted capsules, as in training; `--body-collision meshes` runs the model with the link meshes
(a 34 MB model, its physics ~1.5x slower).

By default the env's tensor work runs compiled by `torch.compile`, as in training (the first environment of each size
compiles its graphs at its first steps, outside the timing); `--compilers torch eager` also times it eagerly, in
the same run.

    python benchmarks/env.py [--envs 1 16 64 128] [--steps 50] [--blocks 5] [--library PATH] [--body-collision K]
                             [--compilers torch eager]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from mujoco.batch import Batch

from rl_consumer import step as mdp
from rl_consumer.config import DEFAULT_LIBRARY, EnvConfig
from rl_consumer.env import G1RunEnv
from rl_consumer.synthetic import cached_synthetic_library
from rl_consumer.task import BODY_COLLISION, load_task


def raw_twin(env: G1RunEnv) -> Batch:
    """What the env's physics costs with no environment around it: a batch of the same model and threads,
    stepped with nothing but mj_step (no outputs, no stages after); :func:`sync_params` gives it the env's
    per-environment parameters."""
    backend = env.backend
    twin = Batch(backend.batch.model, env.num_envs, nthread=backend.batch.nthread, persistent=True)
    sync_params(env, twin)
    return twin


def sync_params(env: G1RunEnv, twin: Batch) -> None:
    """The env's current randomized parameters (resets redraw them) in the twin."""
    if env.backend.randomized:
        for name, values in env.backend.params.items():
            twin.expand(name)[:] = values
        twin.set_const()


COMPILERS = ("torch", "eager")


def bench(task, n: int, steps: int, blocks: int, threads: int, falls: bool, compiler: str) -> dict[str, float]:
    cfg = EnvConfig(num_envs=n)
    cfg.sim.num_threads = threads
    cfg.sim.compile = compiler != "eager"
    cfg.sim.body_collision = task.body_collision
    if not falls:  # steady state: no episode ends, so no resets (a fallen robot keeps being simulated)
        cfg.terminations.illegal_contact, cfg.terminations.min_base_height = False, -1e9
    env = G1RunEnv(cfg, task=task)
    twin = raw_twin(env)
    decimation = env.backend.decimation
    actions = torch.zeros(n, env.num_actions)
    env_times, raw_times, physics_times = [], [], []
    step_backend = env.backend.step
    spent = [0.0]

    replay: list[tuple[np.ndarray, np.ndarray]] = []

    def timed_backend_step(ctrl) -> None:
        replay.append((env.backend.batch.state.copy(), ctrl.copy()))  # pushes applied; the new targets
        t0 = time.perf_counter()
        step_backend(ctrl)
        spent[0] += time.perf_counter() - t0

    env.backend.step = timed_backend_step  # type: ignore[method-assign]
    # rsl-rl's runner collects rollouts under inference mode (no autograd bookkeeping per operation): the env is
    # timed the way training calls it
    try:
        with torch.inference_mode():
            for _ in range(3):
                env.step(actions)  # warm up: compiles the step's graph
            no_latch = torch.zeros(n, dtype=torch.bool)
            env._run(mdp.retrack, env.state, env.backend.raw(), no_latch, env._noise_draws())  # the after-reset one too
            for _ in range(blocks):
                spent[0] = t_env = t_raw = 0.0
                for _ in range(steps):
                    replay.clear()
                    t0 = time.perf_counter()
                    env.step(actions)
                    t_env += time.perf_counter() - t0
                    ((states, ctrl),) = replay
                    if falls:
                        sync_params(env, twin)  # the parameters of the envs this step reset
                    twin.state[:] = states  # integration state (warmstart included) and the step's controls
                    twin.ctrl[:] = ctrl
                    t0 = time.perf_counter()
                    twin.step(nstep=decimation)
                    t_raw += time.perf_counter() - t0
                env_times.append(t_env)
                raw_times.append(t_raw)
                physics_times.append(spent[0])
    finally:
        env.close()
    # the block with the median ratio is reported (a block's ratio can still catch a burst of load on one side)
    ratios = [e / r for e, r in zip(env_times, raw_times, strict=True)]
    median = sorted(range(blocks), key=ratios.__getitem__)[blocks // 2]
    t_env, t_raw, t_backend = env_times[median], raw_times[median], physics_times[median]
    return {
        "raw": n * steps / t_raw,
        "env": n * steps / t_env,
        "overhead": t_env / t_raw - 1.0,
        "read": (t_backend - t_raw) / t_raw,  # the new state's kinematics and sensors, copying the state out
        "torch": (t_env - t_backend) / t_raw,  # reference, outputs, rewards, observations, resets
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, nargs="+", default=[1, 16, 64, 128])
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--blocks", type=int, default=5)
    p.add_argument("--threads", type=int, default=0, help="physics threads (0: one per core)")
    p.add_argument("--library", default=None, help="default: library/g1_run.h5, else a synthetic G1 library")
    p.add_argument("--body-collision", default="capsules", choices=BODY_COLLISION, help="link collision geometry")
    p.add_argument("--compilers", nargs="+", default=["torch"], choices=COMPILERS,
                   help="how the env's tensor work runs: compiled by torch.compile (as in training), eagerly; each is "
                   "timed in turn")  # fmt: skip
    a = p.parse_args()
    torch.set_num_threads(1)
    library = Path(a.library) if a.library else DEFAULT_LIBRARY
    if not library.is_file():
        library = cached_synthetic_library(Path(tempfile.gettempdir()))
    task = load_task(library, body_collision=a.body_collision)
    print(f"G1 running env, 200 Hz physics, decimation 4, zero actions, library {library.name}, "
          f"{a.body_collision} for the links")  # fmt: skip
    print(f"{'tensor work':>11} {'envs':>5} {'episodes':>9} {'raw MuJoCo':>12} {'env':>12} {'overhead':>9} "
          f"{'= read':>8} {'+ torch':>8}")  # fmt: skip
    print(f"{'':>11} {'':>5} {'':>9} {'steps/s':>12} {'steps/s':>12}")
    for falls in (False, True):
        for n in a.envs:
            for compiler in a.compilers:
                r = bench(task, n, a.steps, a.blocks, a.threads, falls, compiler)
                print(
                    f"{compiler:>11} {n:5d} {'end+reset' if falls else 'no ends':>9} {r['raw']:12.0f} "
                    f"{r['env']:12.0f} {100 * r['overhead']:8.1f}% {100 * r['read']:7.1f}% {100 * r['torch']:7.1f}%",
                    flush=True,
                )


if __name__ == "__main__":
    main()

"""Training at GPU scale: env steps/s of the warp backend beside raw mujoco-warp, PPO iterations/s, GPU memory.

For 1024, 4096 and 8192 environments on one GPU: `env.step` with the warp backend (physics on the GPU, the env's
tensor work as it runs in training) and, paired with it in the same run, raw mujoco-warp stepping the same model
(its own Data, the same decimation, one captured CUDA graph per policy step, nothing read back). Blocks alternate
env and raw so that both see the same GPU clocks; the block with the median ratio is reported. Overhead = env
time / raw time - 1 (goal: at most 30%, and at least 100k env steps/s at 4096 envs on an H100). Then one PPO
training run of a few iterations at 4096 envs (rollout + update) for iterations/s, and the peak GPU memory of the
whole process (warp's arrays and torch's, from the driver).

On a machine with no CUDA GPU it says so and exits 0: nothing is measured.

    python benchmarks/train_gpu.py [--envs 1024 4096 8192] [--steps 20] [--blocks 5] [--ppo-envs 4096]
                                   [--ppo-iterations 3] [--device cuda:0]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from rl_consumer.config import DEFAULT_LIBRARY, EnvConfig, TrainConfig
from rl_consumer.synthetic import cached_synthetic_library
from rl_consumer.task import load_task


def gpu_available(device: str) -> str | None:
    """Why this machine cannot run the benchmark, or None if it can."""
    if not torch.cuda.is_available():
        return "torch sees no CUDA device"
    try:
        import warp as wp
    except ImportError:
        return 'warp-lang is not installed (pip install -e ".[warp]")'
    wp.init()
    if not wp.is_cuda_available():
        return "warp sees no CUDA device"
    return None


def raw_stepper(env, device: str):
    """A function doing one policy step of raw mujoco-warp on the env's model: `decimation` steps of its own Data,
    captured once as a CUDA graph (as the backend's step is), controls held at the default pose."""
    import mujoco_warp as mjw
    import warp as wp

    backend = env.backend
    with wp.ScopedDevice(device):
        d = mjw.make_data(backend.mj_model, nworld=env.num_envs, nconmax=64, njmax=320)
        wp.to_torch(d.qpos).copy_(backend._qpos)
        wp.to_torch(d.ctrl).copy_(backend._ctrl)

        def work() -> None:
            for _ in range(backend.decimation):
                mjw.step(backend.m, d)

        work()  # loads the kernels before the capture
        with wp.ScopedCapture() as capture:
            work()
    return lambda: wp.capture_launch(capture.graph)


def bench_env(task, n: int, steps: int, blocks: int, device: str, compile: bool) -> dict[str, float]:
    from rl_consumer.env import G1RunEnv

    cfg = EnvConfig(num_envs=n, device=device)
    cfg.sim.backend, cfg.sim.compile = "warp", compile
    cfg.terminations.illegal_contact, cfg.terminations.min_base_height = False, -1e9  # steady state: no resets
    env = G1RunEnv(cfg, task=task)
    raw = raw_stepper(env, device)
    actions = torch.zeros(n, env.num_actions)
    env_t, raw_t = [], []
    try:
        with torch.inference_mode():
            for _ in range(3):
                env.step(actions)
                raw()
            torch.cuda.synchronize()
            for _ in range(blocks):
                t0 = time.perf_counter()
                for _ in range(steps):
                    env.step(actions)
                torch.cuda.synchronize()
                t1 = time.perf_counter()
                for _ in range(steps):
                    raw()
                torch.cuda.synchronize()
                env_t.append(t1 - t0)
                raw_t.append(time.perf_counter() - t1)
    finally:
        env.close()
    ratios = [e / r for e, r in zip(env_t, raw_t, strict=True)]
    k = sorted(range(blocks), key=ratios.__getitem__)[blocks // 2]
    return {"raw": n * steps / raw_t[k], "env": n * steps / env_t[k], "overhead": ratios[k] - 1.0}


def bench_ppo(library: str, n: int, iterations: int, device: str) -> float:
    """PPO iterations/s (rollout of the recipe's steps per env + update) at `n` envs, after one warm-up
    iteration."""
    from rl_consumer.distributed import DistributedRunner
    from rl_consumer.env import G1RunEnv

    cfg = TrainConfig()
    cfg.env.library, cfg.env.num_envs, cfg.env.device = library, n, device
    cfg.env.sim.backend, cfg.env.sim.compile = "warp", False
    env = G1RunEnv(cfg.env)
    try:
        runner = DistributedRunner(env, cfg.rsl_rl(), log_dir=None, device=device)
        runner.learn(num_learning_iterations=1)
        torch.cuda.synchronize()
        t0 = time.perf_counter()
        runner.learn(num_learning_iterations=iterations)
        torch.cuda.synchronize()
        return iterations / (time.perf_counter() - t0)
    finally:
        env.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, nargs="+", default=[1024, 4096, 8192])
    p.add_argument("--steps", type=int, default=20, help="policy steps per block")
    p.add_argument("--blocks", type=int, default=5)
    p.add_argument("--ppo-envs", type=int, default=4096)
    p.add_argument("--ppo-iterations", type=int, default=3)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--compile", action="store_true", help="compile the env's tensor work (a minute per size)")
    p.add_argument("--library", default=None, help="default: library/g1_run.h5, else a synthetic G1 library")
    a = p.parse_args()
    why = gpu_available(a.device)
    if why is not None:
        print(f"no GPU on this machine ({why}): nothing measured. Run this where a CUDA GPU is available.")
        return
    torch.set_num_threads(1)
    library = Path(a.library) if a.library else DEFAULT_LIBRARY
    if not library.is_file():
        library = cached_synthetic_library(Path(tempfile.gettempdir()))
    task = load_task(library)
    print(f"G1 running env on {torch.cuda.get_device_name(a.device)}, warp backend, 200 Hz physics, decimation 4, "
          f"zero actions, tensor work {'compiled' if a.compile else 'eager'}")  # fmt: skip
    print(f"{'envs':>6} {'raw mujoco-warp':>16} {'env':>12} {'overhead':>9}")
    print(f"{'':>6} {'steps/s':>16} {'steps/s':>12}")
    for n in a.envs:
        r = bench_env(task, n, a.steps, a.blocks, a.device, a.compile)
        print(f"{n:6d} {r['raw']:16.0f} {r['env']:12.0f} {100 * r['overhead']:8.1f}%", flush=True)
    its = bench_ppo(str(library), a.ppo_envs, a.ppo_iterations, a.device)
    print(f"PPO: {its:.2f} iterations/s at {a.ppo_envs} envs ({TrainConfig().num_steps_per_env} steps per env)")
    free, total = torch.cuda.mem_get_info(a.device)
    print(f"GPU memory: {(total - free) / 2**30:.1f} GiB in use of {total / 2**30:.1f} GiB (warp and torch), "
          f"torch peak {torch.cuda.max_memory_allocated(a.device) / 2**30:.1f} GiB")


if __name__ == "__main__":
    main()

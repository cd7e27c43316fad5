"""Symbolic dynamics speed against Pinocchio's numeric algorithms, measured in the same run.

Prints one table per robot: time per evaluation (one node) of our RNEA and of its Jacobian with respect to
(q, v, a), evaluated by CasADi's SX virtual machine and by generated C, each mapped over 32 nodes as the
transcription uses them, beside ``pin.rnea`` and ``pin.computeRNEADerivatives`` called from Python.

    python benchmarks/dynamics.py [--robots g1 rabbit] [--repeat 200]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from hybridopt.model.codegen import compile_functions
from hybridopt.model.robot import load_robot

NODES = 32
ROOT = Path(__file__).resolve().parents[1]


def best_time(fn, repeat: int) -> float:
    """Median of 5 batches of ``repeat`` calls: robust to the noise of a shared machine."""
    samples = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeat):
            fn()
        samples.append((time.perf_counter() - start) / repeat)
    return statistics.median(samples)


def bench_robot(name: str, repeat: int) -> list[tuple[str, float, str]]:
    robot = load_robot(ROOT / "robots" / name / "robot.yaml")
    sym = robot.symbolic
    q, v, a = ca.SX.sym("q", robot.nq), ca.SX.sym("v", robot.nv), ca.SX.sym("a", robot.nv)
    tau = sym.rnea(q, v, a)
    x = ca.vertcat(q, v, a)
    rnea = ca.Function(f"rnea_{name}", [x], [tau])
    jac = ca.Function(f"rnea_jac_{name}", [x], [ca.jacobian(tau, x)])
    rnea_map, jac_map = rnea.map(NODES), jac.map(NODES)
    start = time.perf_counter()
    compiled = compile_functions([rnea_map, jac_map])
    compile_s = time.perf_counter() - start

    rng = np.random.default_rng(0)
    states = [(robot.random_configuration(rng), rng.normal(size=robot.nv), rng.normal(size=robot.nv))]
    qn, vn, an = states[0]
    X = np.tile(np.concatenate([qn, vn, an])[:, None], (1, NODES))
    model, data = robot.model, robot.data

    t_pin = best_time(lambda: pin.rnea(model, data, qn, vn, an), repeat * NODES)
    t_pin_d = best_time(lambda: pin.computeRNEADerivatives(model, data, qn, vn, an), repeat * NODES)
    rows = [
        ("pin.rnea (reference)", t_pin, "1.00"),
        ("RNEA, SX VM, map 32", best_time(lambda: rnea_map(X), repeat) / NODES, ""),
        ("RNEA, generated C, map 32", best_time(lambda: compiled[rnea_map.name()](X), repeat) / NODES, ""),
        ("pin.computeRNEADerivatives (reference)", t_pin_d, "1.00"),
        ("∂RNEA/∂(q,v,a), SX VM, map 32", best_time(lambda: jac_map(X), repeat) / NODES, ""),
        (
            "∂RNEA/∂(q,v,a), generated C, map 32",
            best_time(lambda: compiled[jac_map.name()](X), repeat) / NODES,
            "",
        ),
    ]
    out = []
    for label, seconds, _ in rows:
        ref = t_pin if "RNEA," in label or label.startswith("pin.rnea") else t_pin_d
        out.append((label, seconds, f"{seconds / ref:.2f}"))
    print(
        f"\n{name}: nq {robot.nq}, nv {robot.nv}; RNEA graph {rnea.n_instructions()} instructions, "
        f"Jacobian {jac.n_instructions()}; C compile (or cache hit) {compile_s:.1f} s"
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", default=["g1", "rabbit"])
    parser.add_argument("--repeat", type=int, default=100)
    args = parser.parse_args()
    for name in args.robots:
        rows = bench_robot(name, args.repeat)
        print(f"{'evaluation (per node)':<42} {'time [µs]':>10} {'× reference':>12}")
        for label, seconds, ratio in rows:
            print(f"{label:<42} {seconds * 1e6:>10.2f} {ratio:>12}")


if __name__ == "__main__":
    main()

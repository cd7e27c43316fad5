"""Self-collision numbers behind the tables of docs/self_collision.md, measured in this run.

1. The shipped G1 library: least link clearance per gait (coal on the URDF meshes) and the pair, and the time
   the check adds to `hybridopt verify`.
2. Spheres fitted to link meshes: how many, their radii, and the worst point of the mesh outside them.
3. The G1 standing on hips rolled inwards, solved without and with `self_collision` constraints.

    python benchmarks/self_collision.py [--skip-solves]
"""

from __future__ import annotations

import argparse
import io
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from hybridopt.gaitlib import GaitLibrary, write_library
from hybridopt.model.collision import SelfCollision, build_geometry_model
from hybridopt.model.robot import load_robot
from hybridopt.model.sphere_fit import fit_spheres, link_triangles, uncovered_distance

ROOT = Path(__file__).resolve().parents[1]
LINKS = ("left_knee_link", "left_hip_roll_link", "left_ankle_pitch_link", "left_wrist_yaw_link", "torso_link")
KNEES = ["left_knee_link", "right_knee_link"]
FEET = ["left_ankle_roll_link", "right_ankle_roll_link"]
PAIRS = [
    KNEES,
    FEET,
    ["left_hip_roll_link", "left_wrist_yaw_link"],
    ["right_hip_roll_link", "right_wrist_yaw_link"],
]
MARGIN = 0.01
KNOCK_KNEED = {"left_hip_roll_joint": [-0.5236, -0.2], "right_hip_roll_joint": [0.2, 0.5236]}


def library_table(robot, collision: SelfCollision) -> None:
    library = GaitLibrary.open(ROOT / "library" / "g1_run.h5")
    gaits = [library.gait(n) for n in library.names] + [library.standing]
    began = time.perf_counter()
    print(f"{'gait':<10} {'clearance [mm]':>14}  closest links")
    for gait in gaits:
        c = collision.trajectory_clearance(gait.data.q)
        print(f"{gait.name if gait is not library.standing else 'standing':<10} {1e3 * c.distance:14.1f}  {c.pair}")
    print(f"checked {sum(len(g.data.q) for g in gaits)} nodes in {time.perf_counter() - began:.2f} s")


def sphere_table(robot) -> None:
    geometry = build_geometry_model(robot)
    print(f"\n{'link':<24} {'spheres':>7} {'radii [mm]':>20} {'extent [mm]':>18} {'worst outside [mm]':>19}")
    rng = np.random.default_rng(0)
    for link in LINKS:
        spheres = fit_spheres(robot, link, 3, geometry)
        triangles = link_triangles(robot, link, geometry)
        samples = np.einsum("snk,nkj->snj", rng.dirichlet(np.ones(3), size=(4, len(triangles))), triangles)
        worst = uncovered_distance(spheres, np.concatenate([triangles.reshape(-1, 3), samples.reshape(-1, 3)]))
        extent = np.ptp(triangles.reshape(-1, 3), axis=0)
        radii = "/".join(f"{1e3 * r:.0f}" for r in spheres.radii)
        print(
            f"{link:<24} {len(spheres.radii):7d} {radii:>20} {'x'.join(f'{1e3 * e:.0f}' for e in extent):>18} "
            f"{1e3 * worst:19.2f}"
        )


def solve_stance(collision: SelfCollision, constrained: bool, tmp: Path) -> None:
    from hybridopt.solve.graph import solve_library
    from hybridopt.solve.library import build, library_header

    data = yaml.safe_load((ROOT / "robots" / "g1" / "stand.yaml").read_text())
    data["robot"] = str(ROOT / "robots" / "g1" / "robot.yaml")
    data["joint_bounds"] = KNOCK_KNEED
    if constrained:
        data["self_collision"] = {"pairs": PAIRS, "margin": MARGIN}
    path = tmp / f"stand_{int(constrained)}.yaml"
    path.write_text(yaml.safe_dump(data))
    robot, config, tr = build(path)
    began = time.perf_counter()
    report = solve_library(tr, [0.0], config.solve.ipopt, log=io.StringIO())
    wall = time.perf_counter() - began
    out = tmp / f"stand_{int(constrained)}.h5"
    write_library(out, library_header(robot, config), report.gaits)
    gait = GaitLibrary.open(out).gait("v0_000")
    c = collision.trajectory_clearance(gait.data.q)
    knees = min(collision.link_distance(q, *KNEES) for q in gait.data.q)
    rows = sum(r.size for r in tr.nlp.rows if r.group.startswith("self_collision["))
    print(
        f"{'with' if constrained else 'without':<8} {rows:5d} rows  {gait.data.iterations:4d} iterations "
        f"{wall:6.1f} s (with build)  objective {gait.data.objective:8.4f}  least clearance "
        f"{1e3 * c.distance:6.1f} mm ({c.pair})  knees {1e3 * knees:6.1f} mm"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-solves", action="store_true", help="only the library and sphere tables")
    args = parser.parse_args()
    robot = load_robot(ROOT / "robots" / "g1" / "robot.yaml")
    began = time.perf_counter()
    collision = SelfCollision(robot)
    print(f"G1: {len(collision.link_pairs)} link pairs checked, geometry built in {time.perf_counter() - began:.2f} s")
    library_table(robot, collision)
    sphere_table(robot)
    if not args.skip_solves:
        print(f"\nG1 standing on hips rolled inwards (knees, feet and hands/hips, margin {1e3 * MARGIN:g} mm):")
        with tempfile.TemporaryDirectory() as tmp:
            for constrained in (False, True):
                solve_stance(collision, constrained, Path(tmp))


if __name__ == "__main__":
    main()

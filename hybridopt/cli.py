"""The ``hybridopt`` command line."""

from __future__ import annotations

import argparse
import sys

from hybridopt.errors import HybridoptError


def _cmd_model(args: argparse.Namespace) -> int:
    from hybridopt.model.robot import load_robot
    from hybridopt.model.selfcheck import format_rows, mujoco_vs_pinocchio, symbolic_vs_pinocchio

    robot = load_robot(args.robot)
    print(robot.summary())
    rows = symbolic_vs_pinocchio(robot, samples=args.samples)
    if robot.free_flyer:
        rows += mujoco_vs_pinocchio(robot, samples=args.samples)
    print(f"\nself-check at {args.samples} random states (symbolic CasADi model and MuJoCo twin vs Pinocchio):")
    print(format_rows(rows))
    return 0 if all(r.ok for r in rows) else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hybridopt", description="Hybrid-system trajectory optimization of gaits.")
    sub = parser.add_subparsers(dest="command", required=True)
    model = sub.add_parser(
        "model",
        help="load a robot.yaml, print its model and check the symbolic dynamics against Pinocchio",
        description="Load ROBOT.yaml, print joints, limits and contacts, and check the symbolic CasADi dynamics "
        "(and the MuJoCo twin) against Pinocchio at random states. Exit code 1 if a check fails.",
    )
    model.add_argument("robot", help="path to a robot.yaml, e.g. robots/g1/robot.yaml")
    model.add_argument("--samples", type=int, default=20, help="number of random states (default 20)")
    model.set_defaults(func=_cmd_model)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except HybridoptError as exc:
        print(f"hybridopt: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

"""The subcommands that read a robot or a library and print a report: ``model`` (the robot and its self-check),
``inspect`` (the table of a library's gaits) and ``verify`` (the independent physics checks of every gait);
``model`` and ``verify`` exit 1 when a check fails.
"""

from __future__ import annotations

import argparse

from hybridopt.cli.argument_types import Subcommands, positive_int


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


def _cmd_inspect(args: argparse.Namespace) -> int:
    from hybridopt.gaitlib import GaitLibrary

    lib = GaitLibrary.open(args.library)
    h = lib.header
    print(
        f"{args.library}: robot {h.robot}, {len(lib.names)} gaits, created {h.created}, hybridopt {h.hybridopt_version}"
    )
    print(f"outputs ({len(h.output_names)}): {', '.join(h.output_names)}")
    print(
        f"{'gait':<10} {'speed':>6} {'step [m]':>9} {'period [s]':>10} {'domains':<28} {'iter':>5} {'time [s]':>8} "
        f"{'objective':>11} {'max viol':>9} status"
    )
    for name in lib.names:
        g = lib.gait(name).data
        doms = " ".join(f"{d}:{T:.3f}" for d, T in zip(g.domains, g.domain_durations, strict=True))
        print(
            f"{name:<10} {g.speed:6.3f} {g.step_length:9.4f} {g.step_duration:10.4f} {doms:<28} {g.iterations:5d} "
            f"{g.solve_time_s:8.3f} {g.objective:11.5g} {g.max_constraint_violation:9.1e} {g.solver_status}"
        )
    if lib.standing is not None:
        print("standing pose: present")
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from hybridopt.verify import format_checks, verify_library

    checks, _ = verify_library(args.library, robot_file=args.robot)
    print(format_checks(checks))
    failed = [c.name for c in checks if not c.ok]
    print(
        f"{len(checks) - len(failed)}/{len(checks)} gaits pass" + (f"; failed: {', '.join(failed)}" if failed else "")
    )
    return 1 if failed else 0


def add_model(sub: Subcommands) -> None:
    model = sub.add_parser(
        "model",
        help="load a robot.yaml, print its model and check the symbolic dynamics against Pinocchio",
        description="Load ROBOT.yaml, print joints, limits and contacts, and check the symbolic CasADi dynamics "
        "(and the MuJoCo twin) against Pinocchio at random states. Exit code 1 if a check fails.",
    )
    model.add_argument("robot", help="path to a robot.yaml, e.g. robots/g1/robot.yaml")
    model.add_argument("--samples", type=positive_int, default=20, help="number of random states (default 20)")
    model.set_defaults(func=_cmd_model)


def add_inspect(sub: Subcommands) -> None:
    inspect = sub.add_parser(
        "inspect",
        help="print a table of the gaits in a library",
        description="Print the header and one row per gait of a gait-library file.",
    )
    inspect.add_argument("library", help="gait-library .h5 file")
    inspect.set_defaults(func=_cmd_inspect)


def add_verify(sub: Subcommands) -> None:
    verify = sub.add_parser(
        "verify",
        help="check every gait of a library with independent physics (Pinocchio, MuJoCo)",
        description="Recompute each gait's dynamics with Pinocchio's numeric RNEA (and MuJoCo's inverse dynamics "
        "where the robot has a MuJoCo model), the impact with its closed form, periodicity, the Bézier fit, "
        "contact margins, limits and flight. One row per gait; exit code 1 if any gait fails.",
    )
    verify.add_argument("library", help="gait-library .h5 file")
    verify.add_argument("--robot", help="robot.yaml (default: robots/<robot>/robot.yaml)")
    verify.set_defaults(func=_cmd_verify)

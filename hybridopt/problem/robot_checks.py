"""The cross-file checks of a problem: every contact, joint, link and frame it names exists in its robot."""

from __future__ import annotations

from hybridopt.errors import ConfigError
from hybridopt.problem.config import ProblemConfig


def check_against_robot(config: ProblemConfig, robot) -> None:
    """The cross-file checks: every contact, joint and frame named in the problem exists in the robot."""
    contact_names = {c.name for c in robot.contacts}
    from hybridopt.model.symmetry import mirrored_name

    mirrored = {c: mirrored_name(c, robot.spec.symmetry.swap) for c in contact_names}
    try:
        config.system.check_contacts(contact_names, mirrored)
    except ValueError as exc:
        raise ConfigError(config.file, "domains", str(exc)) from None
    if config.stance_contact not in contact_names:
        raise ConfigError(
            config.file, "stance", f"unknown contact {config.stance_contact!r} (robot has {sorted(contact_names)})"
        )
    if config.lateral_spacing is not None and config.lateral_spacing.contact not in contact_names:
        raise ConfigError(config.file, "lateral_spacing.contact", f"unknown contact {config.lateral_spacing.contact!r}")
    if config.clearance is not None and config.clearance.contact not in contact_names:
        raise ConfigError(config.file, "clearance.contact", f"unknown contact {config.clearance.contact!r}")
    for i, pair in enumerate(config.self_collision.pairs):
        for link in pair:
            if not robot.model.existBodyName(link):
                raise ConfigError(config.file, f"self_collision.pairs[{i}]", f"unknown link {link!r}")
    for joint in config.solve.guess_pose:
        if not robot.model.existJointName(joint):
            raise ConfigError(config.file, f"guess.pose.{joint}", "unknown joint")
    for joint, (lo, hi) in config.joint_bounds.items():
        if joint not in robot.joint_names:
            raise ConfigError(config.file, f"joint_bounds.{joint}", "unknown actuated joint")
        iq = robot.model.idx_qs[robot.model.getJointId(joint)]
        if lo < robot.q_lower[iq] - 1e-12 or hi > robot.q_upper[iq] + 1e-12:
            raise ConfigError(
                config.file,
                f"joint_bounds.{joint}",
                f"[{lo}, {hi}] must lie inside the robot's limits [{robot.q_lower[iq]:.4g}, {robot.q_upper[iq]:.4g}]",
            )
    for i, out in enumerate(config.outputs):
        if out.kind == "joint" and out.joint not in robot.joint_names:
            raise ConfigError(config.file, f"outputs.list[{i}].joint", f"unknown actuated joint {out.joint!r}")
        if out.frame and not robot.model.existFrame(out.frame):
            raise ConfigError(config.file, f"outputs.list[{i}].frame", f"unknown frame {out.frame!r}")

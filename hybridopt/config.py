"""Gait problem files (YAML) → a typed, validated :class:`ProblemConfig`.

A problem file says which robot, which domain sequence, which virtual-constraint outputs, which bounds, costs and
solver options, and which speeds to solve. Every mistake is reported with the file, the key path and the problem
(:class:`hybridopt.errors.ConfigError`) before any model is built.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybridopt.errors import ConfigError
from hybridopt.hybrid import Domain, Guard, GuardKind, HybridSystem, Reset, ResetKind, Transition
from hybridopt.output_kinds import OUTPUT_KINDS as _KINDS
from hybridopt.yamlio import Section, load_yaml_mapping, load_yaml_text

# per kind, the keys it needs, in the order of a default output name (tuples: names must not depend on the hash seed)
OUTPUT_KINDS = {name: kind.keys for name, kind in _KINDS.items()}
AXES = ("x", "y", "z")
ANGLES = ("roll", "pitch", "yaw")
FRICTION_MODELS = ("pyramid", "cone")
COST_TERMS = (
    "torque",
    "joint_velocity",
    "joint_acceleration",
    "contact_force",
    "acceleration_smoothness",
    "posture",
    "impact_impulse",
)


@dataclass(frozen=True)
class OutputSpec:
    """One virtual-constraint output. Positions (com, frame_position) are relative to the stance foot."""

    name: str
    kind: str
    joint: str = ""
    frame: str = ""
    axis: str = ""
    angle: str = ""


@dataclass(frozen=True)
class ClearanceSpec:
    contact: str
    min_height: float


@dataclass(frozen=True)
class LateralSpacingSpec:
    """The swing ``contact`` keeps at least ``min`` metres to the side of the stance contact: ``side`` = +1 when
    the stance contact is on the +y side (left stance), −1 otherwise."""

    contact: str
    min: float
    side: float = 1.0


@dataclass(frozen=True)
class TouchdownSpec:
    """How a landing contact may arrive, in the world frame, at the last node before its impact.

    Every point of the landing body counts: a point contact's point; a patch's four corners and the origin of the
    joint that carries it (the ankle), so a foot cannot bring its sole in slowly while it pitches into the ground.
    Runners land with the swing leg retracted, the foot nearly at rest over the ground; without these bounds an
    optimizer uses the plastic impact as a free brake (a foot arriving at several m/s), which soft contact in a
    simulator cannot reproduce."""

    max_horizontal_speed: float | None = None  # m/s, the horizontal speed of every point
    vertical_speed: tuple[float, float] | None = None  # m/s, [lower, upper] of every point's vertical velocity
    max_angular_speed: float | None = None  # rad/s, the landing body's angular speed (patches)

    @property
    def active(self) -> bool:
        return any(v is not None for v in (self.max_horizontal_speed, self.vertical_speed, self.max_angular_speed))


@dataclass(frozen=True)
class SelfCollisionSpec:
    """Clearance constraints between named link pairs (``self_collision`` in a problem file): each link is covered
    by ``spheres`` spheres fitted to its collision mesh (:mod:`hybridopt.model.sphere_fit`), and at every node
    every sphere of one link stays ``margin`` metres from every sphere of the other."""

    pairs: tuple[tuple[str, str], ...] = ()
    margin: float = 0.0  # m
    spheres: int = 3  # per link

    @property
    def active(self) -> bool:
        return bool(self.pairs)


@dataclass(frozen=True)
class ProblemConfig:
    file: Path
    name: str
    robot_file: Path
    system: HybridSystem
    stance_contact: str
    outputs: tuple[OutputSpec, ...]
    bezier_degree: int
    friction_model: str
    clearance: ClearanceSpec | None
    costs: dict[str, float]
    speeds: tuple[float, ...]
    ipopt: dict[str, Any] = field(default_factory=dict)
    guess_pose: dict[str, float] = field(default_factory=dict)
    output_bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    joint_bounds: dict[str, tuple[float, float]] = field(default_factory=dict)  # tighter than the robot's limits
    lateral_spacing: LateralSpacingSpec | None = None
    touchdown: TouchdownSpec = field(default_factory=TouchdownSpec)
    self_collision: SelfCollisionSpec = field(default_factory=SelfCollisionSpec)
    output_path: Path | None = None
    integrator: str = "trapezoidal"
    warm_start: str = "primal"  # or "multipliers": continuation passes the neighbour's multipliers, IPOPT warm
    cold_start: str = "direct"  # or "relaxed" / "homotopy": see COLD_STARTS
    # the relaxed stage's mesh: domain name -> intervals, for the domains it discretizes more coarsely
    relaxed_intervals: dict[str, int] = field(default_factory=dict)
    continuation: str = "sequential"  # or "interleaved", "split": see CONTINUATIONS
    ground_margin: float = 0.0  # m: free contacts' least height at the nodes between leaving and reaching the ground
    period: str | float = "free"  # the half-gait duration over the library: see PERIODS
    variable_scaling: str = "none"  # or "physical": see VARIABLE_SCALINGS
    standing_file: Path | None = None  # a problem whose single gait is stored as the library's standing pose
    text: str = ""


def _domain(sec: Section) -> tuple[Domain, Transition]:
    sec.reject_unknown({"name", "contacts", "intervals", "duration", "exit", "integrator", "fitted_outputs"})
    name = sec.get("name", str)
    contacts = sec.get("contacts", list)
    if not all(isinstance(c, str) for c in contacts):
        raise sec.error("contacts", "expected a list of contact names")
    duration = sec.floats("duration", 2)
    intervals = sec.get("intervals", int)
    fitted = sec.get("fitted_outputs", list, [])
    if not all(isinstance(f, str) for f in fitted):
        raise sec.error("fitted_outputs", "expected a list of output names")
    try:
        integrator = sec.get("integrator", str, None)
        if integrator is not None and integrator not in INTEGRATORS:
            raise sec.error("integrator", f"expected one of {', '.join(INTEGRATORS)}, got {integrator!r}")
        domain = Domain(name, tuple(contacts), intervals, (duration[0], duration[1]), integrator, tuple(fitted))
    except ValueError as exc:
        raise sec.error("", str(exc)) from None
    ex = sec.section("exit")
    ex.reject_unknown({"guard", "contact", "reset", "contacts"})
    guard = None
    if "guard" in ex:
        kind = ex.get("guard", str)
        if kind not in {g.value for g in GuardKind}:
            raise ex.error("guard", f"unknown guard {kind!r} (expected one of {', '.join(g.value for g in GuardKind)})")
        guard = Guard(GuardKind(kind), ex.get("contact", str))
    reset_kind = ex.get("reset", str)
    if reset_kind not in {r.value for r in ResetKind}:
        raise ex.error(
            "reset", f"unknown reset {reset_kind!r} (expected one of {', '.join(r.value for r in ResetKind)})"
        )
    landing: tuple[str, ...] = ()
    if reset_kind == "impact":
        default = [guard.contact] if guard is not None else None
        value = ex.get("contacts", list, default)
        if value is None:
            raise ex.error("contacts", "an impact needs the landing contacts (or a touchdown guard)")
        landing = tuple(value)
    try:
        reset = Reset(ResetKind(reset_kind), landing)
    except ValueError as exc:
        raise ex.error("reset", str(exc)) from None
    return domain, Transition(guard, reset)


def _output(sec: Section, index: int) -> OutputSpec:
    kind = sec.get("kind", str)
    if kind not in OUTPUT_KINDS:
        raise sec.error("kind", f"unknown output kind {kind!r} (expected one of {', '.join(OUTPUT_KINDS)})")
    sec.reject_unknown({"kind", "name", *OUTPUT_KINDS[kind]})
    values = {key: sec.get(key, str) for key in OUTPUT_KINDS[kind]}
    if "axis" in values and values["axis"] not in AXES:
        raise sec.error("axis", f"expected one of {', '.join(AXES)}, got {values['axis']!r}")
    if "angle" in values and values["angle"] not in ANGLES:
        raise sec.error("angle", f"expected one of {', '.join(ANGLES)}, got {values['angle']!r}")
    default_name = ":".join([kind, *values.values()])
    return OutputSpec(name=sec.get("name", str, default_name), kind=kind, **values)


INTEGRATORS = ("trapezoidal", "semi_implicit_euler")
# How the speeds after the first are reached. sequential: each from the one before it. interleaved: every other
# speed in a second chain, so each of the two chains steps twice as far; faster where the family is
# smooth, riskier where it bends (G1 running, 1.1 m/s: 309 iterations from 1.3 m/s against 43 from 1.2 m/s).
# split: the faster half of the speeds in one chain, the slower half in another, which reaches its first speed in
# one long warm step from the first gait; every other step is the library's own. Either way the second chain runs in
# a worker on two cores, else after the first: the same gaits
CONTINUATIONS = ("sequential", "interleaved", "split")


def _choice(root: Section, key: str, choices: tuple[str, ...]) -> str:
    """A string key that must be one of ``choices``; the first is the default."""
    value = root.get(key, str, choices[0])
    if value not in choices:
        raise root.error(key, f"expected one of {', '.join(choices)}, got {value!r}")
    return value


def _ground_margin(root: Section) -> float:
    value = root.get("ground_margin", float, 0.0)
    if value < 0:
        raise root.error("ground_margin", f"a height above the ground: expected >= 0, got {value}")
    return value


# direct: the initial guess; relaxed: solve without virtual constraints, fit the curves, then the full problem;
# homotopy: like relaxed, then walk onto the curves in steps (hybridopt.solve.continuation.homotopy_solve)
COLD_STARTS = ("direct", "relaxed", "homotopy")
# "physical": IPOPT sees forces, impulses, torques, accelerations and durations divided by their typical magnitudes
# (hybridopt.transcription.scaling); "none": in SI units as they are
VARIABLE_SCALINGS = ("none", "physical")


# free: every gait chooses its own half-gait duration (within the domains' bounds); constant: every gait keeps the
# first (cold-started) gait's, so speed changes through the step length alone, as the paper builds its library; a
# number: that duration in seconds for every gait
PERIODS = ("free", "constant")


def _period(root: Section, system: HybridSystem) -> str | float:
    value = root.get("period", (str, int, float), "free")
    if isinstance(value, bool) or (isinstance(value, str) and value not in PERIODS):
        raise root.error("period", f"expected one of {', '.join(PERIODS)} or a duration in seconds, got {value!r}")
    if isinstance(value, str):
        return value
    lo, hi = system.duration_range
    if not lo <= value <= hi:
        raise root.error("period", f"{value} s is outside the domains' total duration range [{lo:g}, {hi:g}] s")
    return float(value)


def _relaxed_intervals(root: Section, system: HybridSystem, cold_start: str) -> dict[str, int]:
    """Domain name -> the relaxed stage's intervals there (only for a cold start that has a relaxed stage)."""
    if "relaxed_intervals" not in root:
        return {}
    if cold_start not in ("relaxed", "homotopy"):
        raise root.error(
            "relaxed_intervals", f"only a relaxed or homotopy cold start has a relaxed stage, not {cold_start!r}"
        )
    sec = root.section("relaxed_intervals")
    names = [d.name for d in system.domains]
    sec.reject_unknown(set(names))
    out: dict[str, int] = {}
    for name in sec.data:
        value = sec.get(str(name), int)
        if isinstance(value, bool) or value < 1:
            raise sec.error(str(name), f"a number of intervals: expected an integer >= 1, got {value!r}")
        out[str(name)] = value
    return out


def _touchdown(root: Section, system: HybridSystem) -> TouchdownSpec:
    if "touchdown" not in root:
        return TouchdownSpec()
    if not any(t.guard is not None and t.guard.kind is GuardKind.TOUCHDOWN for t in system.transitions):
        raise root.error("touchdown", "no domain of this problem exits through a touchdown guard")
    sec = root.section("touchdown")
    sec.reject_unknown({"max_horizontal_speed", "vertical_speed", "max_angular_speed"})
    horizontal = sec.get("max_horizontal_speed", float, None)
    if horizontal is not None and not horizontal > 0:
        raise sec.error("max_horizontal_speed", f"a speed: expected > 0 m/s, got {horizontal}")
    vertical = None
    if "vertical_speed" in sec:
        lo, hi = sec.floats("vertical_speed", 2)
        if not lo <= hi:
            raise sec.error("vertical_speed", f"expected [lower, upper] with lower <= upper, got [{lo}, {hi}]")
        if lo > 0:
            raise sec.error("vertical_speed", f"a landing foot moves down or not at all: lower {lo} must be <= 0")
        vertical = (lo, hi)
    angular = sec.get("max_angular_speed", float, None)
    if angular is not None and not angular > 0:
        raise sec.error("max_angular_speed", f"an angular speed: expected > 0 rad/s, got {angular}")
    spec = TouchdownSpec(horizontal, vertical, angular)
    if not spec.active:
        raise root.error(
            "touchdown", "expected at least one of max_horizontal_speed, vertical_speed, max_angular_speed"
        )
    return spec


def _self_collision(root: Section) -> SelfCollisionSpec:
    if "self_collision" not in root:
        return SelfCollisionSpec()
    sec = root.section("self_collision")
    sec.reject_unknown({"pairs", "margin", "spheres"})
    pairs = sec.get("pairs", list)
    if not pairs:
        raise sec.error("pairs", "expected at least one pair of link names")
    out: list[tuple[str, str]] = []
    for i, pair in enumerate(pairs):
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(n, str) and n for n in pair)):
            raise sec.error(f"pairs[{i}]", f"expected two link names [a, b], got {pair!r}")
        if pair[0] == pair[1]:
            raise sec.error(f"pairs[{i}]", f"a link cannot collide with itself: {pair!r}")
        out.append((pair[0], pair[1]))
    margin = sec.get("margin", float, 0.0)
    if margin < 0:
        raise sec.error("margin", f"a distance between links: expected >= 0 m, got {margin}")
    spheres = sec.get("spheres", int, 3)
    if not 1 <= spheres <= 8:
        raise sec.error("spheres", f"spheres per link: expected an integer in [1, 8], got {spheres}")
    return SelfCollisionSpec(tuple(out), margin, spheres)


def _standing_file(root: Section, path: Path) -> Path | None:
    value = root.get("standing", str, None)
    if value is None:
        return None
    standing = (path.parent / value).resolve()
    if not standing.is_file():
        raise root.error("standing", f"standing problem file not found: {standing}")
    return standing


def load_problem(path: str | Path, text: str | None = None) -> ProblemConfig:
    """Parse a problem file. With ``text`` (e.g. the problem stored in a gait library), parse that text as if it
    were the file at ``path``: relative paths in it resolve against ``path``'s directory."""
    path = Path(path).resolve()
    if text is None:
        text = path.read_text() if path.is_file() else ""
        mapping = load_yaml_mapping(path)
    else:
        mapping = load_yaml_text(text, path)
    root = Section(mapping, path)
    root.reject_unknown(
        {
            "name",
            "robot",
            "stance",
            "domains",
            "mirror",
            "outputs",
            "friction",
            "clearance",
            "ground_margin",
            "costs",
            "speeds",
            "solver",
            "output",
            "guess",
            "output_bounds",
            "joint_bounds",
            "lateral_spacing",
            "touchdown",
            "self_collision",
            "standing",
            "integrator",
            "cold_start",
            "relaxed_intervals",
            "warm_start",
            "continuation",
            "period",
            "variable_scaling",
        }
    )
    robot_file = (path.parent / root.get("robot", str)).resolve()
    if not robot_file.is_file():
        raise root.error("robot", f"robot file not found: {robot_file}")
    domain_list = root.get("domains", list)
    if not domain_list:
        raise root.error("domains", "at least one domain is required")
    pairs = [_domain(Section(d, path, f"domains[{i}]")) for i, d in enumerate(domain_list)]
    try:
        system = HybridSystem(tuple(p[0] for p in pairs), tuple(p[1] for p in pairs), root.get("mirror", bool, True))
    except ValueError as exc:
        raise root.error("domains", str(exc)) from None

    out_sec = root.section("outputs")
    out_sec.reject_unknown({"degree", "list"})
    degree = out_sec.get("degree", int, 5)
    if not 1 <= degree <= 12:
        raise out_sec.error("degree", f"Bézier degree must be in [1, 12], got {degree}")
    outputs = tuple(_output(Section(o, path, f"outputs.list[{i}]"), i) for i, o in enumerate(out_sec.get("list", list)))
    names = [o.name for o in outputs]
    if len(set(names)) != len(names):
        raise out_sec.error("list", f"output names must be unique, got {names}")

    for i, d in enumerate(system.domains):
        for f in d.fitted_outputs:
            if f not in names:
                raise ConfigError(path, f"domains[{i}].fitted_outputs", f"{f!r} is not an output name")
    friction = root.get("friction", str, "pyramid")
    if friction not in FRICTION_MODELS:
        raise root.error("friction", f"expected one of {', '.join(FRICTION_MODELS)}, got {friction!r}")
    clearance = None
    if "clearance" in root:
        c = root.section("clearance")
        c.reject_unknown({"contact", "min_height"})
        clearance = ClearanceSpec(c.get("contact", str), c.get("min_height", float))
    bounds_sec = root.section("output_bounds", {})
    output_bounds: dict[str, tuple[float, float]] = {}
    for key in bounds_sec.data:
        lo, hi = bounds_sec.floats(str(key), 2)
        if str(key) not in names:
            raise bounds_sec.error(str(key), f"not an output name (outputs: {', '.join(names)})")
        if not lo < hi:
            raise bounds_sec.error(str(key), f"expected [lower, upper] with lower < upper, got [{lo}, {hi}]")
        output_bounds[str(key)] = (lo, hi)
    joint_sec = root.section("joint_bounds", {})
    joint_bounds: dict[str, tuple[float, float]] = {}
    for key in joint_sec.data:
        lo, hi = joint_sec.floats(str(key), 2)
        if not lo < hi:
            raise joint_sec.error(str(key), f"expected [lower, upper] with lower < upper, got [{lo}, {hi}]")
        joint_bounds[str(key)] = (lo, hi)
    spacing = None
    if "lateral_spacing" in root:
        sp_sec = root.section("lateral_spacing")
        sp_sec.reject_unknown({"contact", "min", "side"})
        side = sp_sec.get("side", str, "left")
        if side not in ("left", "right"):
            raise sp_sec.error("side", f"the stance side: 'left' or 'right', got {side!r}")
        spacing = LateralSpacingSpec(
            sp_sec.get("contact", str), sp_sec.get("min", float), 1.0 if side == "left" else -1.0
        )
    costs_sec = root.section("costs", {"torque": 1.0})
    costs_sec.reject_unknown(set(COST_TERMS))
    costs = {k: costs_sec.get(k, float) for k in costs_sec.data}
    if any(w < 0 for w in costs.values()):
        raise costs_sec.error("", "cost weights must be non-negative")
    speeds = tuple(root.floats("speeds"))
    from hybridopt.speeds import speeds_problem  # here: this block is the speeds' validation, kept in one place

    if (speeds_wrong := speeds_problem(speeds, standing=not system.mirror)) is not None:
        raise root.error("speeds", speeds_wrong)
    solver = root.section("solver", {})
    solver.reject_unknown({"ipopt"})
    output = root.get("output", str, None)
    guess = root.section("guess", {})
    guess.reject_unknown({"pose"})
    pose = guess.section("pose", {})
    for key, value in pose.items():
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise pose.error(str(key), f"expected a joint angle in radians, got {value!r}")
    cold_start = _choice(root, "cold_start", COLD_STARTS)
    return ProblemConfig(
        file=path,
        name=root.get("name", str),
        robot_file=robot_file,
        system=system,
        stance_contact=root.get("stance", str),
        outputs=outputs,
        bezier_degree=degree,
        friction_model=friction,
        clearance=clearance,
        ground_margin=_ground_margin(root),
        period=_period(root, system),
        costs=costs,
        speeds=speeds,
        ipopt=dict(solver.section("ipopt", {}).data),
        guess_pose={str(k): float(v) for k, v in pose.items()},
        output_bounds=output_bounds,
        joint_bounds=joint_bounds,
        lateral_spacing=spacing,
        touchdown=_touchdown(root, system),
        self_collision=_self_collision(root),
        output_path=(path.parent / output).resolve() if output else None,
        standing_file=_standing_file(root, path),
        integrator=_choice(root, "integrator", INTEGRATORS),
        cold_start=cold_start,
        relaxed_intervals=_relaxed_intervals(root, system, cold_start),
        warm_start=_choice(root, "warm_start", ("primal", "multipliers")),
        continuation=_choice(root, "continuation", CONTINUATIONS),
        variable_scaling=_choice(root, "variable_scaling", VARIABLE_SCALINGS),
        text=text,
    )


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
    for joint in config.guess_pose:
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


def library_header(robot, config: ProblemConfig):
    """The gait-library header of ``config`` solved for ``robot`` (a :class:`hybridopt.model.robot.Robot`): shared by
    the solver and by anything else that writes a library, so every writer records the same provenance."""
    import hybridopt
    from hybridopt.gaitlib import LibraryHeader

    return LibraryHeader(
        robot=robot.name,
        robot_model_sha256=robot.model_sha256,
        hybridopt_version=hybridopt.__version__,
        problem_yaml=config.text,
        joint_names=list(robot.joint_names),
        actuated_v_index=robot.actuated_v_index.copy(),
        output_names=[o.name for o in config.outputs],
        output_kinds=[o.kind for o in config.outputs],
    )

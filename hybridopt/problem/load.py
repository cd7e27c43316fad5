"""Problem files (YAML) → a typed, validated :class:`ProblemConfig` with its :class:`SolveConfig`.

:mod:`hybridopt.problem.schema` checks each key on its own; this module checks the keys against each other (an
output bound names an output, a relaxed mesh names a domain, a period fits the durations) and builds the configs.
Every mistake is reported with the file, the key path and the problem (:class:`hybridopt.errors.ConfigError`)
before any model is built.
"""

from __future__ import annotations

from pathlib import Path

from hybridopt.errors import ConfigError
from hybridopt.hybrid import Domain, Guard, GuardKind, HybridSystem, Reset, ResetKind, Transition
from hybridopt.problem.choices import Period, StanceSide
from hybridopt.problem.config import ProblemConfig, SolveConfig
from hybridopt.problem.outputs import OutputSpec, default_output_name
from hybridopt.problem.schema import DomainSchema, OutputSchema, ProblemSchema, TouchdownSchema, validate_problem
from hybridopt.problem.specs import ClearanceSpec, LateralSpacingSpec, SelfCollisionSpec, TouchdownSpec
from hybridopt.speeds import speeds_problem
from hybridopt.yamlio import load_yaml_mapping, load_yaml_text


def _domain(d: DomainSchema, file: Path, key: str) -> tuple[Domain, Transition]:
    try:
        domain = Domain(d.name, tuple(d.contacts), d.intervals, d.duration, d.integrator, tuple(d.fitted_outputs))
    except ValueError as exc:
        raise ConfigError(file, key, str(exc)) from None
    ex = d.exit
    guard = None
    if ex.guard is not None:
        if ex.contact is None:
            raise ConfigError(file, f"{key}.exit.contact", "required key is missing")
        guard = Guard(ex.guard, ex.contact)
    landing: tuple[str, ...] = ()
    if ex.reset is ResetKind.IMPACT:
        contacts = ex.contacts if ex.contacts is not None else ([guard.contact] if guard is not None else None)
        if contacts is None:
            problem = "an impact needs the landing contacts (or a touchdown guard)"
            raise ConfigError(file, f"{key}.exit.contacts", problem)
        landing = tuple(contacts)
    try:
        reset = Reset(ex.reset, landing)
    except ValueError as exc:
        raise ConfigError(file, f"{key}.exit.reset", str(exc)) from None
    return domain, Transition(guard, reset)


def _output(o: OutputSchema) -> OutputSpec:
    values = {key: getattr(o, key) for key in ("joint", "frame", "axis", "angle") if getattr(o, key) is not None}
    name = o.name if o.name is not None else default_output_name(o.kind, values)
    return OutputSpec(name=name, kind=o.kind, **values)


def _system(schema: ProblemSchema, file: Path) -> HybridSystem:
    if not schema.domains:
        raise ConfigError(file, "domains", "at least one domain is required")
    pairs = [_domain(d, file, f"domains[{i}]") for i, d in enumerate(schema.domains)]
    try:
        return HybridSystem(tuple(p[0] for p in pairs), tuple(p[1] for p in pairs), schema.mirror)
    except ValueError as exc:
        raise ConfigError(file, "domains", str(exc)) from None


def _outputs(schema: ProblemSchema, system: HybridSystem, file: Path) -> tuple[OutputSpec, ...]:
    outputs = tuple(_output(o) for o in schema.outputs.items)
    names = [o.name for o in outputs]
    if len(set(names)) != len(names):
        raise ConfigError(file, "outputs.list", f"output names must be unique, got {names}")
    for i, d in enumerate(system.domains):
        for f in d.fitted_outputs:
            if f not in names:
                raise ConfigError(file, f"domains[{i}].fitted_outputs", f"{f!r} is not an output name")
    return outputs


def _bounds(
    bounds: dict[str, tuple[float, float]], file: Path, section: str, names: list[str] | None = None
) -> dict[str, tuple[float, float]]:
    """``[lower, upper]`` per name, lower < upper; with ``names``, each key must be one of them."""
    for key, (lo, hi) in bounds.items():
        if names is not None and key not in names:
            raise ConfigError(file, f"{section}.{key}", f"not an output name (outputs: {', '.join(names)})")
        if not lo < hi:
            raise ConfigError(file, f"{section}.{key}", f"expected [lower, upper] with lower < upper, got [{lo}, {hi}]")
    return dict(bounds)


def _period(schema: ProblemSchema, system: HybridSystem, file: Path) -> Period | float:
    if isinstance(schema.period, str):
        return Period(schema.period)
    lo, hi = system.duration_range
    if not lo <= schema.period <= hi:
        raise ConfigError(
            file, "period", f"{schema.period} s is outside the domains' total duration range [{lo:g}, {hi:g}] s"
        )
    return schema.period


def _touchdown(section: TouchdownSchema | None, system: HybridSystem, file: Path) -> TouchdownSpec:
    if section is None:
        return TouchdownSpec()
    if not any(t.guard is not None and t.guard.kind is GuardKind.TOUCHDOWN for t in system.transitions):
        raise ConfigError(file, "touchdown", "no domain of this problem exits through a touchdown guard")
    return TouchdownSpec(section.max_horizontal_speed, section.vertical_speed, section.max_angular_speed)


def _solve(schema: ProblemSchema, system: HybridSystem, file: Path) -> SolveConfig:
    relaxed: dict[str, int] = {}
    if schema.relaxed_intervals is not None:
        if not schema.cold_start.has_relaxed_stage:
            raise ConfigError(
                file,
                "relaxed_intervals",
                f"only a relaxed or homotopy cold start has a relaxed stage, not {schema.cold_start.value!r}",
            )
        names = {d.name for d in system.domains}
        unknown = sorted(k for k in schema.relaxed_intervals if k not in names)
        if unknown:
            raise ConfigError(
                file, f"relaxed_intervals.{unknown[0]}", f"unknown key (allowed: {', '.join(sorted(names))})"
            )
        relaxed = dict(schema.relaxed_intervals)
    return SolveConfig(
        cold_start=schema.cold_start,
        relaxed_intervals=relaxed,
        warm_start=schema.warm_start,
        continuation=schema.continuation,
        variable_scaling=schema.variable_scaling,
        ipopt=dict(schema.solver.ipopt),
        guess_pose={str(k): float(v) for k, v in schema.guess.pose.items()},
    )


def _file_beside(file: Path, value: str, key: str, what: str) -> Path:
    resolved = (file.parent / value).resolve()
    if not resolved.is_file():
        raise ConfigError(file, key, f"{what} file not found: {resolved}")
    return resolved


def _standing_file(schema: ProblemSchema, file: Path) -> Path | None:
    if schema.standing is None:
        return None
    return _file_beside(file, schema.standing, "standing", "standing problem")


def load_problem(path: str | Path, text: str | None = None) -> ProblemConfig:
    """Parse a problem file. With ``text`` (e.g. the problem stored in a gait library), parse that text as if it
    were the file at ``path``: relative paths in it resolve against ``path``'s directory."""
    path = Path(path).resolve()
    if text is None:
        text = path.read_text() if path.is_file() else ""
        mapping = load_yaml_mapping(path)
    else:
        mapping = load_yaml_text(text, path)
    schema = validate_problem(mapping, path)
    robot_file = _file_beside(path, schema.robot, "robot", "robot")
    system = _system(schema, path)
    outputs = _outputs(schema, system, path)
    if (speeds_wrong := speeds_problem(schema.speeds, standing=not system.mirror)) is not None:
        raise ConfigError(path, "speeds", speeds_wrong)
    clearance = schema.clearance
    spacing = schema.lateral_spacing
    collision = schema.self_collision
    return ProblemConfig(
        file=path,
        name=schema.name,
        robot_file=robot_file,
        system=system,
        stance_contact=schema.stance,
        outputs=outputs,
        bezier_degree=schema.outputs.degree,
        friction_model=schema.friction,
        clearance=ClearanceSpec(clearance.contact, clearance.min_height) if clearance is not None else None,
        ground_margin=schema.ground_margin,
        period=_period(schema, system, path),
        costs=dict(schema.costs),
        speeds=tuple(schema.speeds),
        output_bounds=_bounds(schema.output_bounds, path, "output_bounds", [o.name for o in outputs]),
        joint_bounds=_bounds(schema.joint_bounds, path, "joint_bounds"),
        lateral_spacing=(
            LateralSpacingSpec(spacing.contact, spacing.min, 1.0 if spacing.side is StanceSide.LEFT else -1.0)
            if spacing is not None
            else None
        ),
        touchdown=_touchdown(schema.touchdown, system, path),
        self_collision=(
            SelfCollisionSpec(tuple((a, b) for a, b in collision.pairs), collision.margin, collision.spheres)
            if collision is not None
            else SelfCollisionSpec()
        ),
        output_path=(path.parent / schema.output).resolve() if schema.output else None,
        standing_file=_standing_file(schema, path),
        integrator=schema.integrator,
        solve=_solve(schema, system, path),
        text=text,
    )

"""``robot.yaml``: the typed description of a robot, validated before any model is built.

A robot file names the URDF, how the root moves, the contacts, friction, the left/right symmetry and the actuator
data that the URDF lacks. Every problem found is reported with the file and key path (see :class:`ConfigError`).
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass, field
from pathlib import Path

from hybridopt.errors import ConfigError
from hybridopt.yamlio import Section, load_yaml_mapping

ROOT_KINDS = ("free_flyer", "fixed")
CONTACT_KINDS = ("patch", "point")
BASE_MIRRORS = ("sagittal", "none")


@dataclass(frozen=True)
class ContactSpec:
    """A contact: a frame added under ``parent`` (a URDF link) at ``translation``/``rpy``.

    ``patch`` contacts transmit a full 6-D wrench over the rectangle ``x_range`` × ``y_range`` of the frame's
    x-y plane (a foot sole); ``point`` contacts transmit a force only (a point foot).
    """

    name: str
    kind: str
    parent: str
    frame: str
    translation: tuple[float, float, float]
    rpy: tuple[float, float, float]
    x_range: tuple[float, float] = (0.0, 0.0)
    y_range: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class SymmetrySpec:
    swap: tuple[str, str]
    flip_sign: tuple[str, ...]
    base: str


@dataclass(frozen=True)
class CollisionSpec:
    """Self-collision settings (``collision:`` in robot.yaml): link pairs that may touch (their meshes overlap by
    construction, e.g. a link and the housing it turns in) and the penetration depth beyond which a gait fails."""

    allowed_pairs: tuple[tuple[str, str], ...] = ()
    tolerance: float = 0.005  # m


@dataclass(frozen=True)
class RobotSpec:
    file: Path
    name: str
    urdf: Path
    package_dirs: tuple[Path, ...]
    root: str
    root_joints: tuple[str, ...]  # unactuated URDF joints that form the base of a fixed-root model (planar base)
    base_link: str
    plane: str | None  # "xz" for planar robots: contact and outputs live in this plane
    contacts: tuple[ContactSpec, ...]
    friction: float
    symmetry: SymmetrySpec
    armature: dict[str, float] = field(default_factory=dict)  # fnmatch pattern -> reflected rotor inertia
    limit_overrides: dict[str, dict[str, object]] = field(default_factory=dict)
    pd_natural_frequency_hz: float = 10.0
    pd_damping_ratio: float = 2.0
    text: str = ""
    collision: CollisionSpec = field(default_factory=CollisionSpec)
    dynamics_text: str = ""  # ``text`` without the collision section: what the model hash covers


def _collision(root: Section) -> CollisionSpec:
    if "collision" not in root:
        return CollisionSpec()
    sec = root.section("collision")
    sec.reject_unknown({"allowed_pairs", "tolerance"})
    pairs = sec.get("allowed_pairs", list, [])
    out: list[tuple[str, str]] = []
    for i, pair in enumerate(pairs):
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(n, str) and n for n in pair)):
            raise sec.error(f"allowed_pairs[{i}]", f"expected two link names [a, b], got {pair!r}")
        if pair[0] == pair[1]:
            raise sec.error(f"allowed_pairs[{i}]", f"a link is not a pair with itself: {pair!r}")
        out.append((pair[0], pair[1]))
    tolerance = sec.get("tolerance", float, 0.005)
    if tolerance < 0:
        raise sec.error("tolerance", f"a penetration depth in metres: expected >= 0, got {tolerance}")
    return CollisionSpec(tuple(out), tolerance)


def without_collision_section(text: str) -> str:
    """The robot file's text without its top-level ``collision:`` block and the comment lines and blank lines right
    above it. Which link pairs may touch says nothing about the dynamics, so editing it must not change the model
    hash that gait libraries and compiled code are keyed by (a file without the block is returned as it is)."""
    lines = text.splitlines(keepends=True)
    start = next((i for i, line in enumerate(lines) if line.startswith("collision:")), None)
    if start is None:
        return text
    end = start + 1
    while end < len(lines) and (lines[end].startswith((" ", "\t")) or not lines[end].strip()):
        end += 1
    first = start
    while first > 0 and lines[first - 1].startswith("#"):
        first -= 1
    while first > 0 and not lines[first - 1].strip():
        first -= 1
    return "".join(lines[:first] + lines[end:])


def _package_share(package: str, section: Section) -> Path:
    """The data directory of an installed cmeel package such as example-robot-data."""
    try:
        dist = importlib.metadata.distribution(package)
    except importlib.metadata.PackageNotFoundError:
        raise section.error("package", f"package {package!r} is not installed") from None
    share = Path(str(dist.locate_file(f"cmeel.prefix/share/{package}")))
    if not share.is_dir():
        raise section.error("package", f"package {package!r} has no data directory at {share}")
    return share


def _resolve_urdf(root: Section, base_dir: Path) -> tuple[Path, tuple[Path, ...]]:
    value = root.get("urdf", (str, dict))
    if isinstance(value, str):
        urdf = (base_dir / value).resolve()
        package_dirs: tuple[Path, ...] = (urdf.parent,)
    else:
        sec = root.section("urdf")
        sec.reject_unknown({"package", "path"})
        share = _package_share(sec.get("package", str), sec)
        urdf = share / sec.get("path", str)
        package_dirs = (share.parent,)
    if not urdf.is_file():
        raise root.error("urdf", f"URDF file not found: {urdf}")
    return urdf, package_dirs


def _contact(sec: Section, name: str) -> ContactSpec:
    sec.reject_unknown({"type", "parent", "frame", "translation", "rpy", "patch"})
    kind = sec.get("type", str)
    if kind not in CONTACT_KINDS:
        raise sec.error("type", f"unknown contact type {kind!r} (expected one of {', '.join(CONTACT_KINDS)})")
    translation = tuple(sec.floats("translation", 3, [0.0, 0.0, 0.0]))
    rpy = tuple(sec.floats("rpy", 3, [0.0, 0.0, 0.0]))
    x_range = y_range = (0.0, 0.0)
    if kind == "patch":
        patch = sec.section("patch")
        patch.reject_unknown({"x", "y"})
        x_range = tuple(patch.floats("x", 2))
        y_range = tuple(patch.floats("y", 2))
        for key, (lo, hi) in (("x", x_range), ("y", y_range)):
            if not lo < hi:
                raise patch.error(key, f"patch range must satisfy lower < upper, got [{lo}, {hi}]")
    elif "patch" in sec:
        raise sec.error("patch", "a point contact has no patch")
    return ContactSpec(
        name=name,
        kind=kind,
        parent=sec.get("parent", str),
        frame=sec.get("frame", str, name),
        translation=translation,  # type: ignore[arg-type]
        rpy=rpy,  # type: ignore[arg-type]
        x_range=x_range,  # type: ignore[arg-type]
        y_range=y_range,  # type: ignore[arg-type]
    )


def _symmetry(sec: Section) -> SymmetrySpec:
    sec.reject_unknown({"swap", "flip_sign", "base"})
    swap = sec.get("swap", list)
    if len(swap) != 2 or not all(isinstance(s, str) and s for s in swap) or swap[0] == swap[1]:
        raise sec.error("swap", f"expected two different name prefixes such as [left_, right_], got {swap!r}")
    flips = sec.get("flip_sign", list, [])
    if not all(isinstance(s, str) for s in flips):
        raise sec.error("flip_sign", "expected a list of joint-name fragments")
    base = sec.get("base", str, "sagittal")
    if base not in BASE_MIRRORS:
        raise sec.error("base", f"unknown base mirror {base!r} (expected one of {', '.join(BASE_MIRRORS)})")
    return SymmetrySpec(swap=(swap[0], swap[1]), flip_sign=tuple(flips), base=base)


def _number_table(sec: Section, name: str) -> dict[str, float]:
    table = sec.section(name, {})
    out: dict[str, float] = {}
    for key, value in table.items():
        if not isinstance(value, int | float) or isinstance(value, bool) or value < 0:
            raise table.error(str(key), f"expected a non-negative number, got {value!r}")
        out[str(key)] = float(value)
    return out


def load_robot_spec(path: str | Path) -> RobotSpec:
    path = Path(path).resolve()
    root = Section(load_yaml_mapping(path), path)
    root.reject_unknown(
        {
            "name",
            "urdf",
            "root",
            "root_joints",
            "base_link",
            "plane",
            "contacts",
            "friction",
            "symmetry",
            "actuators",
            "limits",
            "collision",
        }
    )
    urdf, package_dirs = _resolve_urdf(root, path.parent)
    root_kind = root.get("root", str, "free_flyer")
    if root_kind not in ROOT_KINDS:
        raise root.error("root", f"unknown root {root_kind!r} (expected one of {', '.join(ROOT_KINDS)})")
    root_joints = tuple(root.get("root_joints", list, []))
    if root_kind == "free_flyer" and root_joints:
        raise root.error("root_joints", "a free-flyer robot has no extra root joints")
    plane = root.get("plane", str, None)
    if plane not in (None, "xz"):
        raise root.error("plane", f"only the sagittal plane 'xz' is supported, got {plane!r}")
    contacts_sec = root.section("contacts")
    if not contacts_sec.data:
        raise contacts_sec.error("", "at least one contact is required")
    contacts = tuple(_contact(contacts_sec.section(str(n)), str(n)) for n in contacts_sec.data)
    friction = root.get("friction", float)
    if not friction > 0:
        raise root.error("friction", f"friction coefficient must be positive, got {friction}")
    actuators = root.section("actuators", {})
    actuators.reject_unknown({"armature", "pd_natural_frequency_hz", "pd_damping_ratio"})
    limits = root.section("limits", {})
    limits.reject_unknown({"position", "velocity", "effort"})
    overrides: dict[str, dict[str, object]] = {}
    for kind in ("position", "velocity", "effort"):
        overrides[kind] = dict(limits.section(kind, {}).data)
    for name, value in overrides["position"].items():
        ok = isinstance(value, list) and len(value) == 2 and all(isinstance(x, int | float) for x in value)
        if not ok or value[0] >= value[1]:
            raise ConfigError(
                path, f"limits.position.{name}", f"expected [lower, upper] with lower < upper, got {value!r}"
            )
    for kind in ("velocity", "effort"):
        for name, value in overrides[kind].items():
            if not isinstance(value, int | float) or isinstance(value, bool) or value <= 0:
                raise ConfigError(path, f"limits.{kind}.{name}", f"expected a positive number, got {value!r}")
    return RobotSpec(
        file=path,
        name=root.get("name", str),
        urdf=urdf,
        package_dirs=package_dirs,
        root=root_kind,
        root_joints=root_joints,
        base_link=root.get("base_link", str),
        plane=plane,
        contacts=contacts,
        friction=friction,
        symmetry=_symmetry(root.section("symmetry")),
        armature=_number_table(actuators, "armature"),
        limit_overrides=overrides,
        pd_natural_frequency_hz=actuators.get("pd_natural_frequency_hz", float, 10.0),
        pd_damping_ratio=actuators.get("pd_damping_ratio", float, 2.0),
        text=path.read_text(),
        collision=_collision(root),
        dynamics_text=without_collision_section(path.read_text()),
    )

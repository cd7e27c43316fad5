"""URDF checks with yourdfpy, before Pinocchio or MuJoCo see the file.

A broken URDF otherwise surfaces deep inside another library, in its words: urdfdom's parser errors, MuJoCo's
"mass and inertia of moving bodies must be larger than mjMINVAL" about a body the user never named, or a mesh that
is silently missing from the collision model. yourdfpy parses the file on its own (without loading meshes), and
every problem is reported in one line that names the link, joint or file:

- mesh files that are missing or unreadable;
- ``package://`` URIs whose package is under none of the package directories;
- moving links without ``<inertial>`` (a link on a fixed joint is merged into its parent, and the planar base's
  links, children of robot.yaml's ``root_joints``, carry no mass by design), and zero or negative masses;
- revolute and prismatic joints without ``<limit>``.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import yourdfpy

from hybridopt.errors import HybridoptError

LIMITED_JOINTS = ("revolute", "prismatic")


class URDFError(HybridoptError, ValueError):
    """A URDF that would break (or silently mislead) Pinocchio or MuJoCo: names the file, the element (``link
    'x'``, ``joint 'y'``) and the problem, on one line."""

    def __init__(self, file: str | Path, problems: list[tuple[str, str]]):
        self.file = str(file)
        self.problems = problems
        element, problem = problems[0]
        rest = "; ".join(f"{e}: {p}" for e, p in problems[1:])
        more = f" (and {len(problems) - 1} more: {rest})" if rest else ""
        super().__init__(f"{self.file}: {element}: {problem}{more}")


def resolve_mesh(uri: str, urdf: Path, package_dirs: Iterable[Path]) -> tuple[Path | None, str | None]:
    """(path, None) for a mesh filename of ``urdf``, or (None, why) where a ``package://`` URI names a package
    under none of ``package_dirs``. The path may not exist: that is the caller's finding."""
    if uri.startswith("package://"):
        relative = uri.removeprefix("package://")
        package = relative.split("/", 1)[0]
        roots = [Path(d) for d in package_dirs]
        for root in roots:
            if (root / package).is_dir():
                return root / relative, None
        return None, f"package {package!r} is under none of the package directories {[str(r) for r in roots]}"
    path = Path(uri.removeprefix("file://"))
    return (path if path.is_absolute() else urdf.parent / path), None


def _mesh_problem(path: Path) -> str | None:
    if not path.is_file():
        return f"mesh file {path} does not exist"
    try:
        with path.open("rb") as handle:
            if not handle.read(1):
                return f"mesh file {path} is empty"
    except OSError as exc:
        return f"mesh file {path} is unreadable ({exc.strerror or exc})"
    return None


def urdf_problems(urdf: Path, package_dirs: Iterable[Path], root_joints: Iterable[str] = ()) -> list[tuple[str, str]]:
    """Every problem found in ``urdf`` as (element, problem), in file order; empty if it is sound."""
    try:
        parsed = yourdfpy.URDF.load(
            str(urdf), build_scene_graph=False, load_meshes=False, load_collision_meshes=False
        ).robot
    except Exception as exc:  # yourdfpy raises lxml's, ValueError, AttributeError... on malformed files
        return [("file", f"not a readable URDF ({type(exc).__name__}: {exc})")]
    package_dirs = list(package_dirs)
    problems: list[tuple[str, str]] = []
    parent_joint = {j.child: j for j in parsed.joints}
    base = set(root_joints)
    for link in parsed.links:
        for kind, elements in (("visual", link.visuals), ("collision", link.collisions)):
            for element in elements:
                mesh = element.geometry.mesh if element.geometry is not None else None
                if mesh is None:
                    continue
                path, unresolved = resolve_mesh(mesh.filename, urdf, package_dirs)
                why = f"{kind} mesh {mesh.filename!r}: {unresolved}" if unresolved else _mesh_problem(path)
                if why is not None:
                    problems.append((f"link {link.name!r}", why))
        joint = parent_joint.get(link.name)
        moving = joint is not None and joint.type != "fixed" and joint.name not in base
        if link.inertial is None or link.inertial.mass is None:
            if moving:
                problems.append((f"link {link.name!r}", f"no <inertial> (moved by joint {joint.name!r})"))
        elif not link.inertial.mass > 0:
            problems.append((f"link {link.name!r}", f"mass {link.inertial.mass:g} kg: expected a positive mass"))
    for joint in parsed.joints:
        if joint.type in LIMITED_JOINTS and joint.limit is None:
            problems.append((f"joint {joint.name!r}", f"a {joint.type} joint without <limit>"))
    return problems


def check_urdf(urdf: Path, package_dirs: Iterable[Path], root_joints: Iterable[str] = ()) -> None:
    """Raise :class:`URDFError` naming the first problem of ``urdf`` (and how many more there are)."""
    problems = urdf_problems(urdf, package_dirs, root_joints)
    if problems:
        raise URDFError(urdf, problems)

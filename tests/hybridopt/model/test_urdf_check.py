"""URDF checks with yourdfpy before Pinocchio or MuJoCo parse the file: broken copies of the RABBIT URDF each get one
line naming the link, joint or file, from load_robot and from `hybridopt model`."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hybridopt.cli import main
from hybridopt.model.robot import load_robot
from hybridopt.model.urdf_check import URDFError, urdf_problems
from tests import ROOT

RABBIT = ROOT / "robots" / "rabbit"
TIBIA_COLLISION = '<collision><geometry><mesh filename="{}"/></geometry></collision>'


def _with_tibia_mesh(text: str, filename: str) -> str:
    """The left tibia collides through a mesh file (RABBIT's own URDF has none)."""
    head, tail = text.split('<link name="left_tibia">', 1)
    return head + '<link name="left_tibia">' + TIBIA_COLLISION.format(filename) + tail


def _missing_mesh(text: str) -> str:
    return _with_tibia_mesh(text, "meshes/tibia.stl")


def _unresolvable_package(text: str) -> str:
    return _with_tibia_mesh(text, "package://rabbit_meshes/tibia.stl")


def _empty_mesh(text: str) -> str:
    return _with_tibia_mesh(text, "empty.stl")


def _no_inertia(text: str) -> str:
    head, tail = text.split('<link name="left_femur">', 1)
    inertial = re.search(r"<inertial>.*?</inertial>", tail, re.S)
    assert inertial is not None
    return head + '<link name="left_femur">' + tail[: inertial.start()] + tail[inertial.end() :]


def _zero_mass(text: str) -> str:
    head, tail = text.split('<link name="right_tibia">', 1)
    return head + '<link name="right_tibia">' + tail.replace('<mass value="3.2"/>', '<mass value="0.0"/>', 1)


def _no_limit(text: str) -> str:
    head, tail = text.split('<joint name="right_knee" type="revolute">', 1)
    limit = re.search(r"<limit [^>]*/>", tail)
    assert limit is not None
    return head + '<joint name="right_knee" type="revolute">' + tail[: limit.start()] + tail[limit.end() :]


BROKEN = {
    "missing mesh": (_missing_mesh, r"link 'left_tibia': mesh file .*meshes/tibia\.stl does not exist"),
    "unresolvable package": (_unresolvable_package, r"link 'left_tibia': collision mesh 'package://rabbit_meshes/"),
    "empty mesh": (_empty_mesh, r"link 'left_tibia': mesh file .*empty\.stl is empty"),
    "no inertia": (_no_inertia, r"link 'left_femur': no <inertial> \(moved by joint 'left_hip'\)"),
    "zero mass": (_zero_mass, r"link 'right_tibia': mass 0 kg: expected a positive mass"),
    "no limit": (_no_limit, r"joint 'right_knee': a revolute joint without <limit>"),
}


def _broken_rabbit(tmp_path: Path, edit) -> Path:
    """A robot file beside an edited copy of the RABBIT URDF; returns the robot file."""
    (tmp_path / "rabbit.urdf").write_text(edit((RABBIT / "rabbit.urdf").read_text()))
    (tmp_path / "empty.stl").write_bytes(b"")
    robot = tmp_path / "robot.yaml"
    robot.write_text((RABBIT / "robot.yaml").read_text())
    return robot


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_a_broken_urdf_gets_one_named_line(tmp_path: Path, case: str, capsys):
    edit, pattern = BROKEN[case]
    robot = _broken_rabbit(tmp_path, edit)
    with pytest.raises(URDFError) as err:
        load_robot(robot)
    message = str(err.value)
    assert "\n" not in message and message.startswith(str(tmp_path / "rabbit.urdf"))
    assert re.search(pattern, message), message
    assert len(err.value.problems) == 1  # nothing else is wrong with the copy
    assert main(["model", str(robot), "--samples", "1"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert re.search(pattern, line)


def test_shipped_urdfs_are_sound():
    """The RABBIT's massless base links are children of its root joints and the G1's massless sensor frames hang
    on fixed joints: neither is a moving link without inertia."""
    from hybridopt.model.robot_config import load_robot_spec

    for name in ("rabbit", "g1"):
        spec = load_robot_spec(ROOT / "robots" / name / "robot.yaml")
        assert urdf_problems(spec.urdf, spec.package_dirs, spec.root_joints) == [], name


def test_every_problem_is_counted_in_the_one_line(tmp_path: Path):
    robot = _broken_rabbit(tmp_path, lambda text: _zero_mass(_no_limit(_missing_mesh(text))))
    with pytest.raises(URDFError, match=r"\(and 2 more: .*right_knee.*\)") as err:
        load_robot(robot)
    assert len(err.value.problems) == 3 and "\n" not in str(err.value)

"""Robot loading: model facts, symmetry maps and the errors a malformed robot.yaml must produce."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from hybridopt.errors import ConfigError
from hybridopt.model.robot import Robot, load_robot
from tests import ROOT

REFLECT = np.diag([1.0, -1.0, 1.0])


def test_g1_model_facts(g1: Robot):
    assert (g1.nq, g1.nv, g1.nu) == (36, 35, 29)
    assert g1.mass == pytest.approx(33.341, abs=1e-3)
    assert g1.joint_names[0] == "left_hip_pitch_joint" and g1.joint_names[-1] == "right_wrist_yaw_joint"
    assert list(g1.actuated_v_index) == list(range(6, 35))
    assert g1.effort_limit[g1.joint_names.index("left_knee_joint")] == 139.0
    assert g1.effort_limit[g1.joint_names.index("left_ankle_pitch_joint")] == 35.0
    assert g1.armature[g1.actuated_v_index[g1.joint_names.index("left_knee_joint")]] == pytest.approx(0.0251019)
    assert np.all(g1.armature[g1.actuated_v_index] > 0)
    assert [c.name for c in g1.contacts] == ["left_foot", "right_foot"]


def test_g1_sole_frame_touches_the_collision_spheres(g1: Robot):
    """The sole plane is the plane tangent to the URDF's foot spheres: a flat foot at z = 0 rests on them."""
    q = g1.neutral()
    sole = g1.frame_placement(q, "left_sole")
    ankle = g1.frame_placement(q, "left_ankle_roll_link")
    sphere_bottom = ankle.act(np.array([0.12, 0.03, -0.03])) - np.array([0, 0, 0.005])
    assert sole.translation[2] == pytest.approx(sphere_bottom[2], abs=1e-12)


def test_rabbit_model_facts(rabbit: Robot):
    assert (rabbit.nq, rabbit.nv, rabbit.nu) == (7, 7, 4)
    assert rabbit.mass == pytest.approx(12.0 + 2 * 6.8 + 2 * 3.2)
    assert rabbit.joint_names == ["left_hip", "left_knee", "right_hip", "right_knee"]
    assert rabbit.B.shape == (7, 4) and np.all(rabbit.B[:3] == 0)
    # straight legs hanging from the hip: feet 0.8 m below it
    assert rabbit.frame_placement(rabbit.neutral(), "left_foot").translation == pytest.approx([0, 0, -0.8])


def test_mirror_is_an_involution(robot: Robot):
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, v, tau = robot.random_configuration(rng), rng.normal(size=robot.nv), rng.normal(size=robot.nu)
        assert np.array_equal(robot.mirror_q(robot.mirror_q(q)), q)
        assert np.array_equal(robot.mirror_v(robot.mirror_v(v)), v)
        assert np.array_equal(robot.mirror_tau(robot.mirror_tau(tau)), tau)
        assert not np.array_equal(robot.mirror_q(q), q)


def test_mirrored_feet_are_mirror_images(robot: Robot):
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = robot.random_configuration(rng)
        left = robot.frame_placement(q, robot.contact("left_foot").frame)
        right = robot.frame_placement(robot.mirror_q(q), robot.contact("right_foot").frame)
        S = REFLECT if robot.free_flyer else np.eye(3)
        assert np.allclose(S @ left.translation, right.translation, atol=1e-12)
        assert np.allclose(S @ left.rotation @ S, right.rotation, atol=1e-12)


def test_mirrored_velocity_mirrors_the_foot_twist(g1: Robot):
    """mirror_v is the derivative of mirror_q: the mirrored state moves the right foot as the mirror image."""
    rng = np.random.default_rng(2)
    model, data = g1.model, g1.data
    left, right = g1.contact("left_foot").frame_id, g1.contact("right_foot").frame_id
    for _ in range(10):
        q, v = g1.random_configuration(rng), rng.normal(size=g1.nv)
        pin.forwardKinematics(model, data, q, v)
        twist = pin.getFrameVelocity(model, data, left, pin.LOCAL_WORLD_ALIGNED).vector
        pin.forwardKinematics(model, data, g1.mirror_q(q), g1.mirror_v(v))
        mirrored = pin.getFrameVelocity(model, data, right, pin.LOCAL_WORLD_ALIGNED).vector
        assert np.allclose(REFLECT @ twist[:3], mirrored[:3], atol=1e-10)
        assert np.allclose(-REFLECT @ twist[3:], mirrored[3:], atol=1e-10)  # angular velocity: pseudo-vector


def test_mirrored_dynamics_match_to_the_urdf_asymmetry(g1: Robot):
    """τ(mirror(x)) = mirror(τ(x)) up to the URDF's slightly asymmetric inertias (torso COM off by 0.34 mm)."""
    rng = np.random.default_rng(3)
    q, v, a = g1.random_configuration(rng), rng.normal(size=g1.nv), rng.normal(size=g1.nv)
    tau = pin.rnea(g1.model, g1.data, q, v, a)
    tau_m = pin.rnea(g1.model, g1.data, g1.mirror_q(q), g1.mirror_v(v), g1.mirror_v(a))
    assert np.abs(g1.mirror_v(tau) - tau_m).max() < 1e-2 * np.abs(tau).max()


# ------------------------------------------------------------------------------------------ malformed files
def write_variant(tmp_path: Path, robot: str, edit) -> Path:
    source = ROOT / "robots" / robot / "robot.yaml"
    data = yaml.safe_load(source.read_text())
    if isinstance(data.get("urdf"), str):
        data["urdf"] = str(source.parent / data["urdf"])
    edit(data)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


CASES = {
    "unknown contact frame": (
        "g1",
        lambda d: d["contacts"]["left_foot"].update(parent="left_toe_link"),
        "contacts.left_foot.parent",
        "left_toe_link",
    ),
    "missing urdf": ("rabbit", lambda d: d.update(urdf="no_such.urdf"), "urdf", "not found"),
    "missing package": (
        "g1",
        lambda d: d["urdf"].update(package="no-such-package"),
        "urdf.package",
        "not installed",
    ),
    "inverted position limit": (
        "g1",
        lambda d: d.update(limits={"position": {"left_knee_joint": [1.0, 0.5]}}),
        "limits.position.left_knee_joint",
        "lower < upper",
    ),
    "negative effort": (
        "g1",
        lambda d: d.update(limits={"effort": {"left_knee_joint": -3}}),
        "limits.effort.left_knee_joint",
        "positive",
    ),
    "limit for unknown joint": (
        "g1",
        lambda d: d.update(limits={"effort": {"left_toe_joint": 3}}),
        "limits.effort.left_toe_joint",
        "matches no joint",
    ),
    "unknown key": ("g1", lambda d: d.update(frictoin=0.5), "frictoin", "unknown key"),
    "missing key": ("g1", lambda d: d.pop("friction"), "friction", "missing"),
    "bad friction": ("g1", lambda d: d.update(friction=-1), "friction", "positive"),
    "bad contact type": (
        "g1",
        lambda d: d["contacts"]["left_foot"].update(type="line"),
        "contacts.left_foot.type",
        "unknown contact type",
    ),
    "empty patch": (
        "g1",
        lambda d: d["contacts"]["left_foot"]["patch"].update(x=[0.1, 0.1]),
        "contacts.left_foot.patch.x",
        "lower < upper",
    ),
    "unmatched mirror": (
        "g1",
        lambda d: d["symmetry"].update(swap=["left_", "port_"]),
        "symmetry.swap",
        "no mirror",
    ),
    "unknown armature pattern": (
        "g1",
        lambda d: d["actuators"]["armature"].update({"*toe*": 0.1}),
        "actuators.armature.*toe*",
        "matches no joint",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_robot_file_names_file_key_and_problem(tmp_path: Path, case: str):
    robot, edit, key, problem = CASES[case]
    path = write_variant(tmp_path, robot, edit)
    with pytest.raises(ConfigError) as info:
        load_robot(path)
    assert info.value.file == str(path.resolve())
    assert info.value.key == key
    assert problem in str(info.value)


def test_invalid_yaml_reports_the_line(tmp_path: Path):
    path = tmp_path / "robot.yaml"
    path.write_text("name: g1\ncontacts: [unclosed\nfriction: 0.7\n")
    with pytest.raises(ConfigError, match=r"line \d+"):
        load_robot(path)


def test_missing_robot_file(tmp_path: Path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_robot(tmp_path / "nothing.yaml")

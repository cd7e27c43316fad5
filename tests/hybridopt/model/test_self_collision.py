"""Self-collision: the links' clearance measured with coal on the URDF's meshes, in verify; robot.yaml's collision
section (allowed pairs, tolerance); a G1 posture built to collide fails, the shipped gaits do not."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hybridopt.errors import ConfigError
from hybridopt.gaitlib import Gait, GaitLibrary
from hybridopt.model.collision import SelfCollision
from hybridopt.model.robot import load_robot
from hybridopt.model.robot_config import without_collision_section
from hybridopt.verify import Tolerances, check_gait, find_robot_file, format_checks, problem_of, verify_library
from tests import ROOT

G1_RUN = ROOT / "library" / "g1_run.h5"
G1_ROBOT = ROOT / "robots" / "g1" / "robot.yaml"
DEFAULT_TOLERANCE = 0.005


@pytest.fixture(scope="module")
def g1_collision(g1) -> SelfCollision:
    return SelfCollision(g1)


def _posture(robot, **joints: float) -> np.ndarray:
    q = robot.neutral()
    q[2] = 0.8
    for name, value in joints.items():
        q[robot.model.idx_qs[robot.model.getJointId(name)]] = value
    return q


def test_pairs_leave_out_rigid_adjacent_and_allowed_links(g1_collision: SelfCollision):
    pairs = g1_collision.link_pairs
    assert ("left_knee_link", "right_knee_link") in pairs
    assert ("left_hip_pitch_link", "left_hip_roll_link") not in pairs  # a joint between them
    assert ("left_knee_link", "left_ankle_pitch_link") not in pairs
    # torso and pelvis are adjacent: the waist yaw and roll links between them carry no geometry
    assert ("pelvis_contour_link", "torso_link") not in pairs
    assert ("head_link", "torso_link") not in pairs  # welded: one body
    assert ("left_hip_pitch_link", "left_hip_yaw_link") in pairs  # two joints apart


def test_clearance_is_the_exact_minimum_over_the_pairs(g1_collision: SelfCollision, g1):
    """The best-first search returns what measuring every pair with coal gives, at random postures."""
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = g1.random_configuration(rng)
        q[3:7] = [0, 0, 0, 1]
        found = g1_collision.clearance(q)
        every = min(g1_collision.link_distance(q, a, b) for a, b in g1_collision.link_pairs)
        assert found.distance == pytest.approx(every, abs=1e-9)
        assert g1_collision.link_distance(q, *found.links) == pytest.approx(found.distance, abs=1e-9)


def test_a_colliding_g1_posture_fails_verify(g1_collision: SelfCollision, g1):
    """Arms rolled into the torso and knees crossed: several pairs penetrate by centimetres, and a gait holding
    that posture at one node fails with the pair named."""
    q = _posture(
        g1,
        left_hip_roll_joint=-0.35,
        right_hip_roll_joint=0.35,
        left_knee_joint=0.3,
        right_knee_joint=0.3,
        left_shoulder_roll_joint=-1.2,
        right_shoulder_roll_joint=1.2,
    )
    assert g1_collision.link_distance(q, "left_knee_link", "right_knee_link") < -0.01
    assert g1_collision.link_distance(q, "torso_link", "left_elbow_link") < -0.01
    assert g1_collision.clearance(q).distance < -0.01
    assert g1_collision.clearance(_posture(g1)).distance > 0  # the neutral pose is clear

    library = GaitLibrary.open(G1_RUN)
    problem = problem_of(library, G1_ROBOT)
    gait = library.gait("v2_000")
    qs = np.array(gait.data.q)
    assert check_gait(g1, problem, gait, collision=g1_collision).ok
    qs[7] = q
    broken = Gait(gait.name, dataclasses.replace(gait.data, q=qs))
    check = check_gait(g1, problem, broken, Tolerances(self_collision=DEFAULT_TOLERANCE), collision=g1_collision)
    (failure,) = [f for f in check.failures if "penetrate" in f]
    assert "at node 7" in failure and "> 5 mm" in failure
    # nor does the tolerance the G1's robot.yaml sets (the default)
    assert any("penetrate" in f for f in check_gait(g1, problem, broken, collision=g1_collision).failures)
    assert check.metrics["self_clearance"] < -0.01


@pytest.mark.skipif(not G1_RUN.is_file(), reason="library/g1_run.h5 not built")
def test_shipped_g1_gaits_clear_themselves():
    """Every shipped gait and the standing pose, in the verify table with their closest pair, keeps every link
    clear of the others (positive clearance on the meshes), under the default tolerance the G1 now uses."""
    assert load_robot(G1_ROBOT).spec.collision.tolerance == DEFAULT_TOLERANCE
    checks, _ = verify_library(G1_RUN)
    table = format_checks(checks)
    assert "self clear" in table.splitlines()[0] and "closest links" in table.splitlines()[0]
    assert len(checks) == 21  # 20 gaits and the standing pose
    for check in checks:
        assert check.ok, (check.name, check.failures)
        assert "/" in check.labels["closest_pair"]
        assert check.metrics["self_clearance"] > 0, (check.name, check.labels["closest_pair"])


def test_rabbit_has_no_collision_geometry_and_no_column():
    checks, _ = verify_library(ROOT / "library" / "rabbit_walk.h5")
    assert all("self_clearance" not in c.metrics for c in checks)
    assert "self clear" not in format_checks(checks)


def test_collision_section_keeps_the_model_hash_and_names_bad_links(tmp_path: Path, g1, g1_collision):
    """Which links may touch is not part of the dynamics: libraries stay valid when it changes."""
    text = without_collision_section(G1_ROBOT.read_text())
    assert "collision:" not in text
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text(
        text + "\n# the hand and the hip\ncollision:\n  allowed_pairs:\n"
        "    - [left_hip_roll_link, left_wrist_yaw_link]\n  tolerance: 0.01\n"
    )
    edited = load_robot(robot_file)
    assert edited.model_sha256 == g1.model_sha256
    assert edited.spec.collision.tolerance == 0.01
    collision = SelfCollision(edited)
    assert ("left_hip_roll_link", "left_wrist_yaw_link") not in collision.link_pairs
    assert collision.link_pairs == g1_collision.link_pairs - {("left_hip_roll_link", "left_wrist_yaw_link")}
    robot_file.write_text(text + "collision:\n  allowed_pairs: [[left_knee_link, left_kne_link]]\n")
    with pytest.raises(ConfigError) as err:
        SelfCollision(load_robot(robot_file))
    assert err.value.key == "collision.allowed_pairs[0]" and "'left_kne_link'" in str(err.value)
    robot_file.write_text(text + "collision: {tolerance: -1}\n")
    with pytest.raises(ConfigError, match=r"collision\.tolerance"):
        load_robot(robot_file)
    assert find_robot_file("g1") == G1_ROBOT

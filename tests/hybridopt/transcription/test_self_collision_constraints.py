"""Clearance constraints in the optimizer: spheres fitted to the link meshes cover them, the `self_collision`
problem key is parsed with named errors and adds only its own rows, and a G1 problem whose unconstrained solution
collides solves collision-free (in the coal check of the meshes) once it asks for them."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
import yaml

from hybridopt.errors import ConfigError
from hybridopt.gaitlib import GaitLibrary, write_library
from hybridopt.model.collision import SelfCollision, build_geometry_model
from hybridopt.model.sphere_fit import fit_spheres, link_triangles, uncovered_distance
from hybridopt.problem import check_against_robot, load_problem
from hybridopt.solve.graph import solve_library
from hybridopt.solve.library import build, library_header
from hybridopt.transcription.multiple_shooting import GaitTranscription
from tests import ROOT

STAND = ROOT / "robots" / "g1" / "stand.yaml"
HANDS_AND_HIPS = [["left_hip_roll_link", "left_wrist_yaw_link"], ["right_hip_roll_link", "right_wrist_yaw_link"]]
KNEES = ["left_knee_link", "right_knee_link"]
FEET = ["left_ankle_roll_link", "right_ankle_roll_link"]  # the URDF's sole spheres, kept as they are
# the hips rolled inwards: standing on them brings the knees together
KNOCK_KNEED = {"left_hip_roll_joint": [-0.5236, -0.2], "right_hip_roll_joint": [0.2, 0.5236]}


def _g1_problem(tmp_path: Path, source: Path = STAND, **changes) -> Path:
    data = yaml.safe_load(source.read_text())
    data["robot"] = str(ROOT / "robots" / "g1" / "robot.yaml")
    data.pop("output", None)
    data.pop("standing", None)
    for key, value in changes.items():  # None: the key taken out
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    path = tmp_path / source.name
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    "link", ["left_knee_link", "left_hip_roll_link", "left_wrist_yaw_link", "torso_link", "left_ankle_pitch_link"]
)
def test_fitted_spheres_cover_the_link_mesh(g1, link: str):
    """Every vertex and random points on every triangle of the collision mesh (coal's, in the link frame) lie
    inside a sphere; and the spheres are not much larger than the mesh."""
    geometry = build_geometry_model(g1)
    spheres = fit_spheres(g1, link, 3, geometry)
    triangles = link_triangles(g1, link, geometry)
    weights = np.random.default_rng(0).dirichlet(np.ones(3), size=(4, len(triangles)))
    samples = np.einsum("snk,nkj->snj", weights, triangles).reshape(-1, 3)
    assert uncovered_distance(spheres, triangles.reshape(-1, 3)) <= 1e-12
    assert uncovered_distance(spheres, samples) <= 1e-12
    extent = np.ptp(triangles.reshape(-1, 3), axis=0)
    assert len(spheres.radii) == 3 and spheres.radii.max() <= 0.5 * np.linalg.norm(extent)


def test_a_links_own_spheres_are_kept(g1):
    """The G1's soles are four spheres in the URDF: they are the link's spheres, at their places."""
    spheres = fit_spheres(g1, "left_ankle_roll_link")
    np.testing.assert_allclose(spheres.radii, 0.005)
    np.testing.assert_allclose(sorted(spheres.centers[:, 0]), [-0.05, -0.05, 0.12, 0.12], atol=1e-9)
    np.testing.assert_allclose(spheres.centers[:, 2], -0.03, atol=1e-9)


@pytest.mark.parametrize(
    "section, key, message",
    [
        ({"pairs": [["left_knee_link"]]}, "self_collision.pairs[0]", "two link names"),
        ({"pairs": [[KNEES[0], KNEES[0]]]}, "self_collision.pairs[0]", "with itself"),
        ({"pairs": []}, "self_collision.pairs", "at least one pair"),
        ({"pairs": [KNEES], "margin": -0.1}, "self_collision.margin", "expected >= 0"),
        ({"pairs": [KNEES], "spheres": 0}, "self_collision.spheres", "[1, 8]"),
        ({"pairs": [KNEES], "radius": 0.1}, "self_collision.radius", "unknown key"),
    ],
)
def test_bad_self_collision_sections_name_their_key(tmp_path: Path, section, key, message):
    with pytest.raises(ConfigError) as err:
        load_problem(_g1_problem(tmp_path, self_collision=section))
    assert err.value.key == key and message in str(err.value)


def test_unknown_and_meshless_links_are_named(tmp_path: Path, g1):
    config = load_problem(_g1_problem(tmp_path, self_collision={"pairs": [["left_knee_link", "left_kne_link"]]}))
    with pytest.raises(ConfigError, match="unknown link 'left_kne_link'") as err:
        check_against_robot(config, g1)
    assert err.value.key == "self_collision.pairs[0]"
    config = load_problem(_g1_problem(tmp_path, self_collision={"pairs": [["left_knee_link", "imu_in_torso"]]}))
    with pytest.raises(ConfigError, match="'imu_in_torso' has no collision mesh"):
        GaitTranscription(g1, config)


def test_without_the_key_every_problem_transcribes_as_before(tmp_path: Path, g1):
    """The G1 running NLP without the key keeps its variables and rows; with the key, only self_collision rows are
    added, one per sphere pair at every node whose configuration no other node's rows already bound. The shipped
    problem is the keyless one plus its rows on the hands against torso and pelvis."""
    shipped = GaitTranscription(g1, load_problem(ROOT / "robots" / "g1" / "run.yaml"))
    run = GaitTranscription(g1, load_problem(_g1_problem(tmp_path, ROOT / "robots/g1/run.yaml", self_collision=None)))
    assert (run.nlp.n_variables, run.nlp.n_constraints) == (5600, 6114)
    hands = [r for r in shipped.nlp.rows if r.group.startswith("self_collision[")]
    assert [(r.group, r.label, r.size) for r in shipped.nlp.rows if r not in hands] == [
        (r.group, r.label, r.size) for r in run.nlp.rows
    ]
    assert len({r.group for r in hands}) == 8 and sum(r.size for r in hands) == 2592
    spec = {"pairs": [KNEES, ["left_ankle_pitch_link", "right_knee_link"]], "margin": 0.02}
    constrained = GaitTranscription(
        g1, load_problem(_g1_problem(tmp_path, ROOT / "robots/g1/run.yaml", self_collision=spec))
    )
    assert constrained.nlp.n_variables == run.nlp.n_variables
    added = [r for r in constrained.nlp.rows if r.group.startswith("self_collision[")]
    kept = [r for r in constrained.nlp.rows if not r.group.startswith("self_collision[")]
    assert [(r.group, r.label, r.size) for r in kept] == [(r.group, r.label, r.size) for r in run.nlp.rows]
    # the pairs are not their own mirror image, so the last node is constrained too: 17 + 20 nodes, 9 rows a pair
    assert {r.group for r in added} == {
        "self_collision[left_knee_link/right_knee_link]",
        "self_collision[left_ankle_pitch_link/right_knee_link]",
    }
    assert sum(r.size for r in added) == 2 * 9 * (17 + 20)
    mirrored = GaitTranscription(
        g1, load_problem(_g1_problem(tmp_path, ROOT / "robots/g1/run.yaml", self_collision={"pairs": [KNEES]}))
    )
    assert sum(r.size for r in mirrored.nlp.rows if r.group.startswith("self_collision[")) == 9 * (17 + 19)


def _solve(path: Path, tmp_path: Path):
    robot, config, tr = build(path)
    report = solve_library(tr, [0.0], config.solve.ipopt, log=io.StringIO())
    out = tmp_path / f"{path.stem}.h5"
    write_library(out, library_header(robot, config), report.gaits)
    return robot, tr, GaitLibrary.open(out).gait("v0_000")


@pytest.mark.slow
def test_a_colliding_g1_stance_solves_collision_free_with_the_constraints(tmp_path: Path, g1):
    """The G1 standing on hips rolled inwards: unconstrained, its knees pass into each other (and its hands rest
    inside its hips, as in the shipped standing pose). With the knees, the feet and the hands and hips constrained
    to a 1 cm margin, the coal check of every link pair's meshes finds no contact, and each pair keeps the margin."""
    collision = SelfCollision(g1)
    free = tmp_path / "free"
    free.mkdir()
    _, _, unconstrained = _solve(_g1_problem(free, joint_bounds=KNOCK_KNEED), free)
    assert collision.trajectory_clearance(unconstrained.data.q).distance < -0.005
    knees = [collision.link_distance(q, *KNEES) for q in unconstrained.data.q]
    assert min(knees) < -0.005

    spec = {"pairs": [KNEES, FEET, *HANDS_AND_HIPS], "margin": 0.01}
    _, tr, gait = _solve(_g1_problem(tmp_path, joint_bounds=KNOCK_KNEED, self_collision=spec), tmp_path)
    assert gait.data.solver_status == "Solve_Succeeded"
    clearance = collision.trajectory_clearance(gait.data.q)
    assert clearance.distance > 0, clearance
    for pair in (KNEES, FEET, *HANDS_AND_HIPS):
        assert min(collision.link_distance(q, *pair) for q in gait.data.q) >= 0.01 - 1e-6, pair
    assert any(r.group.startswith("self_collision[") for r in tr.nlp.rows)

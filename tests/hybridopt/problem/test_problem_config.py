"""Problem files: malformed input gets an error naming file, key and problem."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hybridopt.errors import ConfigError
from hybridopt.model.robot import load_robot
from hybridopt.problem import ColdStart, Continuation, WarmStart, check_against_robot, load_problem
from tests import ROOT


def variant(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load((ROOT / "robots" / "rabbit" / "run.yaml").read_text())
    data["robot"] = str(ROOT / "robots" / "rabbit" / "robot.yaml")
    edit(data)
    path = tmp_path / "problem.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


CASES = {
    "unknown key": (lambda d: d.update(speedz=[1.0]), "speedz", "unknown key"),
    "missing robot": (lambda d: d.update(robot="nope.yaml"), "robot", "not found"),
    "bad guard": (lambda d: d["domains"][0]["exit"].update(guard="jump"), "domains[0].exit.guard", "unknown guard"),
    "zero intervals": (lambda d: d["domains"][0].update(intervals=0), "domains[0]", "at least one interval"),
    "bad duration": (lambda d: d["domains"][1].update(duration=[0.2, 0.1]), "domains[1]", "duration bounds"),
    "bad output kind": (
        lambda d: d["outputs"]["list"].append({"kind": "torque"}),
        "outputs.list[4].kind",
        "unknown output",
    ),
    "bad axis": (
        lambda d: d["outputs"]["list"].append({"kind": "com", "axis": "w"}),
        "outputs.list[4].axis",
        "expected one of",
    ),
    "speeds not numbers": (lambda d: d.update(speeds=["fast"]), "speeds", "list of numbers"),
    "negative cost": (lambda d: d.update(costs={"torque": -1.0}), "costs", "non-negative"),
    "fitted output unknown": (
        lambda d: d["domains"][1].update(fitted_outputs=["com_z"]),
        "domains[1].fitted_outputs",
        "'com_z' is not an output name",
    ),
    "fitted outputs not names": (
        lambda d: d["domains"][1].update(fitted_outputs=[3]),
        "domains[1].fitted_outputs",
        "list of output names",
    ),
    "bad warm start": (lambda d: d.update(warm_start="dual"), "warm_start", "expected one of primal, multipliers"),
    "bad continuation": (
        lambda d: d.update(continuation="parallel"),
        "continuation",
        "expected one of sequential, interleaved, split",
    ),
    "negative ground margin": (lambda d: d.update(ground_margin=-0.01), "ground_margin", "expected >= 0"),
    "unknown period": (lambda d: d.update(period="fixed"), "period", "expected one of free, constant"),
    "period outside the durations": (lambda d: d.update(period=5.0), "period", "outside the domains' total"),
    "unknown variable scaling": (
        lambda d: d.update(variable_scaling="si"),
        "variable_scaling",
        "expected one of none, physical",
    ),
    "relaxed mesh without a relaxed stage": (
        lambda d: d.update(relaxed_intervals={"flight": 6}),
        "relaxed_intervals",
        "only a relaxed or homotopy cold start",
    ),
    "relaxed mesh of an unknown domain": (
        lambda d: d.update(cold_start="relaxed", relaxed_intervals={"stance": 6}),
        "relaxed_intervals.stance",
        "unknown key (allowed: flight, single_support)",
    ),
    "relaxed mesh of no intervals": (
        lambda d: d.update(cold_start="relaxed", relaxed_intervals={"flight": 0}),
        "relaxed_intervals.flight",
        "expected an integer >= 1",
    ),
    "unknown solver section": (lambda d: d.update(solver={"ipopts": {}}), "solver.ipopts", "unknown key"),
    "empty joint bounds": (lambda d: d.update(joint_bounds={"left_knee": [0.5, 0.2]}), "joint_bounds.left_knee", "<"),
}

ROBOT_CASES = {
    "unknown contact": (lambda d: d["domains"][0].update(contacts=["left_hand"]), "domains", "unknown contacts"),
    "touchdown of held contact": (
        lambda d: d["domains"][0]["exit"].update(guard="touchdown"),
        "domains",
        "already in stance",
    ),
    "unknown output joint": (
        lambda d: d["outputs"]["list"][0].update(joint="left_ankle"),
        "outputs.list[0].joint",
        "unknown",
    ),
    "unknown stance": (lambda d: d.update(stance="tail"), "stance", "unknown contact"),
    "joint bounds of an unknown joint": (
        lambda d: d.update(joint_bounds={"tail": [0.0, 1.0]}),
        "joint_bounds.tail",
        "unknown actuated joint",
    ),
    "joint bounds beyond the robot's limits": (
        lambda d: d.update(joint_bounds={"left_knee": [-10.0, 1.0]}),
        "joint_bounds.left_knee",
        "inside the robot's limits",
    ),
    "unknown guess joint": (lambda d: d["guess"]["pose"].update(tail=0.1), "guess.pose.tail", "unknown joint"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_problem_is_rejected_with_its_key(tmp_path: Path, case: str):
    edit, key, problem = CASES[case]
    path = variant(tmp_path, edit)
    with pytest.raises(ConfigError) as info:
        load_problem(path)
    assert info.value.file == str(path.resolve()) and info.value.key == key
    assert problem in info.value.problem


@pytest.mark.parametrize("case", sorted(ROBOT_CASES))
def test_problem_inconsistent_with_robot_is_rejected(tmp_path: Path, case: str, rabbit):
    edit, key, problem = ROBOT_CASES[case]
    config = load_problem(variant(tmp_path, edit))
    with pytest.raises(ConfigError) as info:
        check_against_robot(config, rabbit)
    assert info.value.key == key and problem in info.value.problem


def test_valid_problems_load(rabbit):
    for name in ("walk.yaml", "run.yaml"):
        config = load_problem(ROOT / "robots" / "rabbit" / name)
        check_against_robot(config, load_robot(config.robot_file))
        assert config.bezier_degree == 5 and len(config.outputs) == 4


def test_g1_problem_files_load_with_the_papers_outputs(g1):
    run = load_problem(ROOT / "robots" / "g1" / "run.yaml")
    check_against_robot(run, g1)
    assert len(run.outputs) == 27 and run.bezier_degree == 5
    assert [d.name for d in run.system.domains] == ["single_support", "flight"]
    assert list(run.speeds) == sorted(run.speeds, reverse=True)  # fastest first, as in the paper
    assert run.standing_file is not None
    stand = load_problem(run.standing_file)
    check_against_robot(stand, g1)
    assert [o.name for o in stand.outputs] == [o.name for o in run.outputs]
    assert stand.system.domains[0].contacts == ("left_foot", "right_foot") and not stand.system.mirror


def test_how_a_gait_is_found_is_apart_from_what_it_is():
    """The solve options live in ``config.solve``, as Enums equal to the text of the file."""
    run = load_problem(ROOT / "robots" / "g1" / "run.yaml")
    assert run.solve.cold_start is ColdStart.RELAXED and run.solve.cold_start == "relaxed"
    assert run.solve.continuation is Continuation.SPLIT and run.solve.warm_start is WarmStart.MULTIPLIERS
    assert run.solve.relaxed_intervals == {"single_support": 8, "flight": 8}
    assert not any(hasattr(run, name) for name in ("cold_start", "ipopt", "guess_pose", "variable_scaling"))
    direct = run.with_solve(cold_start=ColdStart.DIRECT)
    assert direct.solve.cold_start is ColdStart.DIRECT and direct.system == run.system and direct.costs == run.costs

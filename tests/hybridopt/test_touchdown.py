"""Touchdown bounds: parsed with named errors, imposed by the transcription, measured independently, and met by
every shipped running gait."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from hybridopt.errors import ConfigError
from hybridopt.gaitlib import GaitLibrary
from hybridopt.landing import landing_point_velocities, landings, peak_normal_force_bw
from hybridopt.model.robot import load_robot
from hybridopt.problem import TouchdownSpec, load_problem
from hybridopt.solve.library import solve_problem
from hybridopt.verify import check_gait, find_robot_file, problem_of
from tests import ROOT


def _rabbit_run(tmp_path: Path, **changes) -> Path:
    data = yaml.safe_load((ROOT / "robots/rabbit/run.yaml").read_text())
    data["robot"] = str(ROOT / "robots/rabbit/robot.yaml")
    data.pop("output", None)
    data.update(changes)
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    "touchdown, key, message",
    [
        ({"max_horizontal_speed": -1.0}, "touchdown.max_horizontal_speed", "expected > 0"),
        ({"vertical_speed": [0.2, 0.5]}, "touchdown.vertical_speed", "must be <= 0"),
        ({"vertical_speed": [-0.1, -0.5]}, "touchdown.vertical_speed", "lower <= upper"),
        ({"max_angular_speed": 0}, "touchdown.max_angular_speed", "expected > 0"),
        ({"max_speed": 1.0}, "touchdown.max_speed", "unknown key"),
        ({}, "touchdown", "at least one of"),
    ],
)
def test_bad_touchdown_sections_name_their_key(tmp_path: Path, touchdown, key, message):
    with pytest.raises(ConfigError) as err:
        load_problem(_rabbit_run(tmp_path, touchdown=touchdown))
    assert err.value.key == key and message in str(err.value)


def test_touchdown_bounds_need_a_touchdown(tmp_path: Path):
    data = yaml.safe_load((ROOT / "robots/rabbit/walk.yaml").read_text())
    data["robot"] = str(ROOT / "robots/rabbit/robot.yaml")
    walk = load_problem(ROOT / "robots/rabbit/walk.yaml")
    if any(t.guard is not None and t.guard.kind.value == "touchdown" for t in walk.system.transitions):
        data["domains"] = [data["domains"][0]]
        data["domains"][0]["exit"] = {"reset": "identity"}
    data["touchdown"] = {"max_horizontal_speed": 0.5}
    path = tmp_path / "walk.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="no domain of this problem exits through a touchdown guard"):
        load_problem(path)


def test_landing_velocities_match_finite_differences_of_the_points(g1):
    """The measured velocity of every landing point equals the time derivative of its position."""
    rng = np.random.default_rng(4)
    q = pin.randomConfiguration(g1.model, -np.ones(g1.nq), np.ones(g1.nq))
    q[:3] = rng.normal(size=3)
    v = rng.normal(size=g1.nv)
    contact = g1.contact("right_foot")
    frame = g1.model.frames[contact.frame_id]
    points = [*contact.corners, frame.placement.inverse().translation]

    def positions(qq):
        pin.framesForwardKinematics(g1.model, g1.data, qq)
        placement = g1.data.oMf[contact.frame_id]
        return np.array([placement.act(p) for p in points])

    h = 1e-6
    fd = (positions(pin.integrate(g1.model, q, h * v)) - positions(pin.integrate(g1.model, q, -h * v))) / (2 * h)
    measured, _ = landing_point_velocities(g1, "right_foot", q, v)
    np.testing.assert_allclose(measured, fd, atol=1e-6)
    assert len(measured) == 5  # four sole corners and the ankle


def test_a_tighter_bound_is_met_by_a_fresh_solve_and_binds(tmp_path: Path):
    """RABBIT at one speed with the landing foot held to 0.3 m/s horizontally: the solved gait meets the bound
    (measured with Pinocchio, not with the transcription's expressions) and the bound is active."""
    spec = {"max_horizontal_speed": 0.3, "vertical_speed": [-0.4, 0.0]}
    path = _rabbit_run(tmp_path, touchdown=spec, speeds=[1.6])
    out = tmp_path / "lib.h5"
    solve_problem(path, out)
    lib = GaitLibrary.open(out)
    robot = load_robot(ROOT / "robots/rabbit/robot.yaml")
    problem = problem_of(lib, ROOT / "robots/rabbit/robot.yaml")
    (landing,) = landings(robot, problem, lib.gait(lib.names[0]).data)
    assert landing.horizontal_speed <= 0.3 + 1e-6
    assert landing.horizontal_speed > 0.3 - 1e-3 or landing.vertical_range[0] < -0.4 + 1e-3  # a bound binds
    assert check_gait(robot, problem, lib.gait(lib.names[0])).ok


def test_verify_reports_a_landing_over_the_problems_bounds():
    lib = GaitLibrary.open(ROOT / "library/rabbit_run.h5")
    robot_file = find_robot_file(lib.header.robot)
    robot = load_robot(robot_file)
    problem = problem_of(lib, robot_file)
    strict = dataclasses.replace(problem, touchdown=TouchdownSpec(0.1, (-0.05, 0.0), None))
    check = check_gait(robot, strict, lib.gait(lib.names[0]))
    assert any("horizontally > 0.1" in f for f in check.failures)
    assert any("vertical speeds" in f for f in check.failures)
    assert check_gait(robot, problem, lib.gait(lib.names[0])).ok


@pytest.mark.parametrize("name", ["g1_run", "rabbit_run"])
def test_every_shipped_running_gait_lands_softly(name: str):
    """No point of the landing foot (sole corners and ankle) faster than 0.8 m/s just before impact, at most
    0.25 m/s of COM speed lost in the impact, and stance forces of a runner (above 1.5 body weights)."""
    path = ROOT / "library" / f"{name}.h5"
    if not path.is_file():
        pytest.skip(f"{path} not built")
    lib = GaitLibrary.open(path)
    robot_file = find_robot_file(lib.header.robot)
    robot, problem = load_robot(robot_file), problem_of(lib, robot_file)
    for gait_name in lib.names:
        g = lib.gait(gait_name).data
        (landing,) = landings(robot, problem, g)
        assert landing.speed <= 0.8, (gait_name, landing.point_velocities)
        assert landing.com_speed_lost <= 0.25, gait_name
        assert peak_normal_force_bw(robot, g) > 1.5, gait_name


def test_library_figure_plots_the_landing_against_speed():
    from hybridopt.viz.context import open_context
    from hybridopt.viz.figures import library_figure

    ctx = open_context(ROOT / "library/rabbit_run.h5")
    fig = library_figure(ctx)
    lines = {ln.get_gid(): ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid()}
    gaits = [ctx.library.gait(n).data for n in ctx.library.names]
    arrivals = [landings(ctx.robot, ctx.problem, g)[0] for g in gaits]
    np.testing.assert_allclose(lines["touchdown_speed"].get_ydata(), [a.speed for a in arrivals])
    np.testing.assert_allclose(lines["impact_com_dv"].get_ydata(), [a.com_speed_lost for a in arrivals])
    np.testing.assert_allclose(lines["peak_force_bw"].get_ydata(), [peak_normal_force_bw(ctx.robot, g) for g in gaits])

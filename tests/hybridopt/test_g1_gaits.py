"""G1: the standing pose and a running gait solved from scratch, and the shipped running library, each verified by
engines that did not produce them (MuJoCo's inverse dynamics, Pinocchio)."""

from __future__ import annotations

import functools
import io
from pathlib import Path

import numpy as np
import pytest

from hybridopt.gaitlib import write_library
from hybridopt.model.robot import load_robot
from hybridopt.solve.graph import solve_library
from hybridopt.solve.library import build, library_header
from hybridopt.verify import check_gait, verify_library
from tests import ROOT

RUN = ROOT / "robots" / "g1" / "run.yaml"
SHIPPED = ROOT / "library" / "g1_run.h5"
POSTURE_LIMITS = {"pelvis_roll": np.radians(15), "pelvis_pitch": np.radians(20), "pelvis_yaw": np.radians(15)}


def _mujoco(robot):
    import mujoco

    from hybridopt.model.mujoco_model import build_mujoco_model

    mj = build_mujoco_model(robot)
    mj.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    return mj


def _assert_running(check, gait, output_names) -> None:
    """What the library promises of every running gait, beyond verify's own pass/fail."""
    assert check.ok, (check.name, check.failures)
    assert check.metrics["mujoco_residual"] < 1e-3  # of the torque scale
    assert check.metrics["periodicity"] < 1e-5
    assert check.metrics["flight_time"] >= 0.02 and check.metrics["flight_min_height"] > 0
    assert check.metrics["flight_com_velocity_error"] < 0.05
    assert check.metrics["flight_angular_momentum_drift"] < 0.2
    for name, limit in POSTURE_LIMITS.items():
        # the problem writes the limits to four decimals (±20° as ±0.3491 rad): within 5e-5 rad of them
        assert np.abs(gait.outputs[:, output_names.index(name)]).max() <= limit + 5e-5, name
    _assert_smooth(gait)


@functools.cache
def _arm_velocity_limits() -> tuple[np.ndarray, np.ndarray]:
    """(joint indices, speed limits in rad/s) of the arm joints, in the library's joint order."""
    robot = load_robot(ROOT / "robots" / "g1" / "robot.yaml")
    arm = np.array([i for i, j in enumerate(robot.joint_names) if any(k in j for k in ("shoulder", "elbow", "wrist"))])
    return arm, robot.velocity_limit[arm]


def _assert_smooth(gait) -> None:
    """Arms that swing rather than flail: without a price on joint acceleration the light wrists were free to whip
    (at 3.0 m/s 2361 rad/s², the wrist roll at 99% of its speed limit), which no runner does and which an RL policy
    started from these states would have to unlearn. (The legs run near their speed limits at the fast end: the
    G1's knees are rated 20 rad/s.)"""
    arm, limit = _arm_velocity_limits()
    speed_share = np.abs(np.asarray(gait.v)[:, 6 + arm]) / limit
    assert speed_share.max() <= 0.7, (gait.name, float(speed_share.max()))
    assert np.abs(np.asarray(gait.a)[:, 6:]).max() <= 800.0, gait.name  # rad/s², every joint


@pytest.mark.slow
def test_g1_standing_pose_solves_and_verifies_with_mujoco(tmp_path: Path):
    import mujoco

    from hybridopt.gaitlib import GaitLibrary
    from hybridopt.model.mujoco_model import build_mujoco_model

    robot, config, tr = build(ROOT / "robots" / "g1" / "stand.yaml")
    report = solve_library(tr, [0.0], config.solve.ipopt, log=io.StringIO())
    path = tmp_path / "stand.h5"
    write_library(path, library_header(robot, config), report.gaits)
    gait = GaitLibrary.open(path).gait("v0_000")
    mj = build_mujoco_model(robot)
    mj.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    check = check_gait(robot, config, gait, mujoco_model=mj)
    assert check.ok, check.failures
    assert check.metrics["mujoco_residual"] < 1e-6  # MuJoCo's inverse dynamics agree with the stored torques
    assert np.abs(gait.v).max() < 1e-3  # standing still
    assert np.all(gait.contact_wrench[:, :, 2] > 0.2 * robot.mass * 9.81)  # both feet carry weight
    assert 0.6 < gait.q[0, 2] < 0.8  # pelvis height of a standing G1
    assert gait.solver_status == "Solve_Succeeded"  # converged, not stopped at "acceptable"
    import pinocchio as pin

    stance = tr.contact_models[config.stance_contact].contact.frame_id
    pin.framesForwardKinematics(robot.model, robot.data, gait.q[0])
    assert abs(robot.data.oMf[stance].translation[1]) < 1e-8  # the lateral gauge: the stance foot at y = 0
    # no binding rows depend on each other at the solution (the last-node holds repeated the periodicity; an
    # even interval count added the trapezoidal rule's alternating mode); step_length = 0·T sits on the bound
    # step_length ≥ 0, which leaves its row empty in the diagnostic's reduced matrix, the only one allowed
    from hybridopt.solve.degeneracy import dependent_constraints
    from hybridopt.solve.seed import decision_vector

    report = dependent_constraints(tr.nlp, decision_vector(tr, gait.data), tr.parameters(0.0))
    assert [{g for g, *_ in d.rows} for d in report.dependencies] == [{"speed"}], report.describe(1e-6)


@pytest.mark.slow
def test_g1_running_gait_solves_from_scratch_and_verifies(tmp_path: Path, g1):
    """The cold start of the library (relaxed problem, fitted curves, full problem) at its fastest speed."""
    from hybridopt.gaitlib import GaitLibrary

    robot, config, tr = build(RUN)
    speed = config.speeds[0]
    report = solve_library(tr, [speed], config.solve.ipopt, log=io.StringIO())
    path = tmp_path / "run.h5"
    write_library(path, library_header(robot, config), report.gaits)
    library = GaitLibrary.open(path)
    gait = library.gait(library.names[0])
    check = check_gait(robot, config, gait, mujoco_model=_mujoco(robot))
    _assert_running(check, gait, library.header.output_names)
    assert gait.step_length / gait.step_duration == pytest.approx(speed, abs=1e-8)


@pytest.mark.skipif(not SHIPPED.is_file(), reason="library/g1_run.h5 not built")
def test_shipped_g1_library_verifies_with_mujoco():
    """Every gait of the shipped library and its standing pose pass MuJoCo's inverse dynamics and the checks the
    library promises (flight, ballistic flight, posture, periodicity)."""
    checks, library = verify_library(SHIPPED)
    assert library.header.problem_yaml == RUN.read_text()  # produced by robots/g1/run.yaml as it is
    assert len(library.names) == 20 and library.standing is not None
    speeds = sorted(library.gait(n).speed for n in library.names)
    np.testing.assert_allclose(speeds, np.round(np.arange(1.1, 3.01, 0.1), 1))
    names = library.header.output_names
    for check in checks:
        if check.name == "standing":
            assert check.ok and check.metrics["mujoco_residual"] < 1e-3, check.failures
            continue
        _assert_running(check, library.gait(check.name), names)


@pytest.mark.skipif(not SHIPPED.is_file(), reason="library/g1_run.h5 not built")
def test_output_bounds_are_not_repeated_where_continuity_or_periodicity_already_bounds_them():
    """Take-off leaves q and the reference point as they were, and periodicity maps the last node onto node 0:
    bounding an output on both sides makes two identical rows, exactly dependent where they bind (the G1's slow
    end). The flight's first node and the half-gait's last node drop them, and on a shipped gait the dropped
    rows' values are indeed those of the rows kept."""
    from hybridopt.gaitlib import GaitLibrary

    _, config, tr = build(RUN)
    names = [o.name for o in config.outputs]
    bounded = {n for n in names if n in config.output_bounds}
    labels = {(r.group, r.label) for r in tr.nlp.rows}
    first, flight = tr.domains[0], tr.domains[-1]
    end = flight.node_label(flight.domain.nodes - 1)
    images = tr.periodic_bound_images()
    assert {names[j] for j in images} == bounded  # every G1 posture bound is mirror-symmetric
    for name in bounded:
        assert (f"output_bounds[{name}]", first.node_label(0)) in labels
        assert (f"output_bounds[{name}]", flight.node_label(0)) not in labels
        assert (f"output_bounds[{name}]", flight.node_label(1)) in labels
        assert (f"output_bounds[{name}]", end) not in labels

    gait = GaitLibrary.open(SHIPPED).gait("v1_100")
    nodes = [np.flatnonzero(gait.domain_index == d) for d in range(2)]
    p_ref = np.zeros(3)

    def y(k: int) -> np.ndarray:
        return np.array(tr.y_fn(gait.q[k], p_ref)).ravel()

    np.testing.assert_allclose(y(nodes[1][0]), y(nodes[0][-1]), atol=1e-9)  # take-off: continuity
    start, last = y(nodes[0][0]), y(nodes[1][-1])
    for j, (i, sign) in images.items():
        assert start[i] == pytest.approx(sign * last[j], abs=1e-8), (names[j], names[i])

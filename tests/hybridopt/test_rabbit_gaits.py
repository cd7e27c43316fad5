"""RABBIT walking and running: the hybrid core end to end, each gait checked with independent physics."""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from hybridopt.bezier import bernstein_basis, bezier_fit
from hybridopt.gaitlib import GaitLibrary
from hybridopt.hybrid import plastic_impact_velocity
from hybridopt.problem import load_problem
from hybridopt.solve.library import solve_problem
from hybridopt.solve.nlp import SolveError
from hybridopt.verify import GaitCheck, check_library_period, verify_library
from tests import ROOT

WALK = ROOT / "robots" / "rabbit" / "walk.yaml"
RUN = ROOT / "robots" / "rabbit" / "run.yaml"


@pytest.fixture(scope="module")
def walk_library(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("walk") / "walk.h5"
    solve_problem(WALK, path, speeds=[0.35, 0.55, 0.75, 0.95], log=io.StringIO())
    return path


@pytest.fixture(scope="module")
def run_library(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("run") / "run.h5"
    solve_problem(RUN, path, speeds=[1.4, 1.8], log=io.StringIO())
    return path


def test_walking_gaits_verify(walk_library: Path):
    checks, library = verify_library(walk_library)
    assert len(checks) == 4
    for check in checks:
        assert check.ok, (check.name, check.failures)
        assert check.metrics["dynamics_residual"] < 1e-6
        assert check.metrics["periodicity"] < 1e-6
        assert check.metrics["bezier_fit"] < 1e-6
    for name in library.names:
        g = library.gait(name)
        assert g.converged and g.step_length / g.step_duration == pytest.approx(g.speed, abs=1e-8)


def test_continuation_gives_monotone_step_lengths(walk_library: Path):
    library = GaitLibrary.open(walk_library)
    steps = [library.gait(n).step_length for n in library.names]
    assert np.all(np.diff(steps) > 0), steps


def test_running_gaits_have_flight_and_verify(run_library: Path):
    checks, library = verify_library(run_library)
    for check in checks:
        assert check.ok, (check.name, check.failures)
        assert check.metrics["flight_time"] > 0.02
        assert check.metrics["flight_min_height"] > 0
    gait = library.gait(library.names[-1])
    flight = gait.domain_index == gait.domains.index("flight")
    assert np.all(gait.contact_wrench[flight] == 0)  # no force while nothing is held
    interior = np.flatnonzero(flight)[1:-1]
    assert np.all(gait.q[interior, 1] > gait.q[interior[0] - 1, 1] - 1.0)  # sanity: base z stays finite


def test_impact_equals_the_closed_form_map(walk_library: Path, rabbit):
    """The NLP's impulse-variable impact reproduces v⁺ = (I − M⁻¹Jᵀ(JM⁻¹Jᵀ)⁻¹J) v⁻ computed with Pinocchio."""
    library = GaitLibrary.open(walk_library)
    frame = rabbit.contact("right_foot").frame_id
    for name in library.names:
        g = library.gait(name)
        q, v_minus = g.q[-1], g.extra["impact_v_minus"]
        pin.computeJointJacobians(rabbit.model, rabbit.data, q)
        pin.updateFramePlacements(rabbit.model, rabbit.data)
        J = pin.getFrameJacobian(rabbit.model, rabbit.data, frame, pin.LOCAL_WORLD_ALIGNED)[[0, 2]]
        closed = plastic_impact_velocity(rabbit.model, q, v_minus, J)
        assert np.abs(closed - g.extra["impact_v_plus"]).max() < 1e-8
        assert np.abs(J @ g.extra["impact_v_plus"]).max() < 1e-8
        assert np.abs(closed - v_minus).max() > 1e-2  # the impact does change the velocity


def test_outputs_match_the_stored_curves_and_the_reader(walk_library: Path):
    library = GaitLibrary.open(walk_library)
    g = library.gait(library.names[0])
    y_d, yd_d = g.desired(g.t / g.step_duration)
    assert np.abs(y_d - g.outputs).max() < 1e-6
    # joint outputs: the stored outputs are the stored joint angles
    assert np.abs(g.outputs - g.q[:, 3:7]).max() < 1e-12
    # rates agree at the domain start, where they are imposed
    assert np.abs(yd_d[0] - g.outputs_dot[0]).max() < 1e-6


def test_infeasible_speed_names_the_violated_constraints_and_writes_nothing(tmp_path: Path):
    out = tmp_path / "never.h5"
    with pytest.raises(SolveError) as info:
        solve_problem(WALK, out, speeds=[6.0], log=io.StringIO())
    message = str(info.value)
    assert "6.0 m/s" in message and "violated by" in message
    assert any(group in message for group in ("speed", "periodicity", "hold", "integration"))
    assert not out.exists() and not list(tmp_path.iterdir())


def test_shipped_walking_library_is_what_the_problem_file_produces():
    library = GaitLibrary.open(ROOT / "library" / "rabbit_walk.h5")
    assert library.header.problem_yaml == WALK.read_text()
    assert list(library.speeds) == pytest.approx([0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95, 1.05])
    checks, _ = verify_library(ROOT / "library" / "rabbit_walk.h5")
    assert all(c.ok for c in checks), [(c.name, c.failures) for c in checks if not c.ok]


STAND = """
name: rabbit_stand
robot: {robot}
stance: left_foot
mirror: false
domains:
  - name: double_support
    contacts: [left_foot, right_foot]
    intervals: 6
    duration: [0.5, 0.5]
    exit: {{reset: identity}}
outputs:
  degree: 5
  list:
    - {{kind: joint, joint: left_hip}}
    - {{kind: joint, joint: right_hip}}
costs: {{torque: 1.0, joint_velocity: 10.0, posture: 10.0, contact_force: 1.0e-4}}
speeds: [0.0]
guess:
  pose: {{left_hip: -0.2, left_knee: 0.4, right_hip: 0.2, right_knee: 0.1}}
"""


def _walk_with_standing(tmp_path: Path, stand_text: str = STAND) -> Path:
    """RABBIT walking with the hip outputs only (what RABBIT can hold standing) and a standing pose."""
    stand = tmp_path / "stand.yaml"
    stand.write_text(stand_text.format(robot=ROOT / "robots" / "rabbit" / "robot.yaml"))
    walk = tmp_path / "walk.yaml"
    text = WALK.read_text().replace("robot: robot.yaml", f"robot: {ROOT / 'robots' / 'rabbit' / 'robot.yaml'}")
    text = text.replace("    - {kind: joint, joint: left_knee}\n", "").replace(
        "    - {kind: joint, joint: right_knee}\n", ""
    )
    walk.write_text(text.replace("output: ../../library/rabbit_walk.h5", f"standing: {stand}\noutput: out.h5"))
    return walk


def test_standing_pose_is_static_and_stored_with_the_library(tmp_path: Path):
    """A double-support, non-mirrored, zero-speed problem gives a static pose; `standing:` stores it in the file.
    (With both point feet held RABBIT keeps 3 degrees of freedom, so it stands with 2 outputs, the hips.)"""
    log = io.StringIO()
    path, _ = solve_problem(_walk_with_standing(tmp_path), speeds=[0.6], log=log)
    # solved in a worker beside the library, its progress table printed after the library's
    assert log.getvalue().index("rabbit_stand:") > log.getvalue().index("1 gaits: solve mean")
    library = GaitLibrary.open(path)
    standing = library.standing
    assert standing is not None and standing.speed == 0.0
    assert np.abs(standing.v).max() < 1e-2  # static to within millimetres per second
    assert np.all(standing.contact_wrench[:, :, 2] > 0)  # both feet carry weight
    checks, _ = verify_library(path)
    assert [c.name for c in checks] == ["v0_600", "standing"]
    assert all(c.ok for c in checks), [(c.name, c.failures) for c in checks]
    # the worker computed what the parent computes
    from hybridopt.solve.graph import solve_library
    from hybridopt.solve.library import build

    _, config, tr = build(tmp_path / "stand.yaml")
    alone = solve_library(tr, list(config.speeds), config.solve.ipopt, log=None).gaits["v0_000"]
    for attribute in ("q", "v", "tau", "bezier"):
        np.testing.assert_array_equal(getattr(standing, attribute), getattr(alone, attribute))


def test_standing_pose_with_other_outputs_is_refused_before_anything_is_solved(tmp_path: Path, monkeypatch):
    from hybridopt.solve import library

    monkeypatch.setattr(library, "solve_on_cluster", lambda *a, **k: pytest.fail("solved before checking"))
    walk = _walk_with_standing(tmp_path, STAND.replace("joint: right_hip", "joint: right_knee"))
    with pytest.raises(ValueError, match="the standing pose must have the library's outputs"):
        solve_problem(walk, speeds=[0.6], log=io.StringIO())
    assert not (tmp_path / "out.h5").exists()


def test_relaxed_start_then_full_problem_converges(rabbit):
    """The two-stage start (no virtual constraints, then fitted curves) leads the full problem to convergence."""
    from hybridopt.solve.initial_guess import relaxed_guess
    from hybridopt.solve.library import build
    from hybridopt.solve.nlp import NLPSolver

    _, config, tr = build(RUN)
    x0 = relaxed_guess(tr, 1.6)
    alpha = tr.nlp.value(x0, tr.domains[0].alpha)
    assert np.abs(alpha).max() > 0.1  # the curves were fitted to the relaxed motion, not left at zero
    result = NLPSolver(tr.nlp, config.solve.ipopt).solve(x0, tr.parameters(1.6))
    assert result.converged and result.max_violation < 1e-8


def test_the_relaxed_stage_is_loosely_optimal_but_feasible(rabbit):
    """The relaxed stage stops at a looser optimality tolerance (it is only a start) but never at a looser
    feasibility: its motion satisfies every row of the relaxed problem to the problem's own tolerance."""
    import casadi as ca

    from hybridopt.solve.initial_guess import RELAXED_IPOPT, relaxed_config, relaxed_solution
    from hybridopt.solve.library import build
    from hybridopt.solve.nlp import DEFAULT_IPOPT
    from hybridopt.transcription.multiple_shooting import GaitTranscription

    _, config, tr = build(RUN)
    assert RELAXED_IPOPT["tol"] > config.solve.ipopt.get("tol", DEFAULT_IPOPT["tol"])
    assert "constr_viol_tol" not in RELAXED_IPOPT
    stage = relaxed_solution(tr, 1.6, config.solve.ipopt)
    assert "Solve_Succeeded" in stage.summary
    relaxed = GaitTranscription(tr.robot, relaxed_config(config), virtual_constraints=False)
    problem = relaxed.nlp.problem()
    g = ca.Function("g", [problem["x"], problem["p"]], [problem["g"]])(stage.x, relaxed.parameters(1.6))
    bounds = relaxed.nlp.bounds()
    worst = relaxed.nlp.violations(np.array(g).ravel(), bounds["lbg"], bounds["ubg"])[0]
    assert worst[0] < 1e-8, worst
    assert np.all(stage.x >= bounds["lbx"] - 1e-9) and np.all(stage.x <= bounds["ubx"] + 1e-9)


def test_homotopy_walks_a_relaxed_start_onto_the_curves(rabbit):
    """θ = 0 with the start's residuals as offsets: the start satisfies every virtual-constraint row; the walk ends
    on the problem itself (θ = 1), converged."""
    import casadi as ca

    from hybridopt.solve.continuation import homotopy_solve
    from hybridopt.solve.initial_guess import relaxed_guess
    from hybridopt.solve.library import build
    from hybridopt.solve.nlp import NLPSolver

    _, config, tr = build(RUN)
    x0 = relaxed_guess(tr, 1.6)
    offsets = tr.homotopy_offsets(x0, 1.6)
    assert max(np.abs(v).max() for v in offsets.values()) > 1e-3  # the start misses the curves
    problem = tr.nlp.problem()
    g = ca.Function("g", [problem["x"], problem["p"]], [problem["g"]])
    at_zero = np.array(g(x0, tr.parameters(1.6, 0.0, offsets))).ravel()
    for _, first, size in tr.homotopy_rows:
        np.testing.assert_allclose(at_zero[first : first + size], 0.0, atol=1e-12)
    log = io.StringIO()
    result = homotopy_solve(NLPSolver(tr.nlp, config.solve.ipopt), tr, x0, 1.6, log)
    assert result.converged and result.max_violation < 1e-8, log.getvalue()
    assert log.getvalue().count("homotopy θ") == 3
    final = np.array(g(result.x, tr.parameters(1.6))).ravel()
    for _, first, size in tr.homotopy_rows:
        assert np.abs(final[first : first + size]).max() < 1e-8


def test_verify_flags_a_joint_resting_on_its_limit(walk_library: Path, rabbit):
    """A joint pinned to its limit through a domain is an optimizer's exploit, not a gait: verify says so."""
    import dataclasses

    from hybridopt.gaitlib import Gait
    from hybridopt.verify import check_gait, find_robot_file, problem_of

    library = GaitLibrary.open(walk_library)
    problem = problem_of(library, find_robot_file("rabbit"))
    gait = library.gait(library.names[0])
    assert not any("on the limit" in f for f in check_gait(rabbit, problem, gait).failures)
    q = gait.q.copy()
    q[:, rabbit.model.idx_qs[rabbit.model.getJointId("left_knee")]] = 0.0  # the knee's lower limit
    pinned = Gait(gait.name, dataclasses.replace(gait.data, q=q))
    assert any(
        "left_knee on the limit through single_support" in f for f in check_gait(rabbit, problem, pinned).failures
    )


def test_fitted_outputs_store_the_least_squares_curve_of_the_motion(tmp_path: Path):
    """An output the actuators cannot steer (here the COM height, beyond RABBIT's four actuated joints) is fitted,
    not imposed: the stored curve is the least-squares fit of the measured motion and verify reports its error."""
    data = yaml.safe_load(RUN.read_text())
    data["robot"] = str(RUN.parent / "robot.yaml")
    data["outputs"]["list"].append({"name": "com_z", "kind": "com", "axis": "z"})
    for domain in data["domains"]:
        domain["fitted_outputs"] = ["com_z"]
    problem = tmp_path / "run_com.yaml"
    problem.write_text(yaml.safe_dump(data))
    out = tmp_path / "run_com.h5"
    solve_problem(problem, out, speeds=[1.4], log=io.StringIO())
    checks, library = verify_library(out)
    assert checks[0].ok, checks[0].failures
    assert checks[0].metrics["bezier_fit"] < 1e-6  # the four imposed outputs
    g = library.gait(library.names[0]).data
    for d in range(len(g.domains)):
        nodes = np.flatnonzero(g.domain_index == d)
        s = np.linspace(0.0, 1.0, len(nodes))
        least_squares = bezier_fit(s, g.outputs[nodes, -1:], 5)[0]
        np.testing.assert_allclose(g.bezier[d][-1], least_squares, atol=1e-8)
        # a COM height is not a quintic of the phase: fitted, not imposed, so the curve misses the nodes a little
        assert np.abs(g.outputs[nodes, -1] - bernstein_basis(s, 5) @ least_squares).max() > 1e-9
    assert 1e-9 < checks[0].metrics["fitted_curve_error"] < 5e-3


def test_multiplier_warm_start_continues_the_family_in_few_iterations(tmp_path: Path):
    """``warm_start: multipliers``: each gait starts from its neighbour's point and multipliers, IPOPT warm."""
    data = yaml.safe_load(RUN.read_text())
    data["robot"] = str(RUN.parent / "robot.yaml")
    data["warm_start"] = "multipliers"
    problem = tmp_path / "run_warm.yaml"
    problem.write_text(yaml.safe_dump(data))
    out = tmp_path / "run_warm.h5"
    _, report = solve_problem(problem, out, speeds=[1.4, 1.5, 1.6], log=io.StringIO())
    checks, _ = verify_library(out)
    assert all(c.ok for c in checks), [c.failures for c in checks]
    cold, *warm = report.iterations
    assert max(warm) < cold, report.iterations
    # the report splits each solve into function evaluations and IPOPT's own work (the benchmark's share)
    assert all(0 < f < t for f, t in zip(report.function_times_s, report.solve_times_s, strict=True))


def test_constraint_jacobian_in_row_blocks_equals_the_whole_one():
    """The block-wise Jacobian (a faster build) is the same matrix as the Jacobian of the whole constraint vector."""
    import casadi as ca

    from hybridopt.solve.library import build
    from hybridopt.solve.nlp import constraint_jacobian

    _, _, tr = build(RUN)
    problem = tr.nlp.problem()
    x, g = problem["x"], problem["g"]
    whole = ca.Function("J", [x, problem["p"]], [constraint_jacobian(tr.nlp, g, x, None)])
    blocks = ca.Function("J", [x, problem["p"]], [constraint_jacobian(tr.nlp, g, x, 50)])
    rng = np.random.default_rng(0)
    point, p = rng.normal(size=x.shape[0]), tr.parameters(1.6)
    a, b = whole(point, p).full(), blocks(point, p).full()
    assert np.abs(a).max() > 1.0
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)


def test_a_solve_with_the_blockwise_jacobian_lands_on_the_whole_jacobians_gait():
    """The continuation's NLP differentiates its constraints in row blocks, the relaxed stage the whole vector: the
    two only round differently, so from the same start they reach the same gait, and a warm start (MUMPS scaled,
    see WARM_START_IPOPT) from it stays there."""
    from hybridopt.solve.initial_guess import relaxed_guess
    from hybridopt.solve.library import build
    from hybridopt.solve.nlp import JACOBIAN_BLOCK_ROWS, WARM_START_IPOPT, NLPSolver

    assert JACOBIAN_BLOCK_ROWS is not None
    assert WARM_START_IPOPT["mumps_scaling"] != 0  # the slow end of the G1 library needs it
    _, config, tr = build(RUN)
    x0 = relaxed_guess(tr, 1.6)
    blocks = NLPSolver(tr.nlp, config.solve.ipopt, jacobian_block_rows=JACOBIAN_BLOCK_ROWS)
    whole = NLPSolver(tr.nlp, config.solve.ipopt, jacobian_block_rows=None)
    a, b = whole.solve(x0, tr.parameters(1.6)), blocks.solve(x0, tr.parameters(1.6))
    assert b.objective == pytest.approx(a.objective, rel=1e-8)
    np.testing.assert_allclose(b.x, a.x, atol=1e-6)
    again = blocks.solve(b.x, tr.parameters(1.6), b.lam_x, b.lam_g)
    assert again.iterations <= 5 and again.objective == pytest.approx(b.objective, rel=1e-9)


@pytest.mark.parametrize("period", ["constant", 0.3])
def test_period_constant_changes_speed_through_the_step_length(tmp_path: Path, period):
    """``period: constant`` keeps the first gait's half-gait duration for the whole family (the paper's library:
    step length, not cadence, changes with speed); a number fixes it for every gait. Without the key the
    duration is free and does change with speed, so the pinned family is a real difference."""
    data = yaml.safe_load(RUN.read_text())
    data["robot"] = str(RUN.parent / "robot.yaml")
    data["warm_start"] = "multipliers"
    data["period"] = period
    problem = tmp_path / "run_period.yaml"
    problem.write_text(yaml.safe_dump(data))
    out = tmp_path / "run_period.h5"
    solve_problem(problem, out, speeds=[1.4, 1.7, 2.0], log=io.StringIO())
    checks, library = verify_library(out)
    assert all(c.ok for c in checks), [c.failures for c in checks]
    gaits = [library.gait(n).data for n in library.names]
    first = gaits[0].step_duration if period == "constant" else period
    for g in gaits:
        assert g.step_duration == pytest.approx(first, abs=1e-7)
        assert g.step_length == pytest.approx(g.speed * first, abs=1e-6)
    # verify holds the library to its period: a gait off it fails
    off = [dataclasses.replace(g, step_duration=first + 0.01) if i == 1 else g for i, g in enumerate(gaits)]
    fresh = [GaitCheck(c.name, c.speed) for c in checks]
    check_library_period(load_problem(problem), off, fresh)
    assert [bool(c.failures) for c in fresh] == [False, True, False]
    assert "not the library's" in fresh[1].failures[0]


def test_free_period_family_changes_its_cadence(run_library: Path):
    """Without the ``period`` key each gait finds its own half-gait duration: the 1.4 and 1.8 m/s gaits differ by
    more than 1 %, so verify's period check would reject this family as a ``period: constant`` one, at the 1.8 m/s
    gait only, and accepts it as the free family it is."""
    library = GaitLibrary.open(run_library)
    gaits = [library.gait(n).data for n in library.names]
    assert [g.speed for g in gaits] == pytest.approx([1.4, 1.8])
    durations = [g.step_duration for g in gaits]
    assert abs(durations[1] - durations[0]) > 0.01 * durations[0], durations
    config = load_problem(RUN)
    for period, rejected in [("constant", [False, True]), ("free", [False, False])]:
        checks = [GaitCheck(n, g.speed) for n, g in zip(library.names, gaits, strict=True)]
        check_library_period(dataclasses.replace(config, period=period, speeds=(1.4, 1.8)), gaits, checks)
        assert [bool(c.failures) for c in checks] == rejected, period


def test_relaxed_start_of_a_constant_period_library_is_the_free_one(tmp_path: Path, rabbit):
    """The first gait of a ``period: constant`` library is free, and so is its relaxed start: the same start, to
    the bit, as without the key (the relaxed NLP carries no period row, whose mere presence changes the rounding);
    held to a number, it keeps that duration."""
    from hybridopt.solve.initial_guess import relaxed_guess
    from hybridopt.transcription.multiple_shooting import GaitTranscription

    config = load_problem(RUN)
    free = GaitTranscription(rabbit, config)
    held = GaitTranscription(rabbit, dataclasses.replace(config, period="constant"))
    assert held.nlp.n_constraints == free.nlp.n_constraints + 1
    np.testing.assert_array_equal(relaxed_guess(held, 1.6), relaxed_guess(free, 1.6))
    x = relaxed_guess(held, 1.6, period=0.3)
    total = sum(float(held.nlp.value(x, dv.duration)[0, 0]) for dv in held.domains)
    assert total == pytest.approx(0.3, abs=1e-6)


def _solve_in_process(problem: Path, out: Path, speeds: list[float], log) -> None:
    """The continuation in this process and its library written: a solver method monkeypatched here does not reach
    the worker processes of the cluster that ``solve_problem`` starts."""
    from hybridopt.gaitlib import write_library
    from hybridopt.library_problem import library_header
    from hybridopt.solve.graph import solve_library
    from hybridopt.solve.library import build

    robot, config, tr = build(problem)
    report = solve_library(tr, speeds, config.solve.ipopt, log=log)
    write_library(out, library_header(robot, config), report.gaits)


def test_a_failed_warm_start_is_bridged_through_halfway_speeds(tmp_path: Path, monkeypatch):
    """A continuation step that is too long is retried through the speed halfway, each half halved again if it
    fails too (``BRIDGE_DEPTH`` = 2), and the gait lands from the nearest solution. Here any warm start over more
    than 0.1 m/s is made to fail: 1.4 → 1.7 m/s must pass through 1.475, 1.55 and 1.625 m/s."""
    from hybridopt.solve import continuation
    from hybridopt.solve.nlp import NLPSolver

    assert continuation.BRIDGE_DEPTH == 2
    data = yaml.safe_load(RUN.read_text())
    data["robot"] = str(RUN.parent / "robot.yaml")
    data["warm_start"] = "multipliers"
    problem = tmp_path / "run_bridge.yaml"
    problem.write_text(yaml.safe_dump(data))
    solved_at: dict[bytes, float] = {}  # each solution's speed, to know where a warm start comes from
    real_solve = NLPSolver.solve

    def solve(self, x0, p, lam_x0=None, lam_g0=None, raise_on_failure=True, bounds=None, max_iter=None, **start):
        speed = float(np.asarray(p).ravel()[0])
        start_speed = solved_at.get(np.asarray(x0).tobytes())
        result = real_solve(
            self, x0, p, lam_x0, lam_g0, raise_on_failure=False, bounds=bounds, max_iter=max_iter, **start
        )
        if start_speed is not None and abs(speed - start_speed) > 0.1 + 1e-9:
            result.status = "Maximum_Iterations_Exceeded"  # too long a step, by this test's rule
        elif result.converged:
            solved_at[result.x.tobytes()] = speed
        return result

    monkeypatch.setattr(NLPSolver, "solve", solve)
    log = io.StringIO()
    out = tmp_path / "run_bridge.h5"
    _solve_in_process(problem, out, [1.4, 1.7], log)
    text = log.getvalue()
    for middle in ("1.4750", "1.5500", "1.6250"):
        assert f"bridge through {middle} m/s: converged" in text, text
    assert sorted(solved_at.values())[-1] == pytest.approx(1.7)
    checks, library = verify_library(out)
    assert library.names == ["v1_400", "v1_700"] and all(c.ok for c in checks), [c.failures for c in checks]


def test_every_solve_from_a_neighbour_is_capped(tmp_path: Path, monkeypatch):
    """A gait whose neighbours lead nowhere must fail fast into the cold start, not run to IPOPT's own limit: on
    the G1 library a retry from the neighbour's point without a cap ran for more than 30 minutes. Here every solve
    from a solution fails; each of them, the bridges and the retry from the neighbour's point included, runs
    under ``WARM_MAX_ITER``, and the cold start lands the gait."""
    from hybridopt.solve import continuation
    from hybridopt.solve.nlp import NLPSolver

    data = yaml.safe_load(RUN.read_text())
    data["robot"] = str(RUN.parent / "robot.yaml")
    data["warm_start"] = "multipliers"
    problem = tmp_path / "run_capped.yaml"
    problem.write_text(yaml.safe_dump(data))
    solutions: set[bytes] = set()
    from_solution: list[int | None] = []
    real_solve = NLPSolver.solve

    def solve(self, x0, p, lam_x0=None, lam_g0=None, raise_on_failure=True, bounds=None, max_iter=None, **start):
        result = real_solve(
            self, x0, p, lam_x0, lam_g0, raise_on_failure=False, bounds=bounds, max_iter=max_iter, **start
        )
        if np.asarray(x0).tobytes() in solutions:
            from_solution.append(max_iter)
            result.status = "Maximum_Iterations_Exceeded"  # no neighbour helps, by this test's rule
        elif result.converged:
            solutions.add(result.x.tobytes())
        return result

    monkeypatch.setattr(NLPSolver, "solve", solve)
    out = tmp_path / "run_capped.h5"
    _solve_in_process(problem, out, [1.4, 1.5], io.StringIO())
    # the warm start, its two bridges' first halves and the retry from the neighbour's point
    assert len(from_solution) == 4, from_solution
    assert set(from_solution) == {continuation.WARM_MAX_ITER}
    checks, library = verify_library(out)
    assert library.names == ["v1_400", "v1_500"] and all(c.ok for c in checks), [c.failures for c in checks]


def test_solve_iteration_limit_is_per_call():
    """``max_iter`` caps one solve (the continuation's warm starts) without changing the solver's own limit."""
    from hybridopt.solve.initial_guess import initial_guess
    from hybridopt.solve.library import build
    from hybridopt.solve.nlp import NLPSolver

    _, _, tr = build(RUN)
    solver = NLPSolver(tr.nlp)
    x0, p = initial_guess(tr, 1.6), tr.parameters(1.6)
    capped = solver.solve(x0, p, raise_on_failure=False, max_iter=3)
    assert capped.status == "Maximum_Iterations_Exceeded" and capped.iterations == 3
    full = solver.solve(x0, p, raise_on_failure=False)
    assert full.converged and full.iterations > 3

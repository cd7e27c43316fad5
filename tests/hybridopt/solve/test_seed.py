"""Starting a solve from a stored gait: the inverse of extract_gait, exact on RABBIT and on the shipped G1
library, and refused (with the reason) for a gait of another layout."""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from hybridopt.cli import main
from hybridopt.gaitlib import GaitLibrary
from hybridopt.solve.initial_guess import initial_guess
from hybridopt.solve.library import build, solve_problem
from hybridopt.solve.nlp import NLPSolver
from hybridopt.solve.seed import SeedError, decision_vector, seed_from_library
from hybridopt.solve.solution import extract_gait
from tests import ROOT

WALK = ROOT / "robots" / "rabbit" / "walk.yaml"
G1_RUN = ROOT / "robots" / "g1" / "run.yaml"
G1_SHIPPED = ROOT / "library" / "g1_run.h5"


@pytest.fixture(scope="module")
def rabbit_solved():
    _, config, tr = build(WALK)
    solver = NLPSolver(tr.nlp, config.solve.ipopt)
    result = solver.solve(initial_guess(tr, 0.5), tr.parameters(0.5))
    return tr, solver, result


def test_a_gait_maps_back_onto_the_point_it_came_from(rabbit_solved):
    tr, _, result = rabbit_solved
    x = decision_vector(tr, extract_gait(tr, result, 0.5))
    assert np.abs(x - result.x).max() < 1e-12


def test_a_seeded_solve_converges_in_a_fraction_of_the_cold_iterations(rabbit_solved):
    tr, solver, cold = rabbit_solved
    x = decision_vector(tr, extract_gait(tr, cold, 0.5))
    again = solver.solve(x, tr.parameters(0.5), seed=True)
    assert again.converged and again.objective == pytest.approx(cold.objective, rel=1e-6)
    np.testing.assert_allclose(again.x, cold.x, atol=1e-6)  # the same gait, not just as cheap a one
    assert again.iterations < cold.iterations / 4
    # IPOPT's cold defaults re-centre the point first and lose most of what the start knew
    assert solver.solve(x, tr.parameters(0.5)).iterations > 2 * again.iterations


@pytest.mark.skipif(not G1_SHIPPED.is_file(), reason="library/g1_run.h5 not built")
def test_the_shipped_g1_gaits_are_feasible_points_of_the_running_nlp():
    """Patch contacts (local 6-D wrenches), the impact and the Bézier curves all map back: every constraint of
    the problem that made the library holds at the mapped point of its fastest and slowest gaits."""
    *_, tr = build(G1_RUN)
    library = GaitLibrary.open(G1_SHIPPED)
    problem = tr.nlp.problem()
    g_fn = ca.Function("g", [problem["x"], problem["p"]], [problem["g"]])
    bounds = tr.nlp.bounds()
    for speed in (library.speeds.max(), library.speeds.min()):
        x, name = seed_from_library(tr, library, speed)
        g = np.array(g_fn(x, tr.parameters(speed))).ravel()
        worst = tr.nlp.violations(g, bounds["lbg"], bounds["ubg"])[0]
        assert worst[0] < 1e-7, (name, worst)
        assert np.all(x >= bounds["lbx"] - 1e-9) and np.all(x <= bounds["ubx"] + 1e-9)


def test_a_gait_of_another_layout_is_refused_with_the_difference(rabbit_solved):
    tr, _, result = rabbit_solved
    gait = extract_gait(tr, result, 0.5)
    fewer = dataclasses.replace(gait, domain_index=gait.domain_index[:-1], q=gait.q[:-1])
    with pytest.raises(SeedError, match="nodes per domain"):
        decision_vector(tr, fewer)
    other = dataclasses.replace(gait, bezier=gait.bezier[:, :, :-1])
    with pytest.raises(SeedError, match="Bézier coefficients of shape"):
        decision_vector(tr, other)


@pytest.mark.skipif(not G1_SHIPPED.is_file(), reason="library/g1_run.h5 not built")
def test_a_library_of_another_robot_is_refused(rabbit_solved):
    tr, _, _ = rabbit_solved
    with pytest.raises(SeedError, match="another model of robot"):
        seed_from_library(tr, GaitLibrary.open(G1_SHIPPED), 0.5)


def test_solve_start_from_replaces_the_cold_start(tmp_path: Path, capsys):
    first = tmp_path / "walk.h5"
    _, cold = solve_problem(WALK, first, speeds=[0.5, 0.6], log=io.StringIO())
    again = tmp_path / "again.h5"
    assert main(["solve", str(WALK), "-o", str(again), "--speeds", "0.5", "0.6", "--start-from", str(first)]) == 0
    printed = capsys.readouterr().out
    assert f"started from {first}:v0_500: Solve_Succeeded" in printed
    seeded = GaitLibrary.open(again)
    assert seeded.gait("v0_500").iterations < cold.iterations[0] / 4
    reference = GaitLibrary.open(first)
    for name in ("v0_500", "v0_600"):
        assert seeded.gait(name).objective == pytest.approx(reference.gait(name).objective, rel=1e-6)

"""A solution carried between meshes of a problem, and the relaxed stage solved on a coarse one."""

from __future__ import annotations

import io

import numpy as np
import pytest

from hybridopt.problem import ColdStart
from hybridopt.solve.library import build
from hybridopt.solve.mesh import resample, with_intervals
from hybridopt.transcription.multiple_shooting import GaitTranscription
from tests import ROOT

RABBIT_RUN = ROOT / "robots" / "rabbit" / "run.yaml"
G1_RUN = ROOT / "robots" / "g1" / "run.yaml"


def test_the_same_mesh_gives_the_same_vector(rabbit):
    from hybridopt.solve.initial_guess import initial_guess

    _, _, tr = build(RABBIT_RUN)
    x = initial_guess(tr, 1.6)
    np.testing.assert_array_equal(resample(tr, tr, x), x)


def test_a_doubled_mesh_keeps_every_node_and_interpolates_on_the_manifold(g1):
    """G1 (a free-flyer): every coarse node reappears at every other fine node, the nodes between are midpoints
    (joints the mean, the base quaternion still of unit norm), and what has no nodes is copied."""
    from hybridopt.solve.initial_guess import initial_guess

    robot, config, coarse = build(G1_RUN)
    fine = GaitTranscription(robot, with_intervals(config, {d.name: 2 * d.intervals for d in config.system.domains}))
    x = initial_guess(coarse, 3.0)
    y = resample(coarse, fine, x)
    for dc, df in zip(coarse.domains, fine.domains, strict=True):
        assert df.domain.nodes == 2 * dc.domain.nodes - 1
        for block in ("q", "v", "tau"):
            c, f = coarse.nlp.value(x, getattr(dc, block)), fine.nlp.value(y, getattr(df, block))
            np.testing.assert_allclose(f[:, ::2], c, atol=1e-12)
        q_c, q_f = coarse.nlp.value(x, dc.q), fine.nlp.value(y, df.q)
        np.testing.assert_allclose(q_f[7:, 1::2], 0.5 * (q_c[7:, :-1] + q_c[7:, 1:]), atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(q_f[3:7], axis=0), 1.0, atol=1e-12)
        assert fine.nlp.value(y, df.duration) == coarse.nlp.value(x, dc.duration)
    assert fine.nlp.value(y, fine.vars.step_length) == coarse.nlp.value(x, coarse.vars.step_length)


def test_a_vector_of_another_problem_is_refused(rabbit):
    _, _, run = build(RABBIT_RUN)
    _, _, walk = build(ROOT / "robots" / "rabbit" / "walk.yaml")
    with pytest.raises(KeyError, match="no variable"):
        resample(walk, run, walk.nlp.initial_guess())


def test_a_relaxed_stage_on_a_coarse_mesh_starts_the_full_problem(rabbit):
    """RABBIT running with its relaxed stage on 10 + 6 intervals instead of 20 + 12: the stage's motion arrives on
    the problem's mesh, and the full problem converges from it to the optimum it reaches from the fine stage."""
    from hybridopt.solve.graph import solve_library

    _, config, tr = build(RABBIT_RUN)
    fine = config.with_solve(cold_start=ColdStart.RELAXED)
    coarse = fine.with_solve(relaxed_intervals={"single_support": 10, "flight": 6})
    results = {}
    for name, cfg in (("fine", fine), ("coarse", coarse)):
        tr.config = cfg
        log = io.StringIO()
        report = solve_library(tr, [1.6], cfg.solve.ipopt, log=log)
        (results[name],) = report.gaits.values()
        assert ("10 + 6 intervals" in log.getvalue()) == (name == "coarse"), log.getvalue()
    assert results["coarse"].objective == pytest.approx(results["fine"].objective, rel=1e-6)


def test_a_full_problem_that_fails_from_the_coarse_stage_retries_from_the_problems_mesh(rabbit, monkeypatch):
    """The full problem's iteration count from a relaxed start is sensitive to that start (on the G1 one coarse
    mesh led nowhere in 300 iterations): where the coarse stage's start does not converge, the stage is solved again
    on the problem's own mesh, and the gait comes from there."""
    from hybridopt.solve import nlp
    from hybridopt.solve.graph import solve_library

    _, config, tr = build(RABBIT_RUN)
    tr.config = config.with_solve(cold_start=ColdStart.RELAXED, relaxed_intervals={"single_support": 10, "flight": 6})
    original, calls = nlp.NLPSolver.solve, []

    def first_fitted_start_fails(self, *args, **kwargs):
        if kwargs.get("fitted"):
            calls.append(kwargs.get("max_iter"))
            if len(calls) == 1:
                kwargs["max_iter"] = 1  # stands in for a start that leads nowhere
        return original(self, *args, **kwargs)

    monkeypatch.setattr(nlp.NLPSolver, "solve", first_fitted_start_fails)
    log = io.StringIO()
    report = solve_library(tr, [1.6], tr.config.solve.ipopt, log=log)
    text = log.getvalue()
    (gait,) = report.gaits.values()
    assert gait.converged, text
    assert "the stage again on the problem's mesh" in text
    stages = [line for line in text.splitlines() if "relaxed start" in line]
    assert len(stages) == 2 and "10 + 6 intervals" in stages[0] and "intervals" not in stages[1], stages
    from hybridopt.solve.continuation import COARSE_START_MAX_ITER

    assert calls == [COARSE_START_MAX_ITER, None]  # capped from the coarse stage only

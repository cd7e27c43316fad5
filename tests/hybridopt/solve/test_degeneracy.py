"""The dependent-constraint report: exact on small NLPs built by hand, and on a RABBIT running gait it finds the
one structural redundancy of the formulation (at the lift-off node) and nothing else exact."""

from __future__ import annotations

import numpy as np

from hybridopt.cli import main
from hybridopt.gaitlib import GaitLibrary
from hybridopt.solve.degeneracy import dependent_constraints
from hybridopt.solve.library import build
from hybridopt.solve.seed import seed_from_library
from hybridopt.transcription.nlp_builder import NLPBuilder
from tests import ROOT


def _nlp(rows: list[tuple[str, str, callable, float, float]]) -> NLPBuilder:
    nlp = NLPBuilder()
    x = nlp.variable("x", 3, lb=-10.0, ub=10.0)
    for group, label, expr, lb, ub in rows:
        nlp.constrain(group, label, expr(x), lb=lb, ub=ub)
    return nlp


def test_a_repeated_row_is_named_and_independent_rows_are_not():
    nlp = _nlp(
        [
            ("sum", "a", lambda x: x[0] + x[1], 1.0, 1.0),
            ("twice_sum", "b", lambda x: 2 * x[0] + 2 * x[1], 2.0, 2.0),  # the first row again, in other units
            ("third", "c", lambda x: x[2], 0.5, 0.5),
        ]
    )
    report = dependent_constraints(nlp, np.array([0.5, 0.5, 0.5]), np.zeros(0))
    assert report.active_rows == 3 and len(report.dependencies) == 1
    dep = report.dependencies[0]
    assert dep.relative_singular_value < 1e-12
    assert {r[0] for r in dep.rows} == {"sum", "twice_sum"}
    assert abs(abs(dep.rows[0][3]) - np.sqrt(0.5)) < 1e-9  # equal weights after unit scaling

    independent = _nlp([("sum", "a", lambda x: x[0] + x[1], 1.0, 1.0), ("third", "c", lambda x: x[2], 0.5, 0.5)])
    assert dependent_constraints(independent, np.array([0.5, 0.5, 0.5]), np.zeros(0)).dependencies == []


def test_inactive_rows_and_variables_on_their_bounds_are_left_out():
    nlp = _nlp(
        [
            ("first", "a", lambda x: x[0], 1.0, 1.0),
            ("loose", "b", lambda x: x[0] + x[1], -np.inf, 5.0),  # x0 + x1 = 1 < 5: not binding
            ("on_bound_var", "c", lambda x: x[2], -np.inf, 10.0),  # x2 = 10 = its upper bound: its column goes
        ]
    )
    report = dependent_constraints(nlp, np.array([1.0, 0.0, 10.0]), np.zeros(0))
    assert report.active_rows == 2 and report.free_variables == 2
    # the row on the bound-held variable is all zeros once its column is gone: dependent, and named
    assert [d.rows[0][0] for d in report.dependencies] == ["on_bound_var"]


def test_the_rabbit_running_gait_is_exactly_degenerate_only_at_lift_off():
    """The lift-off guard fz = 0 sits on the bound fz ≥ 0 and makes the friction pair at that node both bind: the
    report names exactly those rows as the exact dependencies. A new redundancy anywhere else fails this test."""
    *_, tr = build(ROOT / "robots/rabbit/run.yaml")
    library = GaitLibrary.open(ROOT / "library/rabbit_run.h5")
    x, name = seed_from_library(tr, library, 1.6)
    report = dependent_constraints(tr.nlp, x, tr.parameters(library.gait(name).speed))
    exact = [d for d in report.dependencies if d.relative_singular_value < 1e-12]
    assert exact, "the lift-off redundancy should be found"
    last = f"0_single_support[{tr.domains[0].domain.nodes - 1}]"
    for dep in exact:
        groups = {(group, label) for group, label, _, _ in dep.rows}
        assert groups <= {("guard[liftoff left_foot]", "0_single_support"), ("friction[left_foot]", last)}, groups


def test_cli_diagnose_prints_the_report(capsys):
    args = ["diagnose", str(ROOT / "robots/rabbit/run.yaml"), str(ROOT / "library/rabbit_run.h5"), "--speed", "1.6"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "v1_600" in out and "binding constraint rows" in out and "guard[liftoff left_foot]" in out

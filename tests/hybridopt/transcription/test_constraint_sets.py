"""The transcription's constraint sets and variable handles: every row is recorded under the set that added it,
a registry without a set builds the same NLP without exactly that set's rows, reports name the set, and the
handles cover the decision vector in its layout."""

from __future__ import annotations

import dataclasses

import numpy as np

from hybridopt.problem import load_problem
from hybridopt.solve.nlp import SolveResult
from hybridopt.transcription.constraints import DEFAULT_CONSTRAINTS, LateralSpacing, OutputBounds
from hybridopt.transcription.multiple_shooting import GaitTranscription
from hybridopt.transcription.nlp_builder import qualified_group
from tests import ROOT

RUN = ROOT / "robots" / "rabbit" / "run.yaml"


def test_every_row_is_recorded_under_a_registered_set_in_registry_order(rabbit):
    tr = GaitTranscription(rabbit, load_problem(RUN))
    names = DEFAULT_CONSTRAINTS.names
    assert all(r.family in names for r in tr.nlp.rows)
    families = {r.family for r in tr.nlp.rows}
    for expected in ("dynamics", "integration", "contact", "guard", "impact", "periodicity", "speed", "gauge"):
        assert expected in families
    assert "virtual_constraints" in families
    # within a domain the sets follow the registry's order
    first = tr.domains[0].label
    in_first = [r.family for r in tr.nlp.rows if r.label.startswith(first + "[")]
    order = [names.index(f) for f in dict.fromkeys(in_first)]
    assert order == sorted(order)
    assert {r.group for r in tr.nlp.rows if r.family == "contact"} >= {"hold[left_foot]", "friction[left_foot]"}


def test_a_registry_without_a_set_drops_exactly_its_rows(rabbit):
    config = load_problem(RUN)
    full = GaitTranscription(rabbit, config)
    kept = tuple(s for s in DEFAULT_CONSTRAINTS.domain if not isinstance(s, OutputBounds | LateralSpacing))
    fewer = GaitTranscription(rabbit, config, constraints=dataclasses.replace(DEFAULT_CONSTRAINTS, domain=kept))
    dropped = {"output_bounds", "lateral_spacing"}
    expected = [(r.group, r.label, r.size) for r in full.nlp.rows if r.family not in dropped]
    assert [(r.group, r.label, r.size) for r in fewer.nlp.rows] == expected
    assert fewer.nlp.n_variables == full.nlp.n_variables


def test_the_handles_cover_the_decision_vector_in_its_layout(rabbit):
    tr = GaitTranscription(rabbit, load_problem(RUN))
    handles = tr.vars.every()
    assert [v.name for v in handles] == list(tr.nlp.blocks)
    x = np.arange(tr.nlp.n_variables, dtype=float)
    for v in handles:
        block = tr.nlp.blocks[v.name]
        assert v.shape == block.shape
        np.testing.assert_array_equal(tr.nlp.value(x, v), tr.nlp.value(x, v.name))
    assert all(v.per_node for dv in tr.domains for v in (dv.q, dv.v, dv.a, dv.tau, *dv.lam.values()))
    assert [dv.q.configuration for dv in tr.domains] == [True] * len(tr.domains)
    assert not any(v.per_node for v in (tr.vars.step_length, *(imp.v_plus for imp in tr.impacts.values())))


def test_a_failure_report_names_the_set_of_each_violated_row():
    assert qualified_group("contact", "friction[left_foot]") == "contact/friction[left_foot]"
    assert qualified_group("dynamics", "dynamics") == "dynamics"
    assert qualified_group("guard", "guard[touchdown right_foot]") == "guard[touchdown right_foot]"
    result = SolveResult(
        x=np.zeros(1),
        lam_x=np.zeros(1),
        lam_g=np.zeros(1),
        objective=0.0,
        status="Infeasible_Problem_Detected",
        iterations=3,
        solve_time_s=0.1,
        max_violation=0.03,
        worst=[(0.03, "friction[left_foot]", "0_single_support[12]", "contact"), (0.0, "speed", "step", "speed")],
    )
    assert result.diagnostic() == "  contact/friction[left_foot] at 0_single_support[12]: violated by 0.03"

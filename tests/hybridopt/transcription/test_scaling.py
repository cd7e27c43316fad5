"""Variable scaling: IPOPT sees physical values divided by their typical magnitudes; nothing else does."""

from __future__ import annotations

import io
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import yaml

from hybridopt.gaitlib import GaitLibrary
from hybridopt.problem import load_problem
from hybridopt.solve.library import solve_problem
from hybridopt.transcription.multiple_shooting import GaitTranscription
from hybridopt.transcription.nlp_builder import NLPBuilder
from hybridopt.transcription.scaling import VariableScales
from tests import ROOT

RUN = ROOT / "robots" / "rabbit" / "run.yaml"


def _two_blocks() -> tuple[NLPBuilder, ca.SX, ca.SX]:
    nlp = NLPBuilder()
    force = nlp.variable("force", 2, 3, lb=[0.0, -50.0], ub=[800.0, 50.0], scale=[400.0, 20.0])
    angle = nlp.variable("angle", 2, 1, lb=-1.0, ub=1.0)
    nlp.constrain("balance", "node", force[0, 0] - 100.0 * angle[0])
    return nlp, force, angle


def test_scaled_block_is_physical_everywhere_but_in_the_nlp_vector():
    nlp, force, _ = _two_blocks()
    physical = np.array([[100.0, 200.0, 300.0], [-5.0, 0.0, 5.0]])
    x = nlp.initial_guess()
    nlp.set_initial(x, "force", physical)
    nlp.set_initial(x, "angle", [0.25, -0.5])
    np.testing.assert_array_equal(nlp.value(x, "force"), physical)
    np.testing.assert_array_equal(nlp.value(x, "angle").ravel(), [0.25, -0.5])
    # IPOPT's numbers: divided by the row's scale, column-major like every block
    np.testing.assert_allclose(x[:6], [0.25, -0.25, 0.5, 0.0, 0.75, 0.25])
    np.testing.assert_array_equal(x[6:], [0.25, -0.5])
    # the expression the transcription builds with is the physical value
    expr = ca.Function("f", [nlp.problem()["x"]], [force])(x)
    np.testing.assert_allclose(np.array(expr), physical, rtol=1e-15)
    bounds = nlp.bounds()
    np.testing.assert_allclose(bounds["lbx"][:6], np.tile([0.0, -2.5], 3))
    np.testing.assert_allclose(bounds["ubx"][:6], np.tile([2.0, 2.5], 3))
    np.testing.assert_array_equal(bounds["lbx"][6:], [-1.0, -1.0])
    np.testing.assert_array_equal(nlp.x_scale(), [400.0, 20.0] * 3 + [1.0, 1.0])


def test_unit_scale_leaves_the_symbols_as_they_are():
    nlp = NLPBuilder()
    v = nlp.variable("v", 3, 1)
    assert v.is_symbolic() and nlp.blocks["v"].scale is None


@pytest.mark.parametrize("scale", [0.0, -1.0, np.nan, np.inf, [1.0, 0.0]])
def test_a_scale_that_is_not_a_positive_number_is_refused_with_the_variable_name(scale):
    with pytest.raises(ValueError, match="variable 'lam'"):
        NLPBuilder().variable("lam", 2, 4, scale=scale)


def test_physical_scales_come_from_the_robot(g1):
    s = VariableScales.physical(g1.mass, g1.effort_limit)
    assert s.force == pytest.approx(g1.mass * 9.81)
    np.testing.assert_array_equal(s.torque, g1.effort_limit)
    assert VariableScales.physical(10.0, np.array([5.0, np.inf, 0.0])).torque.tolist() == [5.0, 1.0, 1.0]
    with pytest.raises(ValueError, match="unknown variable scaling 'si'"):
        VariableScales.for_problem("si", 1.0, np.ones(2))


def test_g1_running_problem_scales_forces_torques_accelerations_and_durations(g1):
    tr = GaitTranscription(g1, load_problem(ROOT / "robots" / "g1" / "run.yaml"))
    blocks = tr.nlp.blocks
    ss = "0_single_support"
    assert np.all(blocks[f"{ss}.lambda[left_foot]"].scale == pytest.approx(g1.mass * 9.81))
    tau = blocks[f"{ss}.tau"]
    np.testing.assert_array_equal(tau.scale.reshape(tau.shape, order="F"), np.tile(g1.effort_limit[:, None], (1, 17)))
    assert np.all(blocks[f"{ss}.a"].scale == 10.0)
    assert np.all(blocks["1_flight.impulse[right_foot]"].scale == pytest.approx(g1.mass))
    assert blocks[f"{ss}.duration"].scale.tolist() == [0.1]
    assert blocks[f"{ss}.q"].scale is None and blocks[f"{ss}.alpha"].scale is None


def _rabbit_problem(tmp_path: Path, scaling: str) -> Path:
    data = yaml.safe_load(RUN.read_text())
    data["robot"] = str(RUN.parent / data["robot"])
    data["variable_scaling"] = scaling
    # without the touchdown bounds: with them the problem has several local optima near the library's start, and
    # the two scalings' paths end in different ones (objectives 1650.8 and 1705.6 at 1.4 m/s); this test is about
    # the scaling, which must not change a problem whose optimum the paths share
    data.pop("touchdown", None)
    problem = tmp_path / f"run_{scaling}.yaml"
    problem.write_text(yaml.safe_dump(data))
    return problem


def _rabbit_run(tmp_path: Path, scaling: str) -> Path:
    out = tmp_path / f"{scaling}.h5"
    solve_problem(_rabbit_problem(tmp_path, scaling), out, speeds=[1.4, 1.6], log=io.StringIO())
    return out


def test_scaled_and_unscaled_nlps_find_the_same_gaits(tmp_path: Path):
    """Scaling changes IPOPT's path, not the problem: both land on the same RABBIT running gaits."""
    plain, scaled = (GaitLibrary.open(_rabbit_run(tmp_path, s)) for s in ("none", "physical"))
    for name in plain.names:
        a, b = plain.gait(name), scaled.gait(name)
        assert b.data.objective == pytest.approx(a.data.objective, rel=1e-6)
        np.testing.assert_allclose(b.data.domain_durations, a.data.domain_durations, atol=1e-6)
        np.testing.assert_allclose(b.data.q, a.data.q, atol=1e-5)
        np.testing.assert_allclose(b.data.tau, a.data.tau, atol=1e-3)


def test_rabbit_problem_keeps_si_units_unless_asked(rabbit):
    tr = GaitTranscription(rabbit, load_problem(RUN))
    assert tr.config.solve.variable_scaling == "none"
    assert all(b.scale is None for b in tr.nlp.blocks.values())
    np.testing.assert_array_equal(tr.nlp.x_scale(), np.ones(tr.nlp.n_variables))


def test_relaxed_problem_has_the_same_scaled_layout(tmp_path: Path, rabbit):
    """A relaxed cold start hands its solution vector to the full problem as it is: same offsets, same scales."""
    config = load_problem(_rabbit_problem(tmp_path, "physical"))
    full = GaitTranscription(rabbit, config)
    relaxed = GaitTranscription(rabbit, config, virtual_constraints=False)
    assert any(b.scale is not None for b in full.nlp.blocks.values())
    assert list(full.nlp.blocks) == list(relaxed.nlp.blocks)
    for name, block in full.nlp.blocks.items():
        other = relaxed.nlp.blocks[name]
        assert (block.offset, block.shape) == (other.offset, other.shape), name
        assert (block.scale is None) == (other.scale is None), name
        if block.scale is not None:
            np.testing.assert_array_equal(block.scale, other.scale)

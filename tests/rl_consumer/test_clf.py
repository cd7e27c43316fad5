"""The CLF and the reward kernels: P solves the CARE, V is a Lyapunov candidate, the decay penalty and the other
terms behave as the paper writes them, and the ablation switch removes exactly the decay term."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rl_consumer import rewards
from rl_consumer.clf import build_clf, clf_value, eta
from rl_consumer.config import ClfConfig, RewardConfig

NAMES = ["com_x", "pelvis_yaw", "swing_foot_z", "waist_yaw"]
KINDS = ["com", "frame_rpy", "frame_position", "joint"]


@pytest.fixture(scope="module")
def clf():
    return build_clf(NAMES, KINDS, ClfConfig(q_overrides={"swing_foot_z": (5.0, 0.5)}))


def test_p_solves_the_riccati_equation(clf):
    P = clf.P.numpy()
    A, B, Q, R = clf.A, clf.B, clf.Q, clf.R
    residual = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q
    assert np.abs(residual).max() < 1e-9 * np.abs(Q).max()
    assert np.allclose(P, P.T)
    assert np.linalg.eigvalsh(P).min() > 0
    blocks = np.kron(np.eye(len(NAMES)), np.ones((2, 2)))
    assert np.abs(P * (1 - blocks)).max() < 1e-12  # block-diagonal: outputs are decoupled
    # the per-output weights matter: a heavier output gets a larger block
    assert P[4, 4] > P[0, 0]
    assert clf.lambda_max == pytest.approx(np.linalg.eigvalsh(P)[-1])


def test_v_is_nonnegative_and_zero_on_the_reference(clf):
    gen = torch.Generator().manual_seed(0)
    y = torch.randn(256, len(NAMES), generator=gen, dtype=torch.float64)
    yd = torch.randn(256, len(NAMES), generator=gen, dtype=torch.float64)
    is_angle = torch.tensor([k == "frame_rpy" for k in KINDS])
    V = clf_value(eta(y + 0.3 * torch.randn_like(y), yd, y, yd + 0.1, is_angle), clf.P)
    assert (V >= 0).all() and (V > 0).all()
    assert clf_value(eta(y, yd, y, yd, is_angle), clf.P).abs().max() < 1e-12
    # an angle that is off by a full turn is on the reference
    turned = y.clone()
    turned[:, 1] += 2 * torch.pi
    assert clf_value(eta(turned, yd, y, yd, is_angle), clf.P).abs().max() < 1e-12


def test_decay_penalty_is_zero_when_v_decays_fast_enough_and_one_far_above(clf):
    lam, sigma = clf.decay_rate, clf.sigma_vdot
    V = torch.tensor([2.0, 2.0, 2.0, 2.0, 0.0], dtype=torch.float64)
    V_dot = torch.tensor([-lam * 2.0, -3 * lam * 2.0, -lam * 2.0 + 0.5 * sigma, 1e3 * sigma, 0.0], dtype=torch.float64)
    p = rewards.clf_decay_violation(V, V_dot, lam, sigma)
    assert p.tolist() == pytest.approx([0.0, 0.0, 0.5, 1.0, 0.0])


def test_finite_difference_is_over_one_policy_step():
    V_prev, V = torch.tensor([1.0]), torch.tensor([1.5])
    assert rewards.finite_difference(V, V_prev, 0.02).item() == pytest.approx(25.0)


def test_tracking_reward_is_one_on_the_reference_and_decays(clf):
    r = rewards.clf_tracking(torch.tensor([0.0, clf.sigma_v, 10 * clf.sigma_v]), clf.sigma_v)
    assert r.tolist() == pytest.approx([1.0, np.exp(-1.0), np.exp(-10.0)])


def test_regularization_kernels():
    lower, upper = torch.tensor([-1.0, -1.0]), torch.tensor([1.0, 1.0])
    assert rewards.joint_limit_excess(torch.tensor([[0.5, -0.9]]), lower, upper).item() == 0.0
    assert rewards.joint_limit_excess(torch.tensor([[1.25, -1.5]]), lower, upper).item() == pytest.approx(0.75)
    limit = torch.tensor([10.0, 5.0])
    assert rewards.torque_limit_excess(torch.tensor([[9.0, -5.0]]), limit).item() == 0.0
    assert rewards.torque_limit_excess(torch.tensor([[12.0, -7.0]]), limit).item() == pytest.approx(4.0)
    assert rewards.torque_squared(torch.tensor([[3.0, 4.0]])).item() == 25.0
    assert rewards.action_rate(torch.tensor([[1.0, 1.0]]), torch.tensor([[0.0, 3.0]])).item() == 5.0
    assert rewards.holonomic_position(torch.zeros(1, 3), torch.zeros(1, 3), 0.05).item() == 1.0
    assert rewards.holonomic_velocity(torch.tensor([[0.0, 0.0, 0.0, 0.3, 0.4, 0.0]]), 0.5).item() == pytest.approx(
        np.exp(-1.0)
    )
    assert rewards.flight_contact(torch.zeros(1, 2), 100.0).item() == 0.0
    assert rewards.flight_contact(torch.tensor([[1e5, 0.0]]), 100.0).item() == pytest.approx(1.0)


def _inputs(in_flight: bool) -> rewards.RewardInputs:
    n, nu = 1, 2
    return rewards.RewardInputs(
        V=torch.tensor([1.0]),
        V_dot=torch.tensor([50.0]),  # V growing: the decay condition is violated
        in_flight=torch.tensor([in_flight]),
        stance_pos=torch.zeros(n, 3),
        stance_pos0=torch.zeros(n, 3),
        stance_twist=torch.zeros(n, 6),
        foot_force=torch.tensor([[500.0, 0.0]]),
        tau=torch.zeros(n, nu),
        tau_demand=torch.zeros(n, nu),
        tau_limit=torch.ones(nu),
        action=torch.zeros(n, nu),
        prev_action=torch.zeros(n, nu),
        joint_pos=torch.zeros(n, nu),
        joint_lower=-torch.ones(nu),
        joint_upper=torch.ones(nu),
        vx=torch.tensor([1.75]),
        vx_command=torch.tensor([2.0]),
    )


def test_domain_terms_follow_the_reference_domain_and_the_ablation_drops_the_decay_term():
    cfg = RewardConfig()
    stance = rewards.reward_terms(cfg, 1.0, 10.0, 0.5, _inputs(in_flight=False))
    flight = rewards.reward_terms(cfg, 1.0, 10.0, 0.5, _inputs(in_flight=True))
    w = cfg.weights
    assert stance["holonomic_position"].item() == pytest.approx(w.holonomic_position)
    assert stance["holonomic_velocity"].item() == pytest.approx(w.holonomic_velocity)
    assert stance["contact"].item() == 0.0
    assert flight["holonomic_position"].item() == 0.0
    assert flight["contact"].item() == pytest.approx(-w.contact * np.tanh(5.0))
    assert stance["clf_decay"].item() == pytest.approx(-w.clf_decay)
    cfg.clf_decay = False
    ablated = rewards.reward_terms(cfg, 1.0, 10.0, 0.5, _inputs(in_flight=False))
    assert ablated["clf_decay"].item() == 0.0
    assert {k: v.item() for k, v in ablated.items() if k != "clf_decay"} == {
        k: v.item() for k, v in stance.items() if k != "clf_decay"
    }


def test_velocity_tracking_is_off_in_the_papers_table_and_a_gaussian_of_the_speed_error():
    cfg = RewardConfig()
    assert rewards.reward_terms(cfg, 1.0, 10.0, 0.5, _inputs(in_flight=False))["velocity_tracking"].item() == 0.0
    cfg.weights.velocity_tracking = 2.0
    term = rewards.reward_terms(cfg, 1.0, 10.0, 0.5, _inputs(in_flight=False))["velocity_tracking"].item()
    assert term == pytest.approx(2.0 * np.exp(-(0.25**2) / cfg.sigma_speed**2))


def test_block_evaluation_equals_the_dense_form(clf):
    from rl_consumer.clf import clf_value_blocks, errors

    gen = torch.Generator().manual_seed(1)
    y_d, yd_d, y, yd = (torch.randn(32, len(NAMES), generator=gen, dtype=torch.float64) for _ in range(4))
    is_angle = torch.tensor([k == "frame_rpy" for k in KINDS])
    dense = clf_value(eta(y_d, yd_d, y, yd, is_angle), clf.P)
    blocks = clf_value_blocks(*errors(y_d, yd_d, y, yd, is_angle), clf.blocks)
    assert torch.allclose(dense, blocks, rtol=1e-12, atol=1e-12)

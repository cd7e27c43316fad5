"""The outputs y(q): their bounds, and the virtual constraints y(q_k) = B(α_d, s_k) that shape the gait."""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from hybridopt.bezier import bernstein_basis, bernstein_derivative_basis
from hybridopt.hybrid import Domain, ResetKind

if TYPE_CHECKING:
    from hybridopt.transcription.multiple_shooting import GaitTranscription
    from hybridopt.transcription.nodes import DomainNodes
    from hybridopt.transcription.variables import DomainVariables


def held_outputs(tr: GaitTranscription, domain: Domain) -> np.ndarray:
    """Per output: whether it is a position or orientation of a frame held in ``domain``. Such an output is
    constant there; collocating it would repeat the hold constraint (a rank-deficient Jacobian), so its curve is
    pinned to the node-0 value, and bounding it at every node would repeat one active row at every node."""
    held_frames = {tr.contact_models[c].frame for c in domain.contacts}
    return np.array([o.kind in ("frame_position", "frame_rpy") and o.frame in held_frames for o in tr.config.outputs])


class OutputBounds:
    """``output_bounds[y]``: the problem's bounds on outputs, at every node where no other row already bounds the
    same value (see :func:`continuous_entry` and :func:`periodic_bound_images`)."""

    name = "output_bounds"

    def add(self, tr: GaitTranscription, dv: DomainVariables, nodes: DomainNodes) -> None:
        if not tr.n_out:
            return
        cfg, n = tr.config, dv.domain.nodes
        held = held_outputs(tr, dv.domain)
        entered_continuously = dv.index > 0 and continuous_entry(tr, dv.index, nodes.reference_point)
        last_domain = dv.index == len(tr.domains) - 1
        for k in range(n):
            skip = held.copy() if k > 0 else np.zeros(len(held), bool)
            if k == 0 and entered_continuously:
                skip[:] = True
            if k == n - 1 and last_domain:
                # outputs whose bound at the half-gait's last node repeats a bound at node 0 (through periodicity)
                skip |= np.isin(np.arange(len(cfg.outputs)), list(periodic_bound_images(tr)))
            y = nodes.outputs[k]
            for i, out in enumerate(cfg.outputs):
                if out.name in cfg.output_bounds and not skip[i]:
                    lo, hi = cfg.output_bounds[out.name]
                    tr.nlp.constrain(f"output_bounds[{out.name}]", dv.node_label(k), y[i], lb=lo, ub=hi)


class VirtualConstraints:
    """``outputs`` / ``output_rates``: y(q_k) = B(α_d, s_k) at every node, ẏ = B'(α_d, 0)/T_d at the domain start
    only (rates elsewhere would over-constrain the collocated joints); ``held_outputs`` pin a held frame's curve to
    its node-0 value, ``fitted_outputs`` make a curve the least-squares fit of an output the actuators cannot
    steer. Not in the relaxed problem.

    Each row range is residual − (1 − θ)·offset, with the homotopy θ and one ``offset:…`` parameter per range: a
    cold start can walk from a motion off the curves onto them (``tr.homotopy_rows`` records the ranges)."""

    name = "virtual_constraints"

    def add(self, tr: GaitTranscription, dv: DomainVariables, nodes: DomainNodes) -> None:
        if not tr.n_out or not tr.virtual_constraints:
            return
        cfg, d, n = tr.config, dv.domain, dv.domain.nodes
        s = np.linspace(0.0, 1.0, n)
        basis, dbasis = bernstein_basis(s, tr.degree), bernstein_derivative_basis(s, tr.degree)
        ys, alpha, held = nodes.outputs, dv.alpha, held_outputs(tr, d)
        # outputs the actuators cannot steer in this domain (in flight the COM: its decoupling-matrix rows are
        # zero; and, nearly, the base orientation) follow from the dynamics: imposing a curve on them at every node
        # repeats the dynamics (a near-singular Jacobian), so their curve is the least-squares fit to the motion
        # (normal equations), which the library stores like any other
        fitted = np.array([o.name in d.fitted_outputs for o in cfg.outputs]) & ~held
        imposed = np.flatnonzero(~held & ~fitted)
        rows: list[tuple[str, str, ca.SX]] = []
        for k in range(n):
            rows.append(("outputs", dv.node_label(k), ys[k][imposed] - alpha[imposed, :] @ ca.DM(basis[k])))
        for i in np.flatnonzero(held):
            rows.append(("held_outputs", dv.node_label(cfg.outputs[i].name), alpha[i, :].T - ys[0][i]))
        for i in np.flatnonzero(fitted):
            y_i = ca.vertcat(*[ys[k][i] for k in range(n)])
            normal = ca.DM(basis.T) @ (y_i - ca.DM(basis) @ alpha[i, :].T)
            rows.append(("fitted_outputs", dv.node_label(cfg.outputs[i].name), normal))
        ydot = tr.ydot_fn(dv.q[:, 0], dv.v[:, 0], nodes.reference_point)
        rate = ydot[imposed] * dv.duration.expr - alpha[imposed, :] @ ca.DM(dbasis[0])
        rows.append(("output_rates", dv.node_label(0), rate))
        for group, row_label, expr in rows:
            name, offset = tr.params.offset(tr.nlp, group, row_label, expr.numel())
            first = tr.nlp.n_constraints
            tr.nlp.constrain(group, row_label, expr - (1 - tr.params.homotopy) * offset)
            tr.homotopy_rows.append((name, first, expr.numel()))


def continuous_entry(tr: GaitTranscription, index: int, p_ref: ca.SX) -> bool:
    """True where domain ``index`` starts where the one before it ended, with the same reference point (an identity
    reset such as a take-off): its first node's outputs are the previous domain's last ones, whose bounds already
    hold (at that node, or at a held output's node 0 and constant since). Bounding them again makes two identical
    rows, a pair of exactly dependent rows where the bound is active on both sides (``hybridopt diagnose``)."""
    reset = tr.system.transitions[index - 1].reset.kind
    return reset is ResetKind.IDENTITY and tr.nodes[index - 1].reference_point is p_ref


def periodic_bound_images(tr: GaitTranscription) -> dict[int, tuple[int, float]]:
    """Outputs j whose bound at the half-gait's last node is implied by a bound at node 0: j ↦ (i, sign) with
    y_i(q₀) = sign · y_j(q_end) and bound_i = sign · bound_j, so only node 0 carries it.

    Periodicity makes q₀ = Mirror(q_end) (shifted along x); an output that does not depend on the reference point
    (a joint, a frame's roll/pitch/yaw) then takes at node 0 the value ±(its mirror partner at the end), and where
    the two bounds are each other's image the row at the end repeats the row at node 0: exactly dependent rows
    where both are active, on which warm starts wander. Partners and signs are found numerically, from the output
    map itself."""
    cfg, robot = tr.config, tr.robot
    bounded = [o.name in cfg.output_bounds for o in cfg.outputs]
    reset = tr.system.transitions[-1].reset.kind
    if not any(bounded) or reset not in (ResetKind.IDENTITY, ResetKind.IMPACT):
        return {}
    rng = np.random.default_rng(0)
    samples = []
    for _ in range(3):
        q = robot.neutral()
        joints = slice(7, robot.nq) if robot.free_flyer else slice(0, robot.nq)
        q[joints] += rng.uniform(-0.2, 0.2, q[joints].shape)
        if robot.free_flyer:
            quat = np.array([*rng.uniform(-0.1, 0.1, 3), 1.0])
            q[3:7] = quat / np.linalg.norm(quat)
        q0 = robot.mirror_q(q) if tr.system.mirror else q.copy()
        p_a, p_b = rng.normal(size=3), rng.normal(size=3)
        y_end = np.array(tr.y_fn(q, p_a)).ravel()
        y_start, y_start_b = np.array(tr.y_fn(q0, p_a)).ravel(), np.array(tr.y_fn(q0, p_b)).ravel()
        samples.append((y_end, y_start, y_start_b))
    images: dict[int, tuple[int, float]] = {}
    for j, out in enumerate(cfg.outputs):  # the output bounded at the end
        if not bounded[j]:
            continue
        lo_j, hi_j = cfg.output_bounds[out.name]
        for i, partner in enumerate(cfg.outputs):  # its image at node 0
            if j in images or not bounded[i]:
                continue
            for sign in (1.0, -1.0):
                # y_i(q0) = sign * y_j(q_end) on every sample, and y_i free of the reference point
                if not all(abs(ys[i] - sign * ye[j]) < 1e-9 and abs(ys[i] - yb[i]) < 1e-12 for ye, ys, yb in samples):
                    continue
                lo_i, hi_i = cfg.output_bounds[partner.name]
                image = (lo_i, hi_i) if sign > 0 else (-hi_i, -lo_i)
                if abs(image[0] - lo_j) < 1e-12 and abs(image[1] - hi_j) < 1e-12:
                    images[j] = (i, sign)
                    break
    return images

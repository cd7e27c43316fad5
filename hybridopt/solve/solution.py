"""Turn an NLP solution vector into a gait-library record (:class:`hybridopt.gaitlib.GaitData`)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hybridopt.gaitlib import GaitData
from hybridopt.solve.nlp import SolveResult
from hybridopt.transcription.multiple_shooting import GaitTranscription


def extract_gait(tr: GaitTranscription, result: SolveResult, speed: float) -> GaitData:
    robot, nlp, x = tr.robot, tr.nlp, result.x
    model, data = robot.model, robot.data
    contacts = list(tr.contact_models)
    rows: dict[str, list[np.ndarray]] = {
        k: [] for k in ("t", "domain_index", "q", "v", "a", "tau", "wrench", "point", "y", "yd")
    }
    durations, alphas = [], []
    t0 = 0.0
    for dv in tr.domains:
        T = float(nlp.value(x, dv.duration)[0, 0])
        Q, V, A = (nlp.value(x, var) for var in (dv.q, dv.v, dv.a))
        TAU = nlp.value(x, dv.tau)
        LAM = {c: nlp.value(x, lam) for c, lam in dv.lam.items()}
        n = dv.domain.nodes
        rows["t"].append(t0 + np.linspace(0.0, T, n))
        rows["domain_index"].append(np.full(n, dv.index))
        rows["q"].append(Q.T)
        rows["v"].append(V.T)
        rows["a"].append(A.T)
        rows["tau"].append(TAU.T)
        wrench = np.zeros((n, len(contacts), 6))
        point = np.zeros((n, len(contacts), 3))
        for k in range(n):
            pin.framesForwardKinematics(model, data, Q[:, k])
            for j, c in enumerate(contacts):
                m = tr.contact_models[c]
                placement = data.oMf[m.contact.frame_id]
                point[k, j] = placement.translation
                if c in LAM:
                    wrench[k, j] = m.world_wrench(placement.rotation, LAM[c][:, k])
        rows["wrench"].append(wrench)
        rows["point"].append(point)
        p_ref_fn = _reference_point_function(tr, dv.index)
        p_ref = np.array(p_ref_fn(x)).ravel()
        rows["y"].append(np.array([np.array(tr.y_fn(Q[:, k], p_ref)).ravel() for k in range(n)]))
        rows["yd"].append(np.array([np.array(tr.ydot_fn(Q[:, k], V[:, k], p_ref)).ravel() for k in range(n)]))
        durations.append(T)
        alphas.append(nlp.value(x, dv.alpha))
        t0 += T
    extra: dict[str, np.ndarray] = {}
    for i, imp in tr.impacts.items():
        dv = tr.domains[i]
        extra["impact_v_minus"] = nlp.value(x, dv.v)[:, -1]
        extra["impact_v_plus"] = nlp.value(x, imp.v_plus).ravel()
        impulse = np.zeros((len(contacts), 6))
        q_end = nlp.value(x, dv.q)[:, -1]
        pin.framesForwardKinematics(model, data, q_end)
        for c in imp.contacts:
            m = tr.contact_models[c]
            impulse[contacts.index(c)] = m.world_wrench(
                data.oMf[m.contact.frame_id].rotation, nlp.value(x, imp.impulse[c]).ravel()
            )
        extra["impact_impulse"] = impulse
    step_length = float(nlp.value(x, tr.vars.step_length)[0, 0])
    return GaitData(
        speed=float(speed),
        step_length=step_length,
        step_duration=float(sum(durations)),
        domains=[dv.domain.name for dv in tr.domains],
        domain_durations=np.array(durations),
        bezier=np.stack(alphas),
        converged=result.converged,
        solver_status=result.status,
        iterations=result.iterations,
        solve_time_s=result.solve_time_s,
        objective=result.objective,
        max_constraint_violation=result.max_violation,
        t=np.concatenate(rows["t"]),
        domain_index=np.concatenate(rows["domain_index"]).astype(np.int64),
        q=np.concatenate(rows["q"]),
        v=np.concatenate(rows["v"]),
        a=np.concatenate(rows["a"]),
        tau=np.concatenate(rows["tau"]),
        contact_wrench=np.concatenate(rows["wrench"]),
        contact_point=np.concatenate(rows["point"]),
        contact_names=contacts,
        contact_bodies=[tr.contact_models[c].contact.body for c in contacts],
        outputs=np.concatenate(rows["y"]),
        outputs_dot=np.concatenate(rows["yd"]),
        extra=extra,
    )


def _reference_point_function(tr: GaitTranscription, i: int):
    import casadi as ca

    x = tr.nlp.problem()["x"]
    return ca.Function("p_ref", [x], [tr.reference_point(i)])

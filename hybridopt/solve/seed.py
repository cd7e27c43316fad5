"""Start a solve from a gait already in a library: the decision vector a stored gait stands for.

Re-solving a problem after an edit to its costs or bounds, or extending its speed range, need not repeat the cold
start (for the G1 running library a relaxed solve and a long full one, minutes, and the one fragile step of the
job): the stored gait nearest the first speed, mapped back onto the NLP's variables, is as good a start as a
neighbour in the continuation. The mapping is the inverse of :func:`hybridopt.solve.solution.extract_gait`, so it
only means something when the layouts agree: the same robot model, domain sequence, node counts, contacts and
outputs. Anything else raises :class:`SeedError` naming the difference, rather than starting from a vector whose
entries mean other things.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hybridopt.errors import HybridoptError
from hybridopt.gaitlib import GaitData, GaitLibrary
from hybridopt.transcription.multiple_shooting import GaitTranscription


class SeedError(HybridoptError, ValueError):
    """A stored gait cannot start this problem: the message names what differs."""


def _check_layout(tr: GaitTranscription, gait: GaitData, where: str) -> None:
    def require(cond: bool, what: str) -> None:
        if not cond:
            raise SeedError(f"{where} cannot start {tr.config.name}: {what}")

    names = [dv.domain.name for dv in tr.domains]
    require(list(gait.domains) == names, f"domains {list(gait.domains)}, the problem has {names}")
    counts = np.bincount(np.asarray(gait.domain_index), minlength=len(names))
    nodes = [dv.domain.nodes for dv in tr.domains]
    require(list(counts) == nodes, f"nodes per domain {list(counts)}, the problem has {nodes}")
    require(gait.q.shape[1] == tr.robot.nq, f"configurations of size {gait.q.shape[1]}, nq is {tr.robot.nq}")
    require(gait.tau.shape[1] == tr.robot.nu, f"{gait.tau.shape[1]} torques, the robot has {tr.robot.nu} actuators")
    contacts = list(tr.contact_models)
    require(list(gait.contact_names) == contacts, f"contacts {list(gait.contact_names)}, the problem has {contacts}")
    shape = (len(names), tr.n_out, tr.degree + 1)
    require(gait.bezier.shape == shape, f"Bézier coefficients of shape {gait.bezier.shape}, the problem's are {shape}")
    require(not tr.impacts or "impact_v_plus" in gait.extra, "no post-impact velocity (impact_v_plus) stored")


def decision_vector(tr: GaitTranscription, gait: GaitData, where: str = "gait") -> np.ndarray:
    """The NLP point of ``tr`` that ``gait`` was extracted from (the same one, to rounding, for a gait this
    problem produced)."""
    _check_layout(tr, gait, where)
    robot, nlp = tr.robot, tr.nlp
    model, data = robot.model, robot.data
    contacts = list(tr.contact_models)
    x = nlp.initial_guess()
    index = np.asarray(gait.domain_index)
    for dv in tr.domains:
        rows = np.flatnonzero(index == dv.index)
        Q = gait.q[rows].T
        for var, values in ((dv.q, Q), (dv.v, gait.v[rows].T), (dv.a, gait.a[rows].T), (dv.tau, gait.tau[rows].T)):
            nlp.set_initial(x, var, values)
        nlp.set_initial(x, dv.duration, gait.domain_durations[dv.index])
        nlp.set_initial(x, dv.alpha, gait.bezier[dv.index])
        for c in dv.domain.contacts:
            m, j = tr.contact_models[c], contacts.index(c)
            lam = np.zeros((m.dim, len(rows)))
            for k, row in enumerate(rows):
                pin.framesForwardKinematics(model, data, Q[:, k])
                lam[:, k] = m.local_wrench(data.oMf[m.contact.frame_id].rotation, gait.contact_wrench[row, j])
            nlp.set_initial(x, dv.lam[c], lam)
    nlp.set_initial(x, tr.vars.step_length, gait.step_length)
    for i, imp in tr.impacts.items():
        nlp.set_initial(x, imp.v_plus, gait.extra["impact_v_plus"])
        q_end = nlp.value(x, tr.domains[i].q)[:, -1]
        pin.framesForwardKinematics(model, data, q_end)
        for c in imp.contacts:
            m = tr.contact_models[c]
            world = gait.extra["impact_impulse"][contacts.index(c)]
            nlp.set_initial(x, imp.impulse[c], m.local_wrench(data.oMf[m.contact.frame_id].rotation, world))
    return x


def seed_from_library(tr: GaitTranscription, library: GaitLibrary, speed: float) -> tuple[np.ndarray, str]:
    """The decision vector of the library's gait nearest ``speed``, and that gait's name."""
    if library.header.robot_model_sha256 != tr.robot.model_sha256:
        raise SeedError(
            f"{library.path}: made for another model of robot {library.header.robot!r} than {tr.robot.name!r} "
            "(model hashes differ)"
        )
    gait = library.nearest(speed)
    where = f"{library.path}:{gait.name}"
    return decision_vector(tr, gait.data, where), gait.name

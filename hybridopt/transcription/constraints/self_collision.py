"""Links that must not touch: spheres fitted to their meshes keep a margin apart at every node."""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from hybridopt.errors import ConfigError
from hybridopt.model.symmetry import mirrored_name

if TYPE_CHECKING:
    from hybridopt.transcription.multiple_shooting import GaitTranscription


class SelfCollision:
    """``self_collision[a/b]`` (with a ``self_collision`` section): ``|c_i − c_j|² ≥ (r_i + r_j + margin)²`` for
    every sphere i of link a and j of link b of each pair, at every node. Squared distances are smooth everywhere
    (no square root where two centres meet), and the spheres cover the links' meshes, so the meshes keep at least
    the margin apart. A node whose configuration another node's rows already bound is skipped: a domain's first
    node after the one before it (q is continuous through every reset), and the half-gait's last node when the
    pairs are their own mirror image (periodicity maps it onto node 0)."""

    name = "self_collision"

    def add(self, tr: GaitTranscription) -> None:
        spec = tr.config.self_collision
        if not spec.active:
            return
        fn = _gap_function(tr)
        swap = tr.robot.spec.symmetry.swap
        pairs = {tuple(sorted(p)) for p in spec.pairs}
        mirrored = {tuple(sorted(mirrored_name(n, swap) for n in p)) for p in spec.pairs}
        closed = pairs == mirrored if tr.system.mirror else True
        last = len(tr.domains) - 1
        for dv in tr.domains:
            n = dv.domain.nodes
            first = 1 if dv.index > 0 else 0
            end = n - 1 if dv.index == last and closed else n
            for k in range(first, end):
                for (a, b), gap in zip(spec.pairs, fn.call([dv.q[:, k]]), strict=True):
                    tr.nlp.constrain(f"self_collision[{a}/{b}]", dv.node_label(k), gap, lb=0.0, ub=np.inf)


def _gap_function(tr: GaitTranscription) -> ca.Function:
    """q ↦ per pair, the squared sphere distances minus the squared allowed ones."""
    from hybridopt.model.collision import build_geometry_model
    from hybridopt.model.sphere_fit import LinkGeometryError, fit_spheres

    spec, robot = tr.config.self_collision, tr.robot
    sym = robot.symbolic
    geometry = build_geometry_model(robot)
    spheres = {}
    for i, pair in enumerate(spec.pairs):
        for link in pair:
            if link not in spheres:
                try:
                    spheres[link] = fit_spheres(robot, link, spec.spheres, geometry)
                except LinkGeometryError as exc:
                    raise ConfigError(tr.config.file, f"self_collision.pairs[{i}]", exc.args[0]) from None
    q = ca.SX.sym("q", robot.nq)
    # the distance between two links of one robot does not depend on where its base is: with a free-flyer placed
    # at the origin the rows depend on the joints alone, which keeps the base's seven coordinates out of every
    # row's Jacobian
    kin = sym.kinematics(ca.vertcat(ca.DM([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]), q[7:]) if robot.free_flyer else q)
    world = {
        link: [sym.frame_placement(kin, link).act_point(ca.DM(c)) for c in s.centers] for link, s in spheres.items()
    }
    rows = []
    for a, b in spec.pairs:
        gaps = [
            ca.sumsqr(ca_ - cb) - (ra + rb + spec.margin) ** 2
            for ca_, ra in zip(world[a], spheres[a].radii, strict=True)
            for cb, rb in zip(world[b], spheres[b].radii, strict=True)
        ]
        rows.append(ca.vertcat(*gaps))
    return ca.Function("self_collision", [q], rows)

"""Rows of the half-gait as a whole: where it happens (the gauge), how fast it goes, how long it lasts."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from hybridopt.transcription.multiple_shooting import GaitTranscription


class Gauge:
    """``gauge``: the stance contact starts at x = 0, and, for a free-flyer without the mirror, at y = 0. The
    mirror's y ↦ −y pins a half-gait to the line y = 0; without it nothing depends on where a free-floating robot's
    motion happens sideways: a direction of zero curvature that IPOPT regularizes at every iteration, along which
    a standing pose drifts away."""

    name = "gauge"

    def add(self, tr: GaitTranscription) -> None:
        ci = tr.layout.index(tr.config.stance_contact)
        start = tr.nodes[0].kinematics[0]["positions"]
        tr.nlp.constrain("gauge", "x0", start[3 * ci])
        if tr.robot.free_flyer and not tr.system.mirror:
            tr.nlp.constrain("gauge", "y0", start[3 * ci + 1])


class Speed:
    """``speed``: step length L = speed · Σ T_d, with the speed an NLP parameter so one build serves a library."""

    name = "speed"

    def add(self, tr: GaitTranscription) -> None:
        total = sum(dv.duration.expr for dv in tr.domains)
        tr.nlp.constrain("speed", "step", tr.vars.step_length.expr - tr.params.speed * total)


class Period:
    """``period`` (only with a ``period`` other than free): Σ T_d, pinned per solve through this row's bounds
    (``GaitTranscription.bounds``); between the domains' bounds it is inactive, which is how the cold gait of a
    "constant" library solves."""

    name = "period"

    def add(self, tr: GaitTranscription) -> None:
        tr.period_row = None
        if tr.config.period == "free":
            return
        tr.period_row = tr.nlp.n_constraints
        lo, hi = tr.system.duration_range
        tr.nlp.constrain("period", "half_gait", sum(dv.duration.expr for dv in tr.domains), lb=lo, ub=hi)

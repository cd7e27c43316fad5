"""The choice keys of a problem file as str-valued Enums: a member compares equal to the text the file holds, so
YAML, logs and comparisons stay readable while the set of legal values is written down once."""

from __future__ import annotations

from enum import StrEnum


class Integrator(StrEnum):
    """How the dynamics are integrated between two nodes (a domain may name its own)."""

    TRAPEZOIDAL = "trapezoidal"
    SEMI_IMPLICIT_EULER = "semi_implicit_euler"


class FrictionModel(StrEnum):
    """The friction constraint of a contact: a linearized pyramid or the second-order cone."""

    PYRAMID = "pyramid"
    CONE = "cone"


class Period(StrEnum):
    """The half-gait duration over the library, unless the file gives a number of seconds.

    free: every gait chooses its own (within the domains' bounds); constant: every gait keeps the first
    (cold-started) gait's, so speed changes through the step length alone, as the paper builds its library."""

    FREE = "free"
    CONSTANT = "constant"


class ColdStart(StrEnum):
    """How the first gait is started. direct: from the initial guess; relaxed: solve without virtual constraints,
    fit the curves, then the full problem; homotopy: like relaxed, then walk onto the curves in steps
    (:func:`hybridopt.solve.continuation.homotopy_solve`)."""

    DIRECT = "direct"
    RELAXED = "relaxed"
    HOMOTOPY = "homotopy"

    @property
    def has_relaxed_stage(self) -> bool:
        return self in (ColdStart.RELAXED, ColdStart.HOMOTOPY)


class WarmStart(StrEnum):
    """What a continuation step takes from its neighbour: the primal solution, or also its multipliers (IPOPT warm
    start)."""

    PRIMAL = "primal"
    MULTIPLIERS = "multipliers"


class Continuation(StrEnum):
    """How the speeds after the first are reached.

    sequential: each from the one before it. interleaved: every other speed in a second chain, so each of the two
    chains steps twice as far; faster where the family is smooth, riskier where it bends. split: the faster half of
    the speeds in one chain, the slower half in another, which reaches its first speed in one long warm step from
    the first gait; every other step is the library's own. Either way the second chain runs in a worker where there
    is a spare core, else after the first: the same gaits."""

    SEQUENTIAL = "sequential"
    INTERLEAVED = "interleaved"
    SPLIT = "split"


class VariableScaling(StrEnum):
    """physical: IPOPT sees forces, impulses, torques, accelerations and durations divided by their typical
    magnitudes (:mod:`hybridopt.transcription.scaling`); none: in SI units as they are."""

    NONE = "none"
    PHYSICAL = "physical"


class StanceSide(StrEnum):
    """The stance side of a lateral-spacing row."""

    LEFT = "left"
    RIGHT = "right"

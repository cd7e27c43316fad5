"""Which binding constraints of an NLP are (nearly) linearly dependent at a point, by name.

Dependent active constraints are the usual reason IPOPT crawls, stops at "acceptable", or takes another path for
every change of rounding: the multipliers are not unique and the KKT matrix is singular or nearly so. At a point
x the rows that bind (equalities, and inequalities at a bound within ``active_tol``) are stacked, without the
columns of variables sitting on their bounds (those are held by bound multipliers, not rows); the smallest
singular values of that matrix, relative to the largest, measure how dependent the rows are, and each left
singular vector names the rows that combine to (almost) nothing. Dense SVD: a minute or two for the G1 running
NLP (~5000 × 5600), instant for RABBIT; this is a diagnostic, not part of a solve.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg as sla

from hybridopt.solve.nlp import constraint_jacobian
from hybridopt.transcription.nlp_builder import NLPBuilder, qualified_group


@dataclass
class Dependency:
    """One (nearly) vanishing combination of binding rows: σ/σ_max and its largest terms."""

    relative_singular_value: float
    rows: list[tuple[str, str, int, float]]  # (group, label, row within that group's range, weight)
    families: list[str] = field(default_factory=list)  # per row, the constraint set that added it

    def describe(self) -> str:
        families = self.families or [""] * len(self.rows)
        terms = ", ".join(
            f"{qualified_group(family, group)} at {label} r{i} ({w:+.2f})"
            for family, (group, label, i, w) in zip(families, self.rows, strict=True)
        )
        return f"σ/σmax = {self.relative_singular_value:.1e}: {terms}"


@dataclass
class DegeneracyReport:
    active_rows: int
    free_variables: int
    dependencies: list[Dependency]

    def describe(self, tol: float) -> str:
        head = (
            f"{self.active_rows} binding constraint rows on {self.free_variables} variables off their bounds; "
            f"{len(self.dependencies)} singular values below {tol:g} × the largest"
        )
        return "\n".join([head, *(f"  {d.describe()}" for d in self.dependencies)])


def _row_names(nlp: NLPBuilder) -> tuple[list[tuple[str, str, int]], list[str]]:
    """Per row of g: (group, label, row within the range), and the constraint set that added it."""
    names: list[tuple[str, str, int]] = [("", "", 0)] * nlp.n_constraints
    families = [""] * nlp.n_constraints
    for r in nlp.rows:
        for i in range(r.size):
            names[r.offset + i] = (r.group, r.label, i)
            families[r.offset + i] = r.family
    return names, families


def constraint_jacobian_function(nlp: NLPBuilder, block_rows: int = 100) -> ca.Function:
    """g and ∂g/∂x, differentiated in row blocks (whole groups at a node): quick to build, and rounding does not
    matter for a diagnostic."""
    problem = nlp.problem()
    jacobian = constraint_jacobian(nlp, problem["g"], problem["x"], block_rows)
    return ca.Function("g_and_jacobian", [problem["x"], problem["p"]], [problem["g"], jacobian])


def dependent_constraints(
    nlp: NLPBuilder,
    x: np.ndarray,
    p: np.ndarray,
    bounds: dict[str, np.ndarray] | None = None,
    tol: float = 1e-6,
    active_tol: float = 1e-6,
    top: int = 6,
    jacobian: ca.Function | None = None,
) -> DegeneracyReport:
    """Every combination of binding rows at ``x`` with σ/σ_max < ``tol``, smallest first, each with its ``top``
    largest rows."""
    bounds = nlp.bounds() if bounds is None else bounds
    fn = jacobian if jacobian is not None else constraint_jacobian_function(nlp)
    g_dm, J_dm = fn(x, p)
    g = np.array(g_dm).ravel()
    J = ca.DM(J_dm).full()
    lbg, ubg, lbx, ubx = bounds["lbg"], bounds["ubg"], bounds["lbx"], bounds["ubx"]
    binding = (lbg == ubg) | (np.abs(g - lbg) <= active_tol) | (np.abs(g - ubg) <= active_tol)
    unit = nlp.x_scale()  # active_tol in physical units, as for the rows
    on_bound = (np.abs(x - lbx) * unit <= active_tol) | (np.abs(x - ubx) * unit <= active_tol)
    rows = np.flatnonzero(binding)
    A = J[rows][:, ~on_bound]
    # rank does not depend on units, but σ/σmax does: unit rows and columns first (one pass of each), so that a
    # small value means dependence, not a row in metres beside one in newton metres
    for axis in (1, 0):
        norms = np.linalg.norm(A, axis=axis, keepdims=True)
        A = A / np.where(norms > 0, norms, 1.0)
    if A.size == 0:
        return DegeneracyReport(len(rows), int((~on_bound).sum()), [])
    # more rows than columns: the surplus is dependent by counting alone, and only the full U names it
    U, s, _ = sla.svd(A, full_matrices=A.shape[0] > A.shape[1], lapack_driver="gesdd")
    scale = s[0] if s[0] > 0 else 1.0
    names, families = _row_names(nlp)
    found: list[Dependency] = []
    relative = np.concatenate([s / scale, np.zeros(U.shape[1] - len(s))])
    for k in np.flatnonzero(relative < tol)[::-1]:
        u = U[:, k]
        largest = np.argsort(-np.abs(u))[:top]
        kept = [i for i in largest if abs(u[i]) > 1e-3]
        terms = [(*names[rows[i]], float(u[i])) for i in kept]
        found.append(Dependency(float(relative[k]), terms, [families[rows[i]] for i in kept]))
    return DegeneracyReport(len(rows), int((~on_bound).sum()), found)

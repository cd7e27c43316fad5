"""IPOPT on a built transcription: options, one solve, and diagnostics that speak in constraint-group names."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from hybridopt.errors import HybridoptError
from hybridopt.transcription.nlp_builder import NLPBuilder

# What made the prototypes fast: exact Hessian, MUMPS without its (expensive, here useless) scaling and
# permutation; tight tolerances because verify checks the physics to 1e-6.
DEFAULT_IPOPT: dict[str, Any] = {
    "linear_solver": "mumps",
    "mumps_permuting_scaling": 0,
    "mumps_scaling": 0,
    "tol": 1e-8,
    "constr_viol_tol": 1e-9,
    # "acceptable" must still mean physically consistent: IPOPT's default accepts violations up to 1e-2
    "acceptable_constr_viol_tol": 1e-8,
    "max_iter": 1000,
    "print_level": 0,
    "sb": "yes",
}
SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


class SolveError(HybridoptError, RuntimeError):
    """IPOPT did not converge; the message names the most violated constraint groups and nodes."""

    def __init__(self, message: str, result: SolveResult):
        super().__init__(message)
        self.result = result


@dataclass
class SolveResult:
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    objective: float
    status: str
    iterations: int
    solve_time_s: float
    max_violation: float
    worst: list[tuple[float, str, str]] = field(default_factory=list)

    @property
    def converged(self) -> bool:
        return self.status in SUCCESS

    def diagnostic(self, top: int = 5) -> str:
        rows = [
            f"  {group} at {label}: violated by {value:.3g}" for value, group, label in self.worst[:top] if value > 0
        ]
        return "\n".join(rows) if rows else "  (no constraint violated; the solver stopped on its own criteria)"


class NLPSolver:
    """One IPOPT instance for a transcription: build once, solve for many parameter values."""

    def __init__(self, nlp: NLPBuilder, ipopt: dict[str, Any] | None = None):
        self.nlp = nlp
        options = {**DEFAULT_IPOPT, **(ipopt or {})}
        start = time.perf_counter()
        self.solver = ca.nlpsol("gait", "ipopt", nlp.problem(), {"ipopt": options, "print_time": False})
        self.build_time_s = time.perf_counter() - start
        self.bounds = nlp.bounds()
        self._g = ca.Function("g", [nlp.problem()["x"], nlp.problem()["p"]], [nlp.problem()["g"]])

    def solve(
        self,
        x0: np.ndarray,
        p: np.ndarray,
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
        raise_on_failure: bool = True,
    ) -> SolveResult:
        args: dict[str, Any] = {"x0": x0, "p": p, **self.bounds}
        if lam_x0 is not None and lam_g0 is not None:
            args["lam_x0"], args["lam_g0"] = lam_x0, lam_g0
        start = time.perf_counter()
        out = self.solver(**args)
        elapsed = time.perf_counter() - start
        stats = self.solver.stats()
        x = np.array(out["x"]).ravel()
        status = "NaN in solution" if not np.all(np.isfinite(x)) else stats["return_status"]
        g = np.array(self._g(x, p)).ravel()
        worst = self.nlp.violations(g, self.bounds["lbg"], self.bounds["ubg"])
        bound_violation = float(np.max(np.maximum(np.maximum(self.bounds["lbx"] - x, x - self.bounds["ubx"]), 0)))
        result = SolveResult(
            x=x,
            lam_x=np.array(out["lam_x"]).ravel(),
            lam_g=np.array(out["lam_g"]).ravel(),
            objective=float(out["f"]),
            status=status,
            iterations=int(stats.get("iter_count", -1)),
            solve_time_s=elapsed,
            max_violation=max(worst[0][0] if worst else 0.0, bound_violation),
            worst=worst,
        )
        if raise_on_failure and not result.converged:
            raise SolveError(
                f"IPOPT: {status} after {result.iterations} iterations; most violated:\n{result.diagnostic()}", result
            )
        return result

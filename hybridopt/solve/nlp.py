"""IPOPT on a built transcription: options, one solve, and diagnostics that speak in constraint-group names."""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from hybridopt.errors import HybridoptError
from hybridopt.interrupts import call_interruptibly
from hybridopt.solve.runtime import retain_freed_memory, single_threaded_blas
from hybridopt.transcription.nlp_builder import NLPBuilder, qualified_group

# What made the prototypes fast: exact Hessian, MUMPS without its (expensive, here useless) scaling and
# permutation (warm starts put them back: see WARM_START_IPOPT); tight tolerances because verify checks the physics
# to 1e-6. MUMPS's automatic ordering is kept: on the G1 running NLP the others measured 0.27 s (PORD), 0.29 s
# (METIS), 0.56 s (AMD), 8.3 s (AMF) and 22 s (QAMD) per iteration against 0.29 s for the automatic choice.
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
# Starting from a neighbouring solution and its multipliers: a small barrier parameter and small pushes off the
# bounds keep IPOPT near the given point instead of re-centring it (what a cold start must do). Not too small: the
# G1 running chain 3.0 -> 1.1 m/s from the same start (measured in SI units, before the problem was scaled) took
# 454 iterations with mu_init 1e-4, 460 with 3e-5, 648 with 1e-5 (one gait 184), 511 with 3e-4, 576 with 1e-3; the
# adaptive mu strategy failed at 1.1 m/s
WARM_START_IPOPT: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-4,
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    # MUMPS's scaling back on for warm starts only. A neighbour's solution is near a degenerate point: at the G1's
    # slow end, posture bounds bind together with their mirror images and the KKT matrix is close to singular
    # there. Unscaled, MUMPS's pivots lose accuracy and IPOPT wanders: 1.2 -> 1.1 m/s, from the same 1.2 m/s
    # solution and multipliers, hit the 250-iteration cap unscaled; it converged in 39 iterations with scaling 8
    # (row/column iterative) alone, 31 with IPOPT's defaults (permuting scaling 7 + scaling 77), 188 with 77 alone.
    # The permutation costs: the G1 library's warm gaits took 11.7 s on average with 7 + 77 and 8.1 s with 8 alone,
    # in nearly the same iterations. Cold starts keep the unscaled factorizations they were tuned with (the G1
    # 3.0 m/s cold start changes its path with any change of rounding)
    "mumps_permuting_scaling": 0,
    "mumps_scaling": 8,
}

# Starting from a stored solution without its multipliers (solve --start-from): the point is kept as it is (no
# push off the bounds) and IPOPT starts on the central path of a small barrier parameter, with bound multipliers
# μ/slack. From the shipped G1 3.0 m/s gait this converged in 8 iterations (12 since the problem is scaled); IPOPT's
# cold defaults, which re-centre the point first, took 132 (more than the cold start's full problem).
SEED_IPOPT: dict[str, Any] = {
    "mu_init": 1e-6,
    "bound_push": 1e-9,
    "bound_frac": 1e-9,
    "slack_bound_push": 1e-9,
    "slack_bound_frac": 1e-9,
    "bound_mult_init_method": "mu-based",
}
# Starting from a relaxed solution with curves fitted to it (``cold_start: relaxed``): the point is feasible except
# for the virtual constraints and sits on the bounds the relaxed optimum binds; IPOPT's default push (1e-2 of each
# bound's range) moves it off them before the first step. A smaller push keeps it there: the G1 3.0 m/s full problem,
# from the same relaxed start, took 253 iterations at the default, 202 at 1e-3, 124 at 1e-4 and 167 at 1e-6, each to
# the same optimum (809.037); without any push and with the seed's small barrier parameter it did not converge in 400
FITTED_START_IPOPT: dict[str, Any] = {"bound_push": 1e-4, "bound_frac": 1e-4}
START_OPTIONS: dict[str, dict[str, Any]] = {
    "cold": {},
    "warm": WARM_START_IPOPT,
    "seed": SEED_IPOPT,
    "fitted": FITTED_START_IPOPT,
}

# None: one Jacobian of the whole constraint vector. A number: differentiate blocks of about that many rows (whole
# groups at a node); each block's graph is small, while one Jacobian of the whole graph sweeps all of it for every
# colour. The default for a problem's NLP (the continuation's): the G1 running NLP builds in 42 s instead of 126 s,
# the standing pose's in 6 s instead of 68, and the 3.0 m/s cold start takes 170 iterations instead of 220 (same
# objective). Blocks round differently; the relaxed stage, whose path was tuned with the whole Jacobian, keeps it
# (:data:`RELAXED_JACOBIAN_BLOCK_ROWS`)
JACOBIAN_BLOCK_ROWS: int | None = 100
# with 100-row blocks the G1 relaxed stage once went to 400 iterations without converging (206 whole); today it
# converges either way (257 against 223 iterations), and the whole Jacobian stays
RELAXED_JACOBIAN_BLOCK_ROWS: int | None = None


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
    worst: list[tuple[float, str, str, str]] = field(default_factory=list)  # (violation, group, label, set)
    # of solve_time_s, the time in CasADi's function evaluations (f, g, their derivatives); the rest is IPOPT's
    # own, mostly the factorizations of the KKT system: where to look when a solve is slow
    function_time_s: float = 0.0

    @property
    def converged(self) -> bool:
        return self.status in SUCCESS

    def diagnostic(self, top: int = 5) -> str:
        rows = [
            f"  {qualified_group(family, group)} at {label}: violated by {value:.3g}"
            for value, group, label, family in self.worst[:top]
            if value > 0
        ]
        return "\n".join(rows) if rows else "  (no constraint violated; the solver stopped on its own criteria)"


class NLPSolver:
    """IPOPT for a transcription: build once, solve for many parameter values.

    The expensive part of a build is the symbolic derivatives (objective gradient, constraint Jacobian, Hessian of
    the Lagrangian); they are made once here and shared by every IPOPT instance, so a second instance with other
    options (the warm start's) costs nothing to create.
    """

    def __init__(
        self,
        nlp: NLPBuilder,
        ipopt: dict[str, Any] | None = None,
        jacobian_block_rows: int | None = JACOBIAN_BLOCK_ROWS,
    ):
        self.nlp = nlp
        self.options = {**DEFAULT_IPOPT, **(ipopt or {})}
        retain_freed_memory()  # 12% of a G1 solve was page faults on MUMPS's freed workspace (see runtime.py)
        single_threaded_blas()  # the same iterates on any machine (runtime.py)
        start = time.perf_counter()
        self._derivatives = _derivative_functions(nlp, jacobian_block_rows)
        self.solver = self._instance(self.options)
        self.build_time_s = time.perf_counter() - start
        self._instances: dict[tuple[str, int | None], ca.Function] = {("cold", None): self.solver}
        self.bounds = nlp.bounds()
        self._x_scale = nlp.x_scale()
        self._g = ca.Function("g", [nlp.problem()["x"], nlp.problem()["p"]], [nlp.problem()["g"]])

    def _instance(self, options: dict[str, Any]) -> ca.Function:
        return ca.nlpsol(
            "gait",
            "ipopt",
            self._derivatives["nlp"],
            {
                "ipopt": options,
                "print_time": False,
                "grad_f": self._derivatives["grad_f"],
                "jac_g": self._derivatives["jac_g"],
                "hess_lag": self._derivatives["hess_lag"],
            },
        )

    def _instance_for(self, kind: str, max_iter: int | None) -> ca.Function:
        key = (kind, max_iter)
        if key not in self._instances:
            options = {**self.options, **START_OPTIONS[kind]}
            self._instances[key] = self._instance(options if max_iter is None else {**options, "max_iter": max_iter})
        return self._instances[key]

    def solve(
        self,
        x0: np.ndarray,
        p: np.ndarray,
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
        raise_on_failure: bool = True,
        bounds: dict[str, np.ndarray] | None = None,
        max_iter: int | None = None,
        seed: bool = False,
        fitted: bool = False,
    ) -> SolveResult:
        """With multipliers, IPOPT starts warm (:data:`WARM_START_IPOPT` on top of this solver's options); with
        ``seed``, ``x0`` is a solution of a nearby problem without its multipliers (:data:`SEED_IPOPT`); with
        ``fitted``, a relaxed solution with curves fitted to it (:data:`FITTED_START_IPOPT`).
        ``bounds`` replaces the NLP's own (lbx, ubx, lbg, ubg) for this solve; ``max_iter`` this solver's limit."""
        bounds = self.bounds if bounds is None else bounds
        args: dict[str, Any] = {"x0": x0, "p": p, **bounds}
        kind = "seed" if seed else "fitted" if fitted else "cold"
        if lam_x0 is not None and lam_g0 is not None:
            args["lam_x0"], args["lam_g0"] = lam_x0, lam_g0
            kind = "warm"
        solver = self._instance_for(kind, max_iter)
        start = time.perf_counter()
        # a Ctrl-C or SIGTERM stops IPOPT at its next iteration and is raised here: never a failed solve to retry
        out = call_interruptibly(solver, **args)
        elapsed = time.perf_counter() - start
        stats = solver.stats()
        x = np.array(out["x"]).ravel()
        status = "NaN in solution" if not np.all(np.isfinite(x)) else stats["return_status"]
        g = np.array(self._g(x, p)).ravel()
        worst = self.nlp.violations(g, bounds["lbg"], bounds["ubg"])
        # in physical units, like the constraint rows beside it (x and its bounds are in IPOPT's)
        excess = np.maximum(np.maximum(bounds["lbx"] - x, x - bounds["ubx"]), 0) * self._x_scale
        bound_violation = float(np.max(excess))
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
            function_time_s=float(sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_"))),
        )
        if raise_on_failure and not result.converged:
            raise SolveError(
                f"IPOPT: {status} after {result.iterations} iterations; most violated:\n{result.diagnostic()}", result
            )
        return result


def _derivative_functions(nlp: NLPBuilder, block_rows: int | None) -> dict[str, ca.Function]:
    """The functions IPOPT evaluates, in the signatures casadi's nlpsol expects (upper triangle of the Hessian).

    The constraint Jacobian may be differentiated in row blocks (``block_rows``, see :data:`JACOBIAN_BLOCK_ROWS`);
    the Hessian gains nothing from blocks and is taken whole.
    """
    problem = nlp.problem()
    x, p, f, g = problem["x"], problem["p"], problem["f"], problem["g"]
    return _functions(x, p, f, g, constraint_jacobian(nlp, g, x, block_rows))


def constraint_jacobian(nlp: NLPBuilder, g: ca.SX, x: ca.SX, block_rows: int | None) -> ca.SX:
    """∂g/∂x whole (None) or differentiated in blocks of about ``block_rows`` rows, cut between recorded row ranges
    (see :data:`JACOBIAN_BLOCK_ROWS`)."""
    jacobian = None
    if block_rows is not None and g.shape[0] > 0:
        edges = [0]
        for r in nlp.rows:
            if r.offset + r.size - edges[-1] > block_rows:
                edges.append(r.offset + r.size)
        if edges[-1] != g.shape[0]:
            edges.append(g.shape[0])
        jacobian = ca.vertcat(*[ca.jacobian(g[a:b], x) for a, b in itertools.pairwise(edges)])
    return ca.jacobian(g, x) if jacobian is None else jacobian


def _functions(x: ca.SX, p: ca.SX, f: ca.SX, g: ca.SX, jacobian: ca.SX) -> dict[str, ca.Function]:
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.shape[0])
    hessian = ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0])
    return {
        "nlp": ca.Function("nlp", [x, p], [f, g], ["x", "p"], ["f", "g"]),
        "grad_f": ca.Function("nlp_grad_f", [x, p], [f, ca.gradient(f, x)], ["x", "p"], ["f", "grad_f_x"]),
        "jac_g": ca.Function("nlp_jac_g", [x, p], [g, jacobian], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function(
            "nlp_hess_l", [x, p, lam_f, lam_g], [hessian], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"]
        ),
    }

"""A small registry of decision variables, parameters, named constraint groups and named cost terms.

IPOPT sees one vector x and one vector g; people need names. Every variable block and every constraint row is
recorded with its group (e.g. ``friction[left_foot]``) and label (e.g. ``single_support[12]``), and with the
constraint set that added it (e.g. ``contact``), so a failed solve can say which constraint at which node is
violated, and a solution can be read back by name.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Protocol

import casadi as ca
import numpy as np


@dataclass
class Block:
    name: str
    offset: int
    shape: tuple[int, int]
    scale: np.ndarray | None = None  # per element (column-major): physical value = scale * NLP variable

    @property
    def size(self) -> int:
        return self.shape[0] * self.shape[1]


class Named(Protocol):
    """A handle of a variable block (``hybridopt.transcription.variables.Variable``): anything with its name."""

    @property
    def name(self) -> str: ...


@dataclass
class RowRange:
    group: str
    label: str
    offset: int
    size: int
    family: str = ""  # the constraint set that added the rows (see :meth:`NLPBuilder.constraint_set`)


@dataclass
class NLPBuilder:
    x: list[ca.SX] = field(default_factory=list)
    lbx: list[np.ndarray] = field(default_factory=list)
    ubx: list[np.ndarray] = field(default_factory=list)
    x0: list[np.ndarray] = field(default_factory=list)
    blocks: dict[str, Block] = field(default_factory=dict)
    p: list[ca.SX] = field(default_factory=list)
    param_blocks: dict[str, Block] = field(default_factory=dict)
    param_defaults: dict[str, np.ndarray | None] = field(default_factory=dict)
    g: list[ca.SX] = field(default_factory=list)
    lbg: list[np.ndarray] = field(default_factory=list)
    ubg: list[np.ndarray] = field(default_factory=list)
    rows: list[RowRange] = field(default_factory=list)
    costs: dict[str, ca.SX] = field(default_factory=dict)
    _nx: int = 0
    _ng: int = 0
    _np: int = 0
    _family: str = ""

    def variable(self, name: str, rows: int, cols: int = 1, lb=-np.inf, ub=np.inf, scale=1.0) -> ca.SX:
        """A rows×cols block of decision variables; bounds broadcast to the block (column-major, like CasADi).

        ``scale`` (a number or one per row) is the variable's typical magnitude in physical units: IPOPT sees the
        physical value divided by it, so that forces of hundreds of newtons and durations of tenths of seconds
        reach it as numbers of order one. The returned expression, bounds, :meth:`set_initial` and :meth:`value`
        are all in physical units."""
        if name in self.blocks:
            raise KeyError(f"variable {name!r} defined twice")

        def per_element(value) -> np.ndarray:
            column = np.asarray(value, float).reshape(-1, 1) if np.ndim(value) else value
            return np.broadcast_to(column, (rows, cols)).ravel(order="F")

        sym = ca.SX.sym(name, rows, cols)
        size = rows * cols
        scales = per_element(scale)
        if not np.all(np.isfinite(scales) & (scales > 0)):
            raise ValueError(f"variable {name!r}: scales must be positive and finite, got {scale!r}")
        unscaled = bool(np.all(scales == 1.0))
        self.blocks[name] = Block(name, self._nx, (rows, cols), None if unscaled else scales.copy())
        self.x.append(ca.vec(sym))
        self.lbx.append(per_element(lb) / scales)
        self.ubx.append(per_element(ub) / scales)
        self.x0.append(np.zeros(size))
        self._nx += size
        if unscaled:
            return sym
        return sym * ca.DM(scales.reshape((rows, cols), order="F"))

    def parameter(self, name: str, size: int = 1, default: float | None = None) -> ca.SX:
        """A parameter of the NLP (fixed during a solve); one without a default must be given to every solve."""
        if name in self.param_blocks:
            raise KeyError(f"parameter {name!r} defined twice")
        sym = ca.SX.sym(name, size)
        self.param_blocks[name] = Block(name, self._np, (size, 1))
        self.param_defaults[name] = None if default is None else np.full(size, float(default))
        self.p.append(sym)
        self._np += size
        return sym

    def parameter_vector(self, **values) -> np.ndarray:
        """The p of a solve: the given parameters by name, every other one at its default."""
        unknown = set(values) - set(self.param_blocks)
        if unknown:
            raise KeyError(f"unknown parameters {sorted(unknown)} (have {sorted(self.param_blocks)[:5]}...)")
        p = np.zeros(self._np)
        for name, block in self.param_blocks.items():
            value = values.get(name, self.param_defaults[name])
            if value is None:
                raise ValueError(f"parameter {name!r} has no default: give it")
            p[block.offset : block.offset + block.size] = np.broadcast_to(np.asarray(value, float).ravel(), block.size)
        return p

    def constrain(self, group: str, label: str, expr: ca.SX, lb=0.0, ub=0.0) -> None:
        """lb ≤ expr ≤ ub, recorded under ``group`` at ``label``."""
        expr = ca.vec(expr)
        n = expr.shape[0]
        if n == 0:
            return
        self.g.append(expr)
        self.lbg.append(np.broadcast_to(np.asarray(lb, float), (n,)).copy())
        self.ubg.append(np.broadcast_to(np.asarray(ub, float), (n,)).copy())
        self.rows.append(RowRange(group, label, self._ng, n, self._family))
        self._ng += n

    @contextmanager
    def constraint_set(self, name: str) -> Iterator[None]:
        """Rows constrained inside this block are recorded as added by the constraint set ``name``."""
        outer, self._family = self._family, name
        try:
            yield
        finally:
            self._family = outer

    def minimize(self, name: str, expr: ca.SX) -> None:
        self.costs[name] = self.costs.get(name, 0) + expr

    # ------------------------------------------------------------------------------------ assembled
    @property
    def n_variables(self) -> int:
        return self._nx

    @property
    def n_constraints(self) -> int:
        return self._ng

    def problem(self) -> dict[str, ca.SX]:
        objective = sum(self.costs.values()) if self.costs else ca.SX(0)
        return {"x": ca.vertcat(*self.x), "p": ca.vertcat(*self.p), "f": objective, "g": ca.vertcat(*self.g)}

    def x_scale(self) -> np.ndarray:
        """Per element of the NLP vector: physical value = x_scale * x (ones where a block is unscaled)."""
        scale = np.ones(self._nx)
        for block in self.blocks.values():
            if block.scale is not None:
                scale[block.offset : block.offset + block.size] = block.scale
        return scale

    def bounds(self) -> dict[str, np.ndarray]:
        """Bounds in IPOPT's units: lbx and ubx of a scaled block are its physical bounds divided by the scale
        (like x, the solver's multipliers and every vector handed to IPOPT); g is physical."""
        return {
            "lbx": np.concatenate(self.lbx),
            "ubx": np.concatenate(self.ubx),
            "lbg": np.concatenate(self.lbg),
            "ubg": np.concatenate(self.ubg),
        }

    def initial_guess(self) -> np.ndarray:
        return np.concatenate(self.x0)

    def set_initial(self, x0: np.ndarray, var: Named | str, value) -> None:
        """Block ``var`` (a handle, or its name) of ``x0`` set to ``value``, given in physical units."""
        block = self.blocks[_name(var)]
        arr = np.asarray(value, float)
        if arr.size == block.size:
            arr = arr.reshape(block.shape, order="F")
        values = np.broadcast_to(arr, block.shape).ravel(order="F")
        x0[block.offset : block.offset + block.size] = values if block.scale is None else values / block.scale

    def value(self, x: np.ndarray, var: Named | str) -> np.ndarray:
        """Block ``var`` (a handle, or its name) of the NLP vector ``x``, in physical units."""
        block = self.blocks[_name(var)]
        values = np.asarray(x[block.offset : block.offset + block.size])
        return (values if block.scale is None else values * block.scale).reshape(block.shape, order="F")

    def violations(self, g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> list[tuple[float, str, str, str]]:
        """(violation, group, label, constraint set) per recorded row range, largest first."""
        excess = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
        out = [(float(excess[r.offset : r.offset + r.size].max()), r.group, r.label, r.family) for r in self.rows]
        return sorted(out, key=lambda item: -item[0])


def qualified_group(family: str, group: str) -> str:
    """``family/group`` (e.g. ``contact/friction[left_foot]``), or the group alone where it already says it."""
    return group if not family or group.split("[")[0] == family else f"{family}/{group}"


def _name(var: Named | str) -> str:
    return var if isinstance(var, str) else var.name

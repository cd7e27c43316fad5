"""The gait library evaluated in torch, batched over environments: desired outputs and rates per env.

Each environment runs a gait clock ``phase`` ∈ [0, 1) over one full gait (two steps, the period of the phase
observation). The first half is the stored left-stance step, the second its mirror image (right stance). Within
a step, time t = step_phase · step_duration picks the domain (single support / flight) and the domain phase
s exactly as ``hybridopt.gaitlib.Gait.desired`` does; the test suite holds the two equal.

Lateral and yaw commands bend the references the way the paper describes (stance/swing foot placement and
orientation, COM), in the stance frame: over a step of duration T at elapsed time τ the COM and pelvis
translate by v_y τ and turn by ω_z τ, the swing foot moves from -v_y T to +v_y T and turns from -ω_z T to
+ω_z T (the previous step's displacement, in the new stance frame, to the next one), the stance foot stays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from hybridopt.gaitlib import GaitLibrary
from rl_consumer.outputs import OutputLayout


@dataclass
class Reference:
    """Desired outputs of every environment at one instant."""

    y: torch.Tensor  # [N, n_out]
    ydot: torch.Tensor  # [N, n_out] time derivatives
    right: torch.Tensor  # [N] bool: right-stance step (mirrored)
    in_flight: torch.Tensor  # [N] bool: the reference is in a domain without contacts
    step_time: torch.Tensor  # [N] s since the step started
    step_duration: torch.Tensor  # [N] s


@dataclass
class GaitSelection:
    """Which stored gait(s) each env follows: y = (1 - w) gait[lo] + w gait[hi] (nearest: lo = hi, w = 0)."""

    lo: torch.Tensor  # [N] long
    hi: torch.Tensor
    w: torch.Tensor  # [N]
    durations: torch.Tensor  # [N, n_domains] s
    step_duration: torch.Tensor  # [N] s
    ends: torch.Tensor  # [N, n_domains] s: when each domain ends


class TorchGaitLibrary:
    """Bézier coefficients and domain durations of all gaits as tensors, plus the standing pose."""

    def __init__(
        self,
        library: GaitLibrary,
        flight_domains: list[bool],
        layout: OutputLayout,
        standing_outputs: np.ndarray,
        interpolate: bool = False,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        gaits = [library.gait(n) for n in library.names]
        shapes = {np.shape(g.bezier) for g in gaits}
        if len(shapes) != 1:
            raise ValueError(f"gaits have different Bézier shapes {shapes}: cannot batch them")
        self.dtype = dtype
        self.interpolate = interpolate and len(gaits) > 1
        self.speeds = torch.tensor(library.speeds, dtype=dtype)
        self.bezier = torch.tensor(np.stack([g.bezier for g in gaits]), dtype=dtype)  # [G, nd, n, M+1]
        self.durations = torch.tensor(np.stack([g.domain_durations for g in gaits]), dtype=dtype)  # [G, nd]
        self.flight = torch.tensor(flight_domains, dtype=torch.bool)
        self.sign = layout.mirror_sign.to(dtype)
        self.layout = layout
        degree = self.bezier.shape[-1] - 1
        self._powers = torch.arange(degree + 1, dtype=dtype)
        # Bernstein → monomial: B_k(s) = Σ_j C(M,k) C(M-k,j-k) (-1)^(j-k) s^j, so y(s) = Σ_j a_j s^j with a = c @ T
        T = np.zeros((degree + 1, degree + 1))
        for k in range(degree + 1):
            for j in range(k, degree + 1):
                T[k, j] = math.comb(degree, k) * math.comb(degree - k, j - k) * (-1) ** (j - k)
        monomial = self.bezier @ torch.tensor(T, dtype=dtype)  # [G, nd, n, M+1]
        derivative = torch.zeros_like(monomial)
        derivative[..., :-1] = monomial[..., 1:] * self._powers[1:]  # d/ds in the same powers of s
        # value and slope coefficients side by side: one gather and one product per evaluation serve both
        self.coefficients = torch.stack((monomial, derivative), dim=-2)  # [G, nd, n, 2, M+1]
        # one row per (gait, domain): a row gather (index_select) costs a fraction of a two-index gather; powers
        # of s first, outputs last, so that compiled code loads each power's coefficients as contiguous vectors
        rows = self.coefficients.reshape(-1, 2 * self.coefficients.shape[2], degree + 1)
        self._rows = rows.transpose(1, 2).contiguous()  # [G nd, M+1, 2n]
        self._n_domains = self.coefficients.shape[1]
        standing = library.standing
        if standing is not None:  # a stored standing pose: its (first domain's) curve at s = 0
            self.standing_y = torch.tensor(np.asarray(standing.bezier)[0, :, 0], dtype=dtype)
        else:  # the outputs of the default pose
            self.standing_y = torch.tensor(standing_outputs, dtype=dtype)

    # ---------------------------------------------------------------------------------- gait selection
    def select(self, speed: torch.Tensor) -> GaitSelection:
        """Nearest gait per env (ties to the slower, as GaitLibrary.nearest) or the two neighbours to
        interpolate (speeds clamped to the library's range)."""
        v = speed.to(self.dtype)
        if not self.interpolate:
            i = torch.argmin(torch.abs(self.speeds[None, :] - v[:, None]), dim=1)
            durations = self.durations[i]
            return GaitSelection(i, i, torch.zeros_like(v), durations, durations.sum(1), torch.cumsum(durations, 1))
        v = v.clamp(self.speeds[0], self.speeds[-1])
        i = (torch.searchsorted(self.speeds, v, right=True) - 1).clamp(0, len(self.speeds) - 2)
        w = (v - self.speeds[i]) / (self.speeds[i + 1] - self.speeds[i])
        durations = torch.lerp(self.durations[i], self.durations[i + 1], w[:, None])
        return GaitSelection(i, i + 1, w, durations, durations.sum(1), torch.cumsum(durations, 1))

    # ---------------------------------------------------------------------------------- evaluation
    def step_desired(
        self, speed: torch.Tensor | GaitSelection, step_phase: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Desired y, ẏ [N, n_out] of the stored (left-stance) step and the domain index [N], at step phases in
        [0, 1] (wrapped like Gait.domain_phase); equals ``GaitLibrary.nearest/interpolate(v).desired(phase)``."""
        sel = speed if isinstance(speed, GaitSelection) else self.select(speed)
        p = step_phase.to(self.dtype)
        return self._desired(sel, torch.where((p < 0) | (p > 1), torch.remainder(p, 1.0), p))

    def _desired(self, sel: GaitSelection, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`step_desired` at step phases already in [0, 1]."""
        t = p * sel.step_duration
        # the domains that ended by t (searchsorted on the few sorted ends, as a comparison that compiles into
        # the kernels around it)
        dom = (sel.ends <= t[:, None]).sum(1, keepdim=True).clamp(max=sel.ends.shape[1] - 1)  # [N, 1]
        T = sel.durations.gather(1, dom).squeeze(1)
        s = ((t - sel.ends.gather(1, dom).squeeze(1) + T) / T).clamp(0.0, 1.0)
        dom = dom.squeeze(1)
        c = self._rows.index_select(0, sel.lo * self._n_domains + dom)  # [N, M+1, 2n]; values: [N, n, (y, dy/ds)]
        if self.interpolate:
            c = torch.lerp(c, self._rows.index_select(0, sel.hi * self._n_domains + dom), sel.w[:, None, None])
        powers = [torch.ones_like(s)]
        for _ in range(c.shape[1] - 1):  # s^j by products: a compiled pow would run per output and power
            powers.append(powers[-1] * s)
        values = (c * torch.stack(powers, dim=1)[:, :, None]).sum(1).view(len(s), c.shape[2] // 2, 2)
        return values[..., 0], values[..., 1] / T[:, None], dom

    def evaluate(
        self,
        speed: torch.Tensor | GaitSelection,
        phase: torch.Tensor,
        standing: torch.Tensor,
        vy: torch.Tensor | None = None,
        wz: torch.Tensor | None = None,
    ) -> Reference:
        """The reference of every env at gait phase `phase` [N] ∈ [0, 1): left step, then mirrored right step;
        standing envs [N] (bool) get the standing pose. Optional lateral/yaw commands bend the references."""
        sel = speed if isinstance(speed, GaitSelection) else self.select(speed)
        p = phase.to(self.dtype)
        second = p >= 0.5
        right = second & ~standing
        step_phase = torch.where(second, 2 * p - 1, 2 * p)  # in [0, 1) for phases in [0, 1)
        y, yd, dom = self._desired(sel, step_phase)
        sign = torch.where(right[:, None], self.sign, 1.0)
        y, yd = y * sign, yd * sign
        tau = step_phase * sel.step_duration
        if vy is not None and wz is not None:  # zero commands bend nothing
            y, yd = bend_for_commands(self.layout, y, yd, tau, sel.step_duration, vy.to(self.dtype), wz.to(self.dtype))
        stand = standing[:, None]
        y, yd = torch.where(stand, self.standing_y, y), torch.where(stand, 0.0, yd)
        return Reference(y, yd, right, self.flight[dom] & ~standing, tau, sel.step_duration)


def bend_for_commands(
    layout: OutputLayout,
    y: torch.Tensor,
    yd: torch.Tensor,
    tau: torch.Tensor,
    T: torch.Tensor,
    vy: torch.Tensor,
    wz: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """References adjusted for lateral velocity `vy` and yaw rate `wz` (stance frame), see the module text.

    Body and swing foot differ only in their angle, shift and rates (columns 0 and 1 below), so all pairs turn in
    one batched rotation."""
    swing_time = 2 * tau - T
    psi = torch.stack((wz * tau, wz * swing_time), dim=1)  # [N, group]
    dpsi = torch.stack((wz, 2 * wz), dim=1)
    lateral = torch.stack((vy * tau, vy * swing_time), dim=1)
    dlateral = torch.stack((vy, 2 * vy), dim=1)
    y, yd = y.clone(), yd.clone()
    ix, iy, group = layout.turned_pairs
    if len(ix):
        c, s, rate = torch.cos(psi)[:, group], torch.sin(psi)[:, group], dpsi[:, group]
        x0, y0, xd0, yd0 = y.index_select(1, ix), y.index_select(1, iy), yd.index_select(1, ix), yd.index_select(1, iy)
        x_rot, y_rot = c * x0 - s * y0, s * x0 + c * y0
        y[:, ix], y[:, iy] = x_rot, y_rot + lateral[:, group]
        yd[:, ix] = c * xd0 - s * yd0 - rate * y_rot
        yd[:, iy] = s * xd0 + c * yd0 + rate * x_rot + dlateral[:, group]
    yaws, yaw_group = layout.turned_yaws
    if len(yaws):
        y[:, yaws] += psi[:, yaw_group]
        yd[:, yaws] += dpsi[:, yaw_group]
    return y, yd

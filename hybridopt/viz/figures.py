"""Figures of a gait and of a library, built on ``matplotlib.figure.Figure`` (no pyplot, so no display is needed
and a notebook shows them with ``display(fig)``).

``gait_figure``: every virtual-constraint output as stored at the nodes (markers) against its Bézier curve, drawn
per domain in that domain's own phase; joint torques as a fraction of their limits; normal contact force and the
friction margin of each held contact; domains shaded (single support, flight, double support). ``library_figure``:
how step length, domain durations, flight time, peak torque, cost, solve time and the landing (the touchdown speed
of the landing foot, the COM speed the impact takes, the peak normal force) vary with speed. Each line
carries a ``gid`` (``nodes:<output>``, ``bezier:<output>:<domain>``, ...) so tests can read back what was plotted.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pinocchio as pin
from matplotlib.axes import Axes
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from hybridopt.bezier import bezier_eval
from hybridopt.gaitlib import Gait
from hybridopt.landing import landings, peak_normal_force_bw
from hybridopt.viz.context import LibraryContext

DOMAIN_COLORS = {0: "#f6d8ae", 1: "#d6e6f5", 2: "#d8efd3"}  # by number of held contacts: flight, single, double
DOMAIN_KINDS = {0: "flight", 1: "single support", 2: "double support"}
UNITS = {"joint": "rad", "frame_rpy": "rad", "com": "m", "frame_position": "m"}
SAMPLES = 60  # Bézier samples per domain


def domain_starts(gait: Gait) -> np.ndarray:
    """Step phases at which each domain starts, plus 1.0 at the end [n_d + 1]."""
    ends = np.cumsum(np.asarray(gait.data.domain_durations, dtype=float)) / gait.data.step_duration
    return np.concatenate([[0.0], ends[:-1], [1.0]])


def _shade(ax: Axes, ctx: LibraryContext, gait: Gait) -> None:
    starts = domain_starts(gait)
    for d in range(len(gait.data.domains)):
        color = DOMAIN_COLORS.get(min(len(ctx.held(d)), 2))
        ax.axvspan(starts[d], starts[d + 1], color=color, alpha=0.6, lw=0, zorder=0)
    ax.set_xlim(0.0, 1.0)
    ax.grid(alpha=0.3)


def _domain_legend(ctx: LibraryContext, gait: Gait) -> list[Patch]:
    kinds = sorted({min(len(ctx.held(d)), 2) for d in range(len(gait.data.domains))}, reverse=True)
    return [Patch(color=DOMAIN_COLORS[k], alpha=0.6, label=DOMAIN_KINDS[k]) for k in kinds]


def plot_outputs(axes: Iterable[Axes], ctx: LibraryContext, gait: Gait) -> None:
    """One axis per output: node values (markers, gid ``nodes:<name>``) and the Bézier curve of each domain over
    its phase (gid ``bezier:<name>:<d>``), both against the step phase."""
    g = gait.data
    header = ctx.library.header
    starts = domain_starts(gait)
    for i, (ax, name, kind) in enumerate(zip(axes, header.output_names, header.output_kinds, strict=False)):
        _shade(ax, ctx, gait)
        for d in range(len(g.domains)):
            s = np.linspace(0.0, 1.0, SAMPLES)
            phase = starts[d] + s * (starts[d + 1] - starts[d])
            y = bezier_eval(g.bezier[d], s)[:, i]
            ax.plot(phase, y, color="C0", lw=1.5, gid=f"bezier:{name}:{d}", label="Bézier" if d == 0 else None)
        if g.outputs is not None:
            ax.plot(g.t / g.step_duration, g.outputs[:, i], "o", ms=3, color="C3", gid=f"nodes:{name}", label="nodes")
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(UNITS.get(kind, ""), fontsize=8)


def plot_torques(ax: Axes, ctx: LibraryContext, gait: Gait) -> None:
    """τ / τ_max of every actuated joint (gid ``tau:<joint>``) with the limits ±1."""
    g = gait.data
    _shade(ax, ctx, gait)
    ratio = g.tau / ctx.robot.effort_limit
    names = ctx.library.header.joint_names
    for k, joint in enumerate(names):
        ax.plot(g.t / g.step_duration, ratio[:, k], lw=1, gid=f"tau:{joint}", label=joint if len(names) <= 8 else None)
    ax.axhline(1.0, color="k", ls="--", lw=0.8)
    ax.axhline(-1.0, color="k", ls="--", lw=0.8)
    peak = np.unravel_index(np.argmax(np.abs(ratio)), ratio.shape)
    ax.set_title(f"torque / limit (peak {100 * abs(ratio[peak]):.0f}% {names[peak[1]]})", fontsize=9)
    if len(names) <= 8:
        ax.legend(fontsize=6, loc="lower left")


def friction_margins(ctx: LibraryContext, gait: Gait) -> tuple[np.ndarray, np.ndarray]:
    """(normal force [N, nc], friction margin [N, nc]) in each contact's frame; NaN where it is not held.

    The margin is μ f_n − |f_t| (the cone) or the smallest μ f_n − |f_x|, μ f_n − |f_y| (the pyramid, as the
    problem's friction model says): negative means slipping. A point contact's force is world-aligned and the
    ground is level, so its normal is z; a patch's wrench is rotated into the sole frame first."""
    g, robot = gait.data, ctx.robot
    mu, pyramid, planar = robot.spec.friction, ctx.problem.friction_model == "pyramid", robot.spec.plane == "xz"
    n, nc = len(g.t), len(g.contact_names)
    normal, margin = np.full((n, nc), np.nan), np.full((n, nc), np.nan)
    data = robot.model.createData()
    for k in range(n):
        held = ctx.held(int(g.domain_index[k]))
        pin.framesForwardKinematics(robot.model, data, g.q[k])
        for j, name in enumerate(g.contact_names):
            if name not in held:
                continue
            contact = robot.contact(name)
            f = g.contact_wrench[k, j, :3]
            if contact.spec.kind == "patch":
                f = data.oMf[contact.frame_id].rotation.T @ f
            tangential = [abs(f[0])] if planar else [abs(f[0]), abs(f[1])]
            normal[k, j] = f[2]
            margin[k, j] = min(mu * f[2] - t for t in tangential) if pyramid else mu * f[2] - math.hypot(*tangential)
    return normal, margin


def plot_contacts(ax_force: Axes, ax_margin: Axes, ctx: LibraryContext, gait: Gait) -> None:
    """Normal force (gid ``normal:<contact>``) and friction margin (gid ``margin:<contact>``) of held contacts."""
    g = gait.data
    normal, margin = friction_margins(ctx, gait)
    phase = g.t / g.step_duration
    for ax in (ax_force, ax_margin):
        _shade(ax, ctx, gait)
    for j, name in enumerate(g.contact_names):
        ax_force.plot(phase, normal[:, j], lw=1.2, color=f"C{j}", gid=f"normal:{name}", label=name)
        ax_margin.plot(phase, margin[:, j], lw=1.2, color=f"C{j}", gid=f"margin:{name}", label=name)
    ax_force.set_title("normal contact force", fontsize=9)
    ax_force.set_ylabel("N", fontsize=8)
    ax_force.legend(fontsize=6)
    ax_margin.axhline(0.0, color="k", ls="--", lw=0.8)
    low = np.nanmin(margin) if np.any(np.isfinite(margin)) else float("nan")
    ax_margin.set_title(
        f"friction margin ({ctx.problem.friction_model}, μ {ctx.robot.spec.friction}; min {low:.1f} N)", fontsize=9
    )
    ax_margin.set_ylabel("N", fontsize=8)


def gait_figure(ctx: LibraryContext, gait: Gait, ncols: int = 4) -> Figure:
    """The whole gait on one figure: outputs, torques, contact force and friction margin over the step phase."""
    n_out = len(ctx.library.header.output_names)
    n_panels = n_out + 3
    ncols = min(ncols, n_panels)
    nrows = math.ceil(n_panels / ncols)
    fig = Figure(figsize=(3.3 * ncols, 2.4 * nrows + 0.6), layout="constrained")
    axes = list(fig.subplots(nrows, ncols, squeeze=False).ravel())
    plot_outputs(axes[:n_out], ctx, gait)
    plot_torques(axes[n_out], ctx, gait)
    plot_contacts(axes[n_out + 1], axes[n_out + 2], ctx, gait)
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    for ax in axes[max(0, n_panels - ncols) : n_panels]:
        ax.set_xlabel("step phase", fontsize=8)
    for ax in axes[:n_panels]:
        ax.tick_params(labelsize=7)
    handles = [*axes[0].get_legend_handles_labels()[0], *_domain_legend(ctx, gait)]
    fig.legend(handles=handles, loc="outside upper right", ncols=len(handles), fontsize=8)
    g = gait.data
    durations = ", ".join(f"{d} {T:.3f} s" for d, T in zip(g.domains, g.domain_durations, strict=True))
    fig.suptitle(
        f"{ctx.library.header.robot} {gait.name}: {g.speed:.2f} m/s, step {g.step_length:.3f} m in "
        f"{g.step_duration:.3f} s ({durations})",
        fontsize=10,
        x=0.02,
        ha="left",
    )
    return fig


def library_rows(ctx: LibraryContext) -> dict[str, np.ndarray]:
    """Per gait (sorted by speed): speed, step length and duration, each domain's duration, flight time, peak
    torque ratio, objective, solve time and iterations."""
    lib = ctx.library
    gaits = [lib.gait(n).data for n in lib.names]
    flight = [d for d in range(len(gaits[0].domains)) if not ctx.held(d)]
    rows: dict[str, np.ndarray] = {
        "speed": lib.speeds,
        "step_length": np.array([g.step_length for g in gaits]),
        "step_duration": np.array([g.step_duration for g in gaits]),
        "flight_time": np.array([sum(g.domain_durations[d] for d in flight) for g in gaits]),
        "peak_torque_ratio": np.array([np.max(np.abs(g.tau) / ctx.robot.effort_limit) for g in gaits]),
        "objective": np.array([g.objective for g in gaits]),
        "solve_time_s": np.array([g.solve_time_s for g in gaits]),
        "iterations": np.array([g.iterations for g in gaits], dtype=float),
    }
    for d, name in enumerate(gaits[0].domains):
        rows[f"T_{name}"] = np.array([g.domain_durations[d] for g in gaits])
    arrivals = [landings(ctx.robot, ctx.problem, g) for g in gaits]
    if all(arrivals):
        rows["touchdown_speed"] = np.array([max(a.speed for a in arrival) for arrival in arrivals])
        rows["impact_com_dv"] = np.array([max(a.com_speed_lost for a in arrival) for arrival in arrivals])
    rows["peak_force_bw"] = np.array([peak_normal_force_bw(ctx.robot, g) for g in gaits])
    return rows


def library_figure(ctx: LibraryContext) -> Figure:
    """Nine panels against speed: the gait's shape, its effort and solve, and how it lands; every line's gid is its
    key in :func:`library_rows`."""
    rows = library_rows(ctx)
    v = rows["speed"]
    fig = Figure(figsize=(12, 9), layout="constrained")
    ax = fig.subplots(3, 3).ravel()

    def line(a: Axes, key: str, label: str | None = None, style: str = "o-") -> None:
        a.plot(v, rows[key], style, ms=4, gid=key, label=label)

    line(ax[0], "step_length")
    ax[0].set_title("step length [m]")
    for key in [k for k in rows if k.startswith("T_")]:
        line(ax[1], key, label=key[2:])
    line(ax[1], "step_duration", label="step", style="s--")
    ax[1].set_title("domain durations [s]")
    ax[1].legend(fontsize=8)
    line(ax[2], "flight_time")
    ax[2].set_title("flight time [s]")
    line(ax[3], "peak_torque_ratio")
    ax[3].axhline(1.0, color="k", ls="--", lw=0.8)
    ax[3].set_title("peak torque / limit")
    line(ax[4], "objective")
    ax[4].set_title("cost (objective)")
    line(ax[5], "solve_time_s", label="solve time [s]")
    ax[5].set_title("solve time [s] (iterations right)")
    twin = ax[5].twinx()
    twin.plot(v, rows["iterations"], "x:", color="C1", gid="iterations")
    spec = ctx.problem.touchdown
    if "touchdown_speed" in rows:
        line(ax[6], "touchdown_speed")
        if spec.max_horizontal_speed is not None and spec.vertical_speed is not None:
            bound = float(np.hypot(spec.max_horizontal_speed, max(abs(b) for b in spec.vertical_speed)))
            ax[6].axhline(bound, color="k", ls="--", lw=0.8, label="bound")
        ax[6].set_title("landing foot's fastest point at touchdown [m/s]")
        line(ax[7], "impact_com_dv")
        ax[7].set_title("COM speed lost in the impact [m/s]")
        for a in ax[6:8]:  # from zero: a bound that binds would otherwise show as noise about its value
            a.set_ylim(0.0, 1.25 * max(a.get_ylim()[1], 1e-3))
    else:
        ax[6].set_visible(False)
        ax[7].set_visible(False)
    line(ax[8], "peak_force_bw")
    ax[8].set_title("peak normal force [body weights]")
    for a in ax:
        a.set_xlabel("speed [m/s]")
        a.grid(alpha=0.3)
    fig.suptitle(f"{ctx.library.header.robot}: {ctx.path.name}, {len(v)} gaits", fontsize=11)
    return fig


def save_figures(figures: dict[str, Figure], output: str | Path, dpi: int = 100) -> list[Path]:
    """Write figures: one PDF with a page each, or PNGs (``OUT.png`` for one figure, ``OUT_<name>.png`` each for
    several). Returns the paths written."""
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    if output.suffix.lower() == ".pdf":
        with PdfPages(output) as pdf:
            for fig in figures.values():
                pdf.savefig(fig)
        return [output]
    if output.suffix.lower() != ".png":
        raise ValueError(f"{output}: write .png or .pdf")
    if len(figures) == 1:
        next(iter(figures.values())).savefig(output, dpi=dpi)
        return [output]
    paths = []
    for name, fig in figures.items():
        path = output.with_name(f"{output.stem}_{name}{output.suffix}")
        fig.savefig(path, dpi=dpi)
        paths.append(path)
    return paths

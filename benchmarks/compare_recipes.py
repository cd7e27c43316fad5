"""Compare training runs made on one wall-clock budget: one table row and one curve per run.

    python benchmarks/compare_recipes.py RUN_DIR [RUN_DIR ...] [--labels A B ...] [-o recipes.png]

Each RUN_DIR is a ``benchmarks/train_cpu.py`` (or ``train.py``) run; its tensorboard log gives, at the last
iteration, the mean episode length (policy steps of 0.02 s), mean V, the forward-velocity error and the policy's
std, and its config.json the steps collected. The PNG puts the runs' curves side by side against the steps
collected, which is what a CPU budget buys.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from rl_consumer.config import load_run_config
from rl_consumer.curves import curves, training_seconds

PANELS = [
    ("Training/mean_episode_length", "mean episode length [policy steps]"),
    ("Metrics/vx_error", "|v_x − v_cmd| [m/s]"),
    ("Metrics/V", "mean V"),
    ("Model/mean_policy_std", "policy std"),
]


def _value_at(steps: list[int], values: list[float], iteration: int, window: int = 10) -> float:
    """The mean of the last ``window`` logged values up to ``iteration`` (single iterations are noisy)."""
    kept = [v for s, v in zip(steps, values, strict=True) if s <= iteration][-window:]
    return sum(kept) / len(kept) if kept else float("nan")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--labels", nargs="+", default=None)
    p.add_argument("-o", "--out", type=Path, default=Path("recipes.png"))
    p.add_argument("--at-steps", type=float, default=None, metavar="N",
                   help="read each run at the iteration where it had collected N policy steps (default: its last), "
                        "so runs that shared a loaded machine unequally compare at equal samples")  # fmt: skip
    a = p.parse_args()
    labels = a.labels or [run.name for run in a.runs]
    if len(labels) != len(a.runs):
        p.error(f"{len(labels)} labels for {len(a.runs)} runs")
    fig, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.4), squeeze=False)
    print(f"{'run':<44} {'steps':>8} {'minutes':>7} {'ep len':>7} {'V':>7} {'vx err':>7} {'std':>6}")
    for run, label in zip(a.runs, labels, strict=True):
        cfg = load_run_config(run)
        data = curves(run)
        per_iteration = cfg.num_steps_per_env * cfg.env.num_envs
        final = data["Training/mean_episode_length"][0][-1]
        at = final if a.at_steps is None else min(final, int(a.at_steps // per_iteration))
        last = {tag: _value_at(*data[tag], at) for tag, _ in PANELS if tag in data}
        iterations = at + 1
        print(f"{label:<44} {iterations * per_iteration / 1e6:7.2f}M {training_seconds(run) / 60:7.1f} "
              f"{last.get(PANELS[0][0], float('nan')):7.1f} {last.get('Metrics/V', float('nan')):7.1f} "
              f"{last.get('Metrics/vx_error', float('nan')):7.3f} "
              f"{last.get('Model/mean_policy_std', float('nan')):6.3f}")  # fmt: skip
        for ax, (tag, title) in zip(axes[0], PANELS, strict=True):
            if tag in data:
                steps, values = data[tag]
                ax.plot([s * per_iteration / 1e6 for s in steps], values, lw=1.1, label=label)
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("policy steps [M]", fontsize=8)
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()

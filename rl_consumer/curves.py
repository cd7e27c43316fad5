"""Learning curves of a run, read back from its tensorboard log (every sitting of a resumed run), as one PNG.

Beside the curves, the wall time the run has trained for: the sum of the gaps between consecutive logged
iterations, leaving out the pauses between sittings, so a run resumed over days reports its compute, not its
calendar.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

PAUSE_S = 120.0  # a gap between two logged iterations longer than this is a pause between sittings


def _accumulator(log_dir: Path) -> EventAccumulator:
    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return acc


def curves(log_dir: Path) -> dict[str, tuple[list[int], list[float]]]:
    acc = _accumulator(log_dir)
    out = {}
    for tag in acc.Tags()["scalars"]:
        events = acc.Scalars(tag)
        out[tag] = ([e.step for e in events], [e.value for e in events])
    return out


def plot(data: dict[str, tuple[list[int], list[float]]], path: Path, title: str) -> list[str]:
    wanted = ["Training/mean_reward", "Training/mean_episode_length", "Train/mean_reward", "Train/mean_episode_length"]
    wanted += sorted(t for t in data if t.startswith("Reward/"))
    wanted += [t for t in ("Metrics/V", "Metrics/vx_error", "Termination/fall", "Model/mean_policy_std",
                           "Optimizer/learning_rate", "Policy/mean_std") if t in data]  # fmt: skip
    tags = [t for t in wanted if t in data]
    cols = 4
    rows = math.ceil(len(tags) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.6 * rows), squeeze=False)
    for ax, tag in zip(axes.flat, tags, strict=False):
        steps, values = data[tag]
        ax.plot(steps, values, lw=1.2)
        ax.set_title(tag, fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(tags) :]:
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.supxlabel("iteration", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return tags


def training_seconds(log_dir: Path, tag: str = "Training/mean_reward") -> float:
    """Seconds spent training: the gaps between consecutive iterations of ``tag``, pauses between sittings left
    out (:data:`PAUSE_S`)."""
    acc = _accumulator(log_dir)
    if tag not in acc.Tags()["scalars"]:
        tag = next(iter(acc.Tags()["scalars"]))
    times = sorted(e.wall_time for e in acc.Scalars(tag))
    gaps = [b - a for a, b in itertools.pairwise(times)]
    return float(sum(g for g in gaps if g < PAUSE_S))

"""Starting a residual policy on the reference: its mean action zero for every observation.

A freshly initialized MLP outputs actions of order 0.1–1 that depend on the observation. Around the default pose
that is noise like any other; around a reference (residual actions) it is a bias that knocks the robot off the
gait before PPO has learned anything, and the first hundreds of updates go into unlearning it. With the output
layer's weights and bias at zero the policy starts as exactly the reference played through the PD loop (a = 0),
while the hidden layers keep their random features, so gradients still reach every weight.
"""

from __future__ import annotations

import torch


def zero_output_layer(actor: torch.nn.Module) -> torch.nn.Linear:
    """Zero the last ``nn.Linear`` of ``actor`` (its mean head); returns that layer."""
    linears = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)]
    if not linears:
        raise ValueError(f"{type(actor).__name__} has no linear layer to zero")
    last = linears[-1]
    with torch.no_grad():
        last.weight.zero_()
        if last.bias is not None:
            last.bias.zero_()
    return last

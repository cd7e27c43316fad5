"""Per-environment countdowns (command resampling, velocity pushes) that cost one Python float per step.

Each countdown expires every few seconds per environment, so most policy steps have nothing due; counting down a
batch array every step would cost a few array operations each (tens of µs right after a physics step, whose work
has evicted the code from the caches). The elapsed time is kept as one float instead and taken off the array
only when the earliest environment is due, or before the array is read or rewritten.
"""

from __future__ import annotations

import numpy as np
import torch

Array = np.ndarray | torch.Tensor


class Countdown:
    """The seconds each environment has left (`left`, updated in place, shared with its owner)."""

    def __init__(self, left: Array) -> None:
        self.left = left
        self._elapsed = 0.0
        self._earliest = float(left.min())

    def tick(self, dt: float) -> bool:
        """Advance by `dt`; True when some environment may be due (then read :meth:`due`)."""
        self._elapsed += dt
        return self._elapsed >= self._earliest

    def sync(self) -> None:
        """Take the elapsed time off every environment's time left (before reading or rewriting `left`)."""
        if self._elapsed:
            self.left -= self._elapsed
            self._elapsed = 0.0

    def due(self) -> Array:
        """The environments whose time is up (bool mask); give them a new time, then call :meth:`rearm`."""
        self.sync()
        return self.left <= 0

    def rearm(self) -> None:
        """After `left` was rewritten: the next expiry to wait for."""
        self.sync()
        self._earliest = float(self.left.min())

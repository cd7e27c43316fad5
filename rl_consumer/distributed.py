"""Data-parallel PPO over several processes, as torchrun starts them (``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK``).

rsl-rl's runner reads those variables itself (each rank collects its own rollouts, gradients are all-reduced and
rank 0's parameters broadcast at the start), but it joins the process group with NCCL and picks a CUDA device
unconditionally. :class:`DistributedRunner` changes only that step: NCCL and ``cuda:LOCAL_RANK`` on GPUs, gloo on
the CPU, so the same path runs (and is tested) on a machine without a GPU.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from rsl_rl.runners import OnPolicyRunner


def world_size() -> int:
    return int(os.getenv("WORLD_SIZE", "1"))


def global_rank() -> int:
    return int(os.getenv("RANK", "0"))


def local_rank() -> int:
    return int(os.getenv("LOCAL_RANK", "0"))


def rank_device(device: str) -> str:
    """The device this process trains on: a CUDA device is the process's own (``cuda:LOCAL_RANK``) when
    torchrun started several, whatever index was asked for; the CPU stays the CPU."""
    if world_size() > 1 and device.startswith("cuda"):
        return f"cuda:{local_rank()}"
    return device


class DistributedRunner(OnPolicyRunner):
    """rsl-rl's on-policy runner, joining the process group with the backend that fits its device, and writing
    each checkpoint whole or not at all (:meth:`save`)."""

    def save(self, path: str, infos: dict | None = None) -> None:
        """rsl-rl's save, into a temporary file renamed onto ``path`` once complete: a Ctrl-C or a crash during
        ``torch.save`` left a cut-off newest ``model_<it>.pt``, which resume, play and ship then picked."""
        final = Path(path)
        partial = final.with_name(f".{final.name}.partial")
        try:
            super().save(str(partial), infos)
            os.replace(partial, final)
        finally:
            partial.unlink(missing_ok=True)

    def _configure_multi_gpu(self) -> None:
        self.gpu_world_size = world_size()
        self.is_distributed = self.gpu_world_size > 1
        if not self.is_distributed:
            self.gpu_local_rank = self.gpu_global_rank = 0
            self.cfg["multi_gpu"] = None
            return
        self.gpu_local_rank, self.gpu_global_rank = local_rank(), global_rank()
        self.cfg["multi_gpu"] = {
            "global_rank": self.gpu_global_rank,
            "local_rank": self.gpu_local_rank,
            "world_size": self.gpu_world_size,
        }
        cuda = str(self.device).startswith("cuda")
        if cuda and str(self.device) != f"cuda:{self.gpu_local_rank}":
            raise ValueError(f"device {self.device} is not this rank's cuda:{self.gpu_local_rank} (see rank_device)")
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group(
                backend="nccl" if cuda else "gloo", rank=self.gpu_global_rank, world_size=self.gpu_world_size
            )
        if cuda:
            torch.cuda.set_device(self.gpu_local_rank)

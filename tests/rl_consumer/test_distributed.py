"""The multi-process path of train.py on the CPU: two ranks started by torchrun join with gloo, start from rank 0's
weights, collect different rollouts and end one PPO update with identical parameters (all-reduced gradients)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import torch

from rl_consumer.config import REPO_ROOT
from rl_consumer.synthetic import cached_synthetic_library


def test_two_ranks_keep_identical_parameters(tmp_path_factory):
    library = cached_synthetic_library(tmp_path_factory.getbasetemp())
    out = tmp_path_factory.mktemp("ranks")
    rank = Path(__file__).with_name("distributed_rank.py")
    done = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", str(rank),
         str(library), str(out)],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO_ROOT)},
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    ranks = [torch.load(out / f"rank{r}.pt") for r in range(2)]
    keys = ranks[0]["after"].keys()
    # the ranks started from different weights (their own seeds), so equality after the update is the broadcast's
    assert any(not torch.equal(ranks[0]["before"][k], ranks[1]["before"][k]) for k in keys)
    for k in keys:
        assert torch.equal(ranks[0]["after"][k], ranks[1]["after"][k]), k
    # and the update changed them (the test would pass vacuously on parameters that never move)
    assert any(not torch.equal(ranks[0]["after"][k], ranks[0]["before"][k]) for k in keys)

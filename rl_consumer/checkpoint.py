"""Loading rsl-rl checkpoints without running code from them.

rsl-rl's ``OnPolicyRunner.load`` reads a checkpoint with ``torch.load(weights_only=False)``: a full unpickling, so a
crafted ``model_<it>.pt`` runs whatever it names (``os.system``, ``os.makedirs``, ...) the moment ``play.py`` or
``train.py --resume`` opens it. Our checkpoints hold only state dicts (tensors in ordered dicts), the optimizer's
state (tensors, numbers, strings, tuples), the iteration and rsl-rl's ``infos``: all of them within what
``weights_only=True`` unpickles. Anything else is refused with a :class:`CheckpointError` naming the file and what it
holds, before any of it is built. :func:`apply_checkpoint` then does what ``OnPolicyRunner.load`` does after its
``torch.load``.
"""

from __future__ import annotations

import pickle
import re
import zipfile
from pathlib import Path
from typing import Any

import torch
from rsl_rl.runners import OnPolicyRunner

# what OnPolicyRunner.save writes (rsl-rl 5.x and 6.x) and apply_checkpoint reads
REQUIRED_KEYS = ("actor_state_dict", "critic_state_dict", "optimizer_state_dict", "iter")
# how a file torch.load reads begins: torch.save's zip archive, or a pickle (torch's legacy format), which the
# restricted unpickler then judges
ZIP_MAGIC, PICKLE_PROTOCOL = b"PK\x03\x04", b"\x80"


class CheckpointError(ValueError):
    """A file that is not a checkpoint train.py wrote: missing, not a torch file, holding objects other than
    tensors and plain data (refused unread), or lacking what rsl-rl's runner needs (the message names it)."""


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> dict[str, Any]:
    """The checkpoint's dict, unpickled with ``weights_only=True`` (tensors and plain data only)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    with open(path, "rb") as f:
        head = f.read(4)
    if head != ZIP_MAGIC and not head.startswith(PICKLE_PROTOCOL):  # text, noise: no checkpoint, not a hostile one
        raise CheckpointError(f"{path}: not a torch checkpoint (neither torch's zip format nor a pickle)")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        found = re.search(r"^(?:Trying to load )?(unsupported [^\n]*?)\.?$", str(e), re.IGNORECASE | re.MULTILINE)
        what = found.group(1) if found else "not plain data"
        raise CheckpointError(
            f"{path}: refused to load: it holds more than tensors and plain data ({what}); only checkpoints "
            "train.py wrote are loaded"
        ) from None
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError, KeyError) as e:
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: not an rsl-rl checkpoint (a {type(data).__name__}, not a dict)")
    missing = [key for key in REQUIRED_KEYS if key not in data]
    if missing:
        raise CheckpointError(f"{path}: not an rsl-rl checkpoint of this trainer (no {', '.join(missing)})")
    return data


def apply_checkpoint(runner: OnPolicyRunner, data: dict[str, Any]) -> None:
    """Load a checkpoint's models, optimizer and iteration into ``runner``: ``OnPolicyRunner.load`` without its
    unrestricted ``torch.load``."""
    if runner.alg.load(data, None, True):
        runner.current_learning_iteration = data["iter"]

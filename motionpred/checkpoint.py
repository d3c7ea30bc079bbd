"""The one checkpoint format: a versioned dict of plain types and tensors.

It loads with `torch.load(weights_only=True)` (no pickled objects) and is enough on its own to
rebuild the model: config, model name and sizes, state_dict of the plain module, normalisation,
the kinematic statistics the loss used, and the data's skeleton, fps and window lengths. Training
state (optimizer, scheduler, RNG, epoch) is there too, for `--resume`.
"""

from __future__ import annotations

import os
import pickle
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import torch

from motionpred._io import atomic_path
from motionpred.errors import MotionFileError

FORMAT = "motionpred-checkpoint"
VERSION = 1


def save_checkpoint(state: dict[str, Any], path: str | os.PathLike) -> None:
    """Write atomically: a run killed while saving keeps its previous checkpoint."""
    payload = {"format": FORMAT, "version": VERSION, **state}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint safely (weights_only) and check its format and version."""
    path = Path(path)
    if path.is_dir():
        path = path / "best.pt" if (path / "best.pt").exists() else path / "last.pt"
    if not path.is_file():
        raise MotionFileError(path, "checkpoint not found")
    # torch.save writes a zip archive; a truncated file has lost the zip directory at its end
    if not zipfile.is_zipfile(path):
        raise MotionFileError(path, "not a readable checkpoint (truncated or not a torch file: it is "
                              "not a zip archive)")
    try:
        with warnings.catch_warnings():
            # a foreign pickle inside makes torch warn about its protocol before refusing it below
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        # weights_only refused something: torch's message is a page about trusting the file
        found = _UNSAFE_GLOBAL.search(str(err))
        if found is not None:
            raise MotionFileError(path, f"refused: the checkpoint holds a pickled Python object "
                                  f"({found.group(1)}), not only tensors and plain types; motionpred "
                                  "loads checkpoints with weights_only=True and runs no pickled "
                                  "code") from None
        reason = _WEIGHTS_UNPICKLER_REASON.search(str(err))
        raise MotionFileError(path, "not a readable checkpoint (its pickled data is corrupt or holds "
                              f"more than tensors and plain types{': ' + reason.group(1) if reason else ''})"
                              ) from None
    except Exception as err:  # torch raises several types for truncated or foreign files
        raise MotionFileError(path, f"not a readable checkpoint (truncated or not a torch file: "
                              f"{type(err).__name__}: {_first_sentence(err)})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise MotionFileError(path, "not a motionpred checkpoint")
    if ckpt.get("version") != VERSION:
        raise MotionFileError(path, f"checkpoint version {ckpt.get('version')}; this motionpred reads {VERSION}")
    return ckpt


# how torch's weights_only unpickler names what it refused: "GLOBAL posix.system"
_UNSAFE_GLOBAL = re.compile(r"GLOBAL ([\w.]+)")
# and why it stopped otherwise: "WeightsUnpickler error: \n\nUnsupported operand 149"
_WEIGHTS_UNPICKLER_REASON = re.compile(r"WeightsUnpickler error:\s*([^\n]+)")


def _first_sentence(err: BaseException) -> str:
    """torch's messages run to several lines and sentences of advice; the first says what failed."""
    lines = str(err).strip().splitlines()
    first = lines[0] if lines else ""
    return first.split(". ")[0].rstrip(".")[:200]

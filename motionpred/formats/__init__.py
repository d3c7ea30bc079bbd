"""One API for every mocap format: `load(path) -> Motion` and `save(motion, path)`.

Each format is a module here with `read(path, **options) -> Motion`, and `write(motion, path)`
where the format can be written. The format comes from the file's extension, and for `.npz`
from its keys (AMASS files hold `poses`, motionpred's own files hold `rotations`).
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

from motionpred.errors import MotionFileError, MotionpredError
from motionpred.formats._common import listed
from motionpred.formats._npz_archive import NpzArchive
from motionpred.motion import Motion

# format name -> module implementing it
FORMATS = {
    "expmap": "motionpred.formats.expmap",  # CMU benchmark (117 columns) and Human3.6M (99 columns) text
    "bvh": "motionpred.formats.bvh",
    "asfamc": "motionpred.formats.asfamc",  # an .amc file; its skeleton .asf is found beside it
    "amass": "motionpred.formats.amass",  # AMASS .npz (SMPL / SMPL-H poses)
    "dip": "motionpred.formats.dip",  # DIP's AMASS pickles, as fairmotion reads them
    "npz": "motionpred.formats.npz",  # motionpred's own .npz
}

EXTENSIONS = {
    ".txt": "expmap",
    ".csv": "expmap",
    ".bvh": "bvh",
    ".amc": "asfamc",
    ".pkl": "dip",
    ".pickle": "dip",
    ".npz": None,  # AMASS or motionpred: decided by the keys inside
}


def _module(fmt: str):
    if fmt not in FORMATS:
        raise MotionpredError(f"unknown format {fmt!r}; known formats: {', '.join(FORMATS)}")
    return importlib.import_module(FORMATS[fmt])


def open_npz(path: str | os.PathLike) -> NpzArchive:
    """An .npz archive opened without pickle, whose arrays are read only after their headers are
    checked against the bytes really stored (see `_npz_archive`); errors name the file and key."""
    return NpzArchive(path)


def detect_format(path: str | os.PathLike) -> str:
    """The format name of a file, from its extension (and, for .npz, its keys)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in EXTENSIONS:
        raise MotionFileError(path, f"unknown file type {ext or '(no extension)'!r}; readable: "
                              f"{', '.join(sorted(EXTENSIONS))} (or pass format=... / --format)")
    fmt = EXTENSIONS[ext]
    if fmt is None:
        with open_npz(path) as npz:
            keys = set(npz.files)
        if "rotations" in keys:
            fmt = "npz"
        elif "poses" in keys:
            fmt = "amass"
        else:
            raise MotionFileError(path, f"an .npz with neither 'poses' (AMASS) nor 'rotations' "
                                  f"(motionpred); keys found: [{listed(sorted(keys), quote=True)}]")
    return fmt


def load(path: str | os.PathLike, format: str | None = None, **options) -> Motion:
    """Read any supported mocap file into a `Motion`. Raises `MotionFileError` on bad input."""
    path = Path(path)
    if not path.is_file():
        raise MotionFileError(path, "no such file" if not path.exists() else "not a file")
    fmt = format or detect_format(path)
    return _module(fmt).read(path, **options)


def save(motion: Motion, path: str | os.PathLike, format: str | None = None) -> None:
    """Write a `Motion` as `.npz` (motionpred's) or `.bvh`, chosen by the extension. Atomic."""
    path = Path(path)
    writable = {".npz": "npz", ".bvh": "bvh"}
    fmt = format or writable.get(path.suffix.lower())
    if fmt is None:
        raise MotionpredError(f"{path}: cannot write {path.suffix or 'files without an extension'}; "
                              f"writable: {', '.join(writable)}")
    module = _module(fmt)
    if not hasattr(module, "write"):
        raise MotionpredError(f"format {fmt!r} cannot be written")
    module.write(motion, path)

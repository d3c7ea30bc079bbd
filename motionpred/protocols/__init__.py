"""The field's benchmark protocols: a registry from name to Protocol, one module per benchmark.

    protocols.names()         # ['amass', 'cmu-li', 'cmu60', 'h36m']
    protocols.get("h36m")     # the Protocol (motionpred.protocols.base): lengths, splits, windows, ...

The test-window rules are in motionpred.protocols.windows. Nothing here reads files.
"""

from __future__ import annotations

from motionpred.errors import MotionpredError
from motionpred.protocols import amass, cmu60, cmu_li, h36m
from pathlib import PurePosixPath

from motionpred.protocols.base import FileRole, JointSet, LengthVariant, Metric, Protocol, Splits, Table, WindowRule

PROTOCOLS: dict[str, Protocol] = {module.PROTOCOL.name: module.PROTOCOL for module in (cmu60, cmu_li, h36m, amass)}
# How each benchmark's files are laid out: a file's path (relative to the folder given) -> its role.
_ASSIGN = {cmu_li.PROTOCOL.name: cmu_li.assign, h36m.PROTOCOL.name: h36m.assign, amass.PROTOCOL.name: amass.assign}


def names() -> list[str]:
    """The registered protocol names, sorted."""
    return sorted(PROTOCOLS)


def get(name: str) -> Protocol:
    """The protocol registered under `name`; MotionpredError listing the known names otherwise."""
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise MotionpredError(f"unknown protocol {name!r}; known protocols: {', '.join(names())}") from None


def assign(name: str, rel: PurePosixPath) -> FileRole | None:
    """The split and action protocol `name` gives the file at `rel` (relative to the folder a user
    passes to prepare), or None when the protocol does not use it. cmu60 splits as `prepare` does."""
    if name not in _ASSIGN:
        raise MotionpredError(f"protocol {name!r} has no file layout of its own (prepare's default splitting)")
    return _ASSIGN[name](rel)


__all__ = ["PROTOCOLS", "FileRole", "Table", "assign", "JointSet", "LengthVariant", "Metric", "Protocol", "Splits", "WindowRule", "get", "names"]

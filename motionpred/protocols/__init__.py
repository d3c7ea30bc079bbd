"""The field's benchmark protocols: a registry from name to Protocol, one module per benchmark.

    protocols.names()         # ['amass', 'cmu-li', 'cmu60', 'h36m']
    protocols.get("h36m")     # the Protocol (motionpred.protocols.base): lengths, splits, windows, ...

The test-window rules are in motionpred.protocols.windows. Nothing here reads files.
"""

from __future__ import annotations

from motionpred.errors import MotionpredError
from motionpred.protocols import amass, cmu60, cmu_li, h36m
from motionpred.protocols.base import JointSet, LengthVariant, Metric, Protocol, Splits, WindowRule

PROTOCOLS: dict[str, Protocol] = {module.PROTOCOL.name: module.PROTOCOL for module in (cmu60, cmu_li, h36m, amass)}


def names() -> list[str]:
    """The registered protocol names, sorted."""
    return sorted(PROTOCOLS)


def get(name: str) -> Protocol:
    """The protocol registered under `name`; MotionpredError listing the known names otherwise."""
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise MotionpredError(f"unknown protocol {name!r}; known protocols: {', '.join(names())}") from None


__all__ = ["PROTOCOLS", "JointSet", "LengthVariant", "Metric", "Protocol", "Splits", "WindowRule", "get", "names"]

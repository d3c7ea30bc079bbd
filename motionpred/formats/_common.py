"""Helpers every reader shares: how values of a bad file are quoted in messages, counts read from
text, and Skeleton/Motion validation reported as an error of the file."""

from __future__ import annotations

import contextlib
import os
from typing import Iterable, Iterator

from motionpred.errors import MotionFileError, MotionpredError

# A value quoted in a message is cut to this many characters, and a list to this many items: a
# token of a corrupt file can be megabytes long (one line without spaces), and a message is one
# line for a person to read.
SHOWN_CHARS = 60
SHOWN_ITEMS = 12

# More digits than any real count (10^18 frames would be 10^18 lines); it also keeps int() clear of
# Python's 4300-digit limit on parsing integers.
MAX_COUNT_DIGITS = 18


def shown(value: object) -> str:
    """repr(value) for a message, cut to about SHOWN_CHARS characters."""
    text = repr(value)
    if len(text) <= SHOWN_CHARS:
        return text
    size = f" ({len(value)} characters)" if isinstance(value, (str, bytes)) else ""
    return f"{text[:SHOWN_CHARS]}...{size}"


def cut(text: str) -> str:
    """`text` for a message, unquoted, cut to SHOWN_CHARS characters."""
    return text if len(text) <= SHOWN_CHARS else text[:SHOWN_CHARS] + "..."


def listed(items: Iterable[object], sep: str = ", ", quote: bool = False) -> str:
    """Items joined for a message: at most SHOWN_ITEMS, each cut like `shown` (quoted when
    `quote`), then how many there are in all."""
    items = list(items)
    parts = []
    for item in items[:SHOWN_ITEMS]:
        parts.append(shown(item) if quote else cut(str(item)))
    more = f"{sep}... ({len(items)} in all)" if len(items) > SHOWN_ITEMS else ""
    return sep.join(parts) + more


def whole_number(token: str) -> int | None:
    """`token` as a non-negative integer written in ASCII digits, or None. (str.isdigit() alone
    also accepts '²', which int() refuses, and int() of 5000 digits raises.)"""
    if token.isascii() and token.isdigit() and len(token) <= MAX_COUNT_DIGITS:
        return int(token)
    return None


@contextlib.contextmanager
def file_errors(path: str | os.PathLike) -> Iterator[None]:
    """Inside it, a MotionpredError (the validation of Skeleton and of Motion, whose messages start
    with the clip's source, ``str(path)``) becomes a MotionFileError of `path`, for readers."""
    try:
        yield
    except MotionFileError:
        raise
    except MotionpredError as err:
        problem = str(err).removeprefix(f"{path}: ")
        raise MotionFileError(path, problem) from None

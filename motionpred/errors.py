"""Errors a user can cause (bad files, bad arguments). The CLI prints them without a traceback."""

from __future__ import annotations

import os


def printable(text: str) -> str:
    """`text` with the undecodable bytes of file names (lone surrogates) shown escaped, as
    ``\\xe9``, so that it can be written to any UTF-8 stream."""
    try:
        raw = text.encode("utf-8", "surrogateescape")  # the bytes os.fsdecode turned into surrogates
    except UnicodeEncodeError:  # other lone surrogates: not from a file name
        return text.encode("utf-8", "backslashreplace").decode("utf-8")
    return raw.decode("utf-8", "backslashreplace")


class MotionpredError(Exception):
    """A problem the user can fix: the message says what was expected and what was found."""


class MotionFileError(MotionpredError, ValueError):
    """A file that cannot be read, naming the file and, where known, the line or key.

    str(err) reads like a compiler message: ``path:line: problem`` or ``path [key]: problem``.
    """

    def __init__(self, path: str | os.PathLike, problem: str, *, line: int | None = None,
                 key: str | None = None):
        self.path = os.fspath(path)
        self.problem = problem
        self.line = line
        self.key = key
        where = self.path
        if line is not None:
            where += f":{line}"
        if key is not None:
            where += f" [{key}]"
        super().__init__(printable(f"{where}: {problem}"))

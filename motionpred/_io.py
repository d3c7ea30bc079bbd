"""Writing without losing anything: atomic files and folders, output checks, one writer per folder.

The rules every command follows:
- an output is written to a temporary name beside its target and renamed into place, so a killed
  process never leaves a file that looks complete (`atomic_path`, `atomic_dir`);
- a folder is never replaced by a file nor a file by a folder, and an existing file is replaced
  only when the user says so (`check_output_file`);
- a folder being written has one writer at a time (`FolderLock`).
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import re
import shutil
import socket
import tempfile
import time
from pathlib import Path
from typing import Iterator

from motionpred.errors import MotionpredError

log = logging.getLogger(__name__)

# The lock file a writer holds in (or beside) the folder it writes.
LOCK_NAME = ".motionpred.lock"
# Temporary names made by `atomic_path` (".STEM.RANDOM.tmpSUFFIX") and `atomic_dir`
# (".NAME.RANDOM.tmp"): a process killed while writing leaves them, the next writer removes them.
TEMPORARY_NAME = re.compile(r"^\.(?P<stem>.+)\.[A-Za-z0-9_]{8}\.tmp(?P<suffix>(\.[^.]+)?)$")


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _os_error(path: Path, err: OSError, doing: str = "cannot write") -> MotionpredError:
    """One line naming the path the user gave (not the temporary name beside it)."""
    return MotionpredError(f"{os.fsdecode(path)}: {doing} ({err.strerror or err})")


def check_output_file(path: str | os.PathLike, *, overwrite: bool = False, option: str = "--out") -> Path:
    """The checks before a command writes the file `path`; raises MotionpredError if it would lose data.

    Refused: a folder at `path` (a folder is never replaced by a file), a path under an existing
    file, and an existing file unless `overwrite`."""
    path = Path(path)
    if path.is_dir():
        raise MotionpredError(f"{option} {path}: is a folder; expected the path of a file to write")
    for parent in path.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise MotionpredError(f"{option} {path}: {parent} is a file, not a folder")
            break
    if path.exists() or path.is_symlink():
        if not path.is_file():
            raise MotionpredError(f"{option} {path}: exists and is not a regular file")
        if not overwrite:
            raise MotionpredError(f"{option} {path}: the file exists; pass --overwrite to replace it")
    return path


def make_parent_folder(path: Path) -> None:
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise MotionpredError(f"{path}: {parent} is a file, not a folder")
            break
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise _os_error(path.parent, err, "cannot create the folder") from None


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` only if the block succeeds.

    The temporary file lives in the same folder so the final `os.replace` is atomic on POSIX.
    Its name keeps the final suffix, because some writers (numpy's `savez`) append one otherwise.
    A folder at `path` is refused (it is never replaced by a file); OS errors (no space, no
    permission) become a MotionpredError naming the path.
    """
    path = Path(path)
    if path.is_dir():
        raise MotionpredError(f"{path}: is a folder; expected the path of a file to write")
    make_parent_folder(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    except OSError as err:
        raise _os_error(path, err) from None
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it private; the result should not be
    tmp_path = Path(tmp)
    try:
        try:
            yield tmp_path
        except OSError as err:
            raise _os_error(path, err) from None
        try:
            os.replace(tmp_path, path)
        except OSError as err:
            raise _os_error(path, err) from None
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, *, replace: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside `path`; it takes the place of `path` only if the block succeeds.

    An existing folder at `path` is replaced only with `replace=True`, which the caller passes after
    checking that the folder is its own output: the old folder is moved aside, the new one renamed
    in, and only then the old one deleted, so at every instant `path` holds the old complete folder
    or the new one (or, between the two renames, nothing: never a half-written folder).
    """
    path = Path(path)
    if path.exists() or path.is_symlink():
        if not path.is_dir() or path.is_symlink():
            raise MotionpredError(f"{path}: exists and is not a folder; it is never replaced by one")
        if not replace and any(path.iterdir()):
            raise MotionpredError(f"{path}: the folder is not empty")
    make_parent_folder(path)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    except OSError as err:
        raise _os_error(path, err) from None
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it private; the result should not be
    try:
        try:
            yield tmp
        except OSError as err:
            raise _os_error(path, err) from None
        old = None
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old.", suffix=".tmp", dir=path.parent))
            os.replace(path, old)  # onto the empty placeholder: rename(2) replaces an empty folder
        os.replace(tmp, path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def remove_stale_temporaries(folder: str | os.PathLike) -> list[str]:
    """Delete the temporary files and folders a killed writer left in `folder` (by their names,
    which only `atomic_path` and `atomic_dir` make); returns the names removed.

    Call it only while holding the folder's lock: then no live writer is using them."""
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    for entry in folder.iterdir():
        if TEMPORARY_NAME.match(entry.name):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed.append(entry.name)
    if removed:
        log.info("%s: removed %d temporary file(s) left by an interrupted write: %s", folder,
                 len(removed), ", ".join(sorted(removed)))
    return removed


# ----------------------------------------------------------------------------------------------
# one writer at a time

def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


class FolderLock:
    """An exclusive lock on a folder being written, held in the file `lock_path`.

    On POSIX it is an `flock` on the lock file, which the kernel releases when the holder exits
    in any way (kill -9 included), so a lock left by a dead process is never in force; the file
    records the holder's pid, host and start time for the message the next writer prints. Where
    `fcntl` is missing (Windows) the file itself is the lock, and a recorded pid that is no longer
    running on this host marks it stale. The lock is not re-entrant.

    Use as a context manager; `what` names the folder in messages.
    """

    def __init__(self, lock_path: str | os.PathLike, what: str | os.PathLike | None = None):
        self.path = Path(lock_path)
        self.what = os.fsdecode(what if what is not None else self.path.parent)
        self._fd: int | None = None
        self.stale: dict | None = None  # the record of a dead holder this lock took over

    def __enter__(self) -> "FolderLock":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def _record(self) -> str:
        return json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "since": time.time()})

    def _busy(self, record: dict) -> MotionpredError:
        who = f"pid {record.get('pid', '?')}"
        if record.get("host") and record.get("host") != socket.gethostname():
            who += f" on {record['host']}"
        return MotionpredError(f"{self.what}: in use by another motionpred process ({who}, lock {self.path}); "
                               "wait for it to finish or choose another folder")

    @staticmethod
    def _read(fd: int) -> dict:
        try:
            os.lseek(fd, 0, os.SEEK_SET)
            record = json.loads(os.read(fd, 4096).decode("utf-8") or "{}")
        except (OSError, ValueError):
            return {}
        return record if isinstance(record, dict) else {}

    def acquire(self) -> None:
        if self._fd is not None:
            raise RuntimeError(f"{self.path}: already held by this FolderLock")
        if not self.path.parent.is_dir():
            raise MotionpredError(f"{self.path.parent}: no such folder to lock")
        try:
            import fcntl
        except ImportError:
            fcntl = None
        while True:
            try:
                if fcntl is None:
                    fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666 & ~_umask())
                else:
                    fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
            except FileExistsError:  # no fcntl: the file is the lock
                with open(self.path, "rb") as f:
                    try:
                        record = json.loads(f.read(4096) or b"{}")
                    except ValueError:
                        record = {}
                pid = record.get("pid") if isinstance(record, dict) else None
                if (isinstance(pid, int) and record.get("host") == socket.gethostname()
                        and not _pid_alive(pid)):
                    self.path.unlink(missing_ok=True)  # a dead holder's: stale
                    self.stale = record
                    continue
                raise self._busy(record if isinstance(record, dict) else {}) from None
            except OSError as err:
                raise _os_error(self.path, err, "cannot create the lock file") from None
            if fcntl is not None:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError as err:
                    record = self._read(fd)
                    os.close(fd)
                    if err.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                        raise self._busy(record) from None
                    raise _os_error(self.path, err, "cannot lock") from None
                # A holder that was finishing may have unlinked the file between our open and our
                # flock: then we hold a lock on a name nobody else will open; start again.
                try:
                    same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
                except FileNotFoundError:
                    same = False
                if not same:
                    os.close(fd)
                    continue
                previous = self._read(fd)
                if previous.get("pid"):
                    self.stale = previous  # left by a holder that exited without releasing (killed)
            break
        if self.stale:
            log.info("%s: taking over the lock of pid %s, which is no longer running", self.what,
                     self.stale.get("pid"))
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, self._record().encode("utf-8"))
        self._fd = fd

    def release(self) -> None:
        if self._fd is None:
            return
        # unlink while still holding the lock, so nobody can lock the old file after we let go
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None


def folder_lock(folder: str | os.PathLike) -> FolderLock:
    """The lock of a folder that a command writes into (a run, a sweep): `FOLDER/.motionpred.lock`."""
    folder = Path(folder)
    return FolderLock(folder / LOCK_NAME, folder)


def sibling_lock(path: str | os.PathLike) -> FolderLock:
    """The lock of an output that is replaced as a whole (a prepared folder): a hidden file beside it,
    `.NAME.motionpred.lock`, so that the lock outlives the swap of the folder itself."""
    path = Path(path)
    return FolderLock(path.parent / f".{path.name}{LOCK_NAME}", path)

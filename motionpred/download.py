"""Public datasets by name, fetched into a cache folder and checked against a manifest of sha256 sums.

    folder = download("cmu")            # <root>/cmu-expmap, with every file verified
    problems = verify("cmu")            # [] when the copy on disk is complete and intact

The root is, in order: the `root` argument (the CLI's `--root`), $MOTIONPRED_DATA, or
~/.cache/motionpred. A dataset lives in `<root>/<subfolder>/` (for "cmu": `cmu-expmap/`), the same
layout as the project's shared data folder, so a folder that already holds a complete copy is a
valid root and nothing is written to it.

Each dataset has a manifest (motionpred/manifests/<name>.json): its subfolder, the base URL of
its public source, and per file the relative path, size in bytes and sha256. A file's URL is
`<base_url>/<path>`; the base URL can be replaced (argument `base_url`, the CLI's `--url`, or
$MOTIONPRED_<NAME>_URL, e.g. MOTIONPRED_CMU_URL) to use a mirror.

A file is written to `<file>.part`, resumed with an HTTP Range request after a dropped
connection, verified, and only then renamed onto its final name: a file under its final name has
always passed its checksum.

Only the standard library (urllib) and tqdm are used; importing this module does nothing.
"""

from __future__ import annotations

import hashlib
import http.client
import importlib.resources
import json
import logging
import os
import re
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Union

from tqdm import tqdm

from motionpred import _io
from motionpred.errors import MotionFileError, MotionpredError

__all__ = [
    "FileEntry",
    "Manifest",
    "build_manifest",
    "dataset_dir",
    "datasets",
    "default_root",
    "download",
    "load_manifest",
    "verify",
]

log = logging.getLogger(__name__)

DATA_ENV = "MOTIONPRED_DATA"  # environment variable naming the root folder
DEFAULT_ROOT = Path("~/.cache/motionpred")  # used when neither `root` nor $MOTIONPRED_DATA is given
MANIFEST_VERSION = 1  # bumped if the manifest's keys change meaning

_CHUNK_BYTES = 1 << 16  # read/write unit: small enough for a smooth progress bar
_HASH_CHUNK_BYTES = 1 << 20
_BACKOFF_S = 0.5  # first pause before a retry; doubled for each further retry
_MAX_BACKOFF_S = 8.0  # a retry never waits longer than this
_USER_AGENT = "motionpred-download/1"  # some hosts refuse urllib's default agent

# Network failures worth retrying: refused or reset connections, DNS failures (URLError),
# bodies cut short (IncompleteRead and other http.client errors) and timeouts.
_NETWORK_ERRORS = (urllib.error.URLError, http.client.HTTPException, ConnectionError, TimeoutError)
# HTTP statuses that say "try again later" rather than "this URL is wrong".
_TRANSIENT_HTTP = frozenset({408, 425, 429, 500, 502, 503, 504})


@dataclass(frozen=True)
class _Source:
    """Where a registered dataset comes from; used to (re)build its manifest."""

    manifest_file: str  # file name under motionpred/manifests/
    subfolder: str  # folder under the root, as in the project's shared data folder
    base_url: str  # URL of the folder that holds the files' relative paths
    pattern: str  # glob (relative to the dataset folder) of the files the manifest lists
    about: str  # what the data is and how the manifest was made; stored in the json


_CMU_REPO = "chaneyddtt/Convolutional-Sequence-to-Sequence-Model-for-Human-Dynamics"
_CMU_COMMIT = "f27ccb4ed5b0568cde2b7cf096dd2683c901b4d8"

# name -> source. The one place that knows which datasets exist.
_SOURCES: dict[str, _Source] = {
    "cmu": _Source(
        manifest_file="cmu.json",
        subfolder="cmu-expmap",
        base_url=f"https://raw.githubusercontent.com/{_CMU_REPO}/{_CMU_COMMIT}/data/cmu_mocap",
        pattern="**/*.txt",
        about=(
            "CMU motion-capture benchmark of Li et al. (CVPR 2018): 96 exponential-map text files "
            "{train,test}/<action>/<action>_<n>.txt at 120 fps, from the GitHub repository "
            f"{_CMU_REPO} at commit {_CMU_COMMIT}, folder data/cmu_mocap. "
            "The data was obtained from mocap.cs.cmu.edu; the database was created with funding "
            "from NSF EIA-0196217. "
            "Made with motionpred.download.build_manifest(<folder>, name='cmu', "
            "out='motionpred/manifests/cmu.json') over the project's copies in "
            "shared/data/cmu-expmap, which are byte-identical to the public files; skeleton.json "
            "there is not in the public repository and is not listed."
        ),
    ),
}


# --------------------------------------------------------------------------- manifests


@dataclass(frozen=True)
class FileEntry:
    """One file of a dataset as the manifest describes it."""

    path: str  # relative POSIX path under the dataset folder, e.g. "train/walking/walking_1.txt"
    size: int  # bytes
    sha256: str  # lowercase hex digest


@dataclass(frozen=True)
class Manifest:
    """The files of one dataset and where to fetch them."""

    name: str  # registry name, e.g. "cmu"; also names the URL override $MOTIONPRED_<NAME>_URL
    subfolder: str  # folder under the root that holds the files, e.g. "cmu-expmap"
    base_url: str  # a file's URL is base_url + "/" + its path
    files: tuple[FileEntry, ...]

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<manifest>") -> "Manifest":
        """Check and convert the json form; `source` names the file in error messages."""
        if not isinstance(data, Mapping):
            raise MotionFileError(source, f"expected a JSON object, found {type(data).__name__}")
        for key in ("name", "subfolder", "base_url", "files"):
            if key not in data:
                raise MotionFileError(source, "missing key", key=key)
        version = data.get("version", MANIFEST_VERSION)
        if version != MANIFEST_VERSION:
            raise MotionFileError(source, f"expected version {MANIFEST_VERSION}, found {version!r}",
                                  key="version")
        subfolder = data["subfolder"]
        if not isinstance(subfolder, str) or not _is_safe_relative(subfolder):
            raise MotionFileError(source, f"expected a relative folder name, found {subfolder!r}",
                                  key="subfolder")
        files = data["files"]
        if not isinstance(files, list):
            raise MotionFileError(source, f"expected a list, found {type(files).__name__}", key="files")
        entries = []
        seen: set[str] = set()
        for i, item in enumerate(files):
            key = f"files[{i}]"
            if not isinstance(item, Mapping):
                raise MotionFileError(source, "expected an object with path, size, sha256", key=key)
            path, size, digest = item.get("path"), item.get("size"), item.get("sha256")
            # A manifest may come from a user (tests, mirrors): never let it write outside the folder.
            if not isinstance(path, str) or not _is_safe_relative(path):
                raise MotionFileError(source, f"expected a relative path inside the dataset folder, "
                                      f"found {path!r}", key=f"{key}.path")
            if path in seen:
                raise MotionFileError(source, f"path {path!r} listed twice", key=f"{key}.path")
            seen.add(path)
            if not isinstance(size, int) or isinstance(size, bool) or size < 0:
                raise MotionFileError(source, f"expected a byte count, found {size!r}", key=f"{key}.size")
            if not isinstance(digest, str) or not re.fullmatch(r"[0-9a-f]{64}", digest):
                raise MotionFileError(source, f"expected 64 lowercase hex digits, found {digest!r}",
                                      key=f"{key}.sha256")
            entries.append(FileEntry(path=path, size=size, sha256=digest))
        return cls(name=str(data["name"]), subfolder=subfolder, base_url=str(data["base_url"]),
                   files=tuple(entries))

    def url(self, entry: FileEntry, base_url: str | None = None) -> str:
        """The URL of `entry` under `base_url` (default: the manifest's own)."""
        base = (base_url or self.base_url).rstrip("/")
        return f"{base}/{urllib.parse.quote(entry.path)}"


ManifestLike = Union[Manifest, Mapping[str, Any], str, os.PathLike]


def _is_safe_relative(path: str) -> bool:
    """True for a non-empty relative POSIX path with no `..`, no backslash and no empty parts."""
    if not path or "\\" in path or path.startswith("/"):
        return False
    parts = path.split("/")
    return all(part not in ("", ".", "..") for part in parts)


def datasets() -> list[str]:
    """The names `download` accepts."""
    return sorted(_SOURCES)


def _source(name: str) -> _Source:
    try:
        return _SOURCES[name]
    except KeyError:
        raise MotionpredError(f"unknown dataset {name!r}; known datasets: {', '.join(datasets())}") from None


def load_manifest(name: str = "cmu") -> Manifest:
    """The packaged manifest of a registered dataset."""
    spec = _source(name)
    resource = importlib.resources.files("motionpred") / "manifests" / spec.manifest_file
    try:
        text = resource.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MotionFileError(str(resource), "packaged manifest missing: reinstall motionpred") from None
    return _parse_manifest_text(text, str(resource))


def _parse_manifest_text(text: str, source: str) -> Manifest:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise MotionFileError(source, f"not valid JSON: {err.msg}", line=err.lineno) from None
    return Manifest.from_dict(data, source)


def _resolve_manifest(name: str, manifest: ManifestLike | None) -> Manifest:
    """`manifest` if given (object, json dict or path to a json file), else `name`'s packaged one."""
    if manifest is None:
        return load_manifest(name)
    if isinstance(manifest, Manifest):
        return manifest
    if isinstance(manifest, Mapping):
        return Manifest.from_dict(manifest)
    path = Path(manifest)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise MotionFileError(path, f"cannot read manifest: {err.strerror or err}") from None
    return _parse_manifest_text(text, str(path))


def build_manifest(folder: str | os.PathLike, *, name: str = "cmu",
                   out: str | os.PathLike | None = None) -> dict[str, Any]:
    """The manifest (json form) of a registered dataset, computed from a local copy in `folder`.

    `folder` is the dataset folder itself (e.g. shared/data/cmu-expmap). Files are those matching
    the dataset's pattern, sorted by path so that the json is reproducible. With `out`, the json is
    also written there (atomically). This is how motionpred/manifests/*.json are regenerated.
    """
    spec = _source(name)
    folder = Path(folder)
    paths = sorted(p for p in folder.glob(spec.pattern) if p.is_file())
    if not paths:
        raise MotionpredError(f"{folder}: no files matching {spec.pattern!r}; expected a copy of "
                              f"the {name!r} dataset ({spec.subfolder}/)")
    files = [{"path": p.relative_to(folder).as_posix(), "size": p.stat().st_size, "sha256": _sha256(p)}
             for p in paths]
    manifest = {
        "about": spec.about,
        "version": MANIFEST_VERSION,
        "name": name,
        "subfolder": spec.subfolder,
        "base_url": spec.base_url,
        "files": files,
    }
    if out is not None:
        _io.atomic_write_text(out, json.dumps(manifest, indent=1) + "\n")
    return manifest


# --------------------------------------------------------------------------- folders and checks


def default_root() -> Path:
    """$MOTIONPRED_DATA if set (and not empty), else ~/.cache/motionpred."""
    env = os.environ.get(DATA_ENV)
    return Path(env).expanduser() if env else DEFAULT_ROOT.expanduser()


def _resolve_root(root: str | os.PathLike | None) -> Path:
    return Path(root).expanduser() if root is not None else default_root()


def dataset_dir(name: str = "cmu", root: str | os.PathLike | None = None, *,
                manifest: ManifestLike | None = None) -> Path:
    """The folder that holds (or will hold) the dataset: `<root>/<subfolder>`."""
    return _resolve_root(root) / _resolve_manifest(name, manifest).subfolder


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_HASH_CHUNK_BYTES):
            digest.update(chunk)
    return digest.hexdigest()


def _check_file(path: Path, entry: FileEntry) -> str | None:
    """None if `path` holds exactly the manifest's file, else what is wrong with it."""
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return f"{path}: missing"
    # The size is free to read; hash only files that could be right.
    if size != entry.size:
        return f"{path}: expected {entry.size} bytes, found {size}"
    found = _sha256(path)
    if found != entry.sha256:
        return f"{path}: expected sha256 {entry.sha256}, found {found}"
    return None


def verify(name: str = "cmu", root: str | os.PathLike | None = None, *,
           manifest: ManifestLike | None = None) -> list[str]:
    """Problems with the copy under `root` (missing files, wrong size or sha256), one line each.

    An empty list means every file of the manifest is present and intact. Files the manifest
    does not list (e.g. skeleton.json) are ignored. Only reads: works on a read-only root.
    """
    man = _resolve_manifest(name, manifest)
    folder = _resolve_root(root) / man.subfolder
    return [problem for entry in man.files if (problem := _check_file(folder / entry.path, entry))]


# --------------------------------------------------------------------------- downloading


class _DroppedConnection(ConnectionError):
    """The server closed the connection before sending the body it announced."""


class _Mismatch(Exception):
    """A complete download whose size or sha256 differs from the manifest."""

    def __init__(self, size: int, found: str):
        super().__init__(size, found)
        self.size = size
        self.found = found


def _offline_hint(man: Manifest) -> str:
    env = f"MOTIONPRED_{man.name.upper()}_URL"
    return (f"if there is no network, set {DATA_ENV} to a folder containing {man.subfolder}/ "
            f"or pass --root; to use a mirror, pass --url or set {env}")


def _content_range_start(value: str | None) -> int | None:
    """The first byte offset of a `Content-Range: bytes a-b/n` header, or None if unreadable."""
    match = re.match(r"\s*bytes\s+(\d+)-\d+/(\d+|\*)\s*$", value or "")
    return int(match.group(1)) if match else None


def _open(url: str, start: int, timeout: float) -> tuple[http.client.HTTPResponse, int]:
    """Request `url` from byte `start`; return the response and the offset its body starts at.

    The offset is `start` when the server honoured the Range header (206), else 0: a server that
    ignores Range answers 200 with the whole file, and one that cannot serve the range (416, or a
    206 for another range) is asked again for the whole file.
    """
    request = urllib.request.Request(url, headers={"User-Agent": _USER_AGENT})
    if start > 0:
        request.add_header("Range", f"bytes={start}-")
    try:
        response = urllib.request.urlopen(request, timeout=timeout)
    except urllib.error.HTTPError as err:
        if err.code == 416 and start > 0:
            err.close()
            return _open(url, 0, timeout)  # recursion ends: start=0 sends no Range
        raise
    if start > 0 and response.status == 206:
        if _content_range_start(response.headers.get("Content-Range")) == start:
            return response, start
        response.close()
        return _open(url, 0, timeout)
    return response, 0


def _fetch_once(url: str, part: Path, entry: FileEntry, timeout: float,
                on_bytes: Callable[[int], None]) -> int:
    """One request: append to (or restart) `part`; return the offset the server's body started at.

    Returns once the server has sent everything it announced, or as soon as the file grows past
    the manifest's size (the caller then reports the mismatch instead of downloading without end).
    Raises _DroppedConnection if the body is cut short, and urllib/socket errors as they come.
    """
    have = part.stat().st_size if part.exists() else 0
    response, offset = _open(url, have, timeout)
    with response:
        if offset == 0 and have > 0:
            on_bytes(-have)  # the server restarts from zero, so does the progress bar
        declared = response.headers.get("Content-Length")
        declared_bytes = int(declared) if declared and declared.isdigit() else None
        limit = entry.size - offset + 1  # one byte past the expected size proves it is wrong
        received = 0
        with open(part, "ab" if offset > 0 else "wb") as f:
            while received < limit:
                # read1 returns what has arrived instead of waiting to fill the chunk, so bytes
                # received before a timeout are written and resumed after. At a premature end it
                # returns b"" (not IncompleteRead), hence the comparison with Content-Length below.
                chunk = response.read1(min(_CHUNK_BYTES, limit - received))
                if not chunk:
                    break
                f.write(chunk)
                received += len(chunk)
                on_bytes(len(chunk))
    if received >= limit:
        return offset
    if declared_bytes is not None and received < declared_bytes:
        raise _DroppedConnection(f"connection closed after {received} of {declared_bytes} bytes")
    if declared_bytes is None and offset + received < entry.size:
        # Without a length the server's intent is unknown; assume a drop and resume.
        raise _DroppedConnection(f"connection closed after {offset + received} of {entry.size} bytes")
    return offset


def _fetch(url: str, dest: Path, entry: FileEntry, man: Manifest, *, timeout: float, retries: int,
           on_bytes: Callable[[int], None]) -> None:
    """Download `url` to `dest` through `dest.part`, verified; up to 1 + `retries` attempts.

    A .part left by an earlier run is resumed. If the result is wrong and it was built on such a
    prefix, one extra attempt from zero is made for free: the old prefix, not the server, may
    be at fault (an interrupted download of another version, a concurrent writer).
    """
    part = dest.with_name(dest.name + ".part")
    if part.exists():
        size = part.stat().st_size
        if size >= entry.size:
            # Complete (a run stopped before the rename) or junk: its checksum decides, and a
            # Range request past its end would only get 416.
            if size == entry.size and _sha256(part) == entry.sha256:
                os.replace(part, dest)
                on_bytes(size)
                return
            part.unlink()
        else:
            on_bytes(size)  # resumed below: these bytes are already here
    attempts = 1 + max(0, retries)
    tries_left, free_restart = attempts, True
    last_network: BaseException | None = None
    last_mismatch: _Mismatch | None = None
    pause = _BACKOFF_S
    while tries_left > 0:  # each pass spends a try, except the single free restart
        tries_left -= 1
        try:
            offset = 0
            if not (part.exists() and part.stat().st_size >= entry.size):
                offset = _fetch_once(url, part, entry, timeout, on_bytes)
        except urllib.error.HTTPError as err:
            err.close()
            if err.code not in _TRANSIENT_HTTP:
                raise MotionpredError(f"{url}: HTTP {err.code} {err.reason}; check the URL "
                                      f"({_offline_hint(man)})") from None
            last_network, last_mismatch = err, None
        except _NETWORK_ERRORS as err:
            # The .part is kept: the next attempt resumes after what arrived.
            last_network, last_mismatch = err, None
        else:
            size = part.stat().st_size
            found = _sha256(part)
            if size == entry.size and found == entry.sha256:
                os.replace(part, dest)  # atomic: the final name only ever holds a verified file
                return
            # Wrong content. Delete it so that the next try (and any later run) starts from zero.
            part.unlink()
            on_bytes(-size)
            last_network, last_mismatch = None, _Mismatch(size, found)
            if offset > 0 and free_restart:
                free_restart, tries_left = False, tries_left + 1
                continue  # the server was not asked for the whole file yet: no pause either
        if tries_left > 0:
            time.sleep(pause)
            pause = min(2 * pause, _MAX_BACKOFF_S)
    if last_mismatch is not None:
        if last_mismatch.size > entry.size:
            found_text = f"more than {entry.size} bytes (the download was stopped there)"
        else:
            found_text = f"{last_mismatch.size} bytes with sha256 {last_mismatch.found}"
        raise MotionpredError(
            f"{dest}: downloaded from {url} but the content is wrong after {attempts} attempt(s): "
            f"expected {entry.size} bytes with sha256 {entry.sha256}, found {found_text}; "
            f"the download was deleted")
    if isinstance(last_network, urllib.error.HTTPError):
        reason: object = f"HTTP {last_network.code} {last_network.reason}"
    else:
        reason = getattr(last_network, "reason", None) or last_network
    raise MotionpredError(f"could not download {url} after {attempts} attempt(s): {reason}; "
                          f"{_offline_hint(man)}")


def _move_aside(path: Path) -> Path | None:
    """Rename a file that fails its checksum to PATH.mismatch (.mismatch.1, ...), with a warning."""
    if not (path.exists() or path.is_symlink()):
        return None
    aside = path.with_name(path.name + ".mismatch")
    number = 0
    while aside.exists() or aside.is_symlink():
        number += 1
        aside = path.with_name(f"{path.name}.mismatch.{number}")
    os.replace(path, aside)
    log.warning("%s does not match the manifest: kept as %s and downloaded again", path, aside.name)
    return aside


def download(name: str = "cmu", root: str | os.PathLike | None = None, *,
             base_url: str | None = None, progress: bool = True, timeout: float = 30,
             retries: int = 3, manifest: ManifestLike | None = None) -> Path:
    """Make `<root>/<subfolder>` hold every file of the dataset, verified; return that folder.

    Files already present with the right size and sha256 are left alone; if all are, nothing is
    written (a read-only root works). Others, including present files with wrong content, are
    downloaded again. `base_url` replaces the manifest's (else $MOTIONPRED_<NAME>_URL does);
    `timeout` is per socket operation in seconds; a failed file is retried `retries` times,
    resuming after a dropped connection. `manifest` (object, json dict or path) replaces the
    packaged manifest of `name`, for tests and mirrors.

    Raises MotionpredError naming the URL when the network fails, and naming the file with the
    expected and found sha256 when a download does not match the manifest.
    """
    man = _resolve_manifest(name, manifest)
    base = base_url or os.environ.get(f"MOTIONPRED_{man.name.upper()}_URL") or man.base_url
    folder = _resolve_root(root) / man.subfolder
    todo = [entry for entry in man.files if _check_file(folder / entry.path, entry) is not None]
    if not todo:
        return folder
    with tqdm(total=sum(e.size for e in todo), unit="B", unit_scale=True, unit_divisor=1024,
              desc=f"{man.name}", disable=not progress) as bar:
        for i, entry in enumerate(todo, start=1):
            bar.set_postfix_str(f"file {i}/{len(todo)} {entry.path}")
            dest = folder / entry.path
            try:
                dest.parent.mkdir(parents=True, exist_ok=True)
                # A wrong file must not keep its final name, even if its download fails below; it
                # may be the user's own, so it is moved aside, never deleted.
                _move_aside(dest)
                _fetch(man.url(entry, base), dest, entry, man, timeout=timeout, retries=retries,
                       on_bytes=bar.update)
            except OSError as err:
                # Network errors are handled inside _fetch; what reaches here is the disk
                # (read-only root, no space, permissions).
                raise MotionpredError(f"{err.filename or dest}: cannot write ({err.strerror or err}); "
                                      f"pass --root (or set {DATA_ENV}) to a writable folder "
                                      f"with space for the dataset") from None
    return folder

"""`.npz` archives read without trusting them, for the AMASS and motionpred readers.

`np.load` believes an array's header: a member whose header claims shape (1e10, 156) makes it
allocate 11 TiB before finding that the member holds a few bytes, and random bytes are reported
as "pickled (object) data". Here each member's header is parsed first (numpy's own header
parser), and the array is read only when its claimed size matches the bytes the member really
holds (the zip directory's uncompressed size) and is at most `MAX_ARRAY_BYTES`. Arrays of Python
objects, structured or zero-size dtypes are refused before their data is touched; no pickle is
ever loaded. Every problem is a `MotionFileError` naming the file and the member (key).
"""

from __future__ import annotations

import lzma
import math
import os
import zipfile
import zlib
from pathlib import Path

import numpy as np
from numpy.lib import format as npy_format

from motionpred.errors import MotionFileError
from motionpred.formats._common import listed, shown

# The largest array read, in bytes: a 52-joint float64 clip of 1.7 M frames (4 hours at 120 fps).
# AMASS files are a few MB each, so nothing real comes near it, and a corrupt or hostile header
# cannot make a reader allocate more (deflate can expand a member ~1000x, so the file's own size
# is no bound).
MAX_ARRAY_BYTES = 2 ** 31

NPY_MAGIC = b"\x93NUMPY"  # the first 6 bytes of every .npy; 2 version bytes follow
_HEADER_READERS = {(1, 0): npy_format.read_array_header_1_0, (2, 0): npy_format.read_array_header_2_0}
_PLAIN_KINDS = "biufcUS"  # bool, integers, floats, complex, unicode and byte strings
_MAX_CODE_POINT = 0x10FFFF
_SURROGATES = (0xD800, 0xDFFF)  # UTF-16's halves: no character on their own
_READ_CHUNK = 2 ** 20  # bytes per read while filling an array (1 MiB: no second full-size copy)

# What a damaged zip member raises while it is opened or decompressed: a bad local header or CRC
# (BadZipFile), a corrupt deflate/lzma stream, data ending early (EOFError), an unsupported
# compression method (NotImplementedError) or an encrypted member (RuntimeError).
_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, lzma.LZMAError, EOFError, OSError, NotImplementedError,
               RuntimeError, ValueError)


class NpzArchive:
    """The named arrays of an `.npz`: ``archive.files``, ``key in archive``, ``archive[key]``.

    Use as a context manager; `open_npz` makes one.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            with open(self.path, "rb") as f:
                start = f.read(len(NPY_MAGIC))
        except OSError as err:
            raise MotionFileError(self.path, f"cannot read file ({err.strerror or err})") from None
        if start == NPY_MAGIC:
            raise MotionFileError(self.path, "a single .npy array, not an .npz archive of named arrays")
        try:
            self._zip = zipfile.ZipFile(self.path)
        except _ZIP_ERRORS as err:
            raise MotionFileError(self.path, f"not an .npz (zip) archive: {_reason(err)} (the file "
                                  f"starts with {shown(start)})") from None
        # key -> member, as numpy names them: "poses.npy" is the key "poses"; a later duplicate
        # name wins, as in zipfile
        self._members = {(info.filename[:-4] if info.filename.endswith(".npy") else info.filename): info
                         for info in self._zip.infolist()}

    @property
    def files(self) -> list[str]:
        return list(self._members)

    def __contains__(self, key: str) -> bool:
        return key in self._members

    def __enter__(self) -> "NpzArchive":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._zip.close()

    def __getitem__(self, key: str) -> np.ndarray:
        """The array stored under `key`, after checking that its header tells the truth."""
        info = self._members.get(key)
        if info is None:
            raise MotionFileError(self.path, "missing (keys found: "
                                  f"[{listed(sorted(self._members), quote=True)}])", key=key)
        member = f"member {shown(info.filename)}"
        try:
            with self._zip.open(info) as fp:
                shape, fortran_order, dtype = self._header(fp, info, key)
                header_bytes = fp.tell()
                count = math.prod(shape)
                nbytes = count * dtype.itemsize
                described = f"shape {shape} of dtype {dtype.str} ({nbytes} bytes)"
                if nbytes > MAX_ARRAY_BYTES:
                    raise MotionFileError(self.path, f"{member} claims {described}, more than the "
                                          f"{MAX_ARRAY_BYTES / 2 ** 30:g} GiB motionpred reads "
                                          "(MAX_ARRAY_BYTES)", key=key)
                held = info.file_size - header_bytes
                if held != nbytes:
                    raise MotionFileError(self.path, f"{member}'s header claims {described}, but the "
                                          f"member holds {max(held, 0)} bytes of data (a corrupt "
                                          "or truncated file)", key=key)
                flat = np.empty(count, dtype=dtype)  # (count,)
                raw = flat.view(np.uint8)  # (nbytes,) filled in place, chunk by chunk
                filled = 0
                while filled < nbytes:
                    chunk = fp.read(min(_READ_CHUNK, nbytes - filled))
                    if not chunk:
                        raise MotionFileError(self.path, f"{member} ends after {filled} of its {nbytes} "
                                              "bytes of data", key=key)
                    raw[filled:filled + len(chunk)] = np.frombuffer(chunk, dtype=np.uint8)
                    filled += len(chunk)
                fp.read(1)  # reaching the member's end makes zipfile check its CRC
        except MotionFileError:
            raise
        except _ZIP_ERRORS as err:
            raise MotionFileError(self.path, f"{member} is damaged: {_reason(err)}", key=key) from None
        if dtype.kind == "U":
            self._check_code_points(flat, member, key)
        if fortran_order:
            return flat.reshape(shape[::-1]).transpose()
        return flat.reshape(shape)

    def _check_code_points(self, flat: np.ndarray, member: str, key: str) -> None:
        """Unicode arrays hold UCS-4 code points; any 32-bit value can be stored, but numpy raises
        SystemError converting one beyond U+10FFFF to str, and a lone surrogate cannot be written
        as UTF-8 (a file name, a BVH joint name, a terminal)."""
        codes = flat.view(flat.dtype.byteorder.replace("|", "=") + "u4")  # (count * chars,)
        bad = (codes > _MAX_CODE_POINT) | ((codes >= _SURROGATES[0]) & (codes <= _SURROGATES[1]))
        if bad.any():
            raise MotionFileError(self.path, f"{member} holds text that is not valid Unicode (code "
                                  f"point {int(codes[np.argmax(bad)]):#x})", key=key)

    def _header(self, fp, info: zipfile.ZipInfo, key: str) -> tuple[tuple[int, ...], bool, np.dtype]:
        """Parse and check the .npy header at the start of member `info`."""
        member = f"member {shown(info.filename)}"
        start = fp.read(len(NPY_MAGIC) + 2)
        if start[:len(NPY_MAGIC)] != NPY_MAGIC:
            raise MotionFileError(self.path, f"{member} is not a .npy array (it starts with "
                                  f"{shown(start[:len(NPY_MAGIC)])}, not {shown(NPY_MAGIC)})", key=key)
        version = tuple(start[len(NPY_MAGIC):])
        reader = _HEADER_READERS.get(version)
        if reader is None:  # 3.0 only differs by UTF-8 field names, i.e. structured dtypes
            raise MotionFileError(self.path, f"{member} is a .npy of format version {version}; "
                                  "motionpred reads versions 1.0 and 2.0", key=key)
        try:
            shape, fortran_order, dtype = reader(fp)
        except Exception as err:  # noqa: BLE001
            # numpy parses the header dict as Python source (ast, and tokenize for Python 2 era
            # headers) and builds a dtype from it: ValueError, TypeError, OverflowError,
            # SyntaxError, RecursionError and tokenize.TokenError have all been seen on bad bytes
            raise MotionFileError(self.path, f"{member} has a malformed .npy header: {_reason(err)}",
                                  key=key) from None
        shape = tuple(int(d) for d in shape)
        if any(d < 0 for d in shape):
            raise MotionFileError(self.path, f"{member}'s header claims the negative shape {shape}",
                                  key=key)
        if dtype.hasobject:
            raise MotionFileError(self.path, f"{member} holds Python objects (dtype {dtype}), which "
                                  "only pickle can load; motionpred reads .npz files without pickle: "
                                  "re-save it as a plain numeric or string array", key=key)
        if (dtype.names is not None or dtype.subdtype is not None or dtype.kind not in _PLAIN_KINDS
                or dtype.itemsize == 0):
            raise MotionFileError(self.path, f"{member} has dtype {dtype}; motionpred reads plain "
                                  "numeric, bool or string arrays", key=key)
        return shape, fortran_order, dtype


def _reason(err: BaseException) -> str:
    """One line of an exception's text (numpy's header errors span several)."""
    text = str(err).strip().splitlines()
    first = text[0] if text else type(err).__name__
    return first if len(first) <= 200 else first[:200] + "..."

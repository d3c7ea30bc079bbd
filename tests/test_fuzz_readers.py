"""Fuzzing every reader: a mutated file loads as a valid Motion or raises a MotionFileError naming
it, never another exception, in bounded memory and time.

Every reader (exp-map .txt, .bvh, .asf/.amc, AMASS .npz, motionpred .npz, DIP .pkl) starts from
seed files made by the project's writers (and, when MOTIONPRED_DATA is set, the first frames of
the real CMU files), mutated case by case: truncation, byte flips, inserted, deleted and
duplicated bytes, non-UTF-8 bytes, numbers replaced by huge, negative, NaN or malformed ones
(anywhere, and in BVH headers: Frames, Frame Time, CHANNELS, OFFSET), lines deleted, duplicated or
swapped, keywords exchanged; for .npz, rewritten .npy headers (shape, dtype, order), poisoned
values, changed shapes and dtypes, members dropped or renamed, deflate; for pickles, poisoned
poses, other shapes, dtypes and protocols. Everything is seeded: case i of a reader is always
the same file.

Cases per reader: DEFAULT_CASES, or MOTIONPRED_FUZZ_CASES=N. The figures are printed at the end of
the run (and written as JSON to $MOTIONPRED_FUZZ_REPORT when set). The cases run in two worker
processes (`python tests/test_fuzz_readers.py worker ...`) whose address space is limited to what
they hold after importing plus MAX_EXTRA_MEMORY, so an allocation beyond it is a MemoryError and
counts as a failure; a case running longer than CASE_TIMEOUT_S fails too. One case is rebuilt with

    python tests/test_fuzz_readers.py case READER INDEX [--data DIR]

which writes its files into a temporary folder and reads them, printing the outcome.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import pickle
import re
import resource
import signal
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

DEFAULT_CASES = 500  # per reader; MOTIONPRED_FUZZ_CASES overrides
SEED = 20240611
MAX_EXTRA_MEMORY = 2 * 2 ** 30  # bytes a worker may add to its address space after its imports
CASE_TIMEOUT_S = 10
MAX_MESSAGE_CHARS = 1000  # an error message is a line for a person, not a dump of the file
WORKER_TIMEOUT_S = 900
SEED_FRAMES = 12  # frames kept of each real file: enough structure, fast to read
READERS = ("expmap", "bvh", "asfamc", "amass", "npz", "dip")
# two workers for two cores, about equally busy
WORKER_READERS = (("bvh", "asfamc", "dip"), ("expmap", "amass", "npz"))

NASTY_NUMBERS = (b"1e300", b"-1e300", b"1e-320", b"nan", b"-nan", b"inf", b"-inf", b"0", b"-0", b"-1",
                 b"1e5000", b"99999999999999999999999", b"9" * 5000, "\u00b2".encode(), b"",
                 b"0x10", b"1_000", b"1e", b"--1", b"1.7976931348623157e308", b"2.5e-308",
                 b"1000000", b"65536", b"4294967296", b"3", b"12")
NASTY_FLOATS = (np.nan, np.inf, -np.inf, 1e300, -1e300, 1e-320, 1e8, -1e5, 0.0)
NASTY_DIMENSIONS = (0, 1, 2, 3, -1, 7, 156, 10 ** 6, 10 ** 10, 2 ** 62, 2 ** 64)
NASTY_DESCRS = ("'<f8'", "'>f8'", "'<f4'", "'<i8'", "'|b1'", "'<c16'", "'|O'", "'<U0'", "'<U8'",
                "'|S4'", "'|V8'", "'<M8[s]'", "[('a', '<f8')]", "('<f8', (3,))", "'<f16'", "'x'",
                "12", "None")
NON_UTF8 = (b"\xff", b"\xfe\xff", b"\xc3\x28", b"\xed\xa0\x80", b"\xf4\x90\x80\x80", b"\x00", b"\x80abc")
KEYWORDS = {
    ".bvh": (b"HIERARCHY", b"ROOT", b"JOINT", b"End Site", b"OFFSET", b"CHANNELS", b"{", b"}", b"MOTION",
             b"Frames:", b"Frame Time:", b"Xrotation", b"Zposition"),
    ".asf": (b"begin", b"end", b":root", b":bonedata", b":hierarchy", b":units", b"name", b"direction",
             b"length", b"axis", b"dof", b"limits", b"order", b"position", b"orientation", b"root",
             b"angle", b"rad", b"deg", b"XYZ", b"ZZZ"),
    ".amc": (b":DEGREES", b":RADIANS", b":FULLY-SPECIFIED", b"root", b"lfemur", b"1", b"2", b"-3"),
    ".txt": (b",", b",,", b"\n", b" "),
}
_NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


@dataclass
class Seed:
    label: str
    files: dict[str, bytes]  # file name -> content
    target: str  # the file `motionpred.load` reads
    arrays: dict[str, np.ndarray] | None = None  # .npz / .pkl seeds: what the file holds


# --- seeds ----------------------------------------------------------------------------------------

def _small_motion(joints: int, frames: int, seed: int):
    from motionpred import Motion, Skeleton
    rng = np.random.default_rng(seed)
    parents = [-1] + [int(rng.integers(0, j)) for j in range(1, joints)]
    skeleton = Skeleton(names=[f"j{j}" for j in range(joints)], parents=parents,
                        offsets=rng.normal(size=(joints, 3)), units="cm")
    return Motion(rotations=rng.normal(scale=0.6, size=(frames, joints, 3)), fps=30.0, skeleton=skeleton,
                  root_translation=rng.normal(scale=10, size=(frames, 3)))


def _written(write: Callable[[Path], None], name: str) -> bytes:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / name
        write(path)
        return path.read_bytes()


def _head_lines(path: Path, count: int) -> bytes:
    with open(path, "rb") as f:
        return b"".join(f.readline() for _ in range(count))


def build_seeds(reader: str, data: Path | None) -> list[Seed]:
    """Valid files for `reader`: synthetic ones, and real ones when `data` holds them."""
    from motionpred.formats import bvh, npz
    from test_asfamc import ASF, amc_text, random_frames

    seeds: list[Seed] = []
    real = data if data is not None and data.is_dir() else None
    if reader == "expmap":
        rng = np.random.default_rng(1)
        for columns in (117, 99):
            values = rng.normal(scale=0.8, size=(SEED_FRAMES, columns))
            text = "".join(",".join(f"{v:.8f}" for v in row) + "\n" for row in values)
            seeds.append(Seed(f"synthetic {columns} columns", {"clip.txt": text.encode()}, "clip.txt"))
        if real is not None:
            for path in sorted((real / "cmu-expmap").glob("*/*/*.txt"))[:2]:
                seeds.append(Seed(f"real {path.name}", {"clip.txt": _head_lines(path, SEED_FRAMES)}, "clip.txt"))
    elif reader == "bvh":
        for joints, seed in ((4, 0), (9, 1)):
            motion = _small_motion(joints, SEED_FRAMES, seed)
            seeds.append(Seed(f"synthetic {joints} joints", {"clip.bvh": _written(
                lambda p: bvh.write(motion, p), "clip.bvh")}, "clip.bvh"))
        if real is not None:
            for path in sorted((real / "cmu-bvh").glob("*.bvh")):
                text = path.read_bytes()
                header, _, rows = text.partition(b"\nMOTION")
                lines = rows.splitlines(keepends=True)  # '', Frames, Frame Time, rows...
                body = b"".join([b"\nMOTION\n", b"Frames: %d\n" % SEED_FRAMES, lines[2]] + lines[3:3 + SEED_FRAMES])
                seeds.append(Seed(f"real {path.name}", {"clip.bvh": header + body}, "clip.bvh"))
    elif reader == "asfamc":
        frames = random_frames(SEED_FRAMES)
        seeds.append(Seed("synthetic", {"07.asf": ASF.encode(), "07_01.amc": amc_text(frames).encode()},
                          "07_01.amc"))
        if real is not None:
            for asf in sorted((real / "cmu-asfamc").glob("*.asf")):
                amc = asf.with_name(asf.stem + "_01.amc")
                if amc.exists():
                    lines = amc.read_bytes().splitlines(keepends=True)
                    starts = [i for i, line in enumerate(lines) if line.strip().isdigit()]
                    end = starts[SEED_FRAMES] if len(starts) > SEED_FRAMES else len(lines)
                    seeds.append(Seed(f"real {amc.name}", {"07.asf": asf.read_bytes(),
                                                           "07_01.amc": b"".join(lines[:end])}, "07_01.amc"))
    elif reader == "amass":
        rng = np.random.default_rng(2)
        for columns in (156, 72, 165):
            arrays = {"poses": rng.normal(scale=0.5, size=(SEED_FRAMES, columns)),
                      "trans": rng.normal(size=(SEED_FRAMES, 3)), "mocap_framerate": np.array(120.00004),
                      "betas": np.zeros(16), "gender": np.array("female")}
            seeds.append(Seed(f"synthetic {columns} columns", {"clip.npz": _npz_bytes(arrays)}, "clip.npz",
                              arrays))
    elif reader == "npz":
        motions = [("synthetic", _small_motion(5, SEED_FRAMES, 3))]
        if real is not None:
            for path in sorted((real / "cmu-bvh").glob("*.bvh"))[:1]:
                motions.append((f"real {path.name}", bvh.read(path)[:SEED_FRAMES]))
        for label, motion in motions:
            content = _written(lambda p: npz.write(motion, p), "clip.npz")
            with zipfile.ZipFile(io.BytesIO(content)) as archive:
                arrays = {name[:-4]: np.load(io.BytesIO(archive.read(name))) for name in archive.namelist()}
            seeds.append(Seed(label, {"clip.npz": content}, "clip.npz", arrays))
    elif reader == "dip":
        from scipy.spatial.transform import Rotation
        poses = Rotation.random(SEED_FRAMES * 15, random_state=4).as_matrix().reshape(SEED_FRAMES, 135)
        arrays = {"poses": poses, "acc": np.zeros((SEED_FRAMES, 6, 3), dtype=np.float32)}
        for protocol in (2, 4):
            seeds.append(Seed(f"synthetic protocol {protocol}",
                              {"clip.pkl": pickle.dumps(arrays, protocol=protocol)}, "clip.pkl", arrays))
    else:
        raise ValueError(f"unknown reader {reader!r}")
    return seeds


# --- mutations ------------------------------------------------------------------------------------

def _npy(array: np.ndarray, header: str | None = None) -> bytes:
    """A .npy member; `header` replaces the header dict's text (the data stays)."""
    if header is None:
        buffer = io.BytesIO()
        np.lib.format.write_array(buffer, array, allow_pickle=True)
        return buffer.getvalue()
    text = header.encode("latin1")
    total = len(text) + 1 + 10
    text += b" " * ((-total) % 64) + b"\n"
    prefix = b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") if len(text) < 65536 else \
        b"\x93NUMPY\x02\x00" + len(text).to_bytes(4, "little")
    data = array.tobytes() if array.dtype != object else b""
    return prefix + text + data


def _npz_bytes(arrays: dict[str, np.ndarray], members: dict[str, bytes] | None = None,
               compression: int = zipfile.ZIP_STORED) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=compression) as archive:
        for key, value in arrays.items():
            data = (members or {}).get(key)
            archive.writestr(f"{key}.npy", data if data is not None else _npy(np.asarray(value)))
    return buffer.getvalue()


def _pick(rng: np.random.Generator, options):
    return options[int(rng.integers(len(options)))]


def _truncate(rng, data: bytes) -> tuple[str, bytes]:
    at = int(rng.integers(0, max(len(data), 1)))
    return f"truncated to {at} bytes", data[:at]


def _flip(rng, data: bytes) -> tuple[str, bytes]:
    raw = bytearray(data)
    if not raw:
        return "flip of nothing", data
    where = sorted(int(i) for i in rng.integers(0, len(raw), size=int(rng.integers(1, 9))))
    for i in where:
        raw[i] ^= int(rng.integers(1, 256))
    return f"bytes flipped at {where}", bytes(raw)


def _insert(rng, data: bytes) -> tuple[str, bytes]:
    at = int(rng.integers(0, len(data) + 1))
    extra = rng.integers(0, 256, size=int(rng.integers(1, 17))).astype(np.uint8).tobytes()
    return f"{len(extra)} random bytes inserted at {at}", data[:at] + extra + data[at:]


def _delete(rng, data: bytes) -> tuple[str, bytes]:
    at = int(rng.integers(0, max(len(data), 1)))
    size = int(rng.integers(1, 65))
    return f"{size} bytes deleted at {at}", data[:at] + data[at + size:]


def _duplicate(rng, data: bytes) -> tuple[str, bytes]:
    a, b = sorted(int(i) for i in rng.integers(0, max(len(data), 1), size=2))
    at = int(rng.integers(0, len(data) + 1))
    return f"bytes {a}:{b} copied to {at}", data[:at] + data[a:b] + data[at:]


def _non_utf8(rng, data: bytes) -> tuple[str, bytes]:
    at = int(rng.integers(0, len(data) + 1))
    extra = _pick(rng, NON_UTF8)
    return f"{extra!r} inserted at {at}", data[:at] + extra + data[at:]


def _long_token(rng, data: bytes) -> tuple[str, bytes]:
    at = int(rng.integers(0, len(data) + 1))
    size = int(rng.integers(100, 20001))
    return f"a {size}-byte token inserted at {at}", data[:at] + b"x" * size + data[at:]


BYTE_MUTATIONS = (_truncate, _flip, _insert, _delete, _duplicate, _non_utf8, _long_token)


def _number(rng, data: bytes, header_only: bool = False) -> tuple[str, bytes]:
    end = len(data)
    if header_only:  # BVH: the HIERARCHY and the MOTION header, up to the first frame row
        motion = data.find(b"MOTION")
        end = data.find(b"\n", data.find(b"Frame Time", motion) + 1) if motion >= 0 else len(data)
        end = end if end > 0 else len(data)
    matches = [m for m in _NUMBER.finditer(data, 0, end)]
    if not matches:
        return _flip(rng, data)
    match = _pick(rng, matches)
    new = _pick(rng, NASTY_NUMBERS)
    where = "header number" if header_only else "number"
    shown = f"{new[:20]!r}" + (f"... ({len(new)} bytes)" if len(new) > 20 else "")
    return (f"{where} {match.group()!r} at {match.start()} -> {shown}",
            data[:match.start()] + new + data[match.end():])


def _lines(rng, data: bytes) -> tuple[str, bytes]:
    lines = data.splitlines(keepends=True)
    if len(lines) < 2:
        return _truncate(rng, data)
    i, j = (int(k) for k in rng.integers(0, len(lines), size=2))
    action = _pick(rng, ("delete", "duplicate", "swap"))
    if action == "delete":
        del lines[i]
    elif action == "duplicate":
        lines.insert(j, lines[i])
    else:
        lines[i], lines[j] = lines[j], lines[i]
    return f"line {i + 1} {action}d" + (f" with {j + 1}" if action != "delete" else ""), b"".join(lines)


def _keyword(rng, data: bytes, suffix: str) -> tuple[str, bytes]:
    words = KEYWORDS[suffix]
    present = [w for w in words if w in data]
    if not present:
        return _lines(rng, data)
    old, new = _pick(rng, present), _pick(rng, words)
    starts = [m.start() for m in re.finditer(re.escape(old), data)]
    at = _pick(rng, starts)
    return f"{old!r} at {at} -> {new!r}", data[:at] + new + data[at + len(old):]


def _mutate_text(rng, data: bytes, suffix: str) -> tuple[str, bytes]:
    kind = int(rng.integers(10))
    if kind < 3:
        return _number(rng, data, header_only=suffix == ".bvh" and kind == 0)
    if kind < 5:
        return _lines(rng, data)
    if kind < 6:
        return _keyword(rng, data, suffix)
    return _pick(rng, BYTE_MUTATIONS)(rng, data)


def _poisoned(rng, value: np.ndarray) -> tuple[str, np.ndarray]:
    value = np.array(value, dtype=np.float64, copy=True)
    if value.size == 0:
        return "nothing to poison", value
    nasty = _pick(rng, NASTY_FLOATS)
    where = tuple(int(rng.integers(0, max(d, 1))) for d in value.shape)
    value[where] = nasty
    return f"value at {where} -> {nasty}", value


def _reshaped(rng, value: np.ndarray) -> tuple[str, np.ndarray]:
    choice = int(rng.integers(5))
    if choice == 0 and value.ndim:
        return "first axis cut to 0", value[:0]
    if choice == 1 and value.ndim:
        return "last column dropped", value[..., :-1]
    if choice == 2:
        return "flattened", value.reshape(-1)
    if choice == 3:
        return "made 0-d", np.asarray(value.reshape(-1)[:1].reshape(()) if value.size else 0.0)
    return "an axis added", value[None]


def _retyped(rng, value: np.ndarray) -> tuple[str, np.ndarray]:
    dtype = np.dtype(_pick(rng, (np.float32, np.int64, np.bool_, np.complex128, "U3", "S3", object)))
    try:
        return f"cast to {dtype}", value.astype(dtype)
    except (ValueError, TypeError):  # text that is not a number
        return "cast to object", value.astype(object)


def _mutate_npz(rng, seed: Seed) -> tuple[str, bytes]:
    arrays = dict(seed.arrays)
    data = seed.files[seed.target]
    kind = int(rng.integers(12))
    if kind < 3:
        return _pick(rng, BYTE_MUTATIONS)(rng, data)
    key = _pick(rng, sorted(arrays))
    value = np.asarray(arrays[key])
    members: dict[str, bytes] = {}
    if kind < 6:  # a rewritten .npy header over the same data
        shape = tuple(_pick(rng, NASTY_DIMENSIONS) if rng.random() < 0.5 else d for d in value.shape)
        if rng.random() < 0.3:
            shape = shape + (_pick(rng, NASTY_DIMENSIONS),)
        descr = _pick(rng, NASTY_DESCRS) if rng.random() < 0.4 else repr(value.dtype.str)
        fortran = bool(rng.random() < 0.3)
        header = f"{{'descr': {descr}, 'fortran_order': {fortran}, 'shape': {shape!r}, }}"
        if rng.random() < 0.1:
            header = header[:int(rng.integers(len(header)))]
        members[key] = _npy(value, header)
        what = f"[{key}] header -> {header[:120]}"
    elif kind < 8 and value.dtype.kind in "fiub":
        what, arrays[key] = _poisoned(rng, value)
        what = f"[{key}] {what}"
    elif kind < 9:
        what, arrays[key] = _reshaped(rng, value)
        what = f"[{key}] {what}"
    elif kind < 10:
        what, arrays[key] = _retyped(rng, value)
        what = f"[{key}] {what}"
    elif kind < 11:
        del arrays[key]
        what = f"[{key}] removed"
    else:
        arrays[key + "_renamed"] = arrays.pop(key)
        what = f"[{key}] renamed"
    compression = zipfile.ZIP_DEFLATED if rng.random() < 0.3 else zipfile.ZIP_STORED
    content = _npz_bytes(arrays, members, compression)
    if rng.random() < 0.15:
        extra, content = _pick(rng, BYTE_MUTATIONS)(rng, content)
        what += f", then {extra}"
    return what, content


def _mutate_pickle(rng, seed: Seed) -> tuple[str, bytes]:
    data = seed.files[seed.target]
    kind = int(rng.integers(10))
    if kind < 5:
        return _pick(rng, BYTE_MUTATIONS)(rng, data)
    obj: object = dict(seed.arrays)
    poses = seed.arrays["poses"]
    if kind == 5:
        what, obj["poses"] = _poisoned(rng, poses)
    elif kind == 6:
        what, obj["poses"] = _reshaped(rng, poses)
    elif kind == 7:
        what, obj["poses"] = _retyped(rng, poses)
    elif kind == 8:
        choice = int(rng.integers(4))
        what = ("poses removed", "poses as a list", "a list of the dict", "poses as text")[choice]
        if choice == 0:
            del obj["poses"]
        elif choice == 1:
            obj["poses"] = poses.tolist()
        elif choice == 2:
            obj = [obj]
        else:
            obj["poses"] = "poses"
    else:
        what = "poses scaled (not rotations)"
        obj["poses"] = poses * float(rng.uniform(-3, 3))
    protocol = int(rng.integers(0, 6))
    return f"{what}, protocol {protocol}", pickle.dumps(obj, protocol=protocol)


def mutate(rng: np.random.Generator, seed: Seed) -> tuple[str, dict[str, bytes]]:
    """A mutated copy of the seed's files, and what was done."""
    files = dict(seed.files)
    name = seed.target
    if len(files) > 1 and rng.random() < 0.35:  # an .asf beside its .amc
        name = _pick(rng, sorted(n for n in files if n != seed.target))
    suffix = Path(name).suffix
    if suffix == ".npz":
        what, files[name] = _mutate_npz(rng, seed)
    elif suffix == ".pkl":
        what, files[name] = _mutate_pickle(rng, seed)
    else:
        what, files[name] = _mutate_text(rng, files[name], suffix)
    return f"{name}: {what}", files


# --- one case -------------------------------------------------------------------------------------

class CaseTimeout(BaseException):
    """Raised by the alarm: a BaseException, so that no reader's `except Exception` hides it."""


def _on_alarm(signum, frame):
    raise CaseTimeout(f"still running after {CASE_TIMEOUT_S} s")


def check_motion(motion) -> str | None:
    """What is wrong with a Motion a reader returned, or None."""
    from motionpred import Motion
    from motionpred.motion import MAX_FPS, MAX_ROTATION, MIN_FPS
    if not isinstance(motion, Motion):
        return f"returned {type(motion).__name__}, not a Motion"
    rot = motion.rotations
    if rot.ndim != 3 or rot.shape[1:] != (len(motion.skeleton), 3) or rot.dtype != np.float64:
        return f"rotations {rot.dtype} {rot.shape} for {len(motion.skeleton)} joints"
    if not (np.abs(rot) <= MAX_ROTATION).all():
        return "rotations not finite or beyond MAX_ROTATION"
    trans = motion.root_translation
    if trans is not None and (trans.shape != (rot.shape[0], 3) or not np.isfinite(trans).all()):
        return f"root_translation {trans.shape} not matching or not finite"
    if not MIN_FPS <= motion.fps <= MAX_FPS:
        return f"fps {motion.fps}"
    if not np.isfinite(motion.skeleton.offsets).all():
        return "offsets not finite"
    if 0 < rot.shape[0] * rot.shape[1] <= 20000 and not np.isfinite(motion.positions()).all():
        return "forward kinematics not finite"
    return None


def run_case(folder: Path, files: dict[str, bytes], target: str) -> tuple[str, str]:
    """Write `files` into `folder`, load the target. Returns (outcome, detail): outcome is
    'motion', 'error' (a clean MotionFileError) or 'failure'."""
    import motionpred
    from motionpred.errors import MotionFileError, MotionpredError

    for old in folder.iterdir():
        old.unlink()
    for name, content in files.items():
        (folder / name).write_bytes(content)
    path = folder / target
    signal.alarm(CASE_TIMEOUT_S)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                motion = motionpred.load(path)
            except MotionpredError as err:
                text = str(err)
                if not isinstance(err, MotionFileError):
                    return "failure", f"{type(err).__name__} that is no MotionFileError: {text[:300]}"
                if Path(err.path).name not in files:
                    return "failure", f"MotionFileError of another file {err.path!r}: {text[:300]}"
                if "\n" in text or len(text) > MAX_MESSAGE_CHARS:
                    return "failure", f"a message of {len(text)} characters / {text.count(chr(10)) + 1} lines: {text[:300]!r}"
                if "MemoryError" in text or "RecursionError" in text:
                    return "failure", f"a {text[:300]}"
                outcome, detail = "error", text
            else:
                problem = check_motion(motion)
                outcome, detail = ("failure", f"invalid Motion: {problem}") if problem else ("motion", "")
        numeric = [w for w in caught if issubclass(w.category, RuntimeWarning)]
        if numeric and outcome != "failure":
            return "failure", f"numpy warned: {numeric[0].message}"
        return outcome, detail
    except CaseTimeout as err:
        return "failure", str(err)
    except Exception as err:  # the point of the fuzzer: a reader let something through
        frames = traceback.extract_tb(err.__traceback__)[-3:]
        where = " <- ".join(f"{Path(f.filename).name}:{f.lineno}" for f in reversed(frames))
        return "failure", f"{type(err).__name__}: {str(err)[:300]} (at {where})"
    finally:
        signal.alarm(0)


def _case(seeds: list[Seed], reader_index: int, index: int) -> tuple[Seed, str, dict[str, bytes]]:
    rng = np.random.default_rng([SEED, reader_index, index])
    seed = seeds[int(rng.integers(len(seeds)))]
    what, files = mutate(rng, seed)
    return seed, what, files


# --- worker process --------------------------------------------------------------------------------

def _limit_memory() -> int | None:
    """Cap the address space at its current size plus MAX_EXTRA_MEMORY; returns the cap."""
    try:
        status = Path("/proc/self/status").read_text()
    except OSError:
        return None  # not Linux: the RSS check of the test still applies
    size = int(re.search(r"VmSize:\s+(\d+) kB", status).group(1)) * 1024
    cap = size + MAX_EXTRA_MEMORY
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    return cap


def _rss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux reports kB


def worker(readers: list[str], cases: int, data: Path | None, out: Path) -> None:
    import motionpred  # noqa: F401  (imported before the address-space cap)
    import torch  # noqa: F401

    signal.signal(signal.SIGALRM, _on_alarm)
    seeds = {reader: build_seeds(reader, data) for reader in readers}
    start_rss = _rss()
    cap = _limit_memory()
    report = {"readers": {}, "address_space_cap": cap, "start_rss": start_rss}
    with tempfile.TemporaryDirectory() as tmp:
        for reader in readers:
            folder = Path(tmp) / reader
            folder.mkdir()
            counts = {"cases": 0, "motion": 0, "error": 0, "failure": 0}
            failures = []
            for seed in seeds[reader]:  # the seeds themselves must read
                outcome, detail = run_case(folder, seed.files, seed.target)
                if outcome != "motion":
                    failures.append({"case": f"seed {seed.label}", "mutation": "none", "detail": detail})
            began = time.perf_counter()
            index = READERS.index(reader)
            for i in range(cases):
                seed, what, files = _case(seeds[reader], index, i)
                outcome, detail = run_case(folder, files, seed.target)
                counts["cases"] += 1
                counts[outcome] += 1
                if outcome == "failure":
                    failures.append({"case": i, "seed": seed.label, "mutation": what, "detail": detail})
            counts["seconds"] = round(time.perf_counter() - began, 2)
            counts["seeds"] = [s.label for s in seeds[reader]]
            report["readers"][reader] = {**counts, "failures": failures}
    report["peak_rss"] = _rss()
    out.write_text(json.dumps(report, indent=1))


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    w = sub.add_parser("worker")
    w.add_argument("--readers", required=True)
    w.add_argument("--cases", type=int, required=True)
    w.add_argument("--data")
    w.add_argument("--out", required=True)
    c = sub.add_parser("case")
    c.add_argument("reader", choices=READERS)
    c.add_argument("index", type=int)
    c.add_argument("--data", default=os.environ.get("MOTIONPRED_DATA"))
    args = parser.parse_args(argv)
    data = Path(args.data) if args.data else None
    if args.command == "worker":
        worker(args.readers.split(","), args.cases, data, Path(args.out))
        return
    signal.signal(signal.SIGALRM, _on_alarm)
    seed, what, files = _case(build_seeds(args.reader, data), READERS.index(args.reader), args.index)
    folder = Path(tempfile.mkdtemp(prefix=f"fuzz-{args.reader}-{args.index}-"))
    outcome, detail = run_case(folder, files, seed.target)
    print(f"seed: {seed.label}\nmutation: {what}\nfiles: {folder}\noutcome: {outcome}\n{detail}")


# --- the tests ------------------------------------------------------------------------------------

def _cases() -> int:
    value = os.environ.get("MOTIONPRED_FUZZ_CASES", "")
    return int(value) if value.strip() else DEFAULT_CASES


@pytest.fixture(scope="module")
def fuzz_report(request, tmp_path_factory) -> dict:
    """Both workers' reports, merged; the figures are printed once."""
    cases = _cases()
    data = os.environ.get("MOTIONPRED_DATA")
    folder = tmp_path_factory.mktemp("fuzz")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent.parent), str(Path(__file__).parent),
                                          os.environ.get("PYTHONPATH", "")])}
    began = time.perf_counter()
    processes = []
    for k, readers in enumerate(WORKER_READERS):
        command = [sys.executable, __file__, "worker", "--readers", ",".join(readers), "--cases", str(cases),
                   "--out", str(folder / f"worker{k}.json")]
        if data:
            command += ["--data", data]
        processes.append(subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
    reports = []
    for k, process in enumerate(processes):
        try:
            output, _ = process.communicate(timeout=WORKER_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            output, _ = process.communicate()
            pytest.fail(f"fuzz worker {k} ran past {WORKER_TIMEOUT_S} s:\n{output.decode(errors='replace')[-3000:]}")
        if process.returncode != 0:
            pytest.fail(f"fuzz worker {k} died (exit {process.returncode}):\n"
                        f"{output.decode(errors='replace')[-3000:]}")
        reports.append(json.loads((folder / f"worker{k}.json").read_text()))
    merged = {"cases_per_reader": cases, "seed": SEED, "data": data or None,
              "seconds": round(time.perf_counter() - began, 1), "readers": {}, "workers": []}
    for report in reports:
        merged["readers"].update(report.pop("readers"))
        merged["workers"].append(report)
    lines = [f"fuzz: {cases} cases per reader, seed {SEED}, real seeds from {data or '(none)'}, "
             f"{merged['seconds']} s in {len(processes)} workers"]
    for reader in READERS:
        r = merged["readers"][reader]
        lines.append(f"  {reader:7s} {r['cases']:6d} cases: {r['motion']:6d} valid Motion, {r['error']:6d} "
                     f"clean errors, {r['failure']:4d} failures ({r['seconds']} s; seeds: {', '.join(r['seeds'])})")
    for k, w in enumerate(merged["workers"]):
        lines.append(f"  worker {k}: peak RSS {w['peak_rss'] / 2 ** 20:.0f} MiB (after imports "
                     f"{w['start_rss'] / 2 ** 20:.0f} MiB), address space capped at "
                     f"{(w['address_space_cap'] or 0) / 2 ** 30:.1f} GiB")
    capture = request.config.pluginmanager.getplugin("capturemanager")
    if capture is not None:  # shown without -s too: the figures are the point of the run
        with capture.global_and_fixture_disabled():
            print("\n" + "\n".join(lines))
    else:
        print("\n".join(lines))
    if os.environ.get("MOTIONPRED_FUZZ_REPORT"):
        Path(os.environ["MOTIONPRED_FUZZ_REPORT"]).write_text(json.dumps(merged, indent=1))
    return merged


@pytest.mark.parametrize("reader", READERS)
def test_mutated_files_load_or_fail_cleanly(fuzz_report, reader):
    result = fuzz_report["readers"][reader]
    assert result["cases"] == fuzz_report["cases_per_reader"]
    shown = "\n".join(f"  case {f['case']} ({f.get('seed', '')}; {f['mutation']}): {f['detail']}"
                      for f in result["failures"][:15])
    assert not result["failures"], (
        f"{len(result['failures'])} of {result['cases']} {reader} cases failed (rebuild one with "
        f"`python tests/test_fuzz_readers.py case {reader} INDEX`):\n{shown}")


def test_memory_stays_bounded(fuzz_report):
    for k, w in enumerate(fuzz_report["workers"]):
        grown = w["peak_rss"] - w["start_rss"]
        assert grown < MAX_EXTRA_MEMORY, f"worker {k} grew by {grown / 2 ** 20:.0f} MiB"


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    main(sys.argv[1:])

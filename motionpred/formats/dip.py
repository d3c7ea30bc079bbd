"""DIP's AMASS pickles, the input of fairmotion's motion-prediction task -> 24-joint SMPL `Motion`.

A file is a pickled dict whose `poses` (N, 135) holds, per frame, 15 SMPL joints x a 3x3 rotation
matrix (row-major, 9 values), at 60 fps. The 15 joints are `skeletons.SMPL_MAJOR_JOINTS`, in that
order; as fairmotion does, the other 9 SMPL joints (pelvis, ankles, feet, wrists, hands) are the
identity, so these clips have no global orientation and no translation: the skeleton is
`smpl_skeleton(up_axis="y")`, the SMPL body frame. Other keys (DIP's synthetic IMU data) are
ignored.

Pickles can run code when loaded. This reader unpickles with a restricted unpickler that admits
only what numpy arrays and plain Python values need, and refuses every other global with a
MotionFileError, before anything is called. DIP wrote its pickles with Python 2, so byte strings
are decoded as latin-1 (what numpy needs to rebuild Python 2 arrays).
"""

from __future__ import annotations

import builtins
import importlib
import io
import os
import pickle
import pickletools
from pathlib import Path
from typing import Any, BinaryIO, Callable

import numpy as np

from motionpred.errors import MotionFileError
from motionpred.formats import skeletons
from motionpred.formats._common import cut, file_errors, listed, shown
from motionpred.motion import Motion, fps_problem
from motionpred.rotations import rotmat_to_aa_np

DIP_FPS = 60.0
ROTMAT_VALUES = 9  # a row-major 3x3 matrix per joint
# |R R^T - I| and |det R - 1| allowed before a matrix is not a rotation: DIP stores float32-era
# values, whose products are off by ~1e-7; 1e-3 still rejects anything that is not a rotation.
ROTATION_TOLERANCE = 1e-3

# The deepest nesting of containers a pickle may build. DIP's files are a dict of arrays (depth ~4);
# hashing a dict key that is a tuple nested ~10^5 deep overflows the C stack inside the unpickler
# (a crash, not an exception), so `_check_opcodes` refuses such files before unpickling.
MAX_PICKLE_DEPTH = 1000

# Python 2 pickles name builtins "__builtin__" and some types by their Python 2 names; the
# default Unpickler.find_class maps them, an overriding one has to do it itself.
_PY2_BUILTINS = {"unicode": "str", "long": "int"}
_SAFE_BUILTINS = frozenset({"dict", "list", "tuple", "str", "int", "float", "bytes", "bytearray",
                            "set", "frozenset", "complex", "bool"})
_LATIN1_NAMES = frozenset({"latin1", "iso88591", "l1"})


def _latin1_encode(text: str, encoding: str = "latin1", errors: str = "strict") -> bytes:
    """Stand-in for _codecs.encode, which Python 3 pickles (protocol < 3) use to store bytes.

    Only the latin-1 codec is admitted, by name and without a codec lookup.
    """
    if encoding.lower().replace("-", "").replace("_", "") not in _LATIN1_NAMES:
        raise pickle.UnpicklingError(f"refusing _codecs.encode with codec {shown(encoding)}")
    return text.encode("latin1", errors)


def _numpy_global(names: tuple[str, ...], attribute: str) -> Callable[[], Any]:
    """A resolver for a numpy internal that moved (numpy.core -> numpy._core in numpy 2)."""
    def resolve() -> Any:
        for name in names:
            try:
                return getattr(importlib.import_module(name), attribute)
            except (ImportError, AttributeError):
                continue
        raise pickle.UnpicklingError(f"this numpy has no {names[0]}.{attribute}")
    return resolve


def _checked_reconstruct(resolve: Callable[[], Any]) -> Callable[[], Any]:
    """numpy's `_reconstruct(ndarray, (0,), b'b')`, the first step of unpickling an array (its
    `__setstate__` then fills it from bytes, checking their size). Any other call (another class,
    or a real shape, which would allocate it from nothing) is refused."""
    def checked(subtype: Any, shape: Any, dtype: Any) -> Any:
        if subtype is not _NDARRAY or tuple(shape) not in ((0,), ()):
            raise pickle.UnpicklingError(f"refusing numpy _reconstruct({shown(subtype)}, "
                                         f"{shown(shape)}, ...): a pickled array starts empty")
        return resolve()(np.ndarray, shape, dtype)
    return lambda: checked


class _NdarrayName:
    """Stands for `numpy.ndarray` in a pickle: only `_reconstruct` takes it, so a pickle cannot
    call the class itself (``ndarray((10**10,))`` allocates 80 GB)."""

    def __repr__(self) -> str:
        return "numpy.ndarray"

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        raise pickle.UnpicklingError("refusing to call numpy.ndarray: a pickled array is made by "
                                     "_reconstruct and filled from its bytes")


_NDARRAY = _NdarrayName()


def _from_data(cls: type) -> Callable[..., Any]:
    """`bytes` / `bytearray` as pickles use them (from a string or bytes); ``bytes(10**10)``, a size,
    would allocate and zero 10 GB, and is refused."""
    def make(*args: Any) -> Any:
        if args and isinstance(args[0], int):
            raise pickle.UnpicklingError(f"refusing {cls.__name__}({args[0]}): a size, not data")
        return cls(*args)
    return make


_MULTIARRAY = ("numpy._core.multiarray", "numpy.core.multiarray")
_NUMERIC = ("numpy._core.numeric", "numpy.core.numeric")
# (module, name) as written in the pickle -> resolver of the object it may stand for
_ALLOWED_GLOBALS: dict[tuple[str, str], Callable[[], Any]] = {
    **{(module, "_reconstruct"): _checked_reconstruct(_numpy_global(_MULTIARRAY, "_reconstruct"))
       for module in _MULTIARRAY},
    **{(module, "scalar"): _numpy_global(_MULTIARRAY, "scalar") for module in _MULTIARRAY},
    **{(module, "_frombuffer"): _numpy_global(_NUMERIC, "_frombuffer") for module in _NUMERIC},
    ("numpy", "ndarray"): lambda: _NDARRAY,
    ("numpy", "dtype"): lambda: np.dtype,
    ("_codecs", "encode"): lambda: _latin1_encode,
}


class _RestrictedUnpickler(pickle.Unpickler):
    """An Unpickler that resolves only numpy-array and plain-type globals."""

    def __init__(self, file: BinaryIO, path: Path):
        super().__init__(file, encoding="latin1")
        self._path = path

    def find_class(self, module: str, name: str) -> Any:
        if module in ("builtins", "__builtin__"):
            name = _PY2_BUILTINS.get(name, name) if module == "__builtin__" else name
            if name in ("bytes", "bytearray"):
                return _from_data(getattr(builtins, name))
            if name in _SAFE_BUILTINS:
                return getattr(builtins, name)
        elif (module, name) in _ALLOWED_GLOBALS:
            return _ALLOWED_GLOBALS[(module, name)]()
        raise MotionFileError(self._path, f"refusing to load {cut(module)}.{cut(name)}: only numpy "
                              "arrays and plain types are allowed in a DIP pickle")

    def persistent_load(self, pid: Any) -> Any:
        raise MotionFileError(self._path, "refusing a persistent id: only numpy arrays and plain "
                              "types are allowed in a DIP pickle")


def load_pickle(path: str | os.PathLike) -> Any:
    """Unpickle `path` with the restricted unpickler; anything but numpy arrays and plain types
    (and any malformed pickle) raises MotionFileError.

    The file is read whole and its opcodes checked first (`_check_opcodes`), so what unpickling
    allocates is bounded by the file's size, whatever lengths and indices the file claims.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise MotionFileError(path, f"cannot read file ({err.strerror or err})") from None
    try:
        _check_opcodes(path, data)
        return _RestrictedUnpickler(io.BytesIO(data), path).load()
    except MotionFileError:
        raise
    except Exception as err:  # a corrupt pickle fails in many ways (EOF, bad opcode, bad args)
        raise MotionFileError(path, f"not a readable pickle ({type(err).__name__}: "
                              f"{_first_line(err)})") from None


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return (text[0] if text else "")[:200]


class _Node:
    """A value on the simulated stack of `_check_opcodes`: how deeply it nests containers."""

    __slots__ = ("depth",)

    def __init__(self, depth: int):
        self.depth = depth


_MARK = object()  # a MARK on the simulated stack
_MEMO_PUT = frozenset({"PUT", "BINPUT", "LONG_BINPUT", "MEMOIZE"})
_MEMO_GET = frozenset({"GET", "BINGET", "LONG_BINGET"})
# opcodes that change the container below their arguments in place and leave it on the stack
_IN_PLACE = frozenset({"APPEND", "APPENDS", "SETITEM", "SETITEMS", "ADDITEMS", "BUILD"})


def _check_opcodes(path: Path, data: bytes) -> None:
    """Walk the pickle's opcodes without running them (pickletools), refusing what would make the C
    unpickler allocate beyond the file's size or overflow its stack.

    pickletools checks that every counted string or bytes has its bytes in the file (the C
    unpickler allocates the claimed length before reading it). Memo indices must not exceed the
    number of opcodes so far (the C memo is an array resized to twice the index: LONG_BINPUT
    0xFFFFFFF0 allocates 64 GB). The stack is simulated to bound the nesting depth (see
    MAX_PICKLE_DEPTH).
    """
    stack: list[Any] = []  # _Node or _MARK
    memo: dict[int, _Node] = {}

    def malformed(problem: str) -> MotionFileError:
        return MotionFileError(path, f"not a readable pickle ({problem})")

    for count, (opcode, arg, pos) in enumerate(pickletools.genops(data)):
        name = opcode.name
        if name in _MEMO_PUT:
            index = len(memo) if name == "MEMOIZE" else arg
            if not stack or stack[-1] is _MARK:
                raise malformed(f"{name} with nothing to store, at byte {pos}")
            if index > count:
                raise malformed(f"{name} to memo index {index} after {count} opcodes, at byte {pos}")
            memo[index] = stack[-1]
            continue
        if name in _MEMO_GET:
            if arg not in memo:
                raise malformed(f"{name} of memo index {arg}, which was never stored, at byte {pos}")
            stack.append(memo[arg])
            continue
        if name == "DUP":
            if not stack:
                raise malformed(f"DUP on an empty stack, at byte {pos}")
            stack.append(stack[-1])
            continue
        before, after = opcode.stack_before, opcode.stack_after
        consumed: list[_Node] = []
        below = len(before)
        if pickletools.markobject in before:
            if _MARK not in stack:
                raise malformed(f"{name} without a MARK, at byte {pos}")
            mark = len(stack) - 1 - stack[::-1].index(_MARK)
            consumed = stack[mark + 1:]
            del stack[mark:]
            below = before.index(pickletools.markobject)
        if len(stack) < below or _MARK in stack[len(stack) - below:]:
            raise malformed(f"{name} on a stack too short for it, at byte {pos}")
        args = stack[len(stack) - below:] if below else []
        del stack[len(stack) - below:]
        if after == [pickletools.markobject]:
            stack.append(_MARK)
            continue
        if not after:
            continue
        if name in _IN_PLACE:  # the container (args[0]) now holds the other arguments
            node = args[0]
            node.depth = max(node.depth, 1 + max((n.depth for n in args[1:] + consumed), default=0))
        else:  # a new value made of its arguments (none for a constant)
            node = _Node(1 + max((n.depth for n in args + consumed), default=0))
        if node.depth > MAX_PICKLE_DEPTH:
            raise malformed(f"containers nested more than {MAX_PICKLE_DEPTH} deep, at byte {pos}")
        stack.append(node)


def read(path: str | os.PathLike, fps: float | None = None) -> Motion:
    """Read a DIP AMASS pickle as a 24-joint SMPL Motion.

    Returns rotations (N, 24, 3) axis-angle radians (the 15 stored joints converted from their
    matrices, the others zero), root_translation None, fps `fps` or 60.
    """
    path = Path(path)
    data = load_pickle(path)
    if not isinstance(data, dict):
        raise MotionFileError(path, f"expected a dict with 'poses', found {type(data).__name__}")
    if "poses" not in data:
        # DIP-IMU's real recordings hold SMPL axis-angle poses under 'gt' instead
        hint = " (a DIP-IMU recording? its 'gt' poses are not this format)" if "gt" in data else ""
        keys = sorted(shown(k) if isinstance(k, str) else f"<{type(k).__name__}>" for k in data)
        raise MotionFileError(path, f"no 'poses'{hint}; keys found: [{listed(keys)}]", key="poses")
    try:
        poses = np.asarray(data["poses"])
    except (ValueError, TypeError) as err:
        raise MotionFileError(path, f"not an array ({err})", key="poses") from None
    num_major = len(skeletons.SMPL_MAJOR_JOINTS)
    expected_columns = num_major * ROTMAT_VALUES
    if poses.ndim != 2 or poses.shape[1] != expected_columns or poses.dtype.kind not in "fiu":
        raise MotionFileError(path, f"shape {poses.shape} dtype {poses.dtype}; expected numbers of shape "
                              f"(N, {expected_columns}) = {num_major} joints x 3x3 matrices", key="poses")
    num_frames = poses.shape[0]
    if num_frames == 0:
        raise MotionFileError(path, "no frames (shape (0, 135))", key="poses")
    poses = poses.astype(np.float64)
    finite = np.isfinite(poses)
    if not finite.all():
        frame, col = (int(i) for i in np.argwhere(~finite)[0])
        raise MotionFileError(path, f"frame {frame} column {col} is {poses[frame, col]}; values must "
                              "be finite", key="poses")
    # a rotation's entries lie in [-1, 1]; checked first, as 1e300 would overflow the products below
    beyond = np.abs(poses) > 1.0 + ROTATION_TOLERANCE
    if beyond.any():
        frame, col = (int(i) for i in np.unravel_index(np.argmax(beyond), beyond.shape))
        raise MotionFileError(path, f"frame {frame} column {col} is {poses[frame, col]:g}; the entries of "
                              "a rotation matrix lie within [-1, 1]", key="poses")
    matrices = poses.reshape(num_frames, num_major, 3, 3)  # (N, 15, 3, 3)
    _check_rotations(path, matrices)

    if fps is not None and fps_problem(fps) is not None:
        raise MotionFileError(path, f"the fps asked for: {fps_problem(fps)}")
    rotations = np.zeros((num_frames, len(skeletons.SMPL_NAMES), 3))  # identity = zero axis-angle
    rotations[:, list(skeletons.SMPL_MAJOR_JOINTS)] = rotmat_to_aa_np(matrices)  # (N, 15, 3)
    with file_errors(path):
        return Motion(rotations=rotations, fps=DIP_FPS if fps is None else float(fps),
                      skeleton=skeletons.smpl_skeleton(up_axis="y"), root_translation=None,
                      source=str(path))


def _check_rotations(path: Path, matrices: np.ndarray) -> None:
    """Raise unless every (N, 15, 3, 3) matrix is orthonormal with determinant +1 (a rotation)."""
    gram = matrices @ np.swapaxes(matrices, -1, -2)  # (N, 15, 3, 3), identity for a rotation
    ortho_error = np.abs(gram - np.eye(3)).max(axis=(-1, -2))  # (N, 15)
    det_error = np.abs(np.linalg.det(matrices) - 1.0)  # (N, 15); -1 for a reflection
    error = np.maximum(ortho_error, det_error)
    if error.max() > ROTATION_TOLERANCE:
        frame, joint = (int(i) for i in np.unravel_index(np.argmax(error), error.shape))
        smpl_joint = skeletons.SMPL_NAMES[skeletons.SMPL_MAJOR_JOINTS[joint]]
        raise MotionFileError(path, f"frame {frame}, joint {joint} ({smpl_joint}) is not a rotation "
                              f"matrix: |R R^T - I| or |det R - 1| is {error[frame, joint]:.3g} "
                              f"(tolerance {ROTATION_TOLERANCE})", key="poses")

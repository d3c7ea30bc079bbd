"""Prediction inside a user's own loop: one frame in, the next T frames out.

    stream = StreamingPredictor("runs/mlp/best.pt", source_fps=120)   # or an exported .onnx / .pt
    for frame in tracker:              # (J, 3) axis-angle radians of the model's skeleton
        stream.push(frame)
        future = stream.predict()      # (T, J, 3): the model's next T frames, at its fps

What it keeps and how:
- A ring buffer of the last S frames at the model's frame rate (S, T and the rate come from the
  checkpoint or the exported file's metadata).
- Source frames arriving at another rate are resampled as they come: each model-rate instant
  that falls between two source frames is the slerp of their joint rotations (linear for an xyz
  model's positions) at its place between them; with an integer ratio this keeps every k-th
  frame, as `prepare` decimates. The first source frame is the first model frame.
- The start: before S model frames have been seen, the buffer is filled in front with the first
  frame, as if the body had stood still in that pose before the stream began (`filled` says how
  many frames are real). predict() before any push is an error.
- Another skeleton: ``joint_map`` lists, for each of the model's joints, the index (or, with
  ``source_names``, the name) of the source joint that drives it, or None for a joint the source
  lacks, which is held at the training mean (axis-angle) or zero.
- A frame with the wrong shape or a non-finite value is refused with a MotionpredError naming
  the joint and the value, and changes nothing.

Backends: a checkpoint (run folder or .pt) runs through the PyTorch Predictor (eval mode, the
plain modules); an ``.onnx`` file made by `motionpred export` through ONNX Runtime; a TorchScript
file from the same command through torch.jit.
"""

from __future__ import annotations

import math
import os
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from motionpred import representations, rotations
from motionpred.deploy import export
from motionpred.errors import MotionpredError

RATE_TOLERANCE = 1e-6  # source/model rate ratios this close to an integer decimate exactly


def _is_torchscript(path: Path) -> bool:
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        return any(name.endswith(f"extra/{export.METADATA_FILE}") for name in archive.namelist())


class _Backend:
    """predict(observed (1, S, J, 3) float32 numpy) -> (T, J, 3) numpy, and the model's facts."""

    def __init__(self, source: str | os.PathLike, threads: int | None):
        path = Path(source)
        if path.suffix == ".onnx":
            try:
                import onnxruntime as ort
            except ImportError:
                raise MotionpredError(f"{path}: running an ONNX file needs onnxruntime: "
                                      "pip install 'motionpred[export]'") from None
            options = ort.SessionOptions()
            if threads:
                options.intra_op_num_threads = threads
            self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
            self.meta = export.read_metadata(path)
            self.kind = "onnxruntime"
        elif path.is_file() and _is_torchscript(path):
            self.module = torch.jit.load(str(path), map_location="cpu").eval()
            self.meta = export.read_metadata(path)
            self.kind = "torchscript"
        else:
            from motionpred.checkpoint import load_checkpoint
            from motionpred.predict import Predictor

            ckpt = load_checkpoint(path)
            self.predictor = Predictor.from_checkpoint(ckpt)
            self.predictor.model.eval()
            self.meta = export.checkpoint_metadata(ckpt, self.predictor)
            self.kind = "torch"
            norm = self.predictor.normalizer
            self.rest = norm.mean.numpy().reshape(-1, 3) if self.predictor.representation == "aa" else None
        if self.kind != "torch":
            self.rest = None
        if threads and self.kind != "onnxruntime":
            torch.set_num_threads(threads)

    def __call__(self, observed: np.ndarray) -> np.ndarray:
        if self.kind == "onnxruntime":
            return self.session.run(None, {export.INPUT_NAME: observed})[0][0]
        with torch.inference_mode():
            src = torch.from_numpy(observed)
            if self.kind == "torchscript":
                return self.module(src)[0].numpy()
            return self.predictor.predict(src)[0].numpy()


class StreamingPredictor:
    """push(frame) one frame at a time, predict() the next T frames; see the module docstring."""

    def __init__(self, source: str | os.PathLike, source_fps: float | None = None,
                 joint_map: Sequence[int | str | None] | None = None, source_names: Sequence[str] | None = None,
                 threads: int | None = None):
        self.backend = _Backend(source, threads)
        meta = self.backend.meta
        self.fps = float(meta["fps"])
        self.src_len, self.tgt_len = int(meta["src_len"]), int(meta["tgt_len"])
        self.joint_names = list(meta["joint_names"])
        self.num_joints = len(self.joint_names)
        self.positions = meta["representation"] == representations.POSITIONS
        self.source_fps = float(source_fps or self.fps)
        if not math.isfinite(self.source_fps) or self.source_fps <= 0:
            raise MotionpredError(f"source_fps: expected a positive frame rate, got {source_fps!r}")
        self._map = self._joint_map(joint_map, source_names)
        self.source_joints = len(source_names) if source_names is not None else (
            self.num_joints if joint_map is None else None)
        rest = self.backend.rest if self.backend.rest is not None else np.zeros((self.num_joints, 3))
        self._rest = np.asarray(rest, dtype=np.float64)
        self.reset()

    def _joint_map(self, joint_map, source_names) -> list[int | None] | None:
        if joint_map is None:
            return None
        if len(joint_map) != self.num_joints:
            raise MotionpredError(f"joint_map: expected one entry for each of the model's {self.num_joints} "
                                  f"joints ({', '.join(self.joint_names[:3])}, ...), got {len(joint_map)}")
        index = {name: i for i, name in enumerate(source_names or [])}
        out: list[int | None] = []
        for model_joint, entry in zip(self.joint_names, joint_map):
            if entry is None or isinstance(entry, (int, np.integer)):
                out.append(None if entry is None else int(entry))
            elif entry in index:
                out.append(index[entry])
            else:
                raise MotionpredError(f"joint_map: model joint {model_joint!r} maps to {entry!r}, which is not "
                                      f"a source joint ({', '.join(list(index)[:4]) or 'no source_names given'}, ...)")
        return out

    def reset(self) -> None:
        """Forget every frame pushed."""
        self._buffer = np.zeros((self.src_len, self.num_joints, 3), dtype=np.float32)  # the ring
        self._next = 0  # where the next model frame is written
        self.filled = 0  # real model frames seen (at most src_len count)
        self._pushed = 0  # source frames pushed
        self._last: np.ndarray | None = None  # the last source frame, mapped (J, 3)
        self._emitted = 0  # model frames produced so far

    def _mapped(self, frame) -> np.ndarray:
        """A checked source frame as the model's (J, 3), float64; MotionpredError names what is wrong."""
        frame = np.asarray(frame, dtype=np.float64)
        joints = self.source_joints
        if frame.ndim != 2 or frame.shape[1] != 3 or (joints is not None and frame.shape[0] != joints):
            want = f"({joints}, 3)" if joints is not None else "(joints, 3)"
            raise MotionpredError(f"push: expected a frame of shape {want}, got {frame.shape}")
        bad = np.argwhere(~np.isfinite(frame))
        if len(bad):
            j, k = bad[0]
            name = self._source_name(int(j))
            raise MotionpredError(f"push: joint {name} axis {'xyz'[k]} is {float(frame[j, k])}; "
                                  "frames must be finite")
        if self._map is None:
            return frame
        out = self._rest.copy()
        for model_joint, src in enumerate(self._map):
            if src is not None:
                if src >= len(frame):
                    raise MotionpredError(f"push: model joint {self.joint_names[model_joint]!r} reads source "
                                          f"joint {src}, but the frame has {len(frame)} joints")
                out[model_joint] = frame[src]
        return out

    def _source_name(self, j: int) -> str:
        if self._map is None:
            return f"{j} ({self.joint_names[j]})"
        return str(j)

    def _interpolate(self, a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
        if u <= 0.0:
            return a
        if u >= 1.0:
            return b
        if self.positions:
            return (1.0 - u) * a + u * b
        return rotations.slerp_pair_aa_np(a, b, u)

    def _append(self, frame: np.ndarray) -> None:
        self._buffer[self._next] = frame
        self._next = (self._next + 1) % self.src_len
        self.filled = min(self.filled + 1, self.src_len)
        self._emitted += 1

    def push(self, frame) -> int:
        """Add one source frame ((source joints, 3): axis-angle radians, or mm for an xyz model);
        returns how many model-rate frames it completed (0 or more when the rates differ)."""
        current = self._mapped(frame)  # raises before any state changes
        index = self._pushed  # this frame's index in the source stream
        before = self._emitted
        if self._last is None:
            self._append(current)
        else:
            ratio = self.source_fps / self.fps  # source frames per model frame
            # model frame m sits at source position m * ratio; emit those in (index - 1, index]
            while True:
                position = self._emitted * ratio
                if position > index + RATE_TOLERANCE:
                    break
                u = position - (index - 1)
                self._append(self._interpolate(self._last, current, u).astype(np.float32))
        self._last = current
        self._pushed += 1
        return self._emitted - before

    def observed(self) -> np.ndarray:
        """(S, J, 3) float32: the model's input now, oldest first; frames before the stream began are
        the first frame (the stated start rule)."""
        if self.filled == 0:
            raise MotionpredError("predict: no frame has been pushed yet")
        ring = np.concatenate([self._buffer[self._next:], self._buffer[:self._next]])  # oldest first
        if self.filled < self.src_len:
            real = ring[self.src_len - self.filled:]
            ring = np.concatenate([np.repeat(real[:1], self.src_len - self.filled, axis=0), real])
        return ring

    def predict(self) -> np.ndarray:
        """(T, J, 3): the model's prediction of the next T frames at its own fps."""
        return self.backend(np.ascontiguousarray(self.observed()[None]))

    def describe(self) -> dict:
        return {"backend": self.backend.kind, "fps": self.fps, "source_fps": self.source_fps,
                "src_len": self.src_len, "tgt_len": self.tgt_len, "joints": self.num_joints,
                "model": self.backend.meta.get("model")}


def joint_map_by_name(model_names: Sequence[str], source_names: Sequence[str],
                      renames: Mapping[str, str] | None = None) -> list[str | None]:
    """A joint_map from names: each model joint driven by the source joint of the same name (or of
    renames[name]); None where the source has no such joint."""
    renames = renames or {}
    have = set(source_names)
    return [renames.get(n, n) if renames.get(n, n) in have else None for n in model_names]

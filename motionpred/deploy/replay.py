"""`motionpred stream`: a mocap file replayed through the StreamingPredictor as if it were live.

Every source frame is pushed, then predict() is called, as a user's loop would; the output holds
each frame's predicted continuation:

- ``.npz``: ``predictions`` (F, T, J, 3) float32 (the continuation predicted after source frame f,
  at the model's fps), ``observed`` (F, J, 3) the frames pushed (mapped to the model's joints),
  ``fps``, ``source_fps``, ``joint_names``, ``latency_ms`` (F,) each push + predict;
- ``.bvh``: a motion on the model's skeleton at the source rate whose frame f is the prediction for
  that instant made ``horizon`` model frames earlier (from the frames up to f - lag, lag =
  round(horizon x source_fps / fps) source frames); the first lag frames, for which nothing was
  predicted yet, are the input's. Rendered beside the input it shows prediction against what
  really happened. The root translation is the one observed when the prediction was made (the
  models predict rotations).

A file of another skeleton is mapped by joint name (joints the file lacks are held at the training
mean); with ``realtime`` each frame is pushed at its time in the file, and frames whose push came
after their time (the loop fell behind) are counted.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from motionpred import formats
from motionpred._io import atomic_path
from motionpred.deploy.stream import StreamingPredictor, joint_map_by_name
from motionpred.errors import MotionpredError


def replay_file(model: str | os.PathLike, path: str | os.PathLike, out: str | os.PathLike,
                input_format: str | None = None, realtime: bool = False, horizon: int | None = None,
                progress: bool = False) -> dict:
    """Stream `path` through `model` and write `out` (.npz or .bvh); returns a summary."""
    out = Path(out)
    if out.suffix.lower() not in (".npz", ".bvh"):
        raise MotionpredError(f"--out {out}: expected a .npz or .bvh file")
    motion = formats.load(path, format=input_format)
    probe = StreamingPredictor(model, source_fps=motion.fps)
    if probe.positions:
        raise MotionpredError(f"{model}: a position (xyz) model streams joint positions; a mocap file holds "
                              "rotations (push positions from your own loop instead)")
    names = list(motion.skeleton.names)
    if names == probe.joint_names:
        stream, mapped = probe, probe.num_joints
    else:
        joint_map = joint_map_by_name(probe.joint_names, names)
        mapped = sum(j is not None for j in joint_map)
        if mapped == 0:
            raise MotionpredError(f"{path}: none of its joints ({', '.join(names[:4])}, ...) is one of the "
                                  f"model's ({', '.join(probe.joint_names[:4])}, ...); it cannot be mapped")
        stream = StreamingPredictor(model, source_fps=motion.fps, joint_map=joint_map, source_names=names)
    if horizon is not None and not 1 <= horizon <= stream.tgt_len:
        raise MotionpredError(f"--horizon: expected 1..{stream.tgt_len} (the predicted frames), got {horizon}")
    frames = motion.num_frames
    predictions = np.empty((frames, stream.tgt_len, stream.num_joints, 3), dtype=np.float32)
    observed = np.empty((frames, stream.num_joints, 3), dtype=np.float32)
    latency = np.empty(frames)
    late = 0
    start = time.perf_counter()
    for f in tqdm(range(frames), desc="stream", unit="frame", disable=not progress):
        if realtime:
            due = start + f / motion.fps
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            elif wait < -0.5 / motion.fps:
                late += 1
        t0 = time.perf_counter()
        stream.push(motion.rotations[f])
        predictions[f] = stream.predict()
        latency[f] = (time.perf_counter() - t0) * 1e3
        observed[f] = stream.observed()[-1]
    summary = {"frames": frames, "source_fps": motion.fps, "fps": stream.fps, "backend": stream.backend.kind,
               "joints": stream.num_joints, "mapped_joints": mapped, "late_frames": late,
               "latency_ms": {"p50": float(np.percentile(latency, 50)), "p99": float(np.percentile(latency, 99))}}
    if out.suffix.lower() == ".npz":
        with atomic_path(out) as tmp:
            np.savez(tmp, predictions=predictions, observed=observed, fps=stream.fps, source_fps=motion.fps,
                     joint_names=np.asarray(stream.joint_names), latency_ms=latency)
        return summary
    if mapped != stream.num_joints or names != stream.joint_names:
        raise MotionpredError(f"--out {out}: a .bvh is written on the file's own skeleton, which is not the "
                              "model's; write a .npz instead")
    h = horizon or stream.tgt_len
    lag = round(h * motion.fps / stream.fps)
    track = motion.rotations.astype(np.float64).copy()
    trans = None if motion.root_translation is None else motion.root_translation.copy()
    for f in range(lag, frames):
        track[f] = predictions[f - lag, h - 1]
        if trans is not None:
            trans[f] = motion.root_translation[f - lag]
    formats.save(replace(motion, rotations=track, root_translation=trans, source=str(out)), out)
    summary["lag_frames"] = lag
    return summary

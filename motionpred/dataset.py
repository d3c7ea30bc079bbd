"""prepare(): mocap files -> a prepared folder; and the torch Dataset over such a folder.

A prepared folder holds
- ``rotations.npy``     (F, J, 3) float32 axis-angle of every clip, concatenated (memory-mappable)
- ``translations.npy``  (F, 3) float32 root translation, when every clip has one
- ``meta.json``         fps, skeleton, windowing, clips index (boundaries, split, action), the
                        evaluation windows, normalisation and kinematic statistics of the training
                        split, and provenance (each source with its sha256, each skipped file)
It is written into a temporary folder and renamed into place, so a killed prepare never leaves a
folder that looks complete (the next prepare of the same folder removes what it left beside it),
and the same inputs give byte-identical output.

Memory: `prepare` streams, so AMASS-size data (tens of hours) fits in bounded memory. Each file is
read, resampled and appended to ``rotations.npy`` / ``translations.npy`` in a temporary folder
beside the output (`_GrowingNpy` says why growing files rather than a counting pass and
``open_memmap``); the statistics are then computed from those float32 values, read back a clip at
a time (normalisation) or spilled to disk column-major and read one channel at a time (the
kinematics, whose exact percentiles need every value of a channel). Peak memory: the longest clip
and one channel of the training split (8 bytes a frame, a few copies); temporary disk beside the
output: about 16 bytes per value of the training split. The numbers are those of numpy over the
whole concatenated arrays, bit for bit (see `_sequential_sum`).

Windows: a window is ``src_len + tgt_len`` consecutive frames. Training windows start at every
position (a stride is chosen when the Dataset is opened); the paper's filter drops training windows
that contain an axis-angle jump over ``max_jump`` between consecutive frames. Validation and test
windows are fixed at prepare time: ``eval_window`` frames every ``eval_stride`` frames from the
start of each clip (the "cmu60" protocol: 144 frames every 30; fairmotion's: 180 every 120, of
which the first src_len + tgt_len are used).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import math
import os
import re
import shutil
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path, PurePosixPath
from typing import Callable, Iterable, Iterator, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from motionpred import formats, kinematics, protocols
from motionpred.protocols import skeletons as protocol_skeletons
from motionpred.protocols import windows as protocol_windows
from motionpred.protocols.base import EXPMAP_GLOBAL_CHANNELS
from motionpred.representations import STD_FLOOR, constant_dims
from motionpred._io import TEMPORARY_NAME, atomic_dir, make_parent_folder, remove_stale_temporaries, sibling_lock
from motionpred.errors import MotionFileError, MotionpredError
from motionpred.motion import Motion
from motionpred.skeleton import Skeleton

log = logging.getLogger(__name__)

META_VERSION = 1
# meta.json's "format": what marks a folder as prepare's own output, which prepare may replace
META_FORMAT = "motionpred-prepared"
# The files prepare writes into its folder; a folder holding anything else is not prepare's alone.
PREPARED_FILES = ("meta.json", "rotations.npy", "translations.npy", "positions.npy")
SPLITS = ("train", "validation", "test")
# Folder names that put a file in a split ("layout" splitting).
LAYOUT_NAMES = {"train": "train", "training": "train", "val": "validation", "valid": "validation",
                "validation": "validation", "test": "test", "testing": "test"}
# fairmotion's split-list files (tasks/motion_prediction/preprocess.py)
SPLIT_LIST_FILES = {"train": "training_fnames.txt", "validation": "validation_fnames.txt",
                    "test": "test_fnames.txt"}
PERCENTILES = tuple(range(101))  # 0..100, so any lower/upper bound pair can be chosen later
EVAL_PRESETS = {"protocol": None, "fairmotion": (180, 120)}  # None: (src_len + tgt_len, 30)
SPLIT_MODES = ("auto", "layout", "hash", "lists")
PROTOCOL_EVAL_STRIDE = 30


@dataclass
class PrepareConfig:
    fps: float = 60.0  # target frame rate; clips are decimated or slerp-resampled to it
    src_len: int = 120  # observed frames per window
    tgt_len: int = 24  # predicted frames per window
    max_jump: float = kinematics.PAPER_MAX_DELTA  # drop training windows with a larger per-frame jump
    format: str | None = None  # force a reader; None detects from the extension
    split: str = "auto"  # "auto" (layout if the folders say, else hash), "layout", "hash", "lists"
    split_lists: str | None = None  # folder with fairmotion's {training,validation,test}_fnames.txt
    val_fraction: float = 0.1  # for "hash" splitting
    test_fraction: float = 0.1  # for "hash" splitting
    eval_windowing: str = "protocol"  # "protocol" (src+tgt every 30) or "fairmotion" (180 every 120)
    eval_window: int | None = None  # overrides the preset's window length
    eval_stride: int | None = None  # overrides the preset's stride
    strict: bool = False  # fail on the first bad file instead of skipping it
    drop_rest_frame: bool = True  # drop a file's first frame when it is a rest pose (is_rest_frame)

    def validate(self) -> "PrepareConfig":
        """Check every value; MotionpredError names the first bad one by its `motionpred prepare`
        flag (--fps, --src-len, ...), with what was expected and what was found. Returns self."""
        def flag(name: str) -> str:
            return "--" + name.replace("_", "-")

        def fail(name: str, expected: str, value) -> None:
            raise MotionpredError(f"{flag(name)}: expected {expected}, got {value!r}")

        def is_int(value) -> bool:
            return isinstance(value, int) and not isinstance(value, bool)

        def is_number(value) -> bool:
            return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)

        for name in ("fps", "max_jump"):
            if not is_number(getattr(self, name)) or getattr(self, name) <= 0:
                fail(name, "a finite number > 0", getattr(self, name))
        if not is_int(self.src_len) or self.src_len < 2:
            fail("src_len", "an integer >= 2", self.src_len)
        if not is_int(self.tgt_len) or self.tgt_len < 1:
            fail("tgt_len", "an integer >= 1", self.tgt_len)
        if self.format is not None and self.format not in formats.FORMATS:
            fail("format", f"one of {', '.join(formats.FORMATS)}", self.format)
        if self.split not in SPLIT_MODES:
            fail("split", f"one of {', '.join(SPLIT_MODES)}", self.split)
        if self.split == "lists" and not self.split_lists:
            raise MotionpredError("--split lists: expected --split-lists DIR (the folder of "
                                  f"{', '.join(SPLIT_LIST_FILES.values())}), got none")
        if self.split_lists and self.split not in ("auto", "lists"):
            raise MotionpredError(f"--split-lists: expected with --split lists (or auto), got --split {self.split}")
        for name in ("val_fraction", "test_fraction"):
            value = getattr(self, name)
            if not is_number(value) or not 0 <= value < 1:
                fail(name, "a number in [0, 1)", value)
        if self.val_fraction + self.test_fraction >= 1:
            raise MotionpredError(f"--val-fraction, --test-fraction: expected a sum < 1 (some files must train), "
                                  f"got {self.val_fraction:g} + {self.test_fraction:g}")
        if self.eval_windowing not in EVAL_PRESETS:
            fail("eval_windowing", f"one of {', '.join(EVAL_PRESETS)}", self.eval_windowing)
        window = self.src_len + self.tgt_len
        if self.eval_window is not None and (not is_int(self.eval_window) or self.eval_window < window):
            fail("eval_window", f"an integer >= --src-len + --tgt-len = {window}", self.eval_window)
        preset = EVAL_PRESETS[self.eval_windowing]
        if self.eval_window is None and preset is not None and preset[0] < window:
            raise MotionpredError(f"--eval-windowing {self.eval_windowing}: its {preset[0]}-frame windows are "
                                  f"shorter than --src-len + --tgt-len = {window}; pass --eval-window")
        if self.eval_stride is not None and (not is_int(self.eval_stride) or self.eval_stride < 1):
            fail("eval_stride", "an integer >= 1", self.eval_stride)
        if not isinstance(self.strict, bool):
            fail("strict", "true or false", self.strict)
        if not isinstance(self.drop_rest_frame, bool):
            raise MotionpredError(f"drop_rest_frame: expected true or false, got {self.drop_rest_frame!r} "
                                  "(--keep-rest-frame sets it false)")
        return self

    def resolved_eval(self) -> tuple[int, int]:
        if self.eval_windowing not in EVAL_PRESETS:
            raise MotionpredError(f"unknown eval windowing {self.eval_windowing!r}; "
                                  f"known: {', '.join(EVAL_PRESETS)}")
        preset = EVAL_PRESETS[self.eval_windowing] or (self.src_len + self.tgt_len, PROTOCOL_EVAL_STRIDE)
        window = self.eval_window or preset[0]
        stride = self.eval_stride or preset[1]
        if window < self.src_len + self.tgt_len:
            raise MotionpredError(f"eval window {window} is shorter than src_len + tgt_len = "
                                  f"{self.src_len + self.tgt_len}")
        return window, stride


@dataclass
class Clip:
    name: str  # source path relative to its SRC root, without extension
    source: str
    split: str
    action: str
    motion: Motion | None = field(default=None, repr=False)
    first_frame: int = 0  # the source frame (after resampling) that is the clip's frame 0


# ----------------------------------------------------------------------------------------------
# finding files and assigning splits

def find_files(sources: Sequence[str | os.PathLike], fmt: str | None) -> list[tuple[Path, Path]]:
    """Every readable file under the sources, as (root, path) pairs in a deterministic order.

    A folder is walked; a file is taken as given. With no forced format, only files with a known
    extension are picked up from folders (a README beside the data is not an error)."""
    found: list[tuple[Path, Path]] = []
    for src in sources:
        src = Path(src)
        if src.is_file():
            found.append((src.parent, src))
        elif src.is_dir():
            files = sorted(p for p in src.rglob("*") if p.is_file() and not p.name.startswith("."))
            if fmt is None:
                files = [p for p in files if p.suffix.lower() in formats.EXTENSIONS]
            found.extend((src, p) for p in files)
        else:
            raise MotionpredError(f"{src}: no such file or folder")
    return found


def _trailing_number(stem: str) -> int:
    match = re.search(r"(\d+)$", stem)
    return int(match.group(1)) if match else -1


def _action_of(rel: Path) -> str:
    """The action of a file: the folder it sits in below its split folder, else its parent folder."""
    parts = rel.parts[:-1]
    for i, part in enumerate(parts):
        if part.lower() in LAYOUT_NAMES and i + 1 < len(parts):
            return parts[i + 1]
    return parts[-1] if parts else "all"


def _layout_split(rel: Path) -> str | None:
    for part in rel.parts[:-1]:
        if part.lower() in LAYOUT_NAMES:
            return LAYOUT_NAMES[part.lower()]
    return None


def _hash_split(rel: Path, val_fraction: float, test_fraction: float) -> str:
    # sha256 of the relative path: stable across machines, Python versions and file order
    # (os.fsencode: a file name that is not valid UTF-8 hashes by its bytes)
    u = int.from_bytes(hashlib.sha256(os.fsencode(rel.as_posix())).digest()[:8], "big") / 2 ** 64
    if u < test_fraction:
        return "test"
    if u < test_fraction + val_fraction:
        return "validation"
    return "train"


def _read_split_lists(folder: Path) -> dict[str, str]:
    """fairmotion-style lists: name -> split, matching a file by its relative path or base name."""
    by_name: dict[str, str] = {}
    for split, fname in SPLIT_LIST_FILES.items():
        path = folder / fname
        if not path.is_file():
            raise MotionpredError(f"{path}: split list missing (expected {', '.join(SPLIT_LIST_FILES.values())} "
                                  f"in {folder})")
        for line in path.read_text().splitlines():
            if line.strip():
                by_name[line.strip()] = split
    return by_name


def assign_splits(files: list[tuple[Path, Path]], cfg: PrepareConfig) -> list[Clip]:
    clips = []
    lists = _read_split_lists(Path(cfg.split_lists)) if cfg.split == "lists" or cfg.split_lists else None
    rels = [(root, path, path.relative_to(root)) for root, path in files]
    has_layout = any(_layout_split(rel) for _, _, rel in rels)
    mode = cfg.split
    if lists is not None:
        mode = "lists"
    elif mode == "auto":
        mode = "layout" if has_layout else "hash"
    if mode not in ("layout", "hash", "lists"):
        raise MotionpredError(f"unknown split mode {cfg.split!r}; known: auto, layout, hash, lists")
    for root, path, rel in rels:
        if mode == "lists":
            split = lists.get(rel.as_posix()) or lists.get(path.name)
            if split is None:
                continue  # not listed: fairmotion ignores such files too
        elif mode == "layout":
            split = _layout_split(rel)
            if split is None:
                raise MotionpredError(f"{path}: not below a train/, validation/ or test/ folder "
                                      "(use --split hash to split by file name)")
        else:
            split = _hash_split(rel, cfg.val_fraction, cfg.test_fraction)
        clips.append(Clip(name=rel.with_suffix("").as_posix(), source=str(path), split=split,
                          action=_action_of(rel)))
    if mode == "layout" and not any(c.split == "validation" for c in clips):
        _protocol_validation(clips)
    return clips


def _protocol_validation(clips: list[Clip]) -> None:
    """The benchmark protocol: the highest-numbered train file of each action validates (only for
    actions with at least two train files, so every action keeps training data)."""
    by_action: dict[str, list[Clip]] = {}
    for clip in clips:
        if clip.split == "train":
            by_action.setdefault(clip.action, []).append(clip)
    for group in by_action.values():
        if len(group) >= 2:
            max(group, key=lambda c: (_trailing_number(Path(c.name).name), c.name)).split = "validation"


# ----------------------------------------------------------------------------------------------
# statistics

def _percentile_stats(values: np.ndarray, mask: np.ndarray | None) -> dict:
    """Per joint and axis statistics over frames. values (N, J, 3); mask (N, J, 3) or None."""
    num_joints = values.shape[1]
    flat = values.reshape(values.shape[0], -1)  # (N, J*3)
    if mask is not None:
        flat = np.where(mask.reshape(flat.shape), flat, np.nan)
    with np.errstate(invalid="ignore"):
        mean = np.nanmean(flat, axis=0)
        std = np.nanstd(flat, axis=0)
        pct = np.nanpercentile(flat, PERCENTILES, axis=0) if mask is not None else \
            np.percentile(flat, PERCENTILES, axis=0)  # (101, J*3)
    count = np.isfinite(flat).sum(0)
    return {"mean": mean.reshape(num_joints, 3).tolist(), "std": std.reshape(num_joints, 3).tolist(),
            "percentiles": pct.reshape(len(PERCENTILES), num_joints, 3).tolist(),
            "count": int(count.min())}


# Streaming, with the numbers of the whole-array computation. The reference is numpy over the
# concatenated training values, float64, (N, C) with C = J*3 channels: mean(0) and std(0) (and
# their nan- versions) sum each column one row after another from +0.0 (numpy sums pairwise only
# along the contiguous axis), and the percentiles of a column depend only on its values. So the
# sums here are sequential too (`_sequential_sum`: a cumulative sum, which has no other order),
# the std takes a second pass over the values once the mean is known, as numpy's does, and the
# percentiles come from one channel's values at a time (`_ColumnSpill`): the same bits as the
# whole-array code, in memory of one clip plus one channel (8 bytes per training frame).

SUM_CHUNK_VALUES = 1 << 20  # values per step of a sequential sum (bounds its temporary)
SPILL_BLOCK_BYTES = 8 << 20  # rows buffered before a spill writes them as one column-major block


def _sequential_sum(values: np.ndarray, total: np.ndarray | float = 0.0) -> np.ndarray:
    """total + values[0] + values[1] + ..., in that order, along axis 0. values (N, ...) -> (...).

    The order of numpy's sum over axis 0 of a C-ordered (N, C >= 2) array; a 1-D np.sum would sum
    pairwise and differ in the last bits."""
    rows = max(1, SUM_CHUNK_VALUES // max(1, math.prod(values.shape[1:])))
    total = np.broadcast_to(np.asarray(total, dtype=np.float64), values.shape[1:])
    for start in range(0, len(values), rows):
        part = values[start:start + rows]
        buf = np.empty((len(part) + 1,) + values.shape[1:])  # (n + 1, ...): the running total first
        buf[0] = total
        buf[1:] = part
        np.cumsum(buf, axis=0, out=buf)
        total = buf[-1].copy()
    return np.array(total, dtype=np.float64)


class _ColumnSpill:
    """Rows (n, C) float64 appended clip by clip to a file, read back one column at a time.

    Rows are buffered and written in blocks, each block column-major (C, m): a column is one
    contiguous read per block. Plain reads, not a memory map, whose pages would count towards
    the process's resident memory."""

    def __init__(self, path: Path, columns: int, block_bytes: int = SPILL_BLOCK_BYTES):
        self.columns = columns
        self.rows = 0
        self._file = open(path, "w+b")
        self._block_rows = max(1, block_bytes // (8 * columns))
        self._pending: list[np.ndarray] = []
        self._pending_rows = 0
        self._blocks: list[tuple[int, int]] = []  # (byte offset, rows) of each block written
        self._end = 0

    def append(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows, dtype=np.float64).reshape(len(rows), self.columns)  # (n, C)
        self._pending.append(rows)
        self._pending_rows += len(rows)
        self.rows += len(rows)
        if self._pending_rows >= self._block_rows:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        block = np.empty((self.columns, self._pending_rows))  # (C, m): the pending rows, transposed
        position = 0
        for rows in self._pending:
            block[:, position:position + len(rows)] = rows.T
            position += len(rows)
        self._pending, self._pending_rows = [], 0
        self._file.seek(self._end)
        self._file.write(memoryview(block).cast("B"))
        self._blocks.append((self._end, block.shape[1]))
        self._end += block.nbytes

    def column(self, j: int) -> np.ndarray:
        """Column j of every row appended, in order. -> (rows,) float64"""
        self._flush()
        out = np.empty(self.rows)
        position = 0
        for offset, rows in self._blocks:
            self._file.seek(offset + j * rows * 8)
            if self._file.readinto(out[position:position + rows]) != rows * 8:
                raise OSError(f"{self._file.name}: short read")
            position += rows
        return out

    def close(self) -> None:
        self._file.close()


def _channel_statistics(values: np.ndarray, masked: bool) -> tuple[float, float, np.ndarray, int]:
    """One channel's mean, std, percentiles (101,) and count of finite values, NaN left out: the
    numbers of `_percentile_stats` (np.nanmean, np.nanstd, np.nan/percentile) for its column.

    values (N,) float64 with NaN where masked; `masked` picks np.nanpercentile over np.percentile."""
    nan = np.isnan(values)
    count = np.intp(nan.size - np.count_nonzero(nan))
    zeroed = np.where(nan, 0.0, values)  # nanmean's and nanvar's copy of the values
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.divide(_sequential_sum(zeroed), count)
        np.subtract(zeroed, mean, out=zeroed)  # nanvar: deviations, then 0 where NaN, squared
        zeroed[nan] = 0.0
        np.multiply(zeroed, zeroed, out=zeroed)
        std = np.sqrt(np.divide(_sequential_sum(zeroed), count))
        del zeroed
        pct = np.nanpercentile(values, PERCENTILES) if masked else np.percentile(values, PERCENTILES)  # (101,)
    return float(mean), float(std), pct, int(np.isfinite(values).sum())


def _channel_stats_dict(per_channel: list[tuple[float, float, np.ndarray, int]], num_joints: int) -> dict:
    """`_percentile_stats`'s dict from the statistics of each of J*3 channels."""
    mean = np.array([c[0] for c in per_channel])
    std = np.array([c[1] for c in per_channel])
    pct = np.stack([c[2] for c in per_channel], axis=-1)  # (101, J*3)
    return {"mean": mean.reshape(num_joints, 3).tolist(), "std": std.reshape(num_joints, 3).tolist(),
            "percentiles": pct.reshape(len(PERCENTILES), num_joints, 3).tolist(),
            "count": min(c[3] for c in per_channel)}


# A first frame is a rest pose when at most this share of its rotation values is non-zero while
# the next frame has at least REST_CONTRAST times as many. Every file of the CMU exp-map release
# starts so (4 of 114 rotation values non-zero, then a real pose up to 2.6 rad away); a BVH that
# opens on its T-pose (all zero) does too. Kept, that frame inflates the training split's
# velocity std by a fifth (median over channels; benchmarks/rest_pose.py, docs/benchmarks.md).
REST_NONZERO_SHARE = 0.1
REST_CONTRAST = 3
REST_ZERO = 1e-6  # |value| (rad) below this counts as zero


def is_rest_frame(rotations: np.ndarray) -> bool:
    """Whether frame 0 of a clip's rotations (T, J, 3) is a rest pose, not motion (see REST_NONZERO_SHARE)."""
    if len(rotations) < 2:
        return False
    nonzero = (np.abs(rotations[:2].reshape(2, -1)) > REST_ZERO).sum(axis=1)  # (2,)
    share = nonzero[0] / rotations[0].size
    return bool(share <= REST_NONZERO_SHARE and nonzero[1] >= REST_CONTRAST * max(nonzero[0], 1))


def kinematic_statistics(clips: Iterable[np.ndarray], max_delta: float, workdir: str | os.PathLike | None = None
                         ) -> dict:
    """Velocity and acceleration statistics per joint and axis, both kinematics definitions.

    clips: arrays (T, J, 3) of axis-angle, read one at a time (a generator is fine). Differences
    never cross clip boundaries. Streaming: each clip's values (and its "rot" velocity, which
    torch computes per clip) go to a spill file in `workdir` (a temporary folder by default; about
    16 bytes per value of the clips); the statistics are then computed one channel at a time with
    the numbers of the whole-array computation (see `_sequential_sum`). Memory: one clip, the
    spill's buffer and one channel's values.
    """
    with tempfile.TemporaryDirectory(prefix=".kinematics.", dir=workdir) as tmp:
        aa_spill: _ColumnSpill | None = None
        rot_spill: _ColumnSpill | None = None
        lengths = []
        try:
            for aa in clips:
                if aa.shape[0] < 3:
                    continue
                t = torch.as_tensor(aa, dtype=torch.float64)  # (T, J, 3)
                num_joints = t.shape[1]
                if aa_spill is None:
                    aa_spill = _ColumnSpill(Path(tmp) / "aa", num_joints * 3)
                    rot_spill = _ColumnSpill(Path(tmp) / "rot", num_joints * 3)
                # the aa kinematics are differences of these values, taken per channel below
                aa_spill.append(t.numpy().reshape(t.shape[0], -1))  # (T, J*3)
                rot_spill.append(kinematics.rot_velocity(t).numpy().reshape(t.shape[0] - 1, -1))  # (T-1, J*3)
                lengths.append(t.shape[0])
            if aa_spill is None:
                raise MotionpredError("no training clip is long enough for kinematic statistics")
            per_channel = {"aa.velocity": [], "aa.acceleration": [], "rot.velocity": [], "rot.acceleration": []}
            lengths = np.asarray(lengths)
            # the differences inside clips of the concatenated values (T_i), velocities (T_i - 1)
            inside_values = _inside_clips(lengths)  # (sum T_i - 1,)
            inside_velocities = _inside_clips(lengths - 1)  # (sum T_i - 2,)
            for channel in range(aa_spill.columns):
                values = aa_spill.column(channel)  # (sum T_i,)
                vel = np.diff(values)[inside_values]  # (sum T_i - 1,): kinematics.aa_velocity
                del values
                acc = np.diff(vel)[inside_velocities]  # (sum T_i - 2,): kinematics.aa_acceleration
                for key, x in (("aa.velocity", vel), ("aa.acceleration", acc)):
                    per_channel[key].append(_channel_statistics(np.where(np.abs(x) <= max_delta, x, np.nan),
                                                                masked=True))
                del vel, acc
                vel = rot_spill.column(channel)  # (sum T_i - 1,)
                per_channel["rot.velocity"].append(_channel_statistics(vel, masked=False))
                acc = np.diff(vel)[inside_velocities]
                del vel
                per_channel["rot.acceleration"].append(_channel_statistics(acc, masked=False))
                del acc
        finally:
            for spill in (aa_spill, rot_spill):
                if spill is not None:
                    spill.close()
    stats: dict = {"max_delta": max_delta, "percentiles": list(PERCENTILES),
                   "units": "rad/frame (velocity), rad/frame^2 (acceleration)"}
    for key, channels in per_channel.items():
        kind, quantity = key.split(".")
        stats.setdefault(kind, {})[quantity] = _channel_stats_dict(channels, num_joints)
    return stats


def _inside_clips(lengths: np.ndarray) -> np.ndarray:
    """Of the differences x[1:] - x[:-1] of clips of `lengths` concatenated, those within a clip. -> (sum - 1,) bool"""
    inside = np.ones(int(lengths.sum()) - 1, dtype=bool)
    inside[np.cumsum(lengths)[:-1] - 1] = False  # last frame of a clip -> first of the next
    return inside


# ----------------------------------------------------------------------------------------------
# windows

def jump_frames(aa: np.ndarray, max_jump: float) -> np.ndarray:
    """Frames t where some axis-angle value changes by more than max_jump from t to t+1. (T, J, 3) -> (K,)"""
    if aa.shape[0] < 2:
        return np.zeros(0, dtype=np.int64)
    return np.nonzero((np.abs(np.diff(aa, axis=0)) > max_jump).any(axis=(1, 2)))[0]


def train_starts(frames: int, window: int, jumps: np.ndarray, stride: int = 1) -> np.ndarray:
    """Start frames of training windows: every `stride` frames, skipping windows with a jump.

    A window [s, s + window) contains the step t -> t+1 for s <= t < s + window - 1."""
    starts = np.arange(0, frames - window + 1, stride)
    if len(jumps) and len(starts):
        bad = np.zeros(frames, dtype=np.int64)
        bad[jumps] = 1
        cum = np.concatenate([[0], np.cumsum(bad)])
        starts = starts[(cum[starts + window - 1] - cum[starts]) == 0]
    return starts


def eval_starts(frames: int, window: int, stride: int) -> np.ndarray:
    return np.arange(0, frames - window + 1, stride)


# ----------------------------------------------------------------------------------------------
# prepare

@dataclass
class PrepareSummary:
    out: Path
    rows: list[dict]  # one per split: clips, frames, windows
    dropped_windows: int  # training windows removed by the jump filter (at stride 1)
    skipped: list[dict]  # {"path", "reason"}


def _reason(path: Path, err: Exception) -> str:
    """Why a file was skipped, without its path (which the listing prints beside the reason)."""
    if isinstance(err, MotionFileError) and Path(err.path) == path:
        where = (f"line {err.line}: " if err.line is not None else "") + (f"[{err.key}] " if err.key else "")
        return where + err.problem
    if isinstance(err, MotionpredError):
        return str(err).removeprefix(f"{path}: ")
    return f"unreadable ({type(err).__name__}: {err})"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _json_dump(obj, path: Path) -> None:
    # sorted keys and no timestamps: the same inputs give the same bytes
    path.write_text(json.dumps(obj, sort_keys=True, indent=1) + "\n", encoding="utf-8")


def is_prepared_folder(path: str | os.PathLike) -> bool:
    """Whether `path` is a folder `prepare` wrote: its meta.json says so."""
    try:
        meta = json.loads((Path(path) / "meta.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    if not isinstance(meta, dict):
        return False
    # folders written before meta.json had a "format" are known by their other keys
    return meta.get("format") == META_FORMAT or {"format_version", "clips", "skeleton", "provenance"} <= meta.keys()


def _is_inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def output_mode(out: str | os.PathLike, sources: Sequence[str | os.PathLike], overwrite: bool = False) -> str:
    """How `prepare` may write the folder `out`, or a MotionpredError if it would lose anything:

    - "new": `out` does not exist or is an empty folder;
    - "replace": `out` is a prepared folder holding nothing but prepare's files: it is replaced whole;
    - "into" (only with `overwrite`): any other folder; prepare's files (`PREPARED_FILES`) are written
      into it and nothing else there is touched.

    A file is never replaced by the folder, and `out` may be neither a source nor inside one."""
    out = Path(out)
    target = out.resolve()
    for src in sources:
        source = Path(src).resolve()
        if _is_inside(target, source):
            where = "is" if target == source else "is inside"
            raise MotionpredError(f"--out {out}: {where} the source {src}; prepare never writes into or over "
                                  "its sources: choose a folder outside them")
    if not (out.exists() or out.is_symlink()):
        return "new"
    if not target.is_dir():
        raise MotionpredError(f"--out {out}: is a file; prepare writes a folder and never replaces a file with one")
    entries = sorted(e.name for e in target.iterdir() if not TEMPORARY_NAME.match(e.name))
    if not entries:
        return "new"
    if set(entries) <= set(PREPARED_FILES) and is_prepared_folder(target) and not any(
            _is_inside(Path(src).resolve(), target) for src in sources):
        return "replace"
    if overwrite:
        return "into"
    shown = ", ".join(entries[:3]) + (f" and {len(entries) - 3} more" if len(entries) > 3 else "")
    what = "a prepared folder that also holds other files" if is_prepared_folder(target) else "not a prepared folder"
    raise MotionpredError(f"--out {out}: {what} ({shown}); pass --overwrite to write the prepared files "
                          f"({', '.join(PREPARED_FILES)}) into it, leaving everything else there as it is, "
                          "or choose another --out")


def _write_prepared(out: Path, mode: str, arrays: dict[str, np.ndarray | Path], meta: dict) -> None:
    """Write the arrays and meta.json (last: its presence marks a complete folder) into `out`.
    An array given as a Path is a finished .npy file, moved in (renamed on the same file system)."""
    def write(folder: Path) -> None:
        for name, array in arrays.items():
            if isinstance(array, Path):
                shutil.move(array, folder / name)
            else:
                np.save(folder / name, array)
        _json_dump(meta, folder / "meta.json")

    out = out.resolve()  # a link to a folder: the folder it names is written, the link stays
    if mode != "into":
        with atomic_dir(out, replace=mode == "replace") as tmp:
            write(tmp)
        return
    remove_stale_temporaries(out)
    tmp = Path(tempfile.mkdtemp(prefix=".prepare.", suffix=".tmp", dir=out))
    try:
        write(tmp)
        (out / "meta.json").unlink(missing_ok=True)  # until the new one is in, the folder is incomplete
        for name in arrays:
            os.replace(tmp / name, out / name)
        os.replace(tmp / "meta.json", out / "meta.json")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class _GrowingNpy:
    """A .npy file written a clip at a time, byte for byte what np.save writes for the whole array.

    numpy pads a .npy header so that the length of axis 0 can be rewritten in place (the way
    appending to a .npy is meant to work): the header is written for 0 rows, the rows are
    appended as they come, and the final header goes over the first on `close`. Chosen over a
    first pass that counts frames and fills `open_memmap`: the count is known only after each
    file is read, resampled and its rest frame dropped, so that pass would read every file twice,
    and a memory map's pages count towards the resident memory of the process writing it."""

    def __init__(self, path: Path, row_shape: tuple[int, ...], dtype: np.dtype = np.dtype(np.float32)):
        self.path = path
        self.row_shape = tuple(row_shape)
        self.dtype = np.dtype(dtype)
        self.rows = 0
        self._file = open(path, "wb")
        self.header_bytes = self._file.write(self._header(0))

    def _header(self, rows: int) -> bytes:
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(header, {"descr": np.lib.format.dtype_to_descr(self.dtype),
                                                      "fortran_order": False, "shape": (rows, *self.row_shape)})
        return header.getvalue()

    def append(self, values: np.ndarray) -> None:
        """values (n, *row_shape), cast to the file's dtype."""
        if values.shape[1:] != self.row_shape:
            raise ValueError(f"{self.path}: rows of shape {values.shape[1:]}, expected {self.row_shape}")
        self._file.write(np.ascontiguousarray(values, dtype=self.dtype).tobytes())
        self.rows += len(values)

    def close(self) -> None:
        if self._file.closed:
            return
        header = self._header(self.rows)
        if len(header) == self.header_bytes:
            self._file.seek(0)
            self._file.write(header)
            self._file.close()
            return
        # a numpy that does not pad the header for growth: write the file again behind the right header
        self._file.close()
        moved = self.path.with_name(self.path.name + ".rows")
        os.replace(self.path, moved)
        with open(moved, "rb") as src, open(self.path, "wb") as dst:
            src.seek(self.header_bytes)
            dst.write(header)
            shutil.copyfileobj(src, dst, 1 << 24)
        moved.unlink()
        self.header_bytes = len(header)

    def discard(self) -> None:
        self._file.close()
        self.path.unlink(missing_ok=True)

    def read(self, ranges: Iterable[tuple[int, int]]) -> Iterator[np.ndarray]:
        """Rows [start, start + count) of the closed file, one range at a time. -> (count, *row_shape)
        Plain reads, not a memory map (whose pages would count towards the resident memory)."""
        row_values = math.prod(self.row_shape)
        with open(self.path, "rb") as f:
            for start, count in ranges:
                f.seek(self.header_bytes + start * row_values * self.dtype.itemsize)
                values = np.fromfile(f, dtype=self.dtype, count=count * row_values)
                if values.size != count * row_values:
                    raise OSError(f"{self.path}: short read")
                yield values.reshape(count, *self.row_shape)


def _normalization_statistics(train_clips: Callable[[], Iterable[np.ndarray]]) -> dict:
    """Mean and std per channel of the training clips (T, J, 3), in two passes over them (the std's
    deviations need the mean), summed in the order of numpy's mean(0)/std(0) over the whole
    (F, J*3) float64 array, so the numbers are that computation's (see `_sequential_sum`)."""
    total, frames = 0.0, 0
    for clip in train_clips():
        values = clip.reshape(len(clip), -1).astype(np.float64)  # (T, J*3)
        total = _sequential_sum(values, total)
        frames += len(values)
    mean = np.divide(total, np.intp(frames))
    squares = 0.0
    for clip in train_clips():
        deviation = clip.reshape(len(clip), -1).astype(np.float64) - mean  # (T, J*3)
        np.square(deviation, out=deviation)
        squares = _sequential_sum(deviation, squares)
    std = np.sqrt(np.divide(squares, np.intp(frames)))
    return {"mean": mean.tolist(), "std": np.where(constant_dims(std), 1.0, std).tolist(),
            "std_floor": STD_FLOOR, "constant_dims": np.nonzero(constant_dims(std))[0].tolist()}


def _summary_rows(clip_meta: list[dict], train_windows: list[int], eval_windows: dict[str, list[list[int]]]
                  ) -> list[dict]:
    """`PreparedData.summary_rows` of the folder being written, from counts (its own way walks every
    training window). train_windows: per clip, its training windows at stride 1 (0 for others)."""
    windows = list(train_windows)
    for split_windows in eval_windows.values():
        for index, _ in split_windows:
            windows[index] += 1
    rows: dict[tuple[str, str], dict] = {}
    for c, count in zip(clip_meta, windows):
        key = (c["split"], c["action"])
        row = rows.setdefault(key, {"split": c["split"], "action": c["action"], "clips": 0, "frames": 0,
                                    "windows": 0})
        row["clips"] += 1
        row["frames"] += c["frames"]
        row["windows"] += count
    order = {s: i for i, s in enumerate(SPLITS)}
    return sorted(rows.values(), key=lambda r: (order[r["split"]], r["action"]))


def remove_stale_staging(target: Path) -> list[str]:
    """Delete the staging folders (``.NAME.RANDOM.tmp`` beside `target`) that a killed prepare of
    `target` left; returns their names. Only while holding `target`'s lock (`sibling_lock`): then no
    live prepare of `target` is using them. Other folders' stagings are left alone."""
    pattern = re.compile(rf"^\.{re.escape(target.name)}\.[A-Za-z0-9_]{{8}}\.tmp$")
    removed = []
    for entry in target.parent.iterdir():
        if pattern.match(entry.name) and entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry.name)
    if removed:
        log.info("%s: removed %d staging folder(s) left by an interrupted prepare: %s", target, len(removed),
                 ", ".join(sorted(removed)))
    return removed


def prepare(sources: Sequence[str | os.PathLike], out: str | os.PathLike, cfg: PrepareConfig | None = None,
            *, progress: bool = True, overwrite: bool = False) -> PrepareSummary:
    """Read, resample, split, window and summarise mocap files into the prepared folder `out`.

    `out` must be new, empty or a prepared folder (replaced whole); `overwrite=True` writes the
    prepared files into any other folder, leaving what else it holds alone (see `output_mode`).

    Streaming, in memory bounded by the longest clip and one channel of the training split: each
    file is read, resampled and appended to the arrays (`_GrowingNpy`) in a temporary folder beside
    `out`, then the statistics are computed from the written float32 values, a clip (normalisation)
    or a channel (`kinematic_statistics`) at a time; the folder takes the place of `out` at the end."""
    cfg = (cfg or PrepareConfig()).validate()
    out = Path(out)
    output_mode(out, sources, overwrite)  # fail before reading anything; checked again under the lock
    if cfg.src_len < 2 or cfg.tgt_len < 1:
        raise MotionpredError(f"src_len must be >= 2 and tgt_len >= 1, got {cfg.src_len}, {cfg.tgt_len}")
    eval_window, eval_stride = cfg.resolved_eval()
    window = cfg.src_len + cfg.tgt_len
    files = find_files(sources, cfg.format)
    if not files:
        raise MotionpredError(f"no motion files found in {', '.join(map(str, sources))}")
    clips = assign_splits(files, cfg)
    if not clips:
        raise MotionpredError("no file was assigned to a split (check the split lists)")

    staging: Path | None = None  # the arrays being written, beside `out` (the same file system)
    rotations: _GrowingNpy | None = None
    translations: _GrowingNpy | None = None
    held = contextlib.ExitStack()  # out's lock, from the first file read to the end
    try:
        skeleton: Skeleton | None = None
        skipped: list[dict] = []
        kept: list[Clip] = []
        sources_meta: list[dict] = []
        has_translation = True
        clip_meta: list[dict] = []
        train_windows: list[int] = []  # per kept clip: training windows at stride 1, after the jump filter
        offset = 0
        eval_windows: dict[str, list[list[int]]] = {"validation": [], "test": []}
        total_train, kept_train = 0, 0
        for clip in tqdm(clips, desc="prepare", unit="file", disable=not progress):
            path = Path(clip.source)
            try:
                motion = formats.load(path, format=cfg.format)
                if skeleton is None:
                    skeleton = motion.skeleton
                elif not motion.skeleton.same_structure(skeleton):
                    raise MotionFileError(path, f"its skeleton ({motion.num_joints} joints: "
                                          f"{', '.join(motion.skeleton.names[:4])}, ...) differs from the "
                                          f"first file's ({len(skeleton)} joints)")
                motion = motion.resample(cfg.fps)
                if cfg.drop_rest_frame and is_rest_frame(motion.rotations):
                    motion = motion[1:]
                    clip.first_frame = 1
            except Exception as err:  # one bad file is skipped with its reason, whatever the reader raised
                if cfg.strict:
                    if isinstance(err, MotionpredError):
                        raise
                    raise MotionFileError(path, _reason(path, err)) from err
                log.debug("skipping %s", path, exc_info=not isinstance(err, MotionpredError))
                skipped.append({"path": str(path), "reason": _reason(path, err)})
                continue
            kept.append(clip)
            sources_meta.append({"path": str(path), "sha256": _sha256(path), "split": clip.split,
                                 "format": cfg.format or formats.detect_format(path)})

            aa = motion.rotations.astype(np.float32)  # (T, J, 3)
            if staging is None:
                make_parent_folder(out)
                target = out.resolve()  # a link to a folder: the folder it names is written
                held.enter_context(sibling_lock(out))  # one prepare at a time writes `out`
                remove_stale_staging(target)
                staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
                rotations = _GrowingNpy(staging / "rotations.npy", aa.shape[1:])
                translations = _GrowingNpy(staging / "translations.npy", (3,))
            rotations.append(aa)
            if has_translation and motion.root_translation is None:
                has_translation = False  # translations.npy only when every clip has one
                translations.discard()
            if has_translation:
                translations.append(motion.root_translation.astype(np.float32))

            frames = aa.shape[0]
            jumps = jump_frames(motion.rotations, cfg.max_jump)
            index = len(clip_meta)
            clip_meta.append({"name": clip.name, "source": clip.source, "split": clip.split, "action": clip.action,
                              "start": offset, "frames": frames, "jump_frames": jumps.tolist(),
                              "first_frame": clip.first_frame})
            train_windows.append(0)
            if clip.split == "train":
                total_train += len(train_starts(frames, window, np.zeros(0, dtype=np.int64)))
                train_windows[-1] = len(train_starts(frames, window, jumps))
                kept_train += train_windows[-1]
            else:
                eval_windows[clip.split].extend([index, int(s)] for s in eval_starts(frames, eval_window, eval_stride))
            offset += frames
            del motion, aa
        if not kept or skeleton is None:
            reasons = "; ".join(f"{s['path']}: {s['reason']}" for s in skipped[:5])  # reasons omit the path
            raise MotionpredError(f"no usable motion file ({len(skipped)} skipped: {reasons})")
        if not any(c.split == "train" for c in kept):
            raise MotionpredError("no usable file in the training split")
        rotations.close()
        if has_translation:
            translations.close()

        # statistics of exactly the float32 values that training will read, read back a clip at a time
        train_ranges = [(c["start"], c["frames"]) for c in clip_meta if c["split"] == "train"]

        def train_clips() -> Iterator[np.ndarray]:
            return (clip.astype(np.float64) for clip in rotations.read(train_ranges))

        norm = _normalization_statistics(train_clips)
        kin = kinematic_statistics(train_clips(), cfg.max_jump, workdir=staging)

        meta = {
            "format": META_FORMAT,
            "format_version": META_VERSION,
            "fps": cfg.fps, "src_len": cfg.src_len, "tgt_len": cfg.tgt_len, "max_jump": cfg.max_jump,
            "representation": "aa",
            "skeleton": skeleton.to_dict(),
            "eval_windowing": {"name": cfg.eval_windowing, "window": eval_window, "stride": eval_stride},
            "clips": clip_meta,
            "eval_windows": eval_windows,
            "train_windows": {"stride1_total": total_train, "stride1_kept": kept_train,
                              "dropped_jump": total_train - kept_train},
            "normalization": norm,
            "kinematics": kin,
            "has_translation": has_translation,
            "provenance": {"sources": sources_meta, "skipped": skipped},
            "rest_frames_dropped": sum(c.first_frame for c in kept),
            "config": asdict(cfg),
        }
        arrays = {"rotations.npy": rotations.path}
        if has_translation:
            arrays["translations.npy"] = translations.path
        _write_prepared(out, output_mode(out, sources, overwrite), arrays, meta)  # under out's lock
    finally:
        for array in (rotations, translations):
            if array is not None:
                array.discard()  # closes the file; after the move into `out` there is nothing to remove
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
        held.close()
    data = PreparedData(out)  # reads meta.json back: the folder is complete and readable
    rows = _summary_rows(data.clips, train_windows, data.meta["eval_windows"])
    return PrepareSummary(out=out, rows=rows, dropped_windows=total_train - kept_train, skipped=skipped)


# ----------------------------------------------------------------------------------------------
# prepare for a named benchmark protocol

# Validation windows of a protocol folder start every this many frames: in its validation files,
# and in the validation tails cut from training files (a protocol without a validation split),
# which are short (cmu-li: 10 % of an action's frames), so every window start is taken there.
PROTOCOL_VALIDATION_STRIDE = 5
VALIDATION_TAIL_STRIDE = 1
# How a protocol without validation files holds out validation windows (prepare_protocol's
# `validation`): "tail", the end of each action's longest training file; "file", for an action
# with at least VALIDATION_FILE_MIN_FILES training files, one whole file (a recording the model
# never trains on, as each test file is), the others keeping the tail rule. The file held out
# gives at least VALIDATION_FILE_MIN_WINDOWS windows where one can (cmu-li's running files give
# 2-21), because the validation mean weighs every scored action alike: an action whose file gives
# 2 windows would otherwise move a fifth of the number on 2 nearly identical windows. "none" holds
# out nothing: every training frame is trained on, as the reference codes train, and no checkpoint
# can be chosen on validation: the one to score is the last of a fixed schedule (a recipe chosen
# on validation beforehand, trained again on all its data).
VALIDATION_RULES = ("tail", "file", "none")
VALIDATION_FILE_MIN_FILES = 3
VALIDATION_FILE_MIN_WINDOWS = 20


def _position_statistics(clips: Iterable[np.ndarray]) -> dict:
    """Velocity and acceleration statistics of joint positions (T, J, 3) per joint and axis (the
    "xyz" kinematics: finite differences, every value counts), in the positions' units per frame."""
    vel, acc = [], []
    for pos in clips:
        if pos.shape[0] >= 3:
            v = np.diff(pos, axis=0)
            vel.append(v)
            acc.append(np.diff(v, axis=0))
    if not vel:
        raise MotionpredError("no training clip is long enough for kinematic statistics")
    return {"percentiles": list(PERCENTILES), "units": "mm/frame (velocity), mm/frame^2 (acceleration)",
            kinematics.POSITION_KINEMATICS: {"velocity": _percentile_stats(np.concatenate(vel), None),
                                             "acceleration": _percentile_stats(np.concatenate(acc), None)}}


def _protocol_lengths(protocol: protocols.Protocol, src_len: int | None, tgt_len: int | None) -> tuple[int, int]:
    src = protocol.src_len if src_len is None else src_len
    tgt = protocol.tgt_len if tgt_len is None else tgt_len
    for flag, value, least in (("--src-len", src, 2), ("--tgt-len", tgt, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise MotionpredError(f"{flag}: expected an integer >= {least}, got {value!r}")
    return src, tgt


def _protocol_files(protocol: protocols.Protocol, sources: Sequence[str | os.PathLike]
                    ) -> tuple[list[tuple[Path, Path, protocols.FileRole]], int]:
    """The protocol's files under the sources with their roles, and how many other files were passed over."""
    found, ignored = [], 0
    for root, path in find_files(sources, None):
        role = protocols.assign(protocol.name, PurePosixPath(path.relative_to(root).as_posix()))
        if role is None:
            ignored += 1
        else:
            found.append((root, path, role))
    if not found:
        raise MotionpredError(f"{', '.join(map(str, sources))}: no file of the {protocol.name} protocol "
                              f"(expected {protocol.data})")
    return found, ignored


def _expected_joints(protocol: protocols.Protocol) -> int:
    return protocol_skeletons.PROTOCOL_SKELETONS[protocol.name]().num_joints


def prepare_protocol(sources: Sequence[str | os.PathLike], out: str | os.PathLike, name: str,
                     src_len: int | None = None, tgt_len: int | None = None, *, strict: bool = False,
                     progress: bool = True, overwrite: bool = False, validation: str = "tail") -> PrepareSummary:
    """Prepare the files of benchmark protocol `name` (see motionpred.protocols) into `out`.

    Unlike `prepare`, everything that decides a published number comes from the protocol: which
    files and splits, the decimation (every step-th row from row 0, no resampling), no jump filter
    (the reference codes have none), the test windows of every window rule, the channels the
    angle metric predicts and the joint positions of the protocol's forward kinematics
    (``positions.npy``, mm). `src_len`/`tgt_len` override the protocol's lengths (e.g. 10 -> 25).
    Files the protocol does not use are passed over; a file that does not fit it (another column
    count) is an error; an unreadable file is skipped with its reason unless `strict`. Missing
    actions are listed in meta.json (``protocol.missing``). `validation` ("tail" or "file", see
    VALIDATION_RULES) chooses the validation windows of a protocol without validation files."""
    protocol = protocols.get(name)
    if validation not in VALIDATION_RULES:
        raise MotionpredError(f"validation: expected one of {', '.join(VALIDATION_RULES)}, got {validation!r}")
    if validation != "tail" and not protocol.validation_tail:
        raise MotionpredError(f"validation: the {name} protocol has validation files of its own, so its "
                              f"validation windows are theirs; {validation!r} applies to a protocol without "
                              "(cmu-li)")
    validation_rule = validation  # the name `validation` is the windows' list below
    if name == "cmu60":
        cfg = PrepareConfig(strict=strict)
        if src_len is not None:
            cfg.src_len = src_len
        if tgt_len is not None:
            cfg.tgt_len = tgt_len
        return prepare(sources, out, cfg, progress=progress, overwrite=overwrite)
    src_len, tgt_len = _protocol_lengths(protocol, src_len, tgt_len)
    window = src_len + tgt_len
    out = Path(out)
    output_mode(out, sources, overwrite)
    files, ignored = _protocol_files(protocol, sources)
    joints_needed = _expected_joints(protocol)
    skeleton: Skeleton | None = None
    skipped: list[dict] = []
    sources_meta: list[dict] = []
    loaded: list[tuple[Path, Path, protocols.FileRole, Motion, int]] = []
    for root, path, role in tqdm(files, desc=f"prepare {name}", unit="file", disable=not progress):
        try:
            motion = formats.load(path, format=protocol.file_format)
        except Exception as err:
            if strict:
                if isinstance(err, MotionpredError):
                    raise
                raise MotionFileError(path, _reason(path, err)) from err
            skipped.append({"path": str(path), "reason": _reason(path, err)})
            continue
        if motion.num_joints < joints_needed or (protocol.file_format == "expmap" and
                                                 motion.num_joints != joints_needed):
            if protocol.file_format == "expmap":
                found = f"{3 + 3 * motion.num_joints} columns ({motion.num_joints} joints)"
                wanted = f"{3 + 3 * joints_needed} columns ({joints_needed} joints)"
            else:
                found, wanted = f"{motion.num_joints} joints", f"at least {joints_needed} joints"
            raise MotionFileError(path, f"{found}, but the {name} protocol reads files of {wanted}")
        if skeleton is None:
            skeleton = motion.skeleton
        step = protocol.frame_step_for(motion.fps)
        if protocol.name == "amass" and motion.num_frames < protocols.amass.MIN_RAW_FRAMES:
            skipped.append({"path": str(path), "reason": f"{motion.num_frames} frames, fewer than the "
                            f"{protocols.amass.MIN_RAW_FRAMES} the protocol needs"})
            continue
        loaded.append((root, path, role, motion, step))
        sources_meta.append({"path": str(path), "sha256": _sha256(path), "split": role.split,
                             "format": protocol.file_format})
    if skeleton is None:
        reasons = "; ".join(f"{s['path']}: {s['reason']}" for s in skipped[:5])
        raise MotionpredError(f"no usable file of the {name} protocol ({len(skipped)} skipped: {reasons})")
    splits_needed = ("train", "test") + (("validation",) if protocol.validation_tail == 0 else ())
    for split in splits_needed:
        if not any(role.split == split for _, _, role, _, _ in loaded):
            where = ", ".join(map(str, sources))
            wanted = getattr(protocol.splits[0], split)
            raise MotionpredError(f"{where}: no usable {split} file of the {name} protocol (expected "
                                  f"{', '.join(wanted[:4])}{', ...' if len(wanted) > 4 else ''})")

    # clips: decimated exactly as the protocol does; training files lose their tail to validation
    clip_meta, rot_parts, trans_parts, pos_parts = [], [], [], []
    has_translation = all(m.root_translation is not None for _, _, _, m, _ in loaded)
    offset = 0
    held_out = _validation_tails(protocol, loaded, window, validation_rule)
    for root, path, role, motion, step in loaded:
        aa = motion.rotations[::step]  # (T, J, 3): rows 0, step, 2 step, ...
        trans = motion.root_translation[::step] if has_translation else None
        pos = protocol_skeletons.protocol_positions(name, aa).numpy()  # (T, J_fk, 3) mm
        rel = path.relative_to(root).with_suffix("").as_posix()
        pieces = [(role.split, 0, len(aa), rel)]
        held = held_out.get(path, 0)
        if held >= len(aa):  # the whole file
            pieces = [("validation", 0, len(aa), rel)]
        elif held:
            pieces = [("train", 0, len(aa) - held, rel), ("validation", len(aa) - held, len(aa), rel + "#tail")]
        for split, first, last, clip_name in pieces:
            clip_meta.append({"name": clip_name, "source": str(path), "split": split, "action": role.action,
                              "subaction": role.subaction, "file_split": role.split, "start": offset,
                              "frames": last - first, "first_frame": first, "fps": motion.fps / step,
                              "jump_frames": []})
            rot_parts.append(aa[first:last].astype(np.float32))
            pos_parts.append(pos[first:last].astype(np.float32))
            if has_translation:
                trans_parts.append(trans[first:last].astype(np.float32))
            offset += last - first

    # test windows of every rule; validation windows every val_stride frames
    val_stride = VALIDATION_TAIL_STRIDE if protocol.validation_tail else PROTOCOL_VALIDATION_STRIDE
    test_files = [(i, c["action"], c["subaction"], c["frames"]) for i, c in enumerate(clip_meta) if c["split"] == "test"]
    rule_windows = {}
    for rule in protocol.window_rules:
        pairs = protocol_windows.rule_windows(name, rule.name, test_files, src_len, tgt_len)
        rule_windows[rule.name] = [[int(f), int(s)] for f, s in pairs]
    validation = [[i, int(s)] for i, c in enumerate(clip_meta) if c["split"] == "validation"
                  for s in eval_starts(c["frames"], window, val_stride)]
    total_train = sum(len(eval_starts(c["frames"], window, 1)) for c in clip_meta if c["split"] == "train")

    # statistics of the training split, in float64 over the float32 values training reads
    train_idx = [i for i, c in enumerate(clip_meta) if c["split"] == "train"]
    train_aa = [rot_parts[i].astype(np.float64) for i in train_idx]
    train_pos = [pos_parts[i].astype(np.float64) for i in train_idx]
    flat = np.concatenate([a.reshape(len(a), -1) for a in train_aa])
    std = flat.std(0)
    norm = {"mean": flat.mean(0).tolist(), "std": np.where(constant_dims(std), 1.0, std).tolist(),
            "std_floor": STD_FLOOR, "constant_dims": np.nonzero(constant_dims(std))[0].tolist()}
    pflat = np.concatenate([p.reshape(len(p), -1) for p in train_pos])
    pstd = pflat.std(0)
    pos_norm = {"mean": pflat.mean(0).tolist(), "std": np.where(constant_dims(pstd), 1.0, pstd).tolist(),
                "std_floor": STD_FLOOR, "units": "mm"}
    fill = protocol_skeletons.PROTOCOL_JOINTS[name]
    proto_meta = {
        "name": name, "src_len": src_len, "tgt_len": tgt_len, "fps": protocol.fps,
        "label_ms_per_frame": protocol.label_ms_per_frame, "real_ms_per_frame": protocol.real_ms_per_frame,
        "windows": rule_windows, "xyz_joints": list(fill.used), "position_units": "mm",
        "validation": _validation_text(protocol, validation_rule, val_stride) if protocol.validation_tail else
                      f"the protocol's validation files, windows every {val_stride} frames",
        "validation_rule": validation_rule if protocol.validation_tail else None,
        "missing": _missing_actions(protocol, clip_meta), "ignored_files": ignored,
    }
    if protocol.file_format == "expmap":
        proto_meta["angle_channels"] = _angle_channels(protocol, rot_parts, trans_parts, clip_meta)
    meta = {
        "format": META_FORMAT, "format_version": META_VERSION,
        "fps": protocol.fps, "src_len": src_len, "tgt_len": tgt_len, "max_jump": kinematics.PAPER_MAX_DELTA,
        "representation": "aa", "skeleton": skeleton.to_dict(),
        "eval_windowing": {"name": f"protocol:{name}", "window": window, "stride": val_stride},
        "clips": clip_meta,
        "eval_windows": {"validation": validation, "test": rule_windows[protocol.window_rules[0].name]},
        "train_windows": {"stride1_total": total_train, "stride1_kept": total_train, "dropped_jump": 0},
        "normalization": norm, "position_normalization": pos_norm,
        "kinematics": kinematic_statistics(train_aa, kinematics.PAPER_MAX_DELTA),
        "position_kinematics": _position_statistics(train_pos),
        "has_translation": has_translation, "has_positions": True, "protocol": proto_meta,
        "provenance": {"sources": sources_meta, "skipped": skipped},
        "config": {"protocol": name, "src_len": src_len, "tgt_len": tgt_len, "strict": strict},
    }
    arrays = {"rotations.npy": np.concatenate(rot_parts), "positions.npy": np.concatenate(pos_parts)}
    if has_translation:
        arrays["translations.npy"] = np.concatenate(trans_parts)
    make_parent_folder(out)
    with sibling_lock(out):
        _write_prepared(out, output_mode(out, sources, overwrite), arrays, meta)
    data = PreparedData(out)
    return PrepareSummary(out=out, rows=data.summary_rows(), dropped_windows=0, skipped=skipped)


def _validation_text(protocol: protocols.Protocol, rule: str, stride: int) -> str:
    """How the validation windows were held out, for meta.json and the reports."""
    if rule == "none":
        return ("none: every frame of every training file is trained on, so no checkpoint is chosen on "
                "validation (score the last one)")
    share = f"{protocol.validation_tail:.0%}"
    tail = (f"the last {share} of {{}} training frames (at least one window), from its longest training file; "
            f"windows every {stride} frame{'s' if stride > 1 else ''}")
    if rule == "file":
        return (f"one whole training file of each action with at least {VALIDATION_FILE_MIN_FILES} (the one "
                f"nearest {share} of the action's training frames, of those giving at least "
                f"{VALIDATION_FILE_MIN_WINDOWS} windows if any does); of each other action " + tail.format("its"))
    return tail.format("each action's")


def _validation_tails(protocol: protocols.Protocol, loaded: list, window: int, rule: str = "tail") -> dict[Path, int]:
    """Frames held out, at its end, of one training file per action when the protocol has no
    validation files: `validation_tail` of the action's training frames (at least one window),
    from its longest file, if that file keeps a training window. With the "file" rule an action
    with at least VALIDATION_FILE_MIN_FILES training files gives instead the whole file whose
    length is nearest that share, of those giving VALIDATION_FILE_MIN_WINDOWS windows (of those
    with a window if none does). The "none" rule holds out nothing. {path: frames}."""
    if protocol.validation_tail <= 0 or rule == "none":
        return {}
    by_action: dict[str, list[tuple[int, Path]]] = {}
    for _, path, role, motion, step in loaded:
        if role.split == "train":
            by_action.setdefault(role.action, []).append((math.ceil(motion.num_frames / step), path))
    held = {}
    for files in by_action.values():
        want = max(window, math.ceil(protocol.validation_tail * sum(f for f, _ in files)))
        enough = window + VALIDATION_FILE_MIN_WINDOWS - 1  # frames of a file with that many window starts
        whole = [f for f in files if f[0] >= enough] or [f for f in files if f[0] >= window]
        if rule == "file" and len(files) >= VALIDATION_FILE_MIN_FILES and whole:
            frames, path = min(whole, key=lambda f: (abs(f[0] - max(want, enough)), str(f[1])))
            held[path] = frames
            continue
        frames, path = max(files, key=lambda f: (f[0], str(f[1])))
        if frames - want >= window:
            held[path] = want
    return held


def _missing_actions(protocol: protocols.Protocol, clips: list[dict]) -> dict[str, list[str]]:
    """Per split, the protocol's actions without a clip (what a table cannot score or train on)."""
    if not protocol.actions:
        return {}
    missing = {}
    for split in ("train", "test"):
        have = {c["action"] for c in clips if c["file_split"] == split}
        if split == "test" and any(c["subaction"] is not None for c in clips):
            # H3.6M's rules draw from both S5 subactions: an action lacking one has no test window
            subs: dict[str, set] = {}
            for c in clips:
                if c["file_split"] == "test":
                    subs.setdefault(c["action"], set()).add(c["subaction"])
            have = {a for a, s in subs.items() if s >= set(protocol_windows.SUBACTIONS)}
        missing[split] = [a for a in protocol.actions if a not in have]
    return missing


def _angle_channels(protocol: protocols.Protocol, rot_parts: list[np.ndarray], trans_parts: list[np.ndarray],
                    clips: list[dict]) -> list[int]:
    """The exp-map row channels the angle models of the reference codes predict (§1, §3a): H3.6M's
    fixed 48; CMU's computed as LTD does: std >= 1e-4 over the downsampled frames of every
    training file (validation tails included: they are training files), then the first 6 dropped."""
    if protocol.angle_channels:
        return list(protocol.angle_channels)
    rows = []
    for i, c in enumerate(clips):
        if c["file_split"] == "train":
            trans = trans_parts[i] if trans_parts else np.zeros((len(rot_parts[i]), 3), np.float32)
            rows.append(np.concatenate([trans, rot_parts[i].reshape(len(trans), -1)], axis=1).astype(np.float64))
    std = np.concatenate(rows).std(0)
    return [int(c) for c in np.nonzero(std >= STD_FLOOR)[0][EXPMAP_GLOBAL_CHANNELS:]]


# ----------------------------------------------------------------------------------------------
# reading a prepared folder

# The meta.json keys that reading a prepared folder needs.
META_KEYS = ("fps", "src_len", "tgt_len", "max_jump", "skeleton", "clips", "eval_windowing", "eval_windows",
             "train_windows", "normalization", "kinematics", "has_translation", "provenance")


class PreparedData:
    """A prepared folder: metadata, memory-mapped clips, windows and statistics."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        meta_path = self.root / "meta.json"
        if not meta_path.is_file():
            raise MotionpredError(f"{self.root}: not a prepared folder (no meta.json); "
                                  "run `motionpred prepare SRC --out DIR` first")
        try:
            self.meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as err:
            raise MotionFileError(meta_path, f"not valid JSON ({err})") from None
        if not isinstance(self.meta, dict):
            raise MotionFileError(meta_path, f"expected a JSON object, got {type(self.meta).__name__}; "
                                  "prepare the data again")
        if self.meta.get("format_version") != META_VERSION:
            raise MotionFileError(meta_path, f"format_version {self.meta.get('format_version')}, "
                                  f"this motionpred reads {META_VERSION}; prepare the data again")
        missing = [k for k in META_KEYS if k not in self.meta]
        if missing:
            raise MotionFileError(meta_path, f"missing key(s) {', '.join(missing)}; prepare the data again")
        try:
            self.skeleton = Skeleton.from_dict(self.meta["skeleton"])
        except MotionpredError:
            raise
        except (KeyError, TypeError, ValueError) as err:
            raise MotionFileError(meta_path, f"not a skeleton ({type(err).__name__}: {err}); prepare the data "
                                  "again", key="skeleton") from None
        self.clips = self.meta["clips"]
        self.rotations = self._array("rotations.npy")  # (F, J, 3) float32
        try:
            frames = max((int(c["start"]) + int(c["frames"]) for c in self.clips), default=0)
        except (KeyError, TypeError, ValueError) as err:
            raise MotionFileError(meta_path, f"a clip without start and frames ({type(err).__name__}: {err}); "
                                  "prepare the data again", key="clips") from None
        if self.rotations.ndim != 3 or self.rotations.shape[1:] != (len(self.skeleton), 3) or \
                self.rotations.shape[0] < frames:
            raise MotionFileError(self.root / "rotations.npy", f"shape {self.rotations.shape}, expected "
                                  f"({frames}, {len(self.skeleton)}, 3) as meta.json says; prepare the data again")
        self.translations = self._array("translations.npy") if self.meta["has_translation"] else None
        # a protocol folder (prepare --protocol): joint positions of the protocol's FK, (F, J_fk, 3) mm
        self.positions = self._array("positions.npy") if self.meta.get("has_positions") else None
        if self.positions is not None and (self.positions.ndim != 3 or self.positions.shape[0] != self.rotations.shape[0]):
            raise MotionFileError(self.root / "positions.npy", f"shape {self.positions.shape}, expected "
                                  f"({self.rotations.shape[0]}, J, 3); prepare the data again")

    def _array(self, name: str) -> np.ndarray:
        """A memory-mapped array of the folder; MotionFileError naming it when missing or unreadable."""
        path = self.root / name
        if not path.is_file():
            raise MotionFileError(path, "missing: the prepared folder is incomplete; prepare the data again")
        try:
            return np.load(path, mmap_mode="r")
        except (OSError, ValueError) as err:
            raise MotionFileError(path, f"not a readable .npy array ({err}); prepare the data again") from None

    @property
    def fps(self) -> float:
        return float(self.meta["fps"])

    @property
    def protocol(self) -> dict | None:
        """The protocol section of meta.json (name, lengths, window rules, joints), None for a
        folder made by plain `prepare`."""
        return self.meta.get("protocol")

    @property
    def xyz_joints(self) -> list[int]:
        """The FK joints an "xyz" model predicts (the protocol's predicted joints)."""
        if self.positions is None or not self.protocol:
            raise MotionpredError(f"{self.root}: no joint positions; the xyz representation needs a folder made "
                                  "by `motionpred prepare --protocol cmu-li|h36m|amass`")
        return list(self.protocol["xyz_joints"])

    def position_kinematics(self) -> dict:
        """The velocity/acceleration statistics of the xyz joints' positions, as `meta["kinematics"]`
        holds them for rotations: {"xyz": {"velocity": {"mean", "std", "percentiles"}, ...}}."""
        joints = self.xyz_joints
        stats = self.meta["position_kinematics"]
        out = {k: v for k, v in stats.items() if k != kinematics.POSITION_KINEMATICS}
        out[kinematics.POSITION_KINEMATICS] = {
            quantity: {"mean": np.asarray(s["mean"])[joints].tolist(), "std": np.asarray(s["std"])[joints].tolist(),
                       "percentiles": np.asarray(s["percentiles"])[:, joints].tolist(), "count": s["count"]}
            for quantity, s in stats[kinematics.POSITION_KINEMATICS].items()}
        return out

    def protocol_windows(self, rule: str, observed: int | None = None) -> np.ndarray:
        """(N, 2) (clip index, start) of the test windows of window rule `rule`.

        With `observed` < src_len (a model that reads only its last `observed` frames), the
        rule's windows of `observed` -> tgt_len frames instead: for a rule whose windows depend
        on the input length (PGBIG's "all": every start of an I + O window) these are the
        published windows of a model observing I = `observed`. Starts stay in this folder's
        src_len -> tgt_len coordinates, so a window may start before its clip (by at most
        src_len - observed frames); `WindowDataset.batch` repeats the clip's first frame there,
        frames the model does not read."""
        rules = (self.protocol or {}).get("windows", {})
        if rule not in rules:
            raise MotionpredError(f"{self.root}: no test windows of rule {rule!r}; it has: {', '.join(rules) or 'none'}")
        if observed is None or observed == self.src_len:
            return np.asarray(rules[rule], dtype=np.int64).reshape(-1, 2)
        if not 1 <= observed < self.src_len:
            raise ValueError(f"observed must be in [1, {self.src_len}], got {observed}")
        test_files = [(i, c["action"], c["subaction"], c["frames"]) for i, c in enumerate(self.clips)
                      if c["split"] == "test"]
        pairs = protocol_windows.rule_windows(self.protocol["name"], rule, test_files, observed, self.tgt_len)
        shift = self.src_len - observed
        return np.asarray([[f, s - shift] for f, s in pairs], dtype=np.int64).reshape(-1, 2)

    @property
    def src_len(self) -> int:
        return int(self.meta["src_len"])

    @property
    def tgt_len(self) -> int:
        return int(self.meta["tgt_len"])

    @property
    def num_joints(self) -> int:
        return len(self.skeleton)

    @property
    def mean(self) -> np.ndarray:
        return np.asarray(self.meta["normalization"]["mean"], dtype=np.float32)  # (J*3,)

    @property
    def std(self) -> np.ndarray:
        return np.asarray(self.meta["normalization"]["std"], dtype=np.float32)  # (J*3,)

    @property
    def constant_channels(self) -> np.ndarray:
        """(J, 3) bool: the joint axes whose axis-angle value does not move in the training split
        (representations.constant_dims, the normaliser's rule); the kinematic loss terms and the
        plausibility metric leave them out."""
        mask = np.zeros(self.num_joints * 3, dtype=bool)
        mask[np.asarray(self.meta["normalization"]["constant_dims"], dtype=np.int64)] = True
        return mask.reshape(self.num_joints, 3)

    def kinematic_stats(self, kind: str, quantity: str) -> dict:
        """Statistics arrays for kind "aa"|"rot" and quantity "velocity"|"acceleration":
        mean (J, 3), std (J, 3), percentiles (101, J, 3)."""
        try:
            s = self.meta["kinematics"][kind][quantity]
        except KeyError:
            raise MotionpredError(f"{self.root}: no {kind} {quantity} statistics in meta.json") from None
        return {k: np.asarray(s[k], dtype=np.float64) for k in ("mean", "std", "percentiles")}

    def clip_array(self, index: int) -> np.ndarray:
        c = self.clips[index]
        return self.rotations[c["start"]:c["start"] + c["frames"]]

    def windows(self, split: str, stride: int = 1, observed: int | None = None) -> np.ndarray:
        """(N, 2) int64 array of (clip index, start frame) for a split.

        Training windows start every `stride` frames, without jumps; validation and test
        windows are the fixed ones of the evaluation windowing (stride does not apply). With
        `observed` < src_len (a model that reads only its last `observed` frames, as LTD's and
        PGBIG's I = 10), training windows are those of observed + tgt_len frames, as those codes
        train, so each clip has src_len - observed more; their starts stay in src_len
        coordinates, down to observed - src_len (see `protocol_windows`)."""
        if split not in SPLITS:
            raise MotionpredError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")
        if split != "train":
            return np.asarray(self.meta["eval_windows"][split], dtype=np.int64).reshape(-1, 2)
        observed = self.src_len if observed is None else observed
        if not 1 <= observed <= self.src_len:
            raise ValueError(f"observed must be in [1, {self.src_len}], got {observed}")
        window = observed + self.tgt_len
        parts = []
        for index, c in enumerate(self.clips):
            if c["split"] == "train":
                jumps = np.asarray(c["jump_frames"], dtype=np.int64)
                starts = train_starts(c["frames"], window, jumps, stride) - (self.src_len - observed)
                parts.append(np.stack([np.full_like(starts, index), starts], -1))
        return np.concatenate(parts) if parts else np.zeros((0, 2), dtype=np.int64)

    def summary_rows(self) -> list[dict]:
        """Per split and action: clips, frames, windows (training windows at stride 1)."""
        rows: dict[tuple[str, str], dict] = {}
        for split in SPLITS:
            for clip_index, _ in self.windows(split):
                key = (split, self.clips[clip_index]["action"])
                rows.setdefault(key, {"split": split, "action": key[1], "clips": 0, "frames": 0, "windows": 0})
                rows[key]["windows"] += 1
        for c in self.clips:
            key = (c["split"], c["action"])
            rows.setdefault(key, {"split": c["split"], "action": c["action"], "clips": 0, "frames": 0,
                                  "windows": 0})
            rows[key]["clips"] += 1
            rows[key]["frames"] += c["frames"]
        order = {s: i for i, s in enumerate(SPLITS)}
        return sorted(rows.values(), key=lambda r: (order[r["split"]], r["action"]))


SOURCES = ("rotations", "positions")


class WindowDataset(torch.utils.data.Dataset):
    """Windows of a prepared folder as (src, tgt) float32 tensors of raw axis-angle radians,
    shaped (src_len, J*3) and (tgt_len, J*3); with ``source="positions"`` (a protocol folder)
    the joint positions of the protocol's predicted joints in mm instead, (src_len, P*3).
    Windows are sliced from the memory map on access, never materialised. Normalisation is the
    caller's (the model wrapper's) business. ``windows`` (N, 2) replaces the split's windows
    (e.g. the test windows of a protocol's window rule)."""

    def __init__(self, data: PreparedData | str | os.PathLike, split: str, stride: int = 1,
                 source: str = "rotations", windows: np.ndarray | None = None):
        self.data = data if isinstance(data, PreparedData) else PreparedData(data)
        self.split = split
        if source not in SOURCES:
            raise MotionpredError(f"unknown window source {source!r}; known: {', '.join(SOURCES)}")
        self.source = source
        if source == "positions":
            self.array = self.data.positions[:, self.data.xyz_joints] if self.data.positions is not None else None
            self.array = np.ascontiguousarray(self.array)  # (F, P, 3): small enough to hold (P*3 floats a frame)
        else:
            self.array = self.data.rotations
        self.index = self.data.windows(split, stride) if windows is None else np.asarray(windows, np.int64).reshape(-1, 2)
        self.src_len, self.tgt_len = self.data.src_len, self.data.tgt_len

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        clip, start = self.index[i]
        first = self.data.clips[clip]["start"] + start
        if start < 0:  # see batch
            src, tgt = self.batch(np.asarray([i]))
            return src[0], tgt[0]
        window = np.asarray(self.array[first:first + self.src_len + self.tgt_len])  # (W, J, 3)
        window = torch.from_numpy(window.reshape(window.shape[0], -1).copy())  # (W, J*3)
        return window[:self.src_len], window[self.src_len:]

    def batch(self, positions: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Windows at the given positions, gathered in one indexing operation:
        src (B, src_len, J*3) and tgt (B, tgt_len, J*3), float32 radians."""
        idx = self.index[positions]  # (B, 2)
        clip_starts = np.asarray([self.data.clips[c]["start"] for c in idx[:, 0]], dtype=np.int64)
        # a negative start (PreparedData.protocol_windows with `observed`) repeats the clip's first frame
        frames = clip_starts[:, None] + np.maximum(idx[:, 1:2] + np.arange(self.src_len + self.tgt_len), 0)  # (B, W)
        window = np.asarray(self.array[frames.reshape(-1)])  # (B*W, J, 3)
        window = torch.from_numpy(window.reshape(len(idx), frames.shape[1], -1))  # (B, W, J*3)
        return window[:, :self.src_len], window[:, self.src_len:]

    def actions(self) -> list[str]:
        """The action of each window, in order."""
        return [self.data.clips[c]["action"] for c, _ in self.index]

    def __getstate__(self) -> dict:
        # to a DataLoader worker started by spawn: the folder, not a copy of its arrays
        return {"root": str(self.data.root), "split": self.split, "source": self.source, "index": self.index}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["root"], state["split"], source=state["source"], windows=state["index"])


def action_weights(actions: Sequence[str | None], balance: float) -> np.ndarray | None:
    """Each window's probability of being drawn, 1 / (windows of its action)^balance normalised
    (windows without an action form one group); None for balance 0 (every window once an epoch),
    shaped (N,) for N windows otherwise. With balance 1 every action is drawn equally
    often: the tables average their errors over actions, not windows, and on cmu-li the five scored
    actions hold under a third of the training windows (docs/benchmarks.md, "Balancing the
    actions")."""
    if balance == 0:
        return None
    _, inverse, counts = np.unique([str(a) for a in actions], return_inverse=True, return_counts=True)
    weights = counts[inverse].astype(np.float64) ** -balance
    return weights / weights.sum()


def epoch_order(windows: int, seed: int, epoch: int, weights: np.ndarray | None = None) -> np.ndarray:
    """The training windows of one epoch, in order: a permutation of all of them, or with
    `weights` (`action_weights`) as many drawn with replacement by those probabilities. It depends
    only on (seed, epoch), so a resumed run sees the same order."""
    rng = np.random.default_rng([seed, epoch])
    return rng.permutation(windows) if weights is None else rng.choice(windows, size=windows, p=weights)


class EpochBatches(torch.utils.data.Dataset):
    """The batches of one epoch, for a DataLoader with ``batch_size=None`` (its workers gather the
    next batches from the memory map while the model trains on this one).

    Item b is this process's share of the global batch ``order[b * batch_size:(b + 1) * batch_size]``
    of `windows` (every `size`-th window from `rank`: distributed.local_share), as
    ``(src (B, S, D), tgt (B, T, D), n)`` with n the global batch's window count."""

    def __init__(self, windows: WindowDataset, order: np.ndarray, batch_size: int, num_batches: int,
                 rank: int = 0, size: int = 1):
        self.windows, self.order, self.batch_size = windows, order, batch_size
        self.num_batches, self.rank, self.size = num_batches, rank, size

    def __len__(self) -> int:
        return self.num_batches

    def __getitem__(self, b: int) -> tuple[torch.Tensor, torch.Tensor, int]:
        chosen = self.order[b * self.batch_size:(b + 1) * self.batch_size]
        src, tgt = self.windows.batch(chosen[self.rank::self.size])
        return src, tgt, len(chosen)

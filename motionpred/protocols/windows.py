"""Test-window rules of the field's benchmarks, as pure functions of the downsampled frame counts.

No data is read: a rule needs only T, the number of frames a file has after the protocol's
decimation (``downsampled_length``). A window of I observed and O predicted frames is the frames
``[start, start + I + O)``; the first predicted frame is ``start + I``. Rules that fix the first
predicted frame (the seeded draws) return ``start = first_predicted - I``, which may be negative
when I exceeds the rule's fixed prefix of 50 frames: that window does not exist in the file.

Windows are returned as ``(key, start)`` pairs: key is the H3.6M subaction (1 or 2) or the CMU
file name. The seeded rules use NumPy's legacy Mersenne-Twister ``RandomState``, whose
``randint(low, high)`` excludes high, so that the draws equal the reference code's
(protocols.md §0.2, §3, §5).
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from motionpred.errors import MotionpredError

# The seed every reference code gives a fresh RandomState per action (H3.6M) or per file (CMU).
SEED = 1234567890
# A draw s puts the first predicted frame at s + DRAW_PREFIX, whatever the input length (§0.2a).
DRAW_PREFIX = 50
# H3.6M SRNN draws: randint(H36M_LOW, T - H36M_PREFIX - H36M_SUFFIX); 150 = prefix 50 + suffix 100.
H36M_LOW = 16
H36M_SUFFIX = 100
# SRNN: 4 iterations, each drawing once for subaction 1 then once for subaction 2 (8 windows).
SRNN_ITERATIONS = 4
# The 256 rule: the same draws, 128 iterations (256 windows per action).
H36M_256_ITERATIONS = 128
SUBACTIONS = (1, 2)
# CMU (LTD): randint(0, T - CMU_SPAN), 8 draws per file; 75 = the fixed 50 + 25 (§3).
CMU_SPAN = 75
CMU_DRAWS = 8
# MSR-GCN's "all" rule starts at range(T - MSRGCN_MARGIN), whatever I and O (§0.2c).
MSRGCN_MARGIN = 100
# AMASS (HisRep --skip_rate 5, siMLPe shift_step 5): every 5th start of every test sequence.
AMASS_STRIDE = 5
# The SRNN draws need T > 16 + 150 frames in both subactions (the draw range must not be empty).
SRNN_MIN_FRAMES = H36M_LOW + DRAW_PREFIX + H36M_SUFFIX
ORDERS = ("grouped", "interleaved")


def downsampled_length(rows: int, step: int) -> int:
    """Frames left after keeping rows 0, step, 2*step, ... of `rows` rows: ceil(rows / step)."""
    if rows < 0 or step < 1:
        raise ValueError(f"expected rows >= 0 and step >= 1, got rows={rows}, step={step}")
    return math.ceil(rows / step)


def _randint(rng: np.random.RandomState, low: int, high: int, what: str) -> int:
    if high <= low:
        raise MotionpredError(f"{what}: too short for this window rule (draw range [{low}, {high}) is empty)")
    return int(rng.randint(low, high))


def h36m_draws(t1: int, t2: int, iterations: int = SRNN_ITERATIONS) -> tuple[list[int], list[int]]:
    """The SRNN draws s of one action (§0.2a/b): a fresh RandomState(SEED), then `iterations`
    times randint(16, T1 - 150) for subaction 1 followed by randint(16, T2 - 150) for subaction 2.
    t1, t2: downsampled frame counts of S5 {action}_1 and {action}_2. Returns (sub1, sub2) draws."""
    rng = np.random.RandomState(SEED)
    high1 = t1 - DRAW_PREFIX - H36M_SUFFIX
    high2 = t2 - DRAW_PREFIX - H36M_SUFFIX
    sub1, sub2 = [], []
    for _ in range(iterations):
        sub1.append(_randint(rng, H36M_LOW, high1, f"subaction 1 with T = {t1} frames"))
        sub2.append(_randint(rng, H36M_LOW, high2, f"subaction 2 with T = {t2} frames"))
    return sub1, sub2


def _h36m_seeded_windows(t1: int, t2: int, src_len: int, iterations: int,
                         order: str) -> list[tuple[int, int]]:
    if order not in ORDERS:
        raise MotionpredError(f"unknown window order {order!r}; known: {', '.join(ORDERS)}")
    sub1, sub2 = h36m_draws(t1, t2, iterations)
    first = [(1, s + DRAW_PREFIX - src_len) for s in sub1]
    second = [(2, s + DRAW_PREFIX - src_len) for s in sub2]
    if order == "grouped":  # LTD, HisRep, PGBIG: all subaction-1 windows, then subaction 2's
        return first + second
    return [window for pair in zip(first, second) for window in pair]  # Martinez: sequence i is sub (i mod 2)+1


def h36m_srnn_windows(t1: int, t2: int, src_len: int, order: str = "grouped") -> list[tuple[int, int]]:
    """The 8 SRNN windows of one action as (subaction, start) pairs (§0.2a): the first predicted
    frame is s + 50, so start = s + 50 - src_len. order "grouped" (LTD, HisRep, PGBIG: 4 of
    subaction 1, then 4 of subaction 2) or "interleaved" (Martinez: 1, 2, 1, 2, ...)."""
    return _h36m_seeded_windows(t1, t2, src_len, SRNN_ITERATIONS, order)


def h36m_256_windows(t1: int, t2: int, src_len: int, order: str = "grouped") -> list[tuple[int, int]]:
    """The 256 windows of one action (§0.2b: HisRep, siMLPe, PGBIG's test_sample_num=256): the SRNN
    draws continued to 128 iterations, so the first 4 of each subaction are the SRNN windows."""
    return _h36m_seeded_windows(t1, t2, src_len, H36M_256_ITERATIONS, order)


def strided_starts(frames: int, src_len: int, tgt_len: int, stride: int = 1) -> list[int]:
    """Every start 0, stride, 2*stride, ... <= frames - (src_len + tgt_len): PGBIG's "all" rule
    (stride 1, H3.6M and CMU), AMASS's (stride 5), and cmu60's (stride 30)."""
    if stride < 1:
        raise ValueError(f"expected stride >= 1, got {stride}")
    return list(range(0, frames - (src_len + tgt_len) + 1, stride))


def msrgcn_all_starts(frames: int) -> list[int]:
    """MSR-GCN's "all" rule for H3.6M (§0.2c): starts range(T - 100), stride 1, whatever I and O,
    so it drops the last starts that PGBIG keeps; the window is [i, i + I + O)."""
    return list(range(max(0, frames - MSRGCN_MARGIN)))


def h36m_all_windows(t1: int, t2: int, src_len: int, tgt_len: int, variant: str = "pgbig",
                     stride: int = 1) -> list[tuple[int, int]]:
    """Every window of both S5 subactions of one action (§0.2c), as (subaction, start) pairs:
    variant "pgbig" (starts 0..T - (I + O) every `stride`) or "msrgcn" (starts range(T - 100))."""
    windows = []
    for subaction, frames in zip(SUBACTIONS, (t1, t2)):
        if variant == "pgbig":
            starts = strided_starts(frames, src_len, tgt_len, stride)
        elif variant == "msrgcn":
            starts = msrgcn_all_starts(frames)
        else:
            raise MotionpredError(f"unknown 'all' variant {variant!r}; known: pgbig, msrgcn")
        windows.extend((subaction, s) for s in starts)
    return windows


def cmu_draws(frames: int, count: int = CMU_DRAWS, span: int = CMU_SPAN) -> list[int]:
    """The LTD CMU draws of one test file (§3): a fresh RandomState(SEED), then `count` times
    randint(0, T - span). span is the fixed 50 + 25 (PGBIG's test_sample_num variant: 50 + O)."""
    rng = np.random.RandomState(SEED)
    return [_randint(rng, 0, frames - span, f"a CMU file with T = {frames} frames") for _ in range(count)]


def cmu_ltd_windows(lengths: Mapping[str, int], src_len: int) -> list[tuple[str, int]]:
    """The LTD 8 windows of every CMU test file, as (file, start) pairs in the order of `lengths`
    (file -> downsampled frame count): window [idx + 50 - I, idx + 50 + O)."""
    return [(name, idx + DRAW_PREFIX - src_len) for name, frames in lengths.items() for idx in cmu_draws(frames)]


def cmu_all_windows(lengths: Mapping[str, int], src_len: int, tgt_len: int,
                    stride: int = 1) -> list[tuple[str, int]]:
    """PGBIG's (and MSR-GCN's) "all" windows of every CMU test file (§3): starts 0..T - (I + O),
    stride 1, i.e. T - I - O + 1 windows per file (T - 34 for I = 10, O = 25)."""
    return [(name, s) for name, frames in lengths.items() for s in strided_starts(frames, src_len, tgt_len, stride)]


def rule_windows(protocol: str, rule: str, files: Sequence[tuple[int, str, int | None, int]], src_len: int,
                 tgt_len: int) -> list[tuple[int, int]]:
    """The test windows of window rule `rule` of `protocol` ("cmu-li", "h36m", "amass") as (file, start)
    pairs, for test files given as (file, action, subaction, downsampled frames).

    Windows that do not fit in their file (a negative start when I > 50 for the seeded rules, an
    end past T) are left out; the caller states how many (a published table has them all)."""
    lengths = {f: frames for f, _, _, frames in files}
    if protocol == "cmu-li":
        if rule == "ltd8":
            windows = [pair for f, _, _, frames in files if frames > CMU_SPAN
                       for pair in cmu_ltd_windows({f: frames}, src_len)]
        elif rule == "all":
            windows = cmu_all_windows(lengths, src_len, tgt_len)
        else:
            raise MotionpredError(f"cmu-li has no window rule {rule!r}; known: ltd8, all")
    elif protocol == "amass":
        if rule != "stride5":
            raise MotionpredError(f"amass has no window rule {rule!r}; known: stride5")
        windows = [(f, s) for f, frames in lengths.items()
                   for s in strided_starts(frames, src_len, tgt_len, AMASS_STRIDE)]
    elif protocol == "h36m":
        by_action: dict[str, dict[int, tuple[int, int]]] = {}
        for f, action, subaction, frames in files:
            by_action.setdefault(action, {})[int(subaction)] = (f, frames)
        windows = []
        for action, subs in by_action.items():
            if set(subs) != set(SUBACTIONS):
                continue  # the rules draw from both subactions: an action missing one is not scored
            (f1, t1), (f2, t2) = subs[1], subs[2]
            key = {1: f1, 2: f2}
            if rule in ("srnn8", "srnn8-martinez"):
                order = "interleaved" if rule == "srnn8-martinez" else "grouped"
                pairs = h36m_srnn_windows(t1, t2, src_len, order) if min(t1, t2) > SRNN_MIN_FRAMES else []
            elif rule == "256":
                pairs = h36m_256_windows(t1, t2, src_len) if min(t1, t2) > SRNN_MIN_FRAMES else []
            elif rule in ("all", "all-msrgcn"):
                pairs = h36m_all_windows(t1, t2, src_len, tgt_len, "pgbig" if rule == "all" else "msrgcn")
            else:
                raise MotionpredError(f"h36m has no window rule {rule!r}; known: srnn8, srnn8-martinez, 256, all, "
                                      "all-msrgcn")
            windows.extend((key[sub], start) for sub, start in pairs)
    else:
        raise MotionpredError(f"protocol {protocol!r} has no test-window rules")
    return [(f, s) for f, s in windows if s >= 0 and s + src_len + tgt_len <= lengths[f]]


__all__ = ["rule_windows", "CMU_DRAWS", "CMU_SPAN", "DRAW_PREFIX", "H36M_256_ITERATIONS", "H36M_LOW", "H36M_SUFFIX",
           "MSRGCN_MARGIN", "SEED", "SRNN_ITERATIONS", "cmu_all_windows", "cmu_draws", "cmu_ltd_windows",
           "downsampled_length", "h36m_256_windows", "h36m_all_windows", "h36m_draws", "h36m_srnn_windows",
           "msrgcn_all_starts", "strided_starts"]

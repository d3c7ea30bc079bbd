"""prepare --protocol and evaluate --protocol on data: the benchmarks' files, splits, decimation,
test windows (against protocols.md §5 and motionpred.protocols.windows), angle channels, FK
positions and zero-velocity tables, on the real CMU files where present and on tiny synthetic
H3.6M and AMASS folders written here; bad input through the CLI; one tiny train -> evaluate run.

Every folder is prepared once per module. Where evaluate_protocol would score thousands of
windows, a copy of the folder's metadata keeps every n-th window of a rule (the windows are
checked in full elsewhere), so the file stays fast on two cores.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motionpred import cli, protocols
from motionpred.dataset import PreparedData, prepare_protocol
from motionpred.errors import MotionpredError
from motionpred.evaluate import evaluate_protocol, zero_velocity_predictor
from motionpred.protocols import skeletons as psk
from motionpred.protocols import windows as pw
from synthetic import write_amass_npz, write_expmap, write_h36m_file, write_h36m_layout, write_layout

# protocols.md §5, CMU test files: action -> (raw rows, T, the 8 LTD draws idx, "all" windows for I=10, O=25).
CMU_REFERENCE = {
    "basketball": (577, 289, (130, 102, 47, 140, 51, 33, 171, 105), 255),
    "jumping": (2086, 1043, (386, 358, 47, 140, 819, 289, 939, 105), 1009),
    "running": (163, 82, (2, 6, 4, 3, 1, 3, 1, 4), 48),
    "soccer": (598, 299, (130, 102, 47, 140, 51, 33, 171, 105), 265),
    "walking": (359, 180, (2, 102, 47, 12, 51, 33, 43, 60), 146),
    "washwindow": (2754, 1377, (1071, 1164, 939, 1129, 316, 644, 288, 185), 1343),
}
# protocols.md §5, H3.6M walking: raw rows (sub1, sub2), T at 25 fps, SRNN draws s of sub1, of sub2.
H36M_WALKING_ROWS = (3000, 2521)
H36M_WALKING_T = (1500, 1261)
H36M_WALKING_DRAWS = ((1087, 1145, 660, 201), (955, 332, 304, 54))
# LTD/PGBIG lengths (10 observed -> 25 predicted): with I != 50 a draw s gives start s + 50 - I,
# so the folders below check the "+ 50 - src_len" and the T - (I + O) + 1 counts non-trivially.
SRC, TGT = 10, 25
DRAW_PREFIX = 50  # §0.2a/§3: the first predicted frame of a draw s is s + 50
CMU_STEP = H36M_STEP = 2
# The 38 joints the CMU 3D error averages over (§3b).
CMU_JOINTS = 38
# The files of this copy of cmu-expmap the protocol cannot use or find (../shared/data/README.md).
CMU_MISSING = {"test": ["basketball_signal", "directing_traffic"], "train": ["washwindow"]}
# float32 storage of positions in mm (values up to ~2000 mm): relative 6e-8 gives ~1e-4 mm.
POSITION_ATOL_MM = 2e-3
H36M_ACTIONS = ("walking", "eating", "smoking")  # smoking lacks S5 smoking_2 (not scored)
H36M_SPLIT_OF = {"S1": "train", "S6": "train", "S7": "train", "S8": "train", "S9": "train",
                 "S11": "validation", "S5": "test"}
H36M_ROWS = 400  # 200 frames at 25 fps: the SRNN rule needs T > 16 + 150


# --- helpers ------------------------------------------------------------------------------------

def read_rows(path: Path) -> np.ndarray:
    """The numbers in an exp-map text file, (rows, columns) float64: the reference the tests compare to."""
    return np.loadtxt(path, delimiter=",", ndmin=2)


def rodrigues(r: np.ndarray) -> np.ndarray:
    """§0.3's Rodrigues formula (exact: the zero rotation gives I)."""
    theta = float(np.linalg.norm(r))
    if theta == 0.0:
        return np.eye(3)
    k = r / theta
    big_k = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * big_k + (1 - np.cos(theta)) * big_k @ big_k


def naive_row_vector_fk(row: np.ndarray, parents, offsets: np.ndarray) -> np.ndarray:
    """§0.4's recursion for one exp-map row, joint by joint: the root's children get neither the
    root rotation nor the translation; others x_i = offset_i G_p + x_p, G_i = R_i G_p. (J, 3)."""
    num = len(parents)
    rot = [rodrigues(row[3 + 3 * j: 6 + 3 * j]) for j in range(num)]
    g, x = [np.eye(3)] * num, np.zeros((num, 3))
    x[0] = offsets[0]
    for j in range(1, num):
        p = parents[j]
        if p == 0:
            x[j], g[j] = offsets[j], rot[j]
        else:
            x[j], g[j] = offsets[j] @ g[p] + x[p], rot[j] @ g[p]
    return x


def clips_of(data: PreparedData, **match) -> list[tuple[int, dict]]:
    return [(i, c) for i, c in enumerate(data.clips) if all(c.get(k) == v for k, v in match.items())]


def clip_positions(data: PreparedData, index: int) -> np.ndarray:
    c = data.clips[index]
    return np.asarray(data.positions[c["start"]:c["start"] + c["frames"]], dtype=np.float64)


def clip_rotations(data: PreparedData, index: int) -> np.ndarray:
    c = data.clips[index]
    return np.asarray(data.rotations[c["start"]:c["start"] + c["frames"]], dtype=np.float64)


def thinned(root: Path, keep_every: dict[str, int]) -> PreparedData:
    """The folder at `root`, read afresh, keeping every n-th test window of the rules named (in memory only)."""
    data = PreparedData(root)
    for rule, step in keep_every.items():
        data.meta["protocol"]["windows"][rule] = data.meta["protocol"]["windows"][rule][::step]
    return data


def zero_velocity_3d(positions: dict[int, np.ndarray], windows: np.ndarray, fill: psk.JointFill,
                     src_len: int, tgt_len: int) -> np.ndarray:
    """(N, tgt_len) per-window MPJPE of zero-velocity, computed directly: the last observed frame's
    positions repeated, completed as the protocol's JointFill says, distance averaged over the
    scored joints. positions: clip index -> (T, J, 3) reference positions."""
    out = []
    for clip, start in windows:
        pos = positions[int(clip)]
        gt = pos[start + src_len: start + src_len + tgt_len]  # (O, J, 3)
        pred = np.repeat(pos[start + src_len - 1][None], tgt_len, axis=0)
        full = gt.copy()
        full[:, list(fill.used)] = pred[:, list(fill.used)]
        full[:, list(fill.duplicate_targets)] = full[:, list(fill.duplicate_sources)]
        out.append(np.linalg.norm(full - gt, axis=-1)[:, list(fill.scored)].mean(-1))
    return np.asarray(out)


def table_frames(protocol: protocols.Protocol, tgt_len: int) -> list[tuple[int, str]]:
    return [(k, f"{(k + 1) * protocol.label_ms_per_frame:g}") for k in protocol.reachable_horizons(tgt_len)]


def fails(capsys, argv: list[str], *needles: str) -> str:
    """The CLI in-process: exit 2 and one stderr line holding every needle; returns the line."""
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# --- 1. cmu-li on the real files ------------------------------------------------------------------

@pytest.fixture(scope="module")
def cmu_li(cmu_expmap_dir, tmp_path_factory) -> PreparedData:
    out = tmp_path_factory.mktemp("cmu_li") / "prepared"
    prepare_protocol([cmu_expmap_dir], out, "cmu-li", src_len=SRC, tgt_len=TGT, progress=False)
    return PreparedData(out)


@pytest.fixture(scope="module")
def cmu_rows(cmu_expmap_dir) -> dict[str, np.ndarray]:
    """Every file of the protocol's 8 actions, by its path relative to cmu-expmap/ without .txt."""
    rows = {}
    for split in ("train", "test"):
        for action in protocols.cmu_li.ACTIONS:
            for path in sorted((cmu_expmap_dir / split / action).glob("*.txt")):
                rows[path.relative_to(cmu_expmap_dir).with_suffix("").as_posix()] = read_rows(path)
    return rows


def _file_key(clip: dict) -> str:
    return clip["name"].removesuffix("#tail")


def test_cmu_li_ltd8_windows_are_the_reference_draws(cmu_li, cmu_rows):
    windows = cmu_li.protocol_windows("ltd8")
    checked = []
    for index, clip in clips_of(cmu_li, split="test"):
        starts = [int(s) for c, s in windows if c == index]
        assert len(starts) == pw.CMU_DRAWS, clip["name"]  # 8 windows per test file
        if clip["action"] not in CMU_REFERENCE:
            continue
        rows, frames, draws, _ = CMU_REFERENCE[clip["action"]]
        assert len(cmu_rows[clip["name"]]) == rows, clip["source"]
        assert clip["frames"] == frames == math.ceil(rows / CMU_STEP), clip
        assert starts == [idx + DRAW_PREFIX - SRC for idx in draws], (clip["name"], starts)
        checked.append(clip["action"])
    assert sorted(checked) == sorted(CMU_REFERENCE), f"§5's CMU test files, this copy gave {checked}"


def test_cmu_li_all_windows_are_every_start(cmu_li):
    windows = cmu_li.protocol_windows("all")
    for index, clip in clips_of(cmu_li, split="test"):
        starts = [int(s) for c, s in windows if c == index]
        assert starts == list(range(clip["frames"] - (SRC + TGT) + 1)), clip["name"]
        if clip["action"] in CMU_REFERENCE:  # §5: T - 34 for I=10, O=25
            assert len(starts) == CMU_REFERENCE[clip["action"]][3], clip["name"]
    assert {int(c) for c, _ in windows} == {i for i, _ in clips_of(cmu_li, split="test")}


def test_cmu_li_missing_actions_and_unused_walking_extra(cmu_li, cmu_expmap_dir):
    meta = cmu_li.protocol
    assert meta["missing"] == CMU_MISSING
    assert all(c["action"] in protocols.cmu_li.ACTIONS for c in cmu_li.clips)
    assert not any("walking_extra" in c["source"] for c in cmu_li.clips)
    extra = sorted(cmu_expmap_dir.glob("*/walking_extra/*.txt"))
    if extra:
        assert meta["ignored_files"] == len(extra)
    used = {Path(c["source"]).resolve() for c in cmu_li.clips}
    wanted = {p.resolve() for split in ("train", "test") for a in protocols.cmu_li.ACTIONS
              for p in (cmu_expmap_dir / split / a).glob("*.txt")}
    assert used == wanted


def test_cmu_li_has_the_64_angle_channels_of_the_training_files(cmu_li, cmu_rows):
    channels = cmu_li.protocol["angle_channels"]
    assert len(channels) == protocols.cmu_li.ANGLE_CHANNELS == 64
    # §3a, from the files: std >= 1e-4 over every 2nd row of all training files, the first 6 dropped
    train = np.concatenate([rows[::CMU_STEP] for key, rows in cmu_rows.items() if key.startswith("train/")])
    std = train.std(0)
    assert channels == [int(c) for c in np.nonzero(std >= 1e-4)[0][6:]]
    assert min(channels) >= 6


@pytest.mark.parametrize("key", ["test/walking/walking_1", "test/running/running_1", "train/soccer/soccer_1"])
def test_cmu_li_positions_are_the_fk_of_the_file_rows(cmu_li, cmu_rows, key):
    raw = cmu_rows[key][::CMU_STEP]  # rows 0, 2, 4, ...
    pieces = sorted((c["first_frame"], i) for i, c in enumerate(cmu_li.clips) if _file_key(c) == key)
    assert pieces and pieces[0][0] == 0
    pos = np.concatenate([clip_positions(cmu_li, i) for _, i in pieces])
    rot = np.concatenate([clip_rotations(cmu_li, i) for _, i in pieces])
    assert pos.shape == (len(raw), CMU_JOINTS, 3)
    np.testing.assert_allclose(rot, raw[:, 3:].reshape(len(raw), CMU_JOINTS, 3), atol=1e-6)
    skel = psk.cmu_skeleton()
    np.testing.assert_allclose(pos, psk.expmap_rows_to_positions(raw, skel), atol=POSITION_ATOL_MM)
    for t in (0, len(raw) // 2, len(raw) - 1):  # §0.4 written out, on a few frames
        np.testing.assert_allclose(pos[t], naive_row_vector_fk(raw[t], skel.parents, skel.offsets),
                                   atol=POSITION_ATOL_MM)


def test_cmu_li_validation_is_the_tail_of_each_actions_longest_training_file(cmu_li, cmu_rows):
    window = SRC + TGT
    val = clips_of(cmu_li, split="validation")
    train_lengths: dict[str, dict[str, int]] = {}
    for key, rows in cmu_rows.items():
        if key.startswith("train/"):
            train_lengths.setdefault(key.split("/")[1], {})[key] = math.ceil(len(rows) / CMU_STEP)
    assert sorted(c["action"] for _, c in val) == sorted(train_lengths)  # one tail per training action
    for index, clip in val:
        key = _file_key(clip)
        assert clip["file_split"] == "train" and key.startswith(f"train/{clip['action']}/"), clip
        lengths = train_lengths[clip["action"]]
        assert lengths[key] == max(lengths.values()), (key, lengths)
        assert clip["frames"] == max(window, math.ceil(0.1 * sum(lengths.values()))), clip
        (head_index, head), = [(i, c) for i, c in clips_of(cmu_li, split="train") if c["name"] == key]
        # the training part ends where the tail begins: no frame is in both
        assert head["first_frame"] == 0 and head["frames"] == clip["first_frame"]
        assert clip["first_frame"] + clip["frames"] == lengths[key]
        np.testing.assert_allclose(clip_rotations(cmu_li, index)[0],
                                   cmu_rows[key][CMU_STEP * clip["first_frame"], 3:].reshape(-1, 3), atol=1e-6)
    windows = cmu_li.windows("validation")
    # every window start of each tail (they are short: a tenth of the action's frames)
    assert len(windows) == sum(clip["frames"] - window + 1 for _, clip in val)
    for c, s in windows:
        clip = cmu_li.clips[int(c)]
        assert clip["split"] == "validation" and 0 <= s and s + window <= clip["frames"]
    # training windows never reach into a tail
    for c, s in cmu_li.windows("train"):
        assert cmu_li.clips[int(c)]["split"] == "train" and s + window <= cmu_li.clips[int(c)]["frames"]


def test_cmu_li_file_validation_holds_out_a_whole_recording_per_action(cmu_li, cmu_rows, cmu_expmap_dir, tmp_path):
    """prepare_protocol(validation="file"): each action with at least 3 training files gives the
    whole one nearest a tenth of its training frames among those giving 20 windows (never trained
    on, as a test file); an action with fewer keeps its tail; the test windows are the tail rule's,
    and the meta says which rule."""
    from motionpred.dataset import VALIDATION_FILE_MIN_FILES, VALIDATION_FILE_MIN_WINDOWS

    window = SRC + TGT
    data = PreparedData(prepare_protocol([cmu_expmap_dir], tmp_path / "prepared", "cmu-li", src_len=SRC,
                                         tgt_len=TGT, progress=False, validation="file").out)
    lengths: dict[str, dict[str, int]] = {}
    for key, rows in cmu_rows.items():
        if key.startswith("train/"):
            lengths.setdefault(key.split("/")[1], {})[key] = math.ceil(len(rows) / CMU_STEP)
    val = clips_of(data, split="validation")
    assert sorted(c["action"] for _, c in val) == sorted(lengths)
    wholes = 0
    for _, clip in val:
        files = lengths[clip["action"]]
        want = max(window, math.ceil(0.1 * sum(files.values())))
        if len(files) >= VALIDATION_FILE_MIN_FILES:
            wholes += 1
            enough = window + VALIDATION_FILE_MIN_WINDOWS - 1
            nearest = min((abs(n - max(want, enough)), key) for key, n in files.items() if n >= enough)[1]
            assert clip["name"] == nearest and clip["first_frame"] == 0 and clip["frames"] == files[nearest], clip
            starts = [s for c, s in data.windows("validation") if data.clips[int(c)]["name"] == nearest]
            assert len(starts) == clip["frames"] - window + 1 >= VALIDATION_FILE_MIN_WINDOWS
            assert not [c for _, c in clips_of(data, split="train") if c["name"] == nearest]
        else:  # directing_traffic: 2 files here
            assert clip["name"].endswith("#tail") and clip["frames"] == want, clip
    assert wholes == sum(len(f) >= VALIDATION_FILE_MIN_FILES for f in lengths.values()) >= 5
    assert data.protocol["windows"] == cmu_li.protocol["windows"]
    assert data.protocol["validation"].startswith("one whole training file of each action with at least 3")
    assert cmu_li.protocol["validation"].startswith("the last 10% of each action's training frames")


def test_cmu_li_without_validation_trains_on_every_training_frame(cmu_li, cmu_rows, cmu_expmap_dir, tmp_path):
    """prepare_protocol(validation="none"): no validation clip or window; each training file is one
    whole training clip (the tail rule's head and tail joined again), its rows decimated as the
    protocol does; the test windows and the statistics' frame count follow."""
    data = PreparedData(prepare_protocol([cmu_expmap_dir], tmp_path / "prepared", "cmu-li", src_len=SRC,
                                         tgt_len=TGT, progress=False, validation="none").out)
    assert not clips_of(data, split="validation") and len(data.windows("validation")) == 0
    train = {c["name"]: (i, c) for i, c in clips_of(data, split="train")}
    files = {key: rows for key, rows in cmu_rows.items() if key.startswith("train/")}
    assert sorted(train) == sorted(files)
    for key, rows in files.items():
        index, clip = train[key]
        assert clip["first_frame"] == 0 and clip["frames"] == math.ceil(len(rows) / CMU_STEP)
        np.testing.assert_allclose(clip_rotations(data, index),
                                   rows[::CMU_STEP, 3:].reshape(clip["frames"], CMU_JOINTS, 3), atol=1e-6)
    tail_frames = sum(c["frames"] for _, c in clips_of(cmu_li, split="train") + clips_of(cmu_li, split="validation")
                      if c["file_split"] == "train")
    assert sum(c["frames"] for _, c in train.values()) == tail_frames
    assert data.protocol["windows"] == cmu_li.protocol["windows"]
    assert data.protocol["validation_rule"] == "none" and data.protocol["validation"].startswith("none: every frame")


def test_cmu_li_zero_velocity_3d_tables_equal_a_direct_computation(cmu_li, cmu_rows):
    data = thinned(cmu_li.root, {"all": 40})  # ltd8 in full (48 windows), every 40th of "all"
    report = evaluate_protocol(zero_velocity_predictor(data), data, baseline=True)
    protocol = protocols.get("cmu-li")
    skel = psk.cmu_skeleton()
    reference = {i: psk.expmap_rows_to_positions(cmu_rows[c["name"]][::CMU_STEP], skel)
                 for i, c in clips_of(data, split="test")}
    frames = table_frames(protocol, TGT)
    for name in ("3d-ltd8", "3d-all"):
        table = report["tables"][name]
        windows = data.protocol_windows(table["window_rule"])
        errors = zero_velocity_3d(reference, windows, psk.CMU_JOINTS, SRC, TGT)
        actions = np.asarray([data.clips[int(c)]["action"] for c, _ in windows])
        assert table["windows"] == len(windows)
        assert sorted(table["per_action"]) == sorted(set(actions))
        for who in (table, table["zero_velocity"]):  # the model is zero-velocity too
            for action in set(actions):
                got = who["per_action"][action]
                assert got["windows"] == int((actions == action).sum())
                want = errors[actions == action].mean(0)
                for k, label in frames:
                    assert got["values"][label] == pytest.approx(want[k], abs=1e-3), (name, action, label)
            for k, label in frames:
                want = np.mean([errors[actions == a].mean(0)[k] for a in set(actions)])
                assert who["mean"][label] == pytest.approx(want, abs=1e-3), (name, label)
    assert report["missing"] == CMU_MISSING


# --- 2. h36m on synthetic files -------------------------------------------------------------------

@pytest.fixture(scope="module")
def h36m_src(tmp_path_factory) -> Path:
    """S1, S5-S9, S11 x walking, eating, smoking x both subactions (400 rows), but S5 smoking_2 is absent."""
    return write_h36m_layout(tmp_path_factory.mktemp("h36m") / "src", rows=H36M_ROWS, actions=H36M_ACTIONS,
                             subjects=tuple(H36M_SPLIT_OF), row_counts={("S5", "smoking", 2): 0})


@pytest.fixture(scope="module")
def h36m(h36m_src) -> PreparedData:
    out = h36m_src.parent / "prepared"
    prepare_protocol([h36m_src], out, "h36m", src_len=SRC, tgt_len=TGT, progress=False)
    return PreparedData(out)


@pytest.fixture(scope="module")
def h36m_walking(tmp_path_factory) -> PreparedData:
    """S1, S11 and S5 walking only, S5's files with §5's raw row counts; the protocol's own lengths
    (50 -> 25), so a draw s starts its window at s."""
    root = tmp_path_factory.mktemp("h36m_walking")
    counts = {("S5", "walking", 1): H36M_WALKING_ROWS[0], ("S5", "walking", 2): H36M_WALKING_ROWS[1]}
    src = write_h36m_layout(root / "src", rows=H36M_ROWS, actions=("walking",), subjects=("S1", "S11", "S5"),
                            row_counts=counts)
    return PreparedData(prepare_protocol([src], root / "prepared", "h36m", progress=False).out)


def test_h36m_splits_by_subject_at_25_fps_every_2nd_row(h36m, h36m_src):
    assert h36m.fps == 25.0 and h36m.protocol["fps"] == 25.0
    files = sorted(h36m_src.rglob("*.txt"))
    assert len(h36m.clips) == len(files)  # no validation tails: S11 validates
    by_name = {c["name"]: (i, c) for i, c in enumerate(h36m.clips)}
    for path in files:
        subject = path.parent.name
        index, clip = by_name[f"{subject}/{path.stem}"]
        assert clip["split"] == H36M_SPLIT_OF[subject], clip
        assert clip["subaction"] == int(path.stem[-1]) and clip["action"] == path.stem[:-2]
        assert clip["fps"] == 25.0
        with open(path) as f:
            rows = sum(1 for line in f if line.strip())
        assert clip["frames"] == math.ceil(rows / H36M_STEP)
        if subject in ("S1", "S5", "S11"):
            kept = read_rows(path)[::H36M_STEP]
            np.testing.assert_allclose(clip_rotations(h36m, index), kept[:, 3:].reshape(len(kept), -1, 3),
                                       atol=1e-6)
            np.testing.assert_allclose(clip_positions(h36m, index),
                                       psk.expmap_rows_to_positions(kept, psk.h36m_skeleton()),
                                       atol=POSITION_ATOL_MM)
    assert h36m.protocol["missing"]["train"] == [a for a in protocols.h36m.ACTIONS if a not in H36M_ACTIONS]
    validation = h36m.windows("validation")
    assert len(validation) and all(h36m.clips[int(c)]["name"].startswith("S11/") for c, _ in validation)


def _s5(data: PreparedData, action: str) -> tuple[dict[int, int], dict[int, int]]:
    """{subaction: clip index} and {subaction: T} of an action's S5 files."""
    found = {c["subaction"]: (i, c["frames"]) for i, c in clips_of(data, split="test", action=action)}
    return {s: v[0] for s, v in found.items()}, {s: v[1] for s, v in found.items()}


@pytest.mark.parametrize("rule", ["srnn8", "srnn8-martinez", "256", "all", "all-msrgcn"])
def test_h36m_windows_are_the_rule_functions_on_the_decimated_lengths(h36m, rule):
    expected = []
    for action in ("walking", "eating"):  # in file order of the folder (S5/eating_* before S5/walking_*)
        index, length = _s5(h36m, action)
        t1, t2 = length[1], length[2]
        pairs = {"srnn8": lambda: pw.h36m_srnn_windows(t1, t2, SRC),
                 "srnn8-martinez": lambda: pw.h36m_srnn_windows(t1, t2, SRC, order="interleaved"),
                 "256": lambda: pw.h36m_256_windows(t1, t2, SRC),
                 "all": lambda: pw.h36m_all_windows(t1, t2, SRC, TGT),
                 "all-msrgcn": lambda: pw.h36m_all_windows(t1, t2, SRC, TGT, variant="msrgcn")}[rule]()
        expected.append((index[1], [(index[sub], s) for sub, s in pairs]))
    expected.sort()
    got = [tuple(map(int, w)) for w in h36m.protocol_windows(rule)]
    want = [w for _, pairs in expected for w in pairs]
    assert sorted(got) == sorted(want)
    # and within an action, in the rule's own order
    for _, pairs in expected:
        clips = {c for c, _ in pairs}
        assert [w for w in got if w[0] in clips] == pairs
    for clip, start in got:  # every window lies in its file
        assert 0 <= start and start + SRC + TGT <= h36m.clips[clip]["frames"]


def test_h36m_srnn8_draws_are_protocols_md_walking(h36m_walking):
    data = h36m_walking
    src_len = protocols.get("h36m").src_len
    assert data.src_len == src_len == 50
    index, length = _s5(data, "walking")
    assert (length[1], length[2]) == H36M_WALKING_T
    windows = [tuple(map(int, w)) for w in data.protocol_windows("srnn8")]
    draws1, draws2 = H36M_WALKING_DRAWS
    assert windows == [(index[1], s + DRAW_PREFIX - src_len) for s in draws1] + \
                      [(index[2], s + DRAW_PREFIX - src_len) for s in draws2]
    martinez = [tuple(map(int, w)) for w in data.protocol_windows("srnn8-martinez")]
    assert martinez == [w for pair in zip(windows[:4], windows[4:]) for w in pair]
    # the 256 rule begins with the same draws in each subaction
    w256 = [tuple(map(int, w)) for w in data.protocol_windows("256")]
    assert [s for c, s in w256 if c == index[1]][:4] == [s + DRAW_PREFIX - src_len for s in draws1]
    assert [s for c, s in w256 if c == index[2]][:4] == [s + DRAW_PREFIX - src_len for s in draws2]
    assert len(w256) == 256
    assert len(data.protocol_windows("all")) == sum(t - (src_len + TGT) + 1 for t in H36M_WALKING_T)


def test_h36m_action_without_both_s5_subactions_is_not_scored(h36m):
    smoking = {i for i, _ in clips_of(h36m, split="test", action="smoking")}
    assert len(smoking) == 1  # S5 smoking_1 is there, smoking_2 is not
    for rule in h36m.protocol["windows"]:
        assert not smoking & {int(c) for c, _ in h36m.protocol_windows(rule)}, rule


def test_h36m_action_without_both_s5_subactions_is_named_missing(h36m):
    assert "smoking" in h36m.protocol["missing"]["test"]


@pytest.fixture(scope="module")
def h36m_report(h36m) -> dict:
    data = thinned(h36m.root, {"256": 16, "all": 20, "all-msrgcn": 20})
    return evaluate_protocol(zero_velocity_predictor(data), data, baseline=True), data


def test_h36m_zero_velocity_reports_every_table(h36m_report):
    report, data = h36m_report
    protocol = protocols.get("h36m")
    assert report["protocol"] == "h36m" and report["representation"] == "aa"
    assert sorted(report["tables"]) == sorted(t.name for t in protocol.tables)
    labels = [label for _, label in table_frames(protocol, TGT)]
    assert report["label_ms"] == labels == ["80", "160", "320", "400", "560", "720", "880", "1000"]
    assert report["real_ms"] == [float(label) for label in labels]  # 25 fps: labels are real time
    for t in protocol.tables:
        table = report["tables"][t.name]
        assert "skipped" not in table, (t.name, table.get("skipped"))
        assert table["metric"] == t.metric and table["window_rule"] == t.window_rule
        assert table["windows"] == len(data.protocol_windows(t.window_rule))
        assert sorted(table["per_action"]) == ["eating", "walking"]  # smoking is not scored
        for who in (table, table["zero_velocity"]):
            values = [who["mean"][label] for label in labels]
            assert all(np.isfinite(values)) and all(v > 0 for v in values), (t.name, values)
        # zero-velocity is the model here: both rows are the same numbers
        assert table["mean"] == table["zero_velocity"]["mean"]


def test_h36m_zero_velocity_3d_srnn8_equals_a_direct_computation(h36m_report, h36m_src):
    report, data = h36m_report
    windows = data.protocol_windows("srnn8")
    reference = {}
    for c in {int(c) for c, _ in windows}:
        rows = read_rows(h36m_src / f"{data.clips[c]['name']}.txt")[::H36M_STEP]
        reference[c] = psk.expmap_rows_to_positions(rows, psk.h36m_skeleton())
    errors = zero_velocity_3d(reference, windows, psk.H36M_JOINTS, SRC, TGT)
    actions = np.asarray([data.clips[int(c)]["action"] for c, _ in windows])
    table = report["tables"]["3d-srnn8"]
    for k, label in table_frames(protocols.get("h36m"), TGT):
        for action in ("walking", "eating"):
            assert table["per_action"][action]["values"][label] == pytest.approx(
                errors[actions == action].mean(0)[k], abs=1e-3)
        assert table["mean"][label] == pytest.approx(
            np.mean([errors[actions == a].mean(0)[k] for a in ("walking", "eating")]), abs=1e-3)


# --- 3. amass on synthetic .npz folders -----------------------------------------------------------

# (dataset, subject, file, raw frames, mocap_framerate)
AMASS_FILES = [
    ("CMU", "01", "01_01_poses.npz", 400, 60.0),
    ("CMU", "02", "02_01_poses.npz", 500, 100.0),
    ("HumanEva", "S1", "walk_poses.npz", 360, 60.0),
    ("BioMotionLab_NTroje", "rub001", "0001_treadmill_poses.npz", 420, 60.0),
    ("BioMotionLab_NTroje", "rub002", "0002_jog_poses.npz", 640, 100.0),
    ("BioMotionLab_NTroje", "rub003", "0003_short_poses.npz", 60, 60.0),  # < 75 raw frames: skipped
]
AMASS_SPLIT = {"CMU": "train", "HumanEva": "validation", "BioMotionLab_NTroje": "test"}
AMASS_SRC, AMASS_TGT = 50, 25


@pytest.fixture(scope="module")
def amass(tmp_path_factory) -> tuple[PreparedData, dict, list]:
    root = tmp_path_factory.mktemp("amass")
    poses = {}
    for seed, (ds, subject, name, frames, fps) in enumerate(AMASS_FILES):
        path = root / "src" / ds / subject / name
        poses[f"{ds}/{subject}/{Path(name).stem}"] = (write_amass_npz(path, frames, fps, seed=10 * seed), fps)
    summary = prepare_protocol([root / "src"], root / "prepared", "amass", progress=False)
    return PreparedData(summary.out), poses, summary.skipped


def test_amass_splits_steps_and_the_short_file(amass):
    data, poses, skipped = amass
    assert len(skipped) == 1 and "0003_short_poses.npz" in skipped[0]["path"], skipped
    assert "60 frames" in skipped[0]["reason"] and "75" in skipped[0]["reason"], skipped[0]["reason"]
    names = {c["name"] for c in data.clips}
    assert names == {k for k, (p, _) in poses.items() if len(p) >= 75}
    for clip in data.clips:
        raw, fps = poses[clip["name"]]
        step = int(fps // 25)
        assert step == {60.0: 2, 100.0: 4}[fps]
        assert clip["split"] == AMASS_SPLIT[clip["action"]], clip
        assert clip["frames"] == math.ceil(len(raw) / step) and clip["fps"] == fps / step


def test_amass_stride5_windows_and_positions(amass):
    data, poses, _ = amass
    windows = [tuple(map(int, w)) for w in data.protocol_windows("stride5")]
    want = []
    for index, clip in clips_of(data, split="test"):
        want += [(index, s) for s in pw.strided_starts(clip["frames"], AMASS_SRC, AMASS_TGT, 5)]
    assert windows == want and len(want) > 0
    assert {data.clips[c]["action"] for c, _ in windows} == {"BioMotionLab_NTroje"}
    for index, clip in enumerate(data.clips):
        raw, fps = poses[clip["name"]]
        kept = raw[::int(fps // 25)]
        np.testing.assert_allclose(clip_positions(data, index), psk.smplh_poses_to_positions(kept),
                                   atol=POSITION_ATOL_MM)


def test_amass_3d_stride5_pools_the_windows(amass):
    data, poses, _ = amass
    report = evaluate_protocol(zero_velocity_predictor(data), data, baseline=False)
    assert list(report["tables"]) == ["3d-stride5"] and report["aggregation"] == "windows pooled"
    assert report["real_ms"] is None  # 30 fps at 60 Hz, 25 fps at 100 Hz: no single real spacing
    table = report["tables"]["3d-stride5"]
    windows = data.protocol_windows("stride5")
    reference = {i: psk.smplh_poses_to_positions(poses[c["name"]][0][::int(poses[c["name"]][1] // 25)])
                 for i, c in clips_of(data, split="test")}
    errors = zero_velocity_3d(reference, windows, psk.AMASS_JOINTS, AMASS_SRC, AMASS_TGT)  # (N, 25)
    per_file = [errors[windows[:, 0] == c].mean(0) for c in reference]
    assert len({int((windows[:, 0] == c).sum()) for c in reference}) == 2  # files of unequal window counts
    for k, label in table_frames(protocols.get("amass"), AMASS_TGT):
        assert table["mean"][label] == pytest.approx(errors.mean(0)[k], abs=1e-3)
        assert abs(np.mean([f[k] for f in per_file]) - errors.mean(0)[k]) > 1e-3  # pooling is visible
    assert table["windows"] == len(windows)


# --- 4. bad input through the CLI -----------------------------------------------------------------

@pytest.fixture(scope="module")
def cmu_li_synthetic(tmp_path_factory) -> Path:
    """A tiny cmu-li folder (train/ and test/ of walking and running, 117 columns)."""
    root = tmp_path_factory.mktemp("cmu_li_syn")
    src = write_layout(root / "src", frames=200)
    return prepare_protocol([src], root / "prepared", "cmu-li", progress=False).out


def test_prepare_cmu_li_without_test_files(tmp_path, capsys):
    src = tmp_path / "cmu"
    write_expmap(src / "train" / "walking" / "walking_1.txt", 200, seed=1)
    out = tmp_path / "out"
    fails(capsys, ["prepare", str(src), "--protocol", "cmu-li", "--out", str(out), "-q"],
          str(src), "no usable test file of the cmu-li protocol", "test/basketball/basketball_1")
    assert not out.exists()


def test_prepare_validation_rule_is_checked(tmp_path, capsys, h36m_src):
    src = write_layout(tmp_path / "src", frames=200)
    out = tmp_path / "out"
    fails(capsys, ["prepare", str(src), "--protocol", "cmu-li", "--validation", "last", "--out", str(out), "-q"],
          "validation: expected one of tail, file, none, got 'last'")
    fails(capsys, ["prepare", str(h36m_src), "--protocol", "h36m", "--validation", "file", "--out", str(out), "-q"],
          "validation: the h36m protocol has validation files of its own")
    fails(capsys, ["prepare", str(src), "--validation", "file", "--out", str(out), "-q"],
          "--validation: only with --protocol")
    assert not out.exists()


def test_prepare_cmu_li_with_a_99_column_file(tmp_path, capsys):
    src = tmp_path / "cmu"
    write_expmap(src / "train" / "walking" / "walking_1.txt", 200, seed=1)
    bad = src / "test" / "walking" / "walking_1.txt"
    write_h36m_file(bad, 200, seed=2)
    out = tmp_path / "out"
    fails(capsys, ["prepare", str(src), "--protocol", "cmu-li", "--out", str(out), "-q"],
          str(bad), "32 joints", "38 joints", "117 columns")
    assert not out.exists()


def test_prepare_protocol_folder_without_any_protocol_file(tmp_path, capsys):
    src = tmp_path / "nothing"
    write_expmap(src / "clips" / "walk.txt", 100, seed=1)  # not .../{train,test}/<action>/<file>.txt
    out = tmp_path / "out"
    fails(capsys, ["prepare", str(src), "--protocol", "cmu-li", "--out", str(out), "-q"],
          str(src), "no file of the cmu-li protocol", "{train,test}/<action>/<action>_<k>.txt")
    fails(capsys, ["prepare", str(src), "--protocol", "h36m", "--out", str(out), "-q"],
          str(src), "no file of the h36m protocol", "S<subject>/<action>_<subaction>.txt")
    assert not out.exists()


def test_prepare_protocol_refuses_fps(tmp_path, capsys):
    src = write_layout(tmp_path / "src", frames=200)
    out = tmp_path / "out"
    fails(capsys, ["prepare", str(src), "--protocol", "cmu-li", "--fps", "30", "--out", str(out), "-q"],
          "--fps: the cmu-li protocol fixes it", "only --src-len and --tgt-len")
    # the published protocols keep every frame, rest pose included, as their reference codes do
    fails(capsys, ["prepare", str(src), "--protocol", "cmu-li", "--keep-rest-frame", "--out", str(out), "-q"],
          "--keep-rest-frame: the cmu-li protocol fixes it")
    assert not out.exists()


def test_evaluate_protocol_on_another_protocols_folder(cmu_li_synthetic, capsys):
    fails(capsys, ["evaluate", "--model", "zero_velocity", "--data", str(cmu_li_synthetic), "--protocol", "h36m",
                   "-q"], f"--data {cmu_li_synthetic}", "prepared for the cmu-li protocol, not h36m",
          "--protocol h36m")


def test_evaluate_protocol_on_a_plain_folder(tiny_prepared, capsys):
    fails(capsys, ["evaluate", "--model", "zero_velocity", "--data", str(tiny_prepared), "--protocol", "cmu-li",
                   "-q"], f"--data {tiny_prepared}", "not a protocol folder", "--protocol cmu-li")


def test_bad_protocol_input_at_process_level(tmp_path):
    src = tmp_path / "cmu"
    write_expmap(src / "train" / "walking" / "walking_1.txt", 200, seed=1)
    proc = subprocess.run([sys.executable, "-m", "motionpred", "prepare", str(src), "--protocol", "cmu-li",
                           "--out", str(tmp_path / "out"), "-q"], capture_output=True, text=True,
                          env=dict(os.environ), timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("motionpred prepare: error: "), proc.stderr
    assert "no usable test file of the cmu-li protocol" in lines[0]


# --- 5. a tiny train -> evaluate --protocol run ----------------------------------------------------

def test_train_xyz_mlp_then_evaluate_protocol_json(h36m, tmp_path, capsys):
    run = tmp_path / "run"
    code = cli.main(["train", "--data", str(h36m.root), "--model", "mlp", "--representation", "xyz",
                     "--loss", "mpjpe+match:vel=1", "--epochs", "1", "--batch-size", "128", "--device", "cpu",
                     "--set", "model.num_blocks=2", "--set", "data.train_stride=10", "--out", str(run), "-q"])
    assert code == 0, capsys.readouterr().err
    capsys.readouterr()
    report_path = tmp_path / "report.json"
    assert cli.main(["evaluate", str(run), "--data", str(h36m.root), "--protocol", "h36m", "--json",
                     str(report_path), "--device", "cpu", "-q"]) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    report = json.loads(report_path.read_text())
    protocol = protocols.get("h36m")
    assert report["protocol"] == "h36m" and report["representation"] == "xyz"
    assert report["label_ms"] == ["80", "160", "320", "400", "560", "720", "880", "1000"]
    assert report["real_ms"] == [80.0, 160.0, 320.0, 400.0, 560.0, 720.0, 880.0, 1000.0]
    assert sorted(report["tables"]) == sorted(t.name for t in protocol.tables)
    for t in protocol.tables:
        table = report["tables"][t.name]
        assert t.name in printed
        if t.metric == "euler_l2":  # a position model predicts no angles
            assert "skipped" in table and "xyz" in table["skipped"], table
            continue
        assert table["windows"] == len(h36m.protocol_windows(t.window_rule))
        assert set(table["mean"]) == set(report["label_ms"]) == set(table["zero_velocity"]["mean"])
        assert all(np.isfinite(list(table["mean"].values())))
        assert sorted(table["per_action"]) == ["eating", "walking"]


def test_position_checkpoints_are_chosen_on_the_scored_actions(h36m, tmp_path):
    """Validation is averaged per action over the actions the tables score, as the tables are:
    here smoking, which has no complete S5 test pair, is left out of "scored_mean"."""
    from motionpred.dataset import WindowDataset
    from motionpred.evaluate import validation_mpjpe, zero_velocity_predictor

    assert "smoking" in h36m.protocol["missing"]["test"]  # with the 12 actions not written at all
    val = WindowDataset(h36m, "validation", source="positions")
    scores = validation_mpjpe(zero_velocity_predictor(h36m, "xyz"), val, h36m)
    src, tgt = val.batch(np.arange(len(val)))
    joints = len(h36m.xyz_joints)
    last = src[:, -1:].reshape(len(val), 1, joints, 3).numpy()
    err = np.linalg.norm(tgt.reshape(len(val), -1, joints, 3).numpy() - last, axis=-1).mean(axis=(1, 2))  # (N,)
    actions = np.asarray(val.actions())
    assert {"walking", "eating", "smoking"} <= set(actions)
    expected = np.mean([err[actions == a].mean() for a in ("eating", "walking")])
    assert scores["scored_mean"] == pytest.approx(expected, rel=1e-5)
    assert scores["mean"] == pytest.approx(err.mean(), rel=1e-5) and scores["mean"] != scores["scored_mean"]
    from motionpred.config import Config
    from motionpred.train import train

    cfg = Config()
    cfg.data.path, cfg.data.representation, cfg.data.train_stride = str(h36m.root), "xyz", 10
    cfg.model.name, cfg.model.params = "mlp", {"num_blocks": 2}
    cfg.loss.base = "mpjpe"
    cfg.train.epochs, cfg.train.batch_size, cfg.train.tensorboard, cfg.train.device = 1, 128, False, "cpu"
    result = train(cfg, tmp_path / "run", progress=False)
    assert result.score_key == "scored_mean" and set(result.baseline_mae) >= {"mean", "scored_mean"}


# --- 5. models that read only their last frames ----------------------------------------------------

def test_a_model_reading_its_last_frames_is_scored_on_the_windows_of_that_input_length(cmu_li_synthetic):
    """PGBIG's "all" rule has a window for every start of I + O frames: a GCN that reads the last 10
    of the folder's 50 observed frames is scored on the I = 10 windows (40 more per file, from the
    start of each file), and LTD's 8 draws, which fix the first predicted frame, stay as they are."""
    import torch

    from motionpred import models, representations
    from motionpred.dataset import WindowDataset
    from motionpred.predict import Predictor

    data = PreparedData(cmu_li_synthetic)
    src_len, tgt_len, observed = data.src_len, data.tgt_len, 10
    assert src_len == 50
    shift = src_len - observed
    w10 = data.protocol_windows("all", observed)
    for index, clip in clips_of(data, split="test"):
        starts = [int(s) for c, s in w10 if c == index]
        assert starts == [s - shift for s in range(clip["frames"] - (observed + tgt_len) + 1)], clip["name"]
    assert len(w10) == len(data.protocol_windows("all")) + shift * len(clips_of(data, split="test"))
    np.testing.assert_array_equal(data.protocol_windows("ltd8", observed), data.protocol_windows("ltd8"))

    # frames before a clip's first are its first frame repeated; the GCN does not read them
    dset = WindowDataset(data, "test", windows=w10)
    src, tgt = dset.batch(np.arange(len(w10)))
    first = [i for i, (c, s) in enumerate(w10) if s == -shift]
    clip_first = np.stack([np.asarray(data.rotations[data.clips[int(w10[i, 0])]["start"]]).reshape(-1) for i in first])
    np.testing.assert_array_equal(src[first, :shift + 1].numpy(), np.repeat(clip_first[:, None], shift + 1, 1))
    torch.manual_seed(0)
    gcn = models.build("gcn", data.num_joints, 3, src_len, tgt_len, input_frames=observed, hidden=16, num_blocks=1).eval()
    assert gcn.observed_frames == observed
    with torch.no_grad():
        for p in gcn.layer_out.parameters():
            p.normal_(0, 0.1)
        x = src[:8].clone()
        y = gcn(x)
        x[:, :shift] = torch.randn_like(x[:, :shift])
        torch.testing.assert_close(gcn(x), y, rtol=0, atol=0)

    # an untrained GCN predicts zero-velocity: its table is zero-velocity's on the I = 10 windows
    torch.manual_seed(0)
    model = models.build("gcn", data.num_joints, 3, src_len, tgt_len, input_frames=observed, hidden=16, num_blocks=1)
    predictor = Predictor(model=model.eval(), representation="aa",
                          normalizer=representations.Normalizer(data.mean, data.std), num_joints=data.num_joints,
                          src_len=src_len, tgt_len=tgt_len, fps=data.fps, skeleton=data.skeleton, name="gcn")
    report = evaluate_protocol(predictor, data)
    table = report["tables"]["3d-all"]
    assert report["observed_frames"] == table["observed_frames"] == observed and table["windows"] == len(w10)
    positions = {i: clip_positions(data, i) for i, _ in clips_of(data, split="test")}
    errors = zero_velocity_3d(positions, w10 + np.asarray([0, shift]), psk.CMU_JOINTS, observed, tgt_len)
    actions = np.asarray([data.clips[int(c)]["action"] for c, _ in w10])
    for k, label in table_frames(protocols.get("cmu-li"), tgt_len):
        want = np.mean([errors[actions == a].mean(0)[k] for a in set(actions)])
        assert table["mean"][label] == pytest.approx(want, abs=1e-2), label
        assert table["zero_velocity"]["mean"][label] == pytest.approx(want, abs=1e-3), label
    zero = evaluate_protocol(zero_velocity_predictor(data), data)["tables"]["3d-all"]
    assert zero["observed_frames"] == src_len and zero["windows"] == len(data.protocol_windows("all"))
    # asked to, the GCN is scored on the windows of all 50 observed frames: zero-velocity's there
    same = evaluate_protocol(predictor, data, observed_frames=src_len)["tables"]["3d-all"]
    assert same["observed_frames"] == src_len and same["windows"] == zero["windows"]
    for label, value in zero["mean"].items():
        assert same["mean"][label] == pytest.approx(value, abs=1e-2), label
    for wrong in (observed - 1, src_len + 1):
        with pytest.raises(MotionpredError, match="observed_frames"):
            evaluate_protocol(predictor, data, observed_frames=wrong)


def test_train_without_validation_windows_says_which_checkpoint_to_score(tmp_path, capsys):
    """`prepare --validation none` then `train`: no validation windows, so best.pt follows the
    training loss; train says so once and names last.pt, and evaluate scores it."""
    src = write_layout(tmp_path / "src", frames=200)
    data = tmp_path / "prepared"
    assert cli.main(["prepare", str(src), "--protocol", "cmu-li", "--validation", "none", "--out", str(data),
                     "--src-len", "10", "-q"]) == 0, capsys.readouterr().err
    capsys.readouterr()
    run = tmp_path / "run"
    code = cli.main(["train", "--data", str(data), "--model", "mlp", "--representation", "xyz", "--epochs", "1",
                     "--batch-size", "64", "--device", "cpu", "--set", "model.num_blocks=2", "--out", str(run), "-q"])
    out = capsys.readouterr().out
    assert code == 0
    assert "no validation windows: best.pt followed the training loss; score last.pt" in out
    assert "best validation" not in out and "zero-velocity" not in out
    assert cli.main(["evaluate", str(run / "last.pt"), "--data", str(data), "--protocol", "cmu-li", "--device", "cpu",
                     "-q"]) == 0, capsys.readouterr().err
    assert "3d-all" in capsys.readouterr().out

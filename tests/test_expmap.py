"""Exp-map text reader: the numbers returned are the numbers in the file; bad files name the line."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

import motionpred
from motionpred.errors import MotionFileError
from motionpred.formats import expmap, skeletons

CMU_COLUMNS = 117
H36M_COLUMNS = 99


def write_table(path: Path, data: np.ndarray) -> Path:
    """One frame per line; repr() of a float round-trips exactly."""
    path.write_text("".join(",".join(repr(float(x)) for x in row) + "\n" for row in data))
    return path


def random_table(rows: int, columns: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    data = rng.normal(size=(rows, columns))
    data[:, :3] *= 30.0  # a root position, not an angle
    return data


@pytest.mark.parametrize("columns, joints, fps, units", [
    (CMU_COLUMNS, 38, 120.0, None),
    (H36M_COLUMNS, 32, 50.0, "mm"),
])
def test_layouts_return_the_numbers_in_the_file(tmp_path, columns, joints, fps, units):
    data = random_table(7, columns)
    motion = expmap.read(write_table(tmp_path / "clip.txt", data))
    assert motion.rotations.shape == (7, joints, 3)
    assert motion.fps == fps
    assert motion.skeleton.units == units
    assert motion.skeleton.row_vector and motion.skeleton.up_axis == "y"
    assert len(motion.skeleton) == joints
    np.testing.assert_array_equal(motion.root_translation, data[:, :3])
    for j in range(joints):  # joint j uses columns 3 + 3j .. 5 + 3j
        np.testing.assert_array_equal(motion.rotations[:, j], data[:, 3 + 3 * j:6 + 3 * j])
    assert motion.source == str(tmp_path / "clip.txt")


@pytest.mark.parametrize("fps", [0.0, float("nan"), float("inf"), 1e-300, 1e300])
def test_implausible_fps_option_is_a_motion_file_error(tmp_path, fps):
    path = write_table(tmp_path / "clip.txt", random_table(3, CMU_COLUMNS))
    with pytest.raises(MotionFileError, match=r"clip\.txt: the fps asked for \(exp-map files do not "
                                              r"store one\): frame rate must"):
        expmap.read(path, fps=fps)


def test_fps_option_overrides_the_default(tmp_path):
    path = write_table(tmp_path / "clip.txt", random_table(3, CMU_COLUMNS))
    assert expmap.read(path, fps=60).fps == 60.0
    with pytest.raises(MotionFileError, match="fps"):
        expmap.read(path, fps=0)


def test_single_frame_and_crlf_and_blank_lines(tmp_path):
    data = random_table(3, H36M_COLUMNS)
    lines = [",".join(repr(float(x)) for x in row) for row in data]
    path = tmp_path / "crlf.txt"
    path.write_bytes(("\r\n".join([lines[0], "", lines[1], "  ", lines[2]]) + "\r\n\r\n").encode())
    motion = expmap.read(path)
    np.testing.assert_array_equal(motion.root_translation, data[:, :3])
    one = expmap.read(write_table(tmp_path / "one.txt", data[:1]))
    assert one.rotations.shape == (1, 32, 3)


def test_zero_pose_positions_follow_the_offsets(tmp_path):
    # All-zero angles: every joint sits at the sum of its chain's offsets (plus the root position).
    data = np.zeros((1, H36M_COLUMNS))
    data[0, :3] = [1.0, 2.0, 3.0]
    motion = expmap.read(write_table(tmp_path / "zero.txt", data))
    positions = motion.positions()[0]
    knee = skeletons.H36M_EXPMAP_NAMES.index("RightLeg")
    expected = np.array([1.0, 2.0, 3.0]) + np.array(skeletons.H36M_EXPMAP_OFFSETS)[[1, 2]].sum(0)
    np.testing.assert_allclose(positions[knee], expected)


def benchmark_positions(frame: np.ndarray, skeleton) -> np.ndarray:
    """The benchmark's own row-vector forward kinematics for one frame (README of the data):
    R_child = R_local(child) . R_parent, x_child = offset_child . R_parent + x_parent."""
    from scipy.spatial.transform import Rotation
    local = Rotation.from_rotvec(frame[3:].reshape(-1, 3)).as_matrix()  # (J, 3, 3), Rodrigues
    glob, pos = [None] * len(skeleton), [None] * len(skeleton)
    for j, p in enumerate(skeleton.parents):
        if p < 0:
            glob[j], pos[j] = local[j], skeleton.offsets[j] + frame[:3]
        else:
            glob[j] = local[j] @ glob[p]
            pos[j] = skeleton.offsets[j] @ glob[p] + pos[p]
    return np.stack(pos)


@pytest.mark.parametrize("columns", [CMU_COLUMNS, H36M_COLUMNS])
def test_positions_agree_with_the_benchmark_forward_kinematics(tmp_path, columns):
    data = random_table(3, columns, seed=2)
    motion = expmap.read(write_table(tmp_path / "clip.txt", data))
    positions = motion.positions()  # (T, J, 3)
    for t in range(3):
        np.testing.assert_allclose(positions[t], benchmark_positions(data[t], motion.skeleton),
                                   atol=1e-9)

def _lines(rows: int, columns: int) -> list[str]:
    return [",".join(["0.5"] * columns) for _ in range(rows)]


def bad_files() -> list[tuple[str, str, int | None, str]]:
    """(name, file text, line the error must name or None, text the message must contain)."""
    rows = _lines(5, CMU_COLUMNS)
    short = rows.copy()
    short[2] = ",".join(["0.5"] * (CMU_COLUMNS - 1))
    word = rows.copy()
    word[1] = word[1].replace("0.5", "abc", 1)
    empty_field = rows.copy()
    empty_field[3] = empty_field[3] + ","
    nan = rows.copy()
    nan[3] = "nan," + nan[3][4:]
    inf = rows.copy()
    inf[4] = ",".join(["0.5"] * 10 + ["-inf"] + ["0.5"] * (CMU_COLUMNS - 11))
    after_blank = rows[:2] + [""] + rows[2:]
    after_blank[4] = after_blank[4].replace("0.5", "x", 1)
    huge_rotation = rows.copy()  # column 8: joint 1, axis y
    huge_rotation[2] = ",".join(["0.5"] * 7 + ["1e300"] + ["0.5"] * (CMU_COLUMNS - 8))
    huge_position = rows[:1] + [""] + rows[1:]
    huge_position[3] = "0.5,-3e7," + huge_position[3][8:]
    return [
        ("huge_rotation", "\n".join(huge_rotation), 3,
         "column 8 is 1e+300, beyond +-1000 for an exp-map value in radians (MAX_ROTATION)"),
        ("huge_position", "\n".join(huge_position), 4,
         "column 2 is -3e+07, beyond +-1e+07 for a root position (MAX_LENGTH)"),
        ("empty", "", None, "empty"),
        ("blank", "\n  \n", None, "empty"),
        ("short_row", "\n".join(short), 3, "116 columns"),
        ("non_numeric", "\n".join(word), 2, "'abc'"),
        ("empty_field", "\n".join(empty_field), 4, "118 columns"),
        ("nan", "\n".join(nan), 4, "nan"),
        ("inf", "\n".join(inf), 5, "column 11"),
        ("line_after_blank", "\n".join(after_blank), 5, "'x'"),
        ("unknown_layout", "\n".join(_lines(3, 10)), 1, "10 columns"),
        ("unknown_layout_first_row_bad", "\n".join(_lines(1, 12) + _lines(2, CMU_COLUMNS)), 1,
         "12 columns"),
    ]


@pytest.mark.parametrize("name, text, line, needle", bad_files(), ids=[b[0] for b in bad_files()])
def test_bad_files_name_the_file_and_line(tmp_path, name, text, line, needle):
    path = tmp_path / f"{name}.txt"
    path.write_text(text)
    with pytest.raises(MotionFileError) as info:
        expmap.read(path)
    err = info.value
    assert str(path) in str(err) and err.path == str(path)
    assert err.line == line, str(err)
    if line is not None:
        assert f"{path}:{line}:" in str(err)
    assert needle in str(err), str(err)


def test_registry_detects_txt_and_csv(tmp_path):
    data = random_table(4, CMU_COLUMNS)
    for name in ("clip.txt", "clip.csv"):
        path = write_table(tmp_path / name, data)
        assert motionpred.formats.detect_format(path) == "expmap"
        motion = motionpred.load(path)
        np.testing.assert_array_equal(motion.rotations.reshape(4, -1), data[:, 3:])


# --- real data --------------------------------------------------------------------------------

def cmu_files(root: Path) -> list[Path]:
    return sorted(root.glob("*/*/*.txt"))


def test_skeleton_constants_equal_the_benchmark_json(cmu_expmap_dir):
    reference = json.loads((cmu_expmap_dir / "skeleton.json").read_text())
    skeleton = skeletons.cmu_expmap_skeleton()
    assert skeleton.parents.tolist() == reference["parents"]
    np.testing.assert_array_equal(skeleton.offsets, np.array(reference["offsets"]))
    assert len(set(skeleton.names)) == len(skeleton.names) == 38


def test_real_files_equal_loadtxt(cmu_expmap_dir):
    files = cmu_files(cmu_expmap_dir)
    for path in files[::20]:
        reference = np.loadtxt(path, delimiter=",")
        with open(path) as f:
            num_lines = sum(1 for _ in f)
        motion = motionpred.load(path)
        assert reference.shape[1] == CMU_COLUMNS
        assert motion.rotations.shape == (num_lines, 38, 3)
        np.testing.assert_array_equal(motion.rotations.reshape(num_lines, -1), reference[:, 3:])
        np.testing.assert_array_equal(motion.root_translation, reference[:, :3])
        assert motion.fps == 120.0


def test_all_cmu_files_load_quickly(cmu_expmap_dir):
    files = cmu_files(cmu_expmap_dir)
    assert len(files) == 96
    start = time.perf_counter()
    motions = [expmap.read(path) for path in files]
    elapsed = time.perf_counter() - start
    assert all(m.num_joints == 38 for m in motions)
    # ~0.5 s on one core; the bound only catches a regression to a Python-level parser
    assert elapsed < 5.0, f"parsing the CMU set took {elapsed:.2f} s"

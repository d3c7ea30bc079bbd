"""BVH reader and writer: the numbers in the file, every channel order, End Sites, round trips,
forward kinematics, every kind of bad input, and agreement with fairmotion on real CMU data."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from motionpred import formats
from motionpred.errors import MotionFileError, MotionpredError
from motionpred.formats import bvh
from motionpred.motion import Motion
from motionpred.skeleton import Skeleton

ROUND_TRIP_TOL = 1e-5


def rotmats(aa: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle -> (..., 3, 3) with scipy, the reference."""
    return Rotation.from_rotvec(aa.reshape(-1, 3)).as_matrix().reshape(aa.shape[:-1] + (3, 3))


def format_rows(values: np.ndarray) -> tuple[str, np.ndarray]:
    """Frame rows as a file holds them (4 decimals) and the numbers those rows hold exactly."""
    text = "\n".join(" ".join(f"{v:.4f}" for v in row) for row in values)
    return text, np.array([[float(f"{v:.4f}") for v in row] for row in values])


def write_file(tmp_path: Path, text: str, name: str = "clip.bvh") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# A root, a joint with a non-ZYX order, a two-channel joint below it with an End Site, and a
# joint without channels: 6 + 3 + 2 + 0 channels.
HIERARCHY = """HIERARCHY
ROOT Hips
{
	OFFSET 0.5 1.0 -0.25
	CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
	JOINT Chest
	{
		OFFSET 0.0 2.0 0.0
		CHANNELS 3 Xrotation Zrotation Yrotation
		JOINT Neck
		{
			OFFSET 0.0 1.5 0.1
			CHANNELS 2 Yrotation Xrotation
			End Site
			{
				OFFSET 0.0 0.7 0.0
			}
		}
	}
	JOINT Tail
	{
		OFFSET 0.0 -1.0 -1.0
		CHANNELS 0
		End Site
		{
			OFFSET 0.0 0.0 -0.5
		}
	}
}
"""


def test_read_returns_the_numbers_in_the_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    values = rng.uniform(-170, 170, size=(5, 11))  # (T, C)
    rows, exact = format_rows(values)
    path = write_file(tmp_path, HIERARCHY + f"MOTION\nFrames: 5\nFrame Time: 0.0083333\n{rows}\n")
    motion = bvh.read(path)

    assert motion.skeleton.names == ["Hips", "Chest", "Neck", "Tail"]
    assert motion.skeleton.parents.tolist() == [-1, 0, 1, 0]
    np.testing.assert_array_equal(motion.skeleton.offsets,
                                  [[0.5, 1.0, -0.25], [0, 2, 0], [0, 1.5, 0.1], [0, -1, -1]])
    assert motion.skeleton.units is None and motion.skeleton.up_axis == "y"
    assert motion.skeleton.row_vector is False
    assert motion.fps == 120.0 and motion.source == str(path)
    assert motion.rotations.shape == (5, 4, 3)

    np.testing.assert_array_equal(motion.root_translation, exact[:, 0:3])
    # Each joint's own CHANNELS order, intrinsic, degrees, computed independently with scipy.
    expected = {
        0: Rotation.from_euler("ZYX", exact[:, 3:6], degrees=True),
        1: Rotation.from_euler("XZY", exact[:, 6:9], degrees=True),
        2: Rotation.from_euler("YX", exact[:, 9:11], degrees=True),
    }
    got = rotmats(motion.rotations)
    for joint, rotation in expected.items():
        np.testing.assert_allclose(got[:, joint], rotation.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(got[:, 3], np.broadcast_to(np.eye(3), (5, 3, 3)), atol=0)

    sites = bvh.read_end_sites(path)
    assert sorted(sites) == ["Neck", "Tail"]
    np.testing.assert_array_equal(sites["Neck"], [0.0, 0.7, 0.0])
    np.testing.assert_array_equal(sites["Tail"], [0.0, 0.0, -0.5])


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "ZXZ", "XYX", "Z", "YX"])
def test_every_rotation_channel_order(tmp_path: Path, order: str) -> None:
    channels = " ".join(f"{axis}rotation" for axis in order)
    text = (f"HIERARCHY\nROOT r\n{{\n\tOFFSET 0 0 0\n\tCHANNELS 3 Xposition Yposition Zposition\n"
            f"\tJOINT j\n\t{{\n\t\tOFFSET 0 1 0\n\t\tCHANNELS {len(order)} {channels}\n"
            f"\t\tEnd Site\n\t\t{{\n\t\t\tOFFSET 0 1 0\n\t\t}}\n\t}}\n}}\n")
    rng = np.random.default_rng(len(order))
    values = np.concatenate([rng.normal(size=(7, 3)), rng.uniform(-180, 180, (7, len(order)))], 1)
    rows, exact = format_rows(values)
    motion = bvh.read(write_file(tmp_path, text + f"MOTION\nFrames: 7\nFrame Time: 0.01\n{rows}\n"))
    reference = Rotation.from_euler(order, exact[:, 3:], degrees=True).as_matrix()
    np.testing.assert_allclose(rotmats(motion.rotations[:, 1]), reference, atol=1e-12)
    np.testing.assert_allclose(rotmats(motion.rotations[:, 0]), np.broadcast_to(np.eye(3), (7, 3, 3)))
    assert motion.fps == 100.0


def test_quaternion_helpers_agree_with_scipy() -> None:
    rng = np.random.default_rng(7)
    angles = rng.uniform(-np.pi, np.pi, size=(4, 50, 3))  # any leading shape
    quat = bvh.intrinsic_euler_to_quat(angles, "YZX")  # (4, 50, 4)
    reference = Rotation.from_euler("YZX", angles.reshape(-1, 3))
    np.testing.assert_allclose(Rotation.from_quat(quat.reshape(-1, 4)).as_matrix(), reference.as_matrix(),
                               atol=1e-14)
    # The log at the awkward angles: zero, tiny, exactly pi, and w < 0 (the same rotation as -q).
    special = np.array([[0, 0, 0, 1], [1e-12, 0, 0, 1], [0, 1, 0, 0], [0.6, 0, 0.8, 0],
                        [-0.1, 0.2, 0.3, -0.9]], dtype=float)
    quats = np.concatenate([special / np.linalg.norm(special, axis=1, keepdims=True),
                            Rotation.random(200, random_state=1).as_quat()])
    aa = bvh.quat_to_aa(quats)
    assert np.linalg.norm(aa, axis=1).max() <= np.pi + 1e-12
    np.testing.assert_allclose(Rotation.from_rotvec(aa).as_matrix(), Rotation.from_quat(quats).as_matrix(),
                               atol=1e-14)
    np.testing.assert_allclose(aa[1], [2e-12, 0, 0], rtol=1e-9)


def test_root_channels_in_any_order_and_lower_case(tmp_path: Path) -> None:
    text = ("HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n CHANNELS 6 yrotation Zposition XROTATION Xposition "
            "Zrotation Yposition\n End Site\n {\n  OFFSET 0 1 0\n }\n}\n"
            "MOTION\nFrames: 1\nFrame Time: 0.04\n10 1 20 2 30 3\n")
    motion = bvh.read(write_file(tmp_path, text))
    np.testing.assert_array_equal(motion.root_translation, [[2.0, 3.0, 1.0]])
    reference = Rotation.from_euler("YXZ", [10, 20, 30], degrees=True).as_matrix()
    np.testing.assert_allclose(rotmats(motion.rotations[0, 0]), reference, atol=1e-12)
    assert motion.fps == 25.0


def test_root_without_position_channels_has_no_translation(tmp_path: Path) -> None:
    text = ("HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Yrotation Xrotation\n"
            " End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.5\n0 0 0\n1 2 3\n")
    motion = bvh.read(write_file(tmp_path, text))
    assert motion.root_translation is None
    assert motion.fps == 2.0


def test_six_channel_joint_keeps_rotation_and_warns_that_translation_is_dropped(tmp_path: Path) -> None:
    text = ("HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation "
            "Yrotation Xrotation\n JOINT j\n {\n  OFFSET 1 0 0\n  CHANNELS 6 Xposition Yposition "
            "Zposition Zrotation Yrotation Xrotation\n  End Site\n  {\n   OFFSET 1 0 0\n  }\n }\n}\n"
            "MOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0 0 0 0 5 6 7 10 20 30\n")
    path = write_file(tmp_path, text)
    with pytest.warns(UserWarning, match="translation is dropped"):
        motion = bvh.read(path)
    reference = Rotation.from_euler("ZYX", [10, 20, 30], degrees=True).as_matrix()
    np.testing.assert_allclose(rotmats(motion.rotations[0, 1]), reference, atol=1e-12)
    np.testing.assert_array_equal(motion.skeleton.offsets[1], [1, 0, 0])


@pytest.mark.parametrize("frame_time, fps", [("0.0083333", 120.0), ("0.008333", 120.0),
                                             ("0.0333333", 30.0), (".016667", 60.0),
                                             ("0.012", 1 / 0.012), ("0.5", 2.0)])
def test_fps_is_one_over_frame_time_snapped_to_integers(tmp_path: Path, frame_time: str,
                                                         fps: float) -> None:
    text = HIERARCHY + f"MOTION\nFrames: 1\nFrame Time: {frame_time}\n" + " ".join(["0"] * 11) + "\n"
    assert bvh.read(write_file(tmp_path, text)).fps == pytest.approx(fps, rel=1e-12)


def test_braces_written_against_names_and_blank_lines(tmp_path: Path) -> None:
    text = ("\nHIERARCHY\nROOT r{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n"
            " End Site{\n  OFFSET 0 1 0 }\n}\n\nMOTION\n\nFrames: 2\nFrame Time: 0.1\n1 2 3\n\n4 5 6\n\n")
    motion = bvh.read(write_file(tmp_path, text))
    np.testing.assert_array_equal(motion.root_translation, [[1, 2, 3], [4, 5, 6]])


def test_forward_kinematics_of_a_known_pose(tmp_path: Path) -> None:
    # The root turns 90 deg about z: the child's offset (1, 0, 0) becomes (0, 1, 0); the child turns
    # 90 deg about x, which moves the grandchild's offset (0, 1, 0) to (0, 0, 1) before the root's turn.
    text = ("HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation "
            "Yrotation Xrotation\n JOINT a\n {\n  OFFSET 1 0 0\n  CHANNELS 3 Zrotation Yrotation "
            "Xrotation\n  JOINT b\n  {\n   OFFSET 0 1 0\n   CHANNELS 3 Zrotation Yrotation Xrotation\n"
            "   End Site\n   {\n    OFFSET 0 1 0\n   }\n  }\n }\n}\n"
            "MOTION\nFrames: 1\nFrame Time: 0.1\n10 20 30 90 0 0 0 0 90 0 0 0\n")
    positions = bvh.read(write_file(tmp_path, text)).positions()[0]  # (J, 3)
    np.testing.assert_allclose(positions, [[10, 20, 30], [10, 21, 30], [10, 21, 31]], atol=1e-12)


def random_motion(num_frames: int, fps: float, row_vector: bool = False,
                  translation: bool = True, seed: int = 0) -> Motion:
    rng = np.random.default_rng(seed)
    skeleton = Skeleton(names=["root", "spine", "head", "arm", "hand", "leg"],
                        parents=[-1, 0, 1, 1, 3, 0], offsets=rng.normal(size=(6, 3)),
                        row_vector=row_vector)
    aa = rng.normal(size=(num_frames, 6, 3))
    # The awkward cases: angles at pi (axis-angle sign ambiguity) and ZYX gimbal lock (Y = +-90 deg).
    awkward = [(0, 1, [0.0, 0.0, np.pi]),
               (1, 2, Rotation.from_euler("ZYX", [30, 90, 10], degrees=True).as_rotvec()),
               (2, 3, Rotation.from_euler("ZYX", [-50, -90, 70], degrees=True).as_rotvec()),
               (3, 4, [0.0, 0.0, 0.0])]
    for frame, joint, value in awkward[:num_frames]:
        aa[frame, joint] = value
    trans = rng.normal(scale=50, size=(num_frames, 3)) if translation else None
    return Motion(rotations=aa, fps=fps, skeleton=skeleton, root_translation=trans, source="synthetic")


@pytest.mark.parametrize("fps", [120.0, 30.0, 24.0, 1 / 0.012])
def test_write_then_read_round_trips(tmp_path: Path, fps: float) -> None:
    motion = random_motion(12, fps)
    path = tmp_path / "out.bvh"
    sites = {"head": np.array([0.0, 0.2, 0.05]), "leg": np.array([0.0, -1.0, 0.0])}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gimbal lock must not leak scipy's warning to users
        bvh.write(motion, path, end_sites=sites)
    back = bvh.read(path)
    assert back.skeleton.names == motion.skeleton.names
    assert back.skeleton.parents.tolist() == motion.skeleton.parents.tolist()
    np.testing.assert_allclose(back.skeleton.offsets, motion.skeleton.offsets, atol=ROUND_TRIP_TOL)
    # Rotation matrices, not axis-angle: at pi, aa and -aa are the same rotation.
    np.testing.assert_allclose(rotmats(back.rotations), rotmats(motion.rotations), atol=ROUND_TRIP_TOL)
    np.testing.assert_allclose(back.root_translation, motion.root_translation, atol=ROUND_TRIP_TOL)
    assert back.fps == pytest.approx(fps, rel=1e-9)
    read_sites = bvh.read_end_sites(path)
    assert sorted(read_sites) == ["hand", "head", "leg"]  # every leaf, zero where none was given
    np.testing.assert_allclose(read_sites["head"], sites["head"])
    np.testing.assert_array_equal(read_sites["hand"], np.zeros(3))
    np.testing.assert_allclose(back.positions(), motion.positions(), atol=1e-4)


def test_write_without_translation_writes_zeros(tmp_path: Path) -> None:
    motion = random_motion(3, 120.0, translation=False)
    bvh.write(motion, tmp_path / "out.bvh")
    np.testing.assert_array_equal(bvh.read(tmp_path / "out.bvh").root_translation, np.zeros((3, 3)))


def test_write_row_vector_skeleton_keeps_the_pose(tmp_path: Path) -> None:
    motion = random_motion(6, 60.0, row_vector=True)
    bvh.write(motion, tmp_path / "row.bvh")
    back = bvh.read(tmp_path / "row.bvh")
    assert back.skeleton.row_vector is False
    np.testing.assert_allclose(back.positions(), motion.positions(), atol=1e-4)
    # Column-vector BVH rotations are the transposes of the row-vector ones.
    np.testing.assert_allclose(rotmats(back.rotations),
                               np.swapaxes(rotmats(motion.rotations), -1, -2), atol=ROUND_TRIP_TOL)


def test_write_puts_joints_in_depth_first_order(tmp_path: Path) -> None:
    # Parents before children but not depth-first: a, b are children of the root, c of a.
    skeleton = Skeleton(names=["root", "a", "b", "c"], parents=[-1, 0, 0, 1],
                        offsets=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    rng = np.random.default_rng(3)
    motion = Motion(rotations=rng.normal(size=(4, 4, 3)), fps=30, skeleton=skeleton,
                    root_translation=rng.normal(size=(4, 3)))
    bvh.write(motion, tmp_path / "dfs.bvh")
    back = bvh.read(tmp_path / "dfs.bvh")
    assert back.skeleton.names == ["root", "a", "c", "b"]
    order = [0, 1, 3, 2]
    np.testing.assert_allclose(rotmats(back.rotations), rotmats(motion.rotations[:, order]),
                               atol=ROUND_TRIP_TOL)
    np.testing.assert_allclose(back.positions(), motion.positions()[:, order], atol=1e-4)


def test_written_file_is_standard_bvh(tmp_path: Path) -> None:
    """What importers such as Blender's expect: keywords, tab indentation, an End Site per leaf,
    one line per frame with 6 + 3 (J - 1) values."""
    motion = random_motion(4, 120.0)
    path = tmp_path / "std.bvh"
    bvh.write(motion, path)
    lines = path.read_text().splitlines()
    assert lines[0] == "HIERARCHY" and lines[1] == "ROOT root" and lines[2] == "{"
    assert lines[4] == "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
    assert "\t\tCHANNELS 3 Zrotation Yrotation Xrotation" in lines
    hierarchy = lines[:lines.index("MOTION")]
    assert all(re.fullmatch(r"\t*\S.*", line) for line in hierarchy)  # tabs only, no spaces
    assert sum(line.strip() == "End Site" for line in hierarchy) == 3  # head, hand, leg
    assert sum(line.count("{") for line in hierarchy) == sum(line.count("}") for line in hierarchy)
    motion_at = lines.index("MOTION")
    assert lines[motion_at + 1] == "Frames: 4"
    assert re.fullmatch(r"Frame Time: 0\.00833333\d*", lines[motion_at + 2])
    assert [len(line.split()) for line in lines[motion_at + 3:]] == [6 + 3 * 5] * 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["std.bvh"]  # no temp file left behind


def test_write_refuses_names_that_are_not_one_token(tmp_path: Path) -> None:
    skeleton = Skeleton(names=["root", "left arm"], parents=[-1, 0], offsets=np.zeros((2, 3)))
    motion = Motion(rotations=np.zeros((1, 2, 3)), fps=30, skeleton=skeleton)
    with pytest.raises(MotionpredError, match="left arm"):
        bvh.write(motion, tmp_path / "bad.bvh")
    assert not (tmp_path / "bad.bvh").exists()


def test_registry_reads_and_writes_bvh(tmp_path: Path) -> None:
    motion = random_motion(3, 120.0)
    formats.save(motion, tmp_path / "reg.bvh")
    back = formats.load(tmp_path / "reg.bvh")
    np.testing.assert_allclose(rotmats(back.rotations), rotmats(motion.rotations), atol=ROUND_TRIP_TOL)


# --- bad input ----------------------------------------------------------------------------------

GOOD_MOTION = "MOTION\nFrames: 2\nFrame Time: 0.0083333\n" + ("0 " * 11 + "\n") * 2
ROW = "0 " * 11
H = len(HIERARCHY.splitlines())  # MOTION is line H + 1, Frames H + 2, Frame Time H + 3, frames H + 4...

# case -> (file text, part of the problem, the line: a number, a string found only on that line, or None)
BAD_FILES: dict[str, tuple[str, str, int | str | None]] = {
    "empty": ("", "empty", None),
    "blank": ("  \n\n\t\n", "empty", None),
    "no hierarchy": ("MOTION\nFrames: 1\nFrame Time: 0.1\n0\n", "no HIERARCHY", 1),
    "no motion": (HIERARCHY, "no MOTION section", None),
    "too few rows": (HIERARCHY + "MOTION\nFrames: 3\nFrame Time: 0.1\n" + (ROW + "\n") * 2,
                     "'Frames: 3' but 2 frame rows", H + 2),
    "too many rows": (HIERARCHY + "MOTION\nFrames: 1\nFrame Time: 0.1\n" + (ROW + "\n") * 2,
                      "'Frames: 1' but 2 frame rows", H + 2),
    "short row": (HIERARCHY + "MOTION\nFrames: 2\nFrame Time: 0.1\n" + ROW + "\n0 0 0 0 0 0 0 0 0 0\n",
                  "frame 2 has 10 values, expected 11", H + 5),
    "non-numeric": (HIERARCHY + "MOTION\nFrames: 2\nFrame Time: 0.1\n" + ROW
                    + "\n0 0 0 0 0 0 0 abc 0 0 0\n",
                    "non-numeric value 'abc' in frame 2 (channel 8: Chest Zrotation)", H + 5),
    "nan": (HIERARCHY + "MOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0 0 0 0 0 0 0 0 nan\n" + ROW + "\n",
            "'nan' in frame 1 is not finite (channel 11: Neck Xrotation)", H + 4),
    "inf": (HIERARCHY + "MOTION\nFrames: 1\nFrame Time: 0.1\n-inf 0 0 0 0 0 0 0 0 0 0\n",
            "'-inf' in frame 1 is not finite (channel 1: Hips Xposition)", H + 4),
    "unknown channel": (HIERARCHY.replace("Xrotation Zrotation Yrotation", "Xrotation Wrotation Yrotation")
                        + GOOD_MOTION, "unknown channel name 'Wrotation'", "Wrotation"),
    "too few channel names": (HIERARCHY.replace("CHANNELS 0", "CHANNELS 2 Zrotation") + GOOD_MOTION,
                              "CHANNELS 2 lists only 1 channel name", "CHANNELS 2 Zrotation"),
    "repeated position": (HIERARCHY.replace("CHANNELS 0", "CHANNELS 2 Xposition Xposition") + GOOD_MOTION,
                          "a position channel is listed twice", "Xposition Xposition"),
    "missing close brace": (HIERARCHY.replace("\t\t\t}\n\t\t}\n", "\t\t\t}\n") + GOOD_MOTION,
                            "unbalanced braces: the '{' of ROOT Hips is never closed", "ROOT Hips"),
    "extra close brace": (HIERARCHY + "}\n" + GOOD_MOTION, "unbalanced braces: '}' without", H + 1),
    "stray open brace": (HIERARCHY.replace("CHANNELS 0", "CHANNELS 0 {") + GOOD_MOTION,
                         "'{' that opens no", "CHANNELS 0 {"),
    "unclosed at end of file": ("HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n", "never closed before the end",
                                "ROOT r"),
    "bad offset": (HIERARCHY.replace("OFFSET 0.0 2.0 0.0", "OFFSET 0.0 two 0.0") + GOOD_MOTION,
                   "OFFSET values must be numbers", "two"),
    "short offset": (HIERARCHY.replace("OFFSET 0.0 2.0 0.0", "OFFSET 0.0 2.0") + GOOD_MOTION,
                     "OFFSET needs 3 numbers", "OFFSET 0.0 2.0"),
    "nan offset": (HIERARCHY.replace("OFFSET 0.0 2.0 0.0", "OFFSET 0.0 nan 0.0") + GOOD_MOTION,
                   "OFFSET values must be finite", "nan"),
    "no offset": (HIERARCHY.replace("\t\tOFFSET 0.0 -1.0 -1.0\n", "") + GOOD_MOTION,
                  "JOINT Tail (line 20) has no OFFSET", None),
    "unknown keyword": (HIERARCHY.replace("CHANNELS 0", "CHANNELS 0\n\t\tSCALE 2") + GOOD_MOTION,
                        "unexpected 'SCALE'", "SCALE"),
    "two roots": (HIERARCHY + "ROOT Other\n{\n}\n" + GOOD_MOTION, "a second ROOT", "ROOT Other"),
    "duplicate joint": (HIERARCHY.replace("JOINT Tail", "JOINT Chest") + GOOD_MOTION,
                        "joint name 'Chest' appears twice", 20),
    "frames not a number": (HIERARCHY + "MOTION\nFrames: many\nFrame Time: 0.1\n",
                            "frame count must be a whole number", H + 2),
    "zero frames": (HIERARCHY + "MOTION\nFrames: 0\nFrame Time: 0.1\n", "Frames: 0", H + 2),
    "no frame time": (HIERARCHY + "MOTION\nFrames: 1\n" + ROW + "\n", "expected 'Frame Time: dt'", H + 3),
    "zero frame time": (HIERARCHY + "MOTION\nFrames: 1\nFrame Time: 0\n" + ROW + "\n",
                        "Frame Time must be a positive number", H + 3),
    "no frames line": (HIERARCHY + "MOTION\nFrame Time: 0.1\n" + ROW + "\n", "expected 'Frames: N'",
                       H + 2),
    # 1 / 1e-320 overflows to inf fps; 1e300 s per frame is 1e-300 fps
    "subnormal frame time": (HIERARCHY + "MOTION\nFrames: 1\nFrame Time: 1e-320\n" + ROW + "\n",
                             "Frame Time must lie between 1e-05 and 1000 s (a frame rate of 0.001 to "
                             "100000 fps), found '1e-320'", H + 3),
    "huge frame time": (HIERARCHY + "MOTION\nFrames: 1\nFrame Time: 1e300\n" + ROW + "\n",
                        "Frame Time must lie between", H + 3),
    "huge rotation": (HIERARCHY + "MOTION\nFrames: 2\nFrame Time: 0.1\n" + ROW
                      + "\n0 0 0 0 0 0 0 1e300 0 0 0\n",
                      "value '1e300' in frame 2 is beyond +-57295.8 degrees (MAX_ROTATION; channel 8: "
                      "Chest Zrotation)", H + 5),
    "huge position": (HIERARCHY + "MOTION\nFrames: 1\nFrame Time: 0.1\n-2e7 0 0 0 0 0 0 0 0 0 0\n",
                      "beyond +-1e+07 units (MAX_LENGTH; channel 1: Hips Xposition)", H + 4),
    "huge offset": (HIERARCHY.replace("OFFSET 0.0 2.0 0.0", "OFFSET 0.0 1e300 0.0") + GOOD_MOTION,
                    "OFFSET values must lie within +-1e+07 (MAX_LENGTH), found '0.0 1e300 0.0'", "1e300"),
    "huge end site": (HIERARCHY.replace("OFFSET 0.0 0.7 0.0", "OFFSET 0.0 -1e12 0.0") + GOOD_MOTION,
                      "OFFSET values must lie within", "-1e12"),
    "superscript frame count": (HIERARCHY + "MOTION\nFrames: \u00b2\nFrame Time: 0.1\n",
                                "frame count must be a whole number, found '\u00b2'", H + 2),
    "frame count of 5000 digits": (HIERARCHY + "MOTION\nFrames: " + "9" * 5000 + "\nFrame Time: 0.1\n",
                                   "frame count must be a whole number", H + 2),
    "superscript channel count": (HIERARCHY.replace("CHANNELS 0", "CHANNELS \u00b2") + GOOD_MOTION,
                                  "CHANNELS must be followed by the number of channels", "\u00b2"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_input_raises_motion_file_error_naming_file_and_line(tmp_path: Path, case: str) -> None:
    text, problem, where = BAD_FILES[case]
    path = write_file(tmp_path, text, name=f"bad_{case.replace(' ', '_')}.bvh")
    with pytest.raises(MotionFileError) as info:
        bvh.read(path)
    err = info.value
    assert path.name in str(err)
    assert problem in err.problem, str(err)
    if where is None:
        return
    if isinstance(where, str):
        matches = [i + 1 for i, line in enumerate(text.splitlines()) if where in line]
        assert len(matches) == 1, f"test bug: {where!r} is on lines {matches}"
        where = matches[0]
    assert err.line == where, str(err)
    assert f"{path.name}:{where}: " in str(err)


def test_a_3000_deep_chain_round_trips(tmp_path: Path) -> None:
    # the writer walked the tree recursively and overflowed Python's stack here
    depth = 3000
    rng = np.random.default_rng(0)
    skeleton = Skeleton(names=[f"j{i}" for i in range(depth)], parents=np.arange(depth) - 1,
                        offsets=rng.normal(size=(depth, 3)))
    motion = Motion(rotations=rng.normal(scale=0.5, size=(3, depth, 3)), fps=30, skeleton=skeleton,
                    root_translation=rng.normal(size=(3, 3)))
    path = tmp_path / "deep.bvh"
    bvh.write(motion, path)
    back = bvh.read(path)
    assert back.skeleton.names == skeleton.names
    np.testing.assert_array_equal(back.skeleton.parents, skeleton.parents)
    np.testing.assert_allclose(back.skeleton.offsets, skeleton.offsets, atol=1e-6)
    np.testing.assert_allclose(rotmats(back.rotations), rotmats(motion.rotations), atol=ROUND_TRIP_TOL)
    # the indentation stops growing, so the file stays linear in the number of joints
    assert path.stat().st_size < 1000 * depth
    assert back.positions().shape == (3, depth, 3)


def test_missing_file_is_a_motion_file_error(tmp_path: Path) -> None:
    with pytest.raises(MotionFileError, match="nothing.bvh"):
        bvh.read(tmp_path / "nothing.bvh")


# --- real CMU data ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cmu_01_01(cmu_bvh_dir: Path) -> Path:
    return cmu_bvh_dir / "01_01.bvh"


@pytest.fixture(scope="module")
def fairmotion_01_01(cmu_01_01: Path):
    """fairmotion 0.0.4's reading of the file (takes ~3 s: once per module)."""
    fairmotion_bvh = pytest.importorskip("fairmotion.data.bvh")
    return fairmotion_bvh.load(str(cmu_01_01))


@pytest.fixture(scope="module")
def ours_01_01(cmu_01_01: Path) -> Motion:
    return bvh.read(cmu_01_01)


def test_real_file_rotations_match_fairmotion(ours_01_01: Motion, fairmotion_01_01) -> None:
    reference = fairmotion_01_01.rotations()  # (T, J, 3, 3) local rotation matrices
    assert reference.shape == (2752, 31, 3, 3)
    assert ours_01_01.skeleton.names == [joint.name for joint in fairmotion_01_01.skel.joints]
    np.testing.assert_allclose(rotmats(ours_01_01.rotations), reference, atol=1e-6)


def test_real_file_root_translation_and_offsets_match_fairmotion(ours_01_01: Motion,
                                                                 fairmotion_01_01) -> None:
    local = fairmotion_01_01.to_matrix(local=True)  # (T, J, 4, 4)
    np.testing.assert_allclose(ours_01_01.root_translation, local[:, 0, :3, 3], atol=1e-9)
    offsets = np.stack([joint.xform_from_parent_joint[:3, 3] for joint in fairmotion_01_01.skel.joints])
    np.testing.assert_allclose(ours_01_01.skeleton.offsets, offsets, atol=1e-12)
    assert ours_01_01.fps == 120.0 and fairmotion_01_01.fps == 120


def test_real_files_load_and_round_trip(cmu_bvh_dir: Path, ours_01_01: Motion, tmp_path: Path) -> None:
    walk = bvh.read(cmu_bvh_dir / "12_01.bvh")
    assert walk.rotations.shape == (524, 31, 3) and walk.fps == 120.0
    assert len(bvh.read_end_sites(cmu_bvh_dir / "01_01.bvh")) == 7
    path = tmp_path / "01_01_copy.bvh"
    bvh.write(ours_01_01, path, end_sites=bvh.read_end_sites(cmu_bvh_dir / "01_01.bvh"))
    back = bvh.read(path)
    np.testing.assert_allclose(rotmats(back.rotations), rotmats(ours_01_01.rotations),
                               atol=ROUND_TRIP_TOL)
    np.testing.assert_allclose(back.root_translation, ours_01_01.root_translation, atol=ROUND_TRIP_TOL)
    assert bvh.read_hierarchy(path).end_sites.keys() == bvh.read_end_sites(cmu_bvh_dir / "01_01.bvh").keys()

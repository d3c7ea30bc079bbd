"""ASF/AMC reader: the Acclaim conventions against scipy, units, comments, finding the .asf, every
kind of bad input, and real CMU files (frame counts, a human-looking pose, agreement with the BVH
conversion of the same trial)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from motionpred import formats
from motionpred.errors import MotionFileError
from motionpred.formats import asfamc, bvh
from motionpred.motion import Motion

# Four bones: `upper` (3 dofs, tilted axis), `lower` below it (2 dofs listed rz-before-rx),
# `fixed` (no dofs) and `twisted` below it (axis order ZYX). Comments and parentheses as in CMU's.
ASF = """# a test skeleton
:version 1.10
:name test
:units
  mass 1.0
  length 0.45
  angle deg
:documentation
   free text: ignored, even begin and end
   begin
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name upper
     direction 0 1 0
     length 2
     axis 0 0 30  XYZ
    dof rx ry rz
    limits (-180.0 180.0)
           (-180.0 180.0)
           (-180.0 180.0)
  end
  begin
     id 2
     name lower   # the second bone
     direction 1 0 0
     length 1.5
     axis 10 -20 45 XYZ
    dof rz rx
    limits (-180 180) (-180 180)
  end
  begin
     id 3
     name fixed
     direction 0 0 1
     length 0.5
     axis 0 0 0 XYZ
  end
  begin
     id 4
     name twisted
     direction 0 -1 0
     length 1
     axis 30 40 50 ZYX
    dof rx ry rz
  end
:hierarchy
  begin
    root upper fixed
    upper lower
    fixed twisted
  end
"""

NAMES = ["root", "upper", "lower", "fixed", "twisted"]


def rotmats(aa: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(aa.reshape(-1, 3)).as_matrix().reshape(aa.shape[:-1] + (3, 3))


def amc_text(frames: np.ndarray, header: str = ":FULLY-SPECIFIED\n:DEGREES\n") -> str:
    """frames (T, 14): root tx ty tz rx ry rz, upper rx ry rz, lower rz rx, twisted rx ry rz."""
    out = ["# made by the test", header.rstrip("\n")]
    for t, f in enumerate(frames):
        out += [str(t + 1),
                "root " + " ".join(f"{v:.6f}" for v in f[0:6]),
                "upper " + " ".join(f"{v:.6f}" for v in f[6:9]),
                "lower " + " ".join(f"{v:.6f}" for v in f[9:11]),
                "twisted " + " ".join(f"{v:.6f}" for v in f[11:14]) + "  # a comment after values"]
    return "\n".join(out) + "\n"


def exact(frames: np.ndarray) -> np.ndarray:
    """The numbers the file holds (6 decimals)."""
    return np.vectorize(lambda v: float(f"{v:.6f}"))(frames)


def make_files(folder: Path, frames: np.ndarray, asf: str = ASF, amc_name: str = "07_03.amc",
               asf_name: str = "07.asf", header: str = ":FULLY-SPECIFIED\n:DEGREES\n") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / asf_name).write_text(asf)
    amc = folder / amc_name
    amc.write_text(amc_text(frames, header))
    return amc


def random_frames(num_frames: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    frames = rng.uniform(-170, 170, size=(num_frames, 14))
    frames[:, :3] = rng.normal(scale=20, size=(num_frames, 3))
    return frames


def test_rotations_follow_the_acclaim_convention(tmp_path: Path) -> None:
    frames = random_frames(6)
    motion = asfamc.read(make_files(tmp_path, frames))
    f = exact(frames)
    assert motion.skeleton.names == NAMES
    assert motion.skeleton.parents.tolist() == [-1, 0, 1, 0, 3]
    assert motion.rotations.shape == (6, 5, 3) and motion.fps == 120.0

    def local(axis_xyz, order: str, dof_xyz: np.ndarray) -> np.ndarray:
        # L = C M C^-1, C and M both rotations about the fixed axes in the bone's axis order.
        sequence = ["xyz".index(a) for a in order]
        c = Rotation.from_euler(order, np.asarray(axis_xyz, float)[sequence], degrees=True)
        m = Rotation.from_euler(order, dof_xyz[:, sequence], degrees=True)
        return (c * m * c.inv()).as_matrix()

    zeros = np.zeros(len(f))
    got = rotmats(motion.rotations)
    np.testing.assert_allclose(got[:, 0], Rotation.from_euler("xyz", f[:, 3:6], degrees=True).as_matrix(),
                               atol=1e-12)
    np.testing.assert_allclose(got[:, 1], local([0, 0, 30], "xyz", f[:, 6:9]), atol=1e-12)
    lower_xyz = np.stack([f[:, 10], zeros, f[:, 9]], axis=1)  # the file lists rz then rx
    np.testing.assert_allclose(got[:, 2], local([10, -20, 45], "xyz", lower_xyz), atol=1e-12)
    np.testing.assert_allclose(got[:, 3], np.broadcast_to(np.eye(3), (6, 3, 3)), atol=0)
    np.testing.assert_allclose(got[:, 4], local([30, 40, 50], "zyx", f[:, 11:14]), atol=1e-12)
    np.testing.assert_allclose(motion.root_translation, f[:, 0:3], atol=0)


def test_offsets_put_each_joint_at_its_parent_bones_tip(tmp_path: Path) -> None:
    skeleton = asfamc.read(make_files(tmp_path, random_frames(1))).skeleton
    np.testing.assert_allclose(skeleton.offsets, [[0, 0, 0], [0, 0, 0], [0, 2, 0], [0, 0, 0], [0, 0, 0.5]])
    assert skeleton.units is None and skeleton.up_axis == "y" and skeleton.row_vector is False
    rest = asfamc.read_asf(tmp_path / "07.asf")
    assert rest.length_scale == 0.45 and rest.angle_unit == "deg"
    assert rest.skeleton().names == NAMES


def test_forward_kinematics_of_a_known_pose(tmp_path: Path) -> None:
    # No axis tilt: turning `upper` 90 deg about z swings its tip (0, 2, 0) to (-2, 0, 0), where
    # `lower` starts; the root's translation moves everything.
    asf = ASF.replace("axis 0 0 30  XYZ", "axis 0 0 0 XYZ")
    frame = np.zeros((1, 14))
    frame[0, :3] = [1, 2, 3]
    frame[0, 8] = 90.0  # upper rz
    positions = asfamc.read(make_files(tmp_path, frame, asf=asf)).positions()[0]  # (J, 3)
    np.testing.assert_allclose(positions[2], [1 - 2, 2, 3], atol=1e-12)
    np.testing.assert_allclose(positions[4], [1, 2, 3.5], atol=1e-12)


def test_axis_tilt_turns_the_rotation_axis(tmp_path: Path) -> None:
    # With `axis 0 0 90`, the bone's local x is the world y: its rx turns about world y.
    asf = ASF.replace("axis 0 0 30  XYZ", "axis 0 0 90 XYZ")
    frame = np.zeros((1, 14))
    frame[0, 6] = 90.0  # upper rx
    motion = asfamc.read(make_files(tmp_path, frame, asf=asf))
    np.testing.assert_allclose(rotmats(motion.rotations[0, 1]),
                               Rotation.from_euler("y", 90, degrees=True).as_matrix(), atol=1e-12)


def test_radians_in_the_amc_header_or_the_asf_units(tmp_path: Path) -> None:
    frames = np.deg2rad(random_frames(3))
    frames[:, :3] = 0.0
    deg = asfamc.read(make_files(tmp_path / "deg", np.rad2deg(frames)))
    rad_header = asfamc.read(make_files(tmp_path / "rad", frames, header=":FULLY-SPECIFIED\n:RADIANS\n"))
    np.testing.assert_allclose(rotmats(rad_header.rotations), rotmats(deg.rotations), atol=1e-5)
    # No header keyword: the AMC follows the ASF's `angle rad` (which also applies to the axis).
    asf_rad = ASF.replace("angle deg", "angle rad").replace("axis 0 0 30  XYZ", f"axis 0 0 {np.pi / 6} XYZ")
    asf_rad = asf_rad.replace("axis 10 -20 45 XYZ", " ".join(
        ["axis"] + [repr(float(np.deg2rad(a))) for a in (10, -20, 45)] + ["XYZ"]))
    asf_rad = asf_rad.replace("axis 30 40 50 ZYX", " ".join(
        ["axis"] + [repr(float(np.deg2rad(a))) for a in (30, 40, 50)] + ["ZYX"]))
    from_asf = asfamc.read(make_files(tmp_path / "asfrad", frames, asf=asf_rad, header=""))
    np.testing.assert_allclose(rotmats(from_asf.rotations), rotmats(deg.rotations), atol=1e-5)


def test_root_order_sets_value_order_and_rotation_sequence(tmp_path: Path) -> None:
    asf = ASF.replace("order TX TY TZ RX RY RZ", "order RZ RY RX TY TX")
    amc = tmp_path / "07_01.amc"
    (tmp_path / "07.asf").write_text(asf)
    amc.write_text(":DEGREES\n1\nroot 10 20 30 5 6\nupper 0 0 0\nlower 0 0\ntwisted 0 0 0\n")
    motion = asfamc.read(amc)
    np.testing.assert_array_equal(motion.root_translation, [[6, 5, 0]])  # TZ absent: 0
    # Applied RZ first, then RY, then RX, about the fixed axes: R = Rx(30) Ry(20) Rz(10).
    np.testing.assert_allclose(rotmats(motion.rotations[0, 0]),
                               Rotation.from_euler("zyx", [10, 20, 30], degrees=True).as_matrix(),
                               atol=1e-12)


def test_bones_in_any_line_order_and_zero_dof_bones_listed(tmp_path: Path) -> None:
    (tmp_path / "07.asf").write_text(ASF)
    amc = tmp_path / "07_02.amc"
    amc.write_text(":DEGREES\n1\ntwisted 1 2 3\nfixed\nlower 4 5\nroot 0 0 0 0 0 0\nupper 7 8 9\n"
                   "2\nroot 0 0 0 0 0 0\nupper 0 0 0\nlower 0 0\ntwisted 0 0 0\n")
    motion = asfamc.read(amc)
    assert motion.num_frames == 2
    np.testing.assert_allclose(rotmats(motion.rotations[1]), np.broadcast_to(np.eye(3), (5, 3, 3)),
                               atol=1e-12)
    np.testing.assert_allclose(motion.rotations[0, 3], 0.0)


@pytest.mark.parametrize("fps", [0.0, -120.0, float("nan"), 1e-300, 1e300])
def test_implausible_fps_option_is_a_motion_file_error(tmp_path: Path, fps: float) -> None:
    amc = make_files(tmp_path, random_frames(2))
    with pytest.raises(MotionFileError, match=r"07_03\.amc: the fps asked for \(AMC files do not store "
                                              r"one\): frame rate must"):
        asfamc.read(amc, fps=fps)


def test_fps_option_and_registry(tmp_path: Path) -> None:
    amc = make_files(tmp_path, random_frames(2))
    assert asfamc.read(amc, fps=60).fps == 60.0
    motion = formats.load(amc, fps=30.0)
    assert motion.fps == 30.0 and motion.skeleton.names == NAMES


def test_finding_the_asf(tmp_path: Path) -> None:
    frames = random_frames(1)
    # By the subject prefix, even beside another .asf.
    amc = make_files(tmp_path / "a", frames)
    (tmp_path / "a" / "99.asf").write_text(ASF.replace("name twisted", "name other")
                                           .replace("fixed twisted", "fixed other"))
    assert asfamc.find_asf(amc) == tmp_path / "a" / "07.asf"
    # The only .asf in the folder.
    amc = make_files(tmp_path / "b", frames, asf_name="skeleton.asf")
    assert asfamc.read(amc).skeleton.names == NAMES
    # Given explicitly, anywhere.
    amc = make_files(tmp_path / "c", frames, asf_name="elsewhere.asf")
    (tmp_path / "c" / "second.asf").write_text(ASF)
    assert asfamc.read(amc, asf=tmp_path / "c" / "elsewhere.asf").num_frames == 1
    # Ambiguous.
    ambiguous = r"07_03\.amc.*no 07\.asf beside it.*elsewhere\.asf, second\.asf"
    with pytest.raises(MotionFileError, match=ambiguous):
        asfamc.read(amc)


def test_missing_asf_is_a_clear_error(tmp_path: Path) -> None:
    amc = tmp_path / "05_01.amc"
    amc.write_text(amc_text(random_frames(1)))
    with pytest.raises(MotionFileError, match=r"05_01\.amc: cannot find its skeleton: no 05\.asf.*none"):
        asfamc.read(amc)
    with pytest.raises(MotionFileError, match=r"gone\.asf: no such file"):
        asfamc.read(amc, asf=tmp_path / "gone.asf")


GOOD_FRAME = "root 0 0 0 0 0 0\nupper 1 2 3\nlower 4 5\ntwisted 6 7 8\n"

# case -> (AMC text, part of the problem, line or None). Lines count from 1.
BAD_AMC: dict[str, tuple[str, str, int | None]] = {
    "empty": ("", "the file is empty", None),
    "only a header": (":FULLY-SPECIFIED\n:DEGREES\n", "no frames", None),
    "missing bone": (":DEGREES\n1\n" + GOOD_FRAME + "2\nroot 0 0 0 0 0 0\nupper 1 2 3\ntwisted 6 7 8\n",
                     "frame 2 has no values for lower", 7),
    "too few values": (":DEGREES\n1\nroot 0 0 0 0 0 0\nupper 1 2\nlower 4 5\ntwisted 6 7 8\n",
                       "upper has 2 values in frame 1, expected 3 (rx ry rz)", 4),
    "too many values": (":DEGREES\n1\nroot 0 0 0 0 0 0 0\nupper 1 2 3\nlower 4 5\ntwisted 6 7 8\n",
                        "root has 7 values in frame 1, expected 6 (tx ty tz rx ry rz)", 3),
    "non-numeric": (":DEGREES\n1\n" + GOOD_FRAME + "2\n" + GOOD_FRAME.replace("4 5", "4 x5"),
                    "non-numeric value 'x5' for lower", 10),
    "nan": (":DEGREES\n1\n" + GOOD_FRAME.replace("6 7 8", "6 nan 8"),
            "value 'nan' is not finite for twisted", 6),
    "inf": (":DEGREES\n1\n" + GOOD_FRAME.replace("root 0 0 0", "root inf 0 0"),
            "value 'inf' is not finite for root", 3),
    "unknown bone": (":DEGREES\n1\n" + GOOD_FRAME + "tail 1 2 3\n", "unknown bone 'tail'", 7),
    "values for a bone without dofs": (":DEGREES\n1\n" + GOOD_FRAME + "fixed 1\n",
                                       "bone 'fixed' has no dof in the ASF but 1 values", 7),
    "bone twice": (":DEGREES\n1\n" + GOOD_FRAME + "upper 1 2 3\n", "upper appears twice in frame 1", 7),
    "values before a frame number": (":DEGREES\n" + GOOD_FRAME, "expected a frame number", 2),
    "frames out of sequence": (":DEGREES\n1\n" + GOOD_FRAME + "3\n" + GOOD_FRAME,
                               "frame 3 follows frame 1", 7),
    "header after frames": (":DEGREES\n1\n" + GOOD_FRAME + ":RADIANS\n", "header keyword :RADIANS", 7),
    "huge angle": (":DEGREES\n1\n" + GOOD_FRAME.replace("4 5", "4 1e300"),
                   "rx value '1e300' is beyond +-57295.8 (MAX_ROTATION) for lower", 5),
    "huge angle in radians": (":RADIANS\n1\n" + GOOD_FRAME.replace("6 7 8", "6 7 -2e3"),
                              "rz value '-2e3' is beyond +-1000 (MAX_ROTATION) for twisted", 6),
    "huge translation": (":DEGREES\n1\n" + GOOD_FRAME.replace("root 0 0 0", "root 0 1e8 0"),
                         "ty value '1e8' is beyond +-1e+07 (MAX_LENGTH) for root", 3),
    # '²'.isdigit() is True but int('²') raises: it is a bone name here, not a frame number
    "superscript frame number": (":DEGREES\n1\n" + GOOD_FRAME + "\u00b2\n" + GOOD_FRAME,
                                 "unknown bone '\u00b2'", 7),
}


@pytest.mark.parametrize("case", list(BAD_AMC))
def test_bad_amc_raises_motion_file_error_naming_file_and_line(tmp_path: Path, case: str) -> None:
    text, problem, line = BAD_AMC[case]
    (tmp_path / "07.asf").write_text(ASF)
    amc = tmp_path / "07_09.amc"
    amc.write_text(text)
    with pytest.raises(MotionFileError) as info:
        asfamc.read(amc)
    err = info.value
    assert "07_09.amc" in str(err)
    assert problem in err.problem, str(err)
    assert err.line == line, str(err)


# case -> (ASF text, part of the problem, the line: a number, a string found only on it, or None)
BAD_ASF: dict[str, tuple[str, str, int | str | None]] = {
    "empty": ("", "the file is empty", None),
    "comments only": ("# nothing\n# here\n", "nothing but comments", None),
    "unknown dof": (ASF.replace("dof rz rx", "dof rz rw"), "`dof` must list distinct tokens", "dof rz rw"),
    "bad axis order": (ASF.replace("axis 10 -20 45 XYZ", "axis 10 -20 45 XXZ"),
                       "a permutation of XYZ, found 'XXZ'", "XXZ"),
    "non-numeric direction": (ASF.replace("direction 1 0 0", "direction 1 zero 0"),
                              "`direction` needs 3 number(s)", "zero"),
    "nan length": (ASF.replace("length 1.5", "length nan"), "`length` must be finite", "length nan"),
    "no end": (ASF.replace("axis 0 0 0 XYZ\n  end", "axis 0 0 0 XYZ"), "`begin` inside bone 'fixed'",
               43),  # the next bone's begin
    "no direction": (ASF.replace("direction 0 0 1\n", ""), "bone 'fixed' has no direction", None),
    "unknown bone in hierarchy": (ASF.replace("fixed twisted", "fixed tail"), "unknown bone 'tail'",
                                  "fixed tail"),
    "two parents": (ASF.replace("fixed twisted", "fixed twisted\n    lower twisted"),
                    "bone 'twisted' is given two parents", "lower twisted"),
    "unattached bone": (ASF.replace("    fixed twisted\n", ""),
                        "not connected to the root by :hierarchy: twisted", None),
    "no root order": (ASF.replace("order TX TY TZ RX RY RZ", ""), "no :root `order` line", None),
    "bad root order": (ASF.replace("order TX TY TZ RX RY RZ", "order TX TY TQ"), "root `order` must list",
                       "TQ"),
    "bad angle unit": (ASF.replace("angle deg", "angle grad"), "`angle` must be deg or rad", "grad"),
    "duplicate bone": (ASF.replace("name fixed", "name upper"), "'upper' is defined twice", None),
    "huge length": (ASF.replace("length 1.5", "length 1e300"), "`length` must lie within +-1e+07",
                    "length 1e300"),
    "huge direction": (ASF.replace("direction 1 0 0", "direction 1e200 0 0"),
                       "`direction` must lie within +-1e+07", "1e200"),
    # each within the bound, the product is not: the skeleton's check names the joint
    "offset beyond the bound": (ASF.replace("direction 0 1 0", "direction 0 9e6 0").replace(
        "length 2\n", "length 9e6\n"), "joint 2 (lower) has offset [0.0, 81000000000000.0, 0.0]; "
        "offsets must be within +-1e+07", None),
    "huge axis angle": (ASF.replace("axis 10 -20 45 XYZ", "axis 10 -20 1e300 XYZ"),
                        "`axis` must lie within", "1e300"),
}


@pytest.mark.parametrize("case", list(BAD_ASF))
def test_bad_asf_raises_motion_file_error_naming_file_and_line(tmp_path: Path, case: str) -> None:
    text, problem, where = BAD_ASF[case]
    (tmp_path / "07.asf").write_text(text)
    amc = tmp_path / "07_09.amc"
    amc.write_text(":DEGREES\n1\n" + GOOD_FRAME)
    with pytest.raises(MotionFileError) as info:
        asfamc.read(amc)
    err = info.value
    assert "07.asf" in str(err)
    assert problem in err.problem, str(err)
    if isinstance(where, str):
        lines = [i + 1 for i, line in enumerate(text.splitlines()) if where in line]
        assert len(lines) == 1, f"test bug: {where!r} is on lines {lines}"
        where = lines[0]
    if where is not None:
        assert err.line == where, str(err)


# --- real CMU data ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cmu_01_01(cmu_asfamc_dir: Path) -> Motion:
    return asfamc.read(cmu_asfamc_dir / "01_01.amc")


@pytest.mark.parametrize("trial, num_frames", [("01_01", 2751), ("11_01", 597)])
def test_real_files_load_with_a_human_pose(cmu_asfamc_dir: Path, cmu_01_01: Motion, trial: str,
                                           num_frames: int) -> None:
    motion = cmu_01_01 if trial == "01_01" else asfamc.read(cmu_asfamc_dir / f"{trial}.amc")
    assert motion.rotations.shape == (num_frames, 31, 3) and motion.fps == 120.0
    assert motion.skeleton.names[:3] == ["root", "lhipjoint", "lfemur"]
    positions = motion.positions()  # (T, J, 3)
    assert np.isfinite(positions).all()
    index = motion.skeleton.index
    first = positions[0]
    for foot in ("lfoot", "rfoot", "ltoes", "rtoes"):
        assert first[index(foot), 1] < first[index("root"), 1] - 5  # feet well below the hips (y up)
    assert first[index("head"), 1] > first[index("thorax"), 1] > first[index("root"), 1]
    # Forward kinematics keeps bone lengths: the thigh (hip to knee) is the ASF's femur length.
    thigh = np.linalg.norm(positions[:, index("ltibia")] - positions[:, index("lfemur")], axis=-1)
    femur = np.linalg.norm(motion.skeleton.offsets[index("ltibia")])
    np.testing.assert_allclose(thigh, femur, rtol=1e-9)
    assert 5 < femur < 10  # ASF units (CMU: 1/0.45 inch each, so ~0.4 m)


# The CMU BVH conversion of the same trial: same joints in the same order under other names.
BVH_NAMES = ["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RHipJoint",
             "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "LowerBack", "Spine", "Spine1",
             "Neck", "Neck1", "Head", "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
             "LeftFingerBase", "LFingers", "LThumb", "RightShoulder", "RightArm", "RightForeArm",
             "RightHand", "RightFingerBase", "RFingers", "RThumb"]


def test_real_amc_agrees_with_the_bvh_of_the_same_trial(cmu_bvh_dir: Path, cmu_01_01: Motion) -> None:
    """01_01.bvh is 01_01.amc converted: its frame k + 1 is AMC frame k (BVH frame 0 is a rest
    pose), its local rotations are the AMC's C M C^-1 rounded to 1e-4 deg, and its root positions
    the AMC's to 1e-4. So a wrong convention for C, M or the value order would show here."""
    converted = bvh.read(cmu_bvh_dir / "01_01.bvh")
    assert converted.skeleton.names == BVH_NAMES
    assert converted.skeleton.parents.tolist() == cmu_01_01.skeleton.parents.tolist()
    assert converted.num_frames == cmu_01_01.num_frames + 1
    ours = Rotation.from_rotvec(cmu_01_01.rotations.reshape(-1, 3))
    theirs = Rotation.from_rotvec(converted.rotations[1:].reshape(-1, 3))
    angle = (ours.inv() * theirs).magnitude()  # (T * J,) radians
    assert angle.max() < np.deg2rad(2e-4)
    np.testing.assert_allclose(converted.root_translation[1:], cmu_01_01.root_translation, atol=1e-4)

    # The conversion zeroed the length of the two bones that branch (thorax: neck and both
    # clavicles; the wrists: hand and thumb), so offsets agree everywhere else ...
    index = cmu_01_01.skeleton.index
    moved = {index(n) for n in ("lowerneck", "lclavicle", "rclavicle", "lhand", "lthumb",
                                "rhand", "rthumb")}
    same = [j for j in range(31) if j not in moved]
    np.testing.assert_allclose(converted.skeleton.offsets[same], cmu_01_01.skeleton.offsets[same],
                               atol=1e-4)
    np.testing.assert_allclose(converted.skeleton.offsets[sorted(moved)], 0.0)
    # ... and FK on the ASF skeleton with the BVH's rotations gives the AMC's joint positions.
    frames = slice(0, None, 50)
    from_bvh = cmu_01_01.skeleton.positions(converted.rotations[1:][frames],
                                            converted.root_translation[1:][frames])
    np.testing.assert_allclose(from_bvh, cmu_01_01.positions()[::50], atol=1e-3)


def test_a_3000_deep_bone_chain_reads(tmp_path: Path) -> None:
    # neither the ASF's depth-first walk nor forward kinematics may recurse per bone
    depth = 3000
    bones = "".join(f"  begin\n     name b{i}\n     direction 0 1 0\n     length 0.5\n     axis 0 0 0 XYZ\n"
                    f"    dof rz\n  end\n" for i in range(depth))
    hierarchy = "".join(f"    {'root' if i == 0 else f'b{i - 1}'} b{i}\n" for i in range(depth))
    asf = (":units\n  angle deg\n:root\n   order TX TY TZ RX RY RZ\n   axis XYZ\n   position 0 0 0\n"
           f"   orientation 0 0 0\n:bonedata\n{bones}:hierarchy\n  begin\n{hierarchy}  end\n")
    (tmp_path / "09.asf").write_text(asf)
    amc = tmp_path / "09_01.amc"
    amc.write_text(":DEGREES\n1\nroot 0 0 0 0 0 0\n" + "".join(f"b{i} 1\n" for i in range(depth)))
    motion = asfamc.read(amc)
    assert motion.num_joints == depth + 1
    assert motion.skeleton.parents.tolist() == list(range(-1, depth))
    positions = motion.positions()  # (1, J, 3): a slowly curling chain, 0.5 per bone
    assert np.isfinite(positions).all()
    np.testing.assert_allclose(np.linalg.norm(np.diff(positions[0], axis=0), axis=1)[1:], 0.5)

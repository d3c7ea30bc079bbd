"""Every bad input file is one clean MotionFileError naming the file, what was expected and what
was found: never another exception, never an allocation sized by a number the file claims.

Format-specific cases live beside each reader's tests (test_bvh.py, test_asfamc.py, test_expmap.py,
test_skeleton_motion.py); here are the ones shared by several readers: .npz archives, frame rates
and bounds in the .npz formats, DIP pickles that claim more than they hold, checkpoints, and
file names or contents that are not UTF-8.
"""

from __future__ import annotations

import io
import os
import pickle
import struct
import tracemalloc
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

import motionpred
from motionpred import Motion, Skeleton
from motionpred.checkpoint import load_checkpoint, save_checkpoint
from motionpred.errors import MotionFileError, MotionpredError
from motionpred.formats import _npz_archive, bvh, dip
from test_asfamc import make_files, random_frames

FRAMES = 4


def clean_error(read, path, *needles: str, key: str | None = None) -> MotionFileError:
    """read(path) raises one MotionFileError of `path`, one line long, holding every needle."""
    with pytest.raises(MotionpredError) as info:
        read(path)
    err = info.value
    assert isinstance(err, MotionFileError), f"{type(err).__name__}: {err}"
    assert err.path == os.fspath(path)
    text = str(err)
    shown = os.fsencode(path).decode("utf-8", "backslashreplace")  # a name that is not UTF-8, escaped
    assert text.startswith(shown) and "\n" not in text, text
    text.encode("utf-8")  # printable to any UTF-8 stream
    for needle in needles:
        assert needle in text, text
    if key is not None:
        assert err.key == key, text
    return err


def small_motion() -> Motion:
    rng = np.random.default_rng(0)
    skeleton = Skeleton(names=["root", "spine", "head"], parents=[-1, 0, 1], offsets=rng.normal(size=(3, 3)))
    return Motion(rotations=rng.normal(size=(FRAMES, 3, 3)), fps=30.0, skeleton=skeleton,
                  root_translation=rng.normal(size=(FRAMES, 3)))


def motionpred_arrays() -> dict[str, np.ndarray]:
    """The arrays of motionpred's .npz for `small_motion()`."""
    motion = small_motion()
    return {"rotations": motion.rotations, "fps": np.array(motion.fps),
            "names": np.array(motion.skeleton.names), "parents": motion.skeleton.parents,
            "offsets": motion.skeleton.offsets, "root_translation": motion.root_translation}


def amass_arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(1)
    return {"poses": rng.normal(scale=0.5, size=(FRAMES, 156)), "trans": rng.normal(size=(FRAMES, 3)),
            "mocap_framerate": np.array(120.0)}


def npy_bytes(array: np.ndarray, header: dict | None = None) -> bytes:
    """A .npy member: `array`'s data after `header` (default: the array's own)."""
    buffer = io.BytesIO()
    header = header or np.lib.format.header_data_from_array_1_0(array)
    np.lib.format.write_array_header_1_0(buffer, header)
    return buffer.getvalue() + array.tobytes()


def write_zip(path: Path, members: dict[str, bytes], compression: int = zipfile.ZIP_STORED) -> Path:
    with zipfile.ZipFile(path, "w", compression=compression) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return path


def npz_with(path: Path, arrays: dict[str, np.ndarray], replace: dict[str, bytes],
             compression: int = zipfile.ZIP_STORED) -> Path:
    """An .npz of `arrays`, with the members in `replace` given raw bytes instead."""
    members = {f"{k}.npy": npy_bytes(np.asarray(v)) for k, v in arrays.items()}
    members.update({f"{k}.npy": v for k, v in replace.items()})
    return write_zip(path, members, compression)


# --- 2. .npz archives: headers are checked against the bytes before anything is allocated ------------

@pytest.mark.parametrize("arrays", [amass_arrays, motionpred_arrays], ids=["amass", "motionpred"])
def test_a_header_claiming_terabytes_is_refused_without_allocating(tmp_path, arrays):
    first = "poses" if "poses" in arrays() else "rotations"
    huge = {"descr": "<f8", "fortran_order": False, "shape": (10 ** 10, 156)}  # 11.4 TiB
    path = npz_with(tmp_path / "huge.npz", arrays(), {first: npy_bytes(np.zeros(8), huge)})
    tracemalloc.start()
    try:
        clean_error(motionpred.load, path, "member '" + first + ".npy' claims shape (10000000000, 156) "
                    "of dtype <f8 (12480000000000 bytes), more than the 2 GiB motionpred reads "
                    "(MAX_ARRAY_BYTES)", key=first)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2 ** 24, peak  # a few MB at most, not the 11 TiB np.load tried


def test_a_header_claiming_more_than_the_member_holds_is_refused(tmp_path):
    lie = {"descr": "<f8", "fortran_order": False, "shape": (1000, 156)}
    path = npz_with(tmp_path / "lie.npz", amass_arrays(), {"poses": npy_bytes(np.zeros((FRAMES, 156)), lie)})
    clean_error(motionpred.load, path, "member 'poses.npy''s header claims shape (1000, 156) of dtype "
                "<f8 (1248000 bytes), but the member holds 4992 bytes of data", key="poses")


def test_a_compressed_member_is_checked_the_same_way(tmp_path):
    # deflate expands ~1000x, so the file's size is no bound: the claimed size is checked
    huge = {"descr": "<f8", "fortran_order": False, "shape": (2 ** 29,)}  # 4 GiB of zeros
    path = write_zip(tmp_path / "bomb.npz", {"poses.npy": npy_bytes(np.zeros(0), huge) + bytes(2 ** 22)},
                     compression=zipfile.ZIP_DEFLATED)
    clean_error(motionpred.load, path, "claims shape (536870912,)", "MAX_ARRAY_BYTES", key="poses")
    good = npz_with(tmp_path / "good.npz", amass_arrays(), {}, compression=zipfile.ZIP_DEFLATED)
    np.testing.assert_array_equal(motionpred.load(good).rotations[:, :22].reshape(FRAMES, -1),
                                  amass_arrays()["poses"][:, :66])


def test_fortran_order_and_big_endian_arrays_read_correctly(tmp_path):
    arrays = amass_arrays()
    arrays["poses"] = np.asfortranarray(arrays["poses"]).astype(">f8")
    path = tmp_path / "f.npz"
    np.savez(path, **arrays)
    motion = motionpred.load(path)
    np.testing.assert_array_equal(motion.rotations[:, :22].reshape(FRAMES, -1), arrays["poses"][:, :66])


@pytest.mark.parametrize("content, needle", [
    (bytes(range(256)) * 4, "not an .npz (zip) archive: File is not a zip file (the file "
                                            "starts with b'\\x00\\x01\\x02\\x03\\x04\\x05')"),
    (b"", "not an .npz (zip) archive"),
    (npy_bytes(np.zeros(3)), "a single .npy array, not an .npz archive of named arrays"),
])
def test_files_that_are_no_npz_archive_say_so(tmp_path, content, needle):
    path = tmp_path / "clip.npz"
    path.write_bytes(content)
    err = clean_error(motionpred.load, path, needle)
    assert "pickle" not in str(err)  # np.load called random bytes "pickled (object) data"


@pytest.mark.parametrize("member, needle", [
    (b"hello, world", "member 'poses.npy' is not a .npy array (it starts with b'hello,', not "
                      "b'\\x93NUMPY')"),
    (b"\x93NUMPY\x01\x00\x10\x00{'descr': '<f8'", "member 'poses.npy' has a malformed .npy header"),
    (b"\x93NUMPY\x09\x00" + bytes(8), "is a .npy of format version (9, 0)"),
    (npy_bytes(np.zeros(0), {"descr": "<f8", "fortran_order": False, "shape": (-1, 156)}),
     "claims the negative shape (-1, 156)"),
    (npy_bytes(np.zeros(0), {"descr": [("a", "<f8")], "fortran_order": False, "shape": (0,)}),
     "has dtype [('a', '<f8')]; motionpred reads plain numeric, bool or string arrays"),
    (npy_bytes(np.zeros(0), {"descr": "<U0", "fortran_order": False, "shape": (10 ** 15,)}),
     "has dtype <U0"),  # zero-size items: any count fits in no bytes
    (npy_bytes(np.zeros((FRAMES, 156)))[:-100], "holds 4892 bytes of data"),
])
def test_damaged_members_name_the_member_and_the_problem(tmp_path, member, needle):
    path = npz_with(tmp_path / "bad.npz", amass_arrays(), {"poses": member})
    clean_error(motionpred.load, path, needle, key="poses")


def test_a_corrupt_member_fails_its_crc_check(tmp_path):
    path = tmp_path / "clip.npz"
    np.savez(path, **amass_arrays())
    raw = bytearray(path.read_bytes())
    raw[raw.find(b"\x93NUMPY") + 200] ^= 0xFF  # inside the first member's data
    path.write_bytes(bytes(raw))
    clean_error(motionpred.load, path, "is damaged: Bad CRC-32")


@pytest.mark.parametrize("arrays, key", [(amass_arrays, "poses"), (motionpred_arrays, "rotations")],
                         ids=["amass", "motionpred"])
def test_object_arrays_are_refused_as_such(tmp_path, arrays, key):
    values = arrays()
    values[key] = np.array([{"x": 1}, None], dtype=object)
    path = tmp_path / "objects.npz"
    np.savez(path, **values)  # numpy pickles object arrays
    clean_error(motionpred.load, path, f"member '{key}.npy' holds Python objects (dtype object), which "
                "only pickle can load; motionpred reads .npz files without pickle", key=key)


@pytest.mark.parametrize("code_point", [0x7FFFFFFF, 0xD800])
def test_text_that_is_not_unicode_is_refused(tmp_path, code_point):
    # numpy raises SystemError turning code points beyond U+10FFFF into str
    names = np.array(["root", "spine", "head"])
    data = bytearray(npy_bytes(names))
    data[-4:] = code_point.to_bytes(4, "little")
    path = npz_with(tmp_path / "names.npz", motionpred_arrays(), {"names": bytes(data)})
    clean_error(motionpred.load, path, f"holds text that is not valid Unicode (code point {code_point:#x})",
                key="names")


def test_the_bound_on_array_size_is_named(monkeypatch, tmp_path):
    path = tmp_path / "clip.npz"
    np.savez(path, **amass_arrays())
    monkeypatch.setattr(_npz_archive, "MAX_ARRAY_BYTES", 1000)
    clean_error(motionpred.load, path, "(4992 bytes), more than the 9.31323e-07 GiB motionpred reads "
                "(MAX_ARRAY_BYTES)", key="poses")


# --- 1, 4, 5. frame rates, offsets and values in the .npz formats -------------------------------------

@pytest.mark.parametrize("fps, needle", [
    (0.0, "frame rate must be positive, got 0 fps"),
    (float("nan"), "frame rate must be a finite number, got nan"),
    (1e-300, "frame rate must lie between 0.001 and 100000 fps, got 1e-300 fps"),
    (1e300, "frame rate must lie between 0.001 and 100000 fps, got 1e+300 fps"),
])
def test_implausible_frame_rates_in_npz_files(tmp_path, fps, needle):
    values = motionpred_arrays()
    values["fps"] = np.array(fps)
    np.savez(tmp_path / "mine.npz", **values)
    clean_error(motionpred.load, tmp_path / "mine.npz", needle, key="fps")
    values = amass_arrays()
    values["mocap_framerate"] = np.array(fps)
    np.savez(tmp_path / "amass.npz", **values)
    clean_error(motionpred.load, tmp_path / "amass.npz", needle, key="mocap_framerate")


@pytest.mark.parametrize("value, needle", [
    (np.nan, "joint 1 (spine) has offset [nan, "),
    (-np.inf, "joint 1 (spine) has offset [-inf, "),
    (1e300, "joint 1 (spine) has offset [1e+300, "),
])
def test_non_finite_or_absurd_offsets_name_the_joint(tmp_path, value, needle):
    values = motionpred_arrays()
    values["offsets"][1, 0] = value
    np.savez(tmp_path / "clip.npz", **values)
    clean_error(motionpred.load, tmp_path / "clip.npz", needle)


def test_absurd_rotations_and_translations_in_npz_files(tmp_path):
    values = motionpred_arrays()
    values["rotations"][2, 1, 0] = 1e300
    np.savez(tmp_path / "mine.npz", **values)
    clean_error(motionpred.load, tmp_path / "mine.npz",
                "rotations beyond +-1000 rad (MAX_ROTATION): frame 2, joint 1 (spine), axis x is 1e+300")
    values = amass_arrays()
    values["poses"][3, 100] = -1e300
    np.savez(tmp_path / "amass.npz", **values)
    clean_error(motionpred.load, tmp_path / "amass.npz",
                "values beyond +-1000 rad (MAX_ROTATION): index (3, 100) is -1e+300", key="poses")
    values = amass_arrays()
    values["trans"][1, 2] = 1e12
    np.savez(tmp_path / "amass.npz", **values)
    clean_error(motionpred.load, tmp_path / "amass.npz",
                "values beyond +-1e+07 m (MAX_LENGTH): index (1, 2) is 1e+12", key="trans")


# --- DIP pickles: what the unpickler allocates is bounded by the file --------------------------------

def dip_file(tmp_path: Path, blob: bytes) -> Path:
    path = tmp_path / "clip.pkl"
    path.write_bytes(blob)
    return path


@pytest.mark.parametrize("blob, needle", [
    # LONG_BINPUT to index 2^32 - 16: the C unpickler resizes its memo array to twice the index (64 GB)
    (b"\x80\x02N" + b"r" + struct.pack("<I", 0xFFFFFFF0) + b".",
     "LONG_BINPUT to memo index 4294967280 after 2 opcodes"),
    # BINBYTES8 claiming 1 TiB: the C unpickler allocates the claimed length before reading
    (b"\x80\x04\x8e" + struct.pack("<Q", 1 << 40) + b"abc.", "expected 1099511627776 bytes in a bytes8"),
    # bytearray(2^30) and numpy.ndarray((2^30,), 'f8') allocate from a size alone
    (b"\x80\x02c__builtin__\nbytearray\nJ\x00\x00\x00\x40\x85R.", "refusing bytearray(1073741824)"),
    (b"\x80\x02cnumpy\nndarray\nJ\x00\x00\x00\x40\x85U\x02f8\x86R.", "refusing to call numpy.ndarray"),
    (b"\x80\x02cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\nJ\x00\x00\x00\x40\x85U\x01b\x87R.",
     "refusing numpy _reconstruct(numpy.ndarray, (1073741824,), ...)"),
    # a dict key nested 10^6 tuples deep: hashing it overflowed the C stack (a segfault)
    (b"\x80\x02}N" + b"\x85" * 10 ** 6 + b"K\x01s.", "containers nested more than 1000 deep"),
])
def test_pickles_claiming_more_than_they_hold_are_refused(tmp_path, blob, needle):
    clean_error(motionpred.load, dip_file(tmp_path, blob), "not a readable pickle (", needle)


def test_dip_fps_option_must_be_plausible(tmp_path):
    poses = Rotation.random(FRAMES * 15, random_state=0).as_matrix().reshape(FRAMES, 135)
    path = dip_file(tmp_path, pickle.dumps({"poses": poses}, protocol=2))
    assert dip.read(path, fps=30).fps == 30.0
    clean_error(lambda p: dip.read(p, fps=float("nan")), path,
                "the fps asked for: frame rate must be a finite number, got nan")


def test_dip_keys_of_any_type_are_listed_without_recursing(tmp_path):
    deep: tuple = ()
    for _ in range(500):
        deep = (deep,)
    path = dip_file(tmp_path, pickle.dumps({deep: 1, "acc": 2}, protocol=2))
    clean_error(motionpred.load, path, "no 'poses'; keys found: ['acc', <tuple>]", key="poses")


# --- 7. checkpoints ---------------------------------------------------------------------------------

@pytest.fixture
def checkpoint(tmp_path) -> Path:
    path = tmp_path / "run" / "last.pt"
    save_checkpoint({"config": {"lr": 0.1}, "model": {"w": torch.zeros(3)}}, path)
    return path


def test_a_truncated_checkpoint_is_one_line(checkpoint):
    raw = checkpoint.read_bytes()
    checkpoint.write_bytes(raw[:len(raw) // 2])
    clean_error(load_checkpoint, checkpoint,
                "not a readable checkpoint (truncated or not a torch file: it is not a zip archive)")
    checkpoint.write_bytes(b"")
    clean_error(load_checkpoint, checkpoint, "not a readable checkpoint (truncated or not a torch file")


def test_a_checkpoint_with_corrupt_pickle_data_is_one_line(checkpoint):
    raw = bytearray(checkpoint.read_bytes())
    with zipfile.ZipFile(checkpoint) as archive:
        data = archive.read(next(n for n in archive.namelist() if n.endswith("data.pkl")))
    raw[raw.find(data) + 5] = 0x95  # an opcode the unpickler does not know
    checkpoint.write_bytes(bytes(raw))
    clean_error(load_checkpoint, checkpoint, "not a readable checkpoint (its pickled data is corrupt or "
                "holds more than tensors and plain types: Unsupported operand 149)")


class RunsCode:
    def __reduce__(self):
        return (os.system, ("echo this must never run",))


def test_a_checkpoint_with_a_pickled_object_is_refused_in_one_line(tmp_path, capfd):
    path = tmp_path / "evil.pt"
    torch.save({"format": "motionpred-checkpoint", "version": 1, "x": RunsCode()}, path)
    err = clean_error(load_checkpoint, path, "refused: the checkpoint holds a pickled Python object "
                      "(posix.system), not only tensors and plain types; motionpred loads checkpoints "
                      "with weights_only=True and runs no pickled code")
    assert "never run" not in capfd.readouterr().out
    assert "PyTorch 2.6" not in str(err)  # none of torch's page of advice


def test_a_plain_pickle_is_not_a_checkpoint(tmp_path):
    path = tmp_path / "plain.pt"
    path.write_bytes(pickle.dumps({"format": "motionpred-checkpoint"}))
    clean_error(load_checkpoint, path, "not a readable checkpoint (truncated or not a torch file")


# --- 8. file names and contents that are not UTF-8 ------------------------------------------------

def non_utf8_name(folder: Path, stem: bytes, suffix: str) -> Path:
    """A path whose name holds bytes that are not UTF-8 (os.fsdecode gives surrogates)."""
    return folder / (os.fsdecode(stem + b"\xff\xfe") + suffix)


@pytest.mark.parametrize("suffix", [".bvh", ".npz", ".txt", ".amc", ".pkl"])
def test_non_utf8_file_names_read_or_fail_cleanly(tmp_path, suffix):
    motion = small_motion()
    path = non_utf8_name(tmp_path, b"clip", suffix)
    if suffix in (".bvh", ".npz"):
        motionpred.save(motion, path)
        assert motionpred.load(path).source == str(path)
    elif suffix == ".txt":
        np.savetxt(path, np.zeros((3, 117)), delimiter=",")
        assert motionpred.load(path).num_frames == 3
    elif suffix == ".amc":
        amc = make_files(tmp_path / "asf", random_frames(3), amc_name=path.name, asf_name="clip.asf")
        assert motionpred.load(amc).num_frames == 3
    elif suffix == ".pkl":
        poses = Rotation.random(FRAMES * 15, random_state=0).as_matrix().reshape(FRAMES, 135)
        path.write_bytes(pickle.dumps({"poses": poses}, protocol=2))
        assert motionpred.load(path).num_frames == FRAMES
    bad = non_utf8_name(tmp_path / "bad", b"bad", suffix)
    bad.parent.mkdir()
    bad.write_bytes(b"\xff\xfe not a motion file \x80\x81\n")
    clean_error(motionpred.load, bad)


def test_non_utf8_bytes_in_names_are_replaced_not_raised(tmp_path):
    path = tmp_path / "clip.bvh"
    bvh.write(small_motion(), path)
    path.write_bytes(path.read_bytes().replace(b"JOINT spine", b"JOINT sp\xffine"))
    assert motionpred.load(path).skeleton.names[1] == "sp\ufffdine"
    amc = make_files(tmp_path / "asf", random_frames(2), amc_name="07_01.amc", asf_name="07.asf")
    asf = amc.parent / "07.asf"
    asf.write_bytes(asf.read_bytes().replace(b"fixed", b"fi\xc3xed"))
    assert "fi\ufffdxed" in motionpred.load(amc).skeleton.names


def test_non_utf8_bytes_among_numbers_are_a_clean_error(tmp_path):
    path = tmp_path / "clip.txt"
    np.savetxt(path, np.zeros((3, 117)), delimiter=",")
    path.write_bytes(path.read_bytes().replace(b"0.0", b"0\xff0", 1))
    clean_error(motionpred.load, path, "column 1 is '0\u00ff0", "not a number")
    path = tmp_path / "clip.bvh"
    bvh.write(small_motion(), path)
    raw = path.read_bytes()
    path.write_bytes(raw[:-10] + b"\xc3\x28" + raw[-8:])
    clean_error(motionpred.load, path, "non-numeric value")


# --- found by the fuzzer (tests/test_fuzz_readers.py) ----------------------------------------------

def test_a_token_of_thousands_of_characters_is_quoted_cut(tmp_path):
    path = tmp_path / "clip.bvh"
    bvh.write(small_motion(), path)
    lines = path.read_text().splitlines()
    row = len(lines) - 1
    lines[row] = "9" * 5000 + lines[row][lines[row].index(" "):]
    path.write_text("\n".join(lines) + "\n")
    err = clean_error(motionpred.load, path, "value '99999999999999999999", "... (5000 characters) in frame "
                      f"{FRAMES} is not finite (channel 1: root Xposition)")
    assert len(str(err)) < len(str(path)) + 300


def test_dip_matrix_entries_beyond_one_are_refused_before_any_product(tmp_path):
    # 1e300 in a matrix made numpy warn "overflow encountered in matmul" before the error
    poses = Rotation.random(FRAMES * 15, random_state=0).as_matrix().reshape(FRAMES, 135)
    poses[2, 7] = 1e300
    path = dip_file(tmp_path, pickle.dumps({"poses": poses}, protocol=2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        clean_error(motionpred.load, path, "frame 2 column 7 is 1e+300; the entries of a rotation matrix "
                    "lie within [-1, 1]", key="poses")


def test_a_python2_era_header_that_breaks_numpys_tokenizer_is_a_clean_error(tmp_path):
    # numpy retries a header it cannot parse through tokenize, which raised TokenError
    member = b"\x93NUMPY\x01\x00" + (63).to_bytes(2, "little") + b"{'descr': 'x', 'fortran_o".ljust(62) + b"\n"
    path = npz_with(tmp_path / "clip.npz", amass_arrays(), {"poses": member})
    clean_error(motionpred.load, path, "member 'poses.npy' has a malformed .npy header", key="poses")

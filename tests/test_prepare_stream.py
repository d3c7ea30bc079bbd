"""Streaming prepare: statistics equal numpy over all the values at once, the growing .npy files
equal np.save's, and peak memory does not grow with the amount of data."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from motionpred import dataset as ds
from motionpred import kinematics
from motionpred.dataset import PERCENTILES, PrepareConfig, PreparedData, prepare

from synthetic import write_amass_npz

MAX_DELTA = 4.0
SOURCE_RATES = (60, 100, 120)  # AMASS's mix: decimated (60, 120) and slerp-resampled (100) to 60 fps


def write_amass_folder(root: Path, files: int, frames: int, seed: int = 0) -> Path:
    """`files` SMPL-H .npz clips of about `frames` frames, their rates cycling through SOURCE_RATES."""
    rng = np.random.default_rng(seed)
    for k in range(files):
        length = int(frames * rng.uniform(0.5, 1.5))
        write_amass_npz(root / "CMU" / f"{k // 10:02d}" / f"{k:03d}_poses.npz", length,
                        SOURCE_RATES[k % len(SOURCE_RATES)], seed=seed * 1000 + k)
    return root


@pytest.fixture()
def amass_folder(tmp_path: Path) -> Path:
    """train/ (8 clips, one validates) and test/ (2 clips) of AMASS files at 60, 100 and 120 fps."""
    root = tmp_path / "src"
    write_amass_folder(root / "train", files=8, frames=400)
    write_amass_folder(root / "test", files=2, frames=400, seed=1)
    # a 5 rad step in one clip: aa values beyond max_delta that the masks leave out
    path = root / "train" / "CMU" / "00" / "002_poses.npz"  # 120 fps: decimated, the step stays
    with np.load(path) as npz:
        arrays = dict(npz)
    arrays["poses"][200:, 4] += 5.0
    np.savez(path, **arrays)
    # 2 frames at 60 fps: in the normalisation, too short for the kinematics
    write_amass_npz(root / "train" / "CMU" / "00" / "000_short.npz", 3, 120, seed=99)
    return root


def train_clips(data: PreparedData) -> list[np.ndarray]:
    return [np.asarray(data.clip_array(i), dtype=np.float64) for i, c in enumerate(data.clips)
            if c["split"] == "train"]


def test_streamed_statistics_equal_numpy_over_all_values(amass_folder, tmp_path):
    data = PreparedData(prepare([amass_folder], tmp_path / "out", progress=False).out)
    train = train_clips(data)
    assert len(train) >= 4 and min(len(a) for a in train) < 3  # the short clip is in the training split
    flat = np.concatenate([a.reshape(len(a), -1) for a in train])  # (F, J*3)
    assert np.allclose(data.meta["normalization"]["mean"], flat.mean(0), rtol=1e-12, atol=0)
    assert np.allclose(data.meta["normalization"]["std"], flat.std(0), rtol=1e-12, atol=0)

    long = [a for a in train if len(a) >= 3]
    vel = np.concatenate([np.diff(a, axis=0) for a in long])  # (N, J, 3)
    acc = np.concatenate([np.diff(a, n=2, axis=0) for a in long])
    rot_vel = np.concatenate([kinematics.rot_velocity(torch.as_tensor(a)).numpy() for a in long])
    rot_acc = np.concatenate([np.diff(kinematics.rot_velocity(torch.as_tensor(a)).numpy(), axis=0) for a in long])
    assert (np.abs(vel) > MAX_DELTA).any() and (np.abs(acc) > MAX_DELTA).any()  # the masks have work to do
    references = {("aa", "velocity"): np.where(np.abs(vel) <= MAX_DELTA, vel, np.nan),
                  ("aa", "acceleration"): np.where(np.abs(acc) <= MAX_DELTA, acc, np.nan),
                  ("rot", "velocity"): rot_vel, ("rot", "acceleration"): rot_acc}
    for (kind, quantity), values in references.items():
        stats = data.kinematic_stats(kind, quantity)
        where = f"{kind} {quantity}"
        assert np.allclose(stats["mean"], np.nanmean(values, 0), rtol=1e-12, atol=1e-300), where
        assert np.allclose(stats["std"], np.nanstd(values, 0), rtol=1e-12, atol=1e-300), where
        expected = np.nanpercentile(values, PERCENTILES, axis=0)  # (101, J, 3)
        diff = np.abs(stats["percentiles"] - expected).max()
        assert np.array_equal(stats["percentiles"], expected), f"{where}: percentiles differ by up to {diff:g}"
        assert data.meta["kinematics"][kind][quantity]["count"] == int(np.isfinite(values).sum(0).min()), where


def test_streamed_statistics_have_the_bits_of_the_whole_array_code(amass_folder, tmp_path):
    """What makes the output byte-identical to the in-memory prepare: the same numbers, not close ones."""
    data = PreparedData(prepare([amass_folder], tmp_path / "out", progress=False).out)
    train = train_clips(data)
    flat = np.concatenate([a.reshape(len(a), -1) for a in train])
    assert data.meta["normalization"]["mean"] == flat.mean(0).tolist()
    std = flat.std(0)
    assert data.meta["normalization"]["std"] == np.where(ds.constant_dims(std), 1.0, std).tolist()

    parts: dict[str, list] = {}
    for a in (a for a in train if len(a) >= 3):
        t = torch.as_tensor(a)
        for kind in kinematics.KINEMATICS:
            vel, vmask, acc, amask = kinematics.velocity_and_acceleration(t, kind, MAX_DELTA)
            exact = kind == "rot"
            parts.setdefault(f"{kind}.velocity", []).append((vel.numpy(), None if exact else vmask.numpy()))
            parts.setdefault(f"{kind}.acceleration", []).append((acc.numpy(), None if exact else amask.numpy()))
    for key, chunks in parts.items():
        kind, quantity = key.split(".")
        mask = None if chunks[0][1] is None else np.concatenate([c[1] for c in chunks])
        whole = ds._percentile_stats(np.concatenate([c[0] for c in chunks]), mask)
        assert data.meta["kinematics"][kind][quantity] == whole, key


def test_kinematic_statistics_reads_a_generator_once(tmp_path):
    rng = np.random.default_rng(3)
    clips = [rng.uniform(-3, 3, size=(n, 4, 3)) for n in (50, 2, 31, 7)]  # wraps beyond max_delta too
    consumed = []

    def clip_stream():
        for clip in clips:
            consumed.append(len(clip))
            yield clip

    stats = ds.kinematic_statistics(clip_stream(), MAX_DELTA, workdir=tmp_path)
    assert consumed == [50, 2, 31, 7]
    assert not list(tmp_path.iterdir())  # the spill files are gone
    vel = np.concatenate([np.diff(c, axis=0) for c in clips if len(c) >= 3])
    masked = np.where(np.abs(vel) <= MAX_DELTA, vel, np.nan)
    assert stats["aa"]["velocity"]["percentiles"] == np.nanpercentile(masked, PERCENTILES, axis=0).tolist()
    assert stats["aa"]["velocity"]["count"] == int(np.isfinite(masked).sum(0).min())


def test_kinematic_statistics_without_a_long_clip_raises():
    with pytest.raises(ds.MotionpredError, match="long enough"):
        ds.kinematic_statistics(iter([np.zeros((2, 3, 3))]), MAX_DELTA)


@pytest.mark.parametrize("columns", [2, 3, 72])
def test_sequential_sum_is_numpys_sum_over_axis_0(columns):
    rng = np.random.default_rng(columns)
    values = rng.standard_normal((5000, columns)) * 10.0 ** rng.uniform(-6, 6, size=(5000, columns))
    values[:, 0] = -0.0  # numpy starts from +0.0: a column of -0.0 sums to +0.0
    total = ds._sequential_sum(values[:1234])
    total = ds._sequential_sum(values[1234:], total)
    assert np.array_equal(total, values.sum(0)) and np.signbit(total[0]) == np.signbit(values.sum(0)[0])


def test_sequential_sum_bounds_its_temporary(monkeypatch):
    monkeypatch.setattr(ds, "SUM_CHUNK_VALUES", 7)  # several steps per call
    values = np.random.default_rng(0).standard_normal((100, 3))
    assert np.array_equal(ds._sequential_sum(values), values.sum(0))


def test_column_spill_returns_each_column_in_order(tmp_path):
    rng = np.random.default_rng(1)
    parts = [rng.standard_normal((n, 6)) for n in (5, 1, 17, 3, 40)]
    spill = ds._ColumnSpill(tmp_path / "spill", 6, block_bytes=8 * 6 * 10)  # a block every 10 rows or so
    for part in parts:
        spill.append(part)
    whole = np.concatenate(parts)
    try:
        for j in range(6):
            assert np.array_equal(spill.column(j), whole[:, j])
    finally:
        spill.close()


@pytest.mark.parametrize("row_shape,dtype", [((24, 3), np.float32), ((3,), np.float32), ((2, 5), np.float64)])
def test_growing_npy_is_np_save_byte_for_byte(tmp_path, row_shape, dtype):
    rng = np.random.default_rng(2)
    parts = [rng.standard_normal((n, *row_shape)) for n in (7, 0, 130)]
    grown = ds._GrowingNpy(tmp_path / "grown.npy", row_shape, dtype)
    for part in parts:
        grown.append(part)
    grown.close()
    expected = io.BytesIO()
    np.save(expected, np.concatenate(parts).astype(dtype))
    assert (tmp_path / "grown.npy").read_bytes() == expected.getvalue()
    back = list(grown.read([(5, 3), (0, 1), (137, 0)]))
    assert np.array_equal(back[0], np.concatenate(parts).astype(dtype)[5:8]) and back[2].shape == (0, *row_shape)


def test_growing_npy_rewrites_a_header_that_does_not_fit(tmp_path, monkeypatch):
    """A numpy whose header for the final length is longer than the one written first."""
    original = ds._GrowingNpy._header

    def header(self, rows):
        text = original(self, rows)
        return text if rows else text[:-64]  # as if the first header were 64 bytes shorter (no growth room)

    monkeypatch.setattr(ds._GrowingNpy, "_header", header)
    grown = ds._GrowingNpy(tmp_path / "grown.npy", (4,))
    values = np.arange(12, dtype=np.float32).reshape(3, 4)
    grown.append(values)
    grown.close()
    expected = io.BytesIO()
    np.save(expected, values)
    assert (tmp_path / "grown.npy").read_bytes() == expected.getvalue()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grown.npy"]


def test_summary_rows_equal_the_prepared_folders(amass_folder, tmp_path):
    summary = prepare([amass_folder], tmp_path / "out", progress=False)
    assert summary.rows == PreparedData(summary.out).summary_rows()
    assert {r["split"] for r in summary.rows} == {"train", "validation", "test"}


def test_no_staging_folder_is_left_behind(amass_folder, tmp_path):
    prepare([amass_folder], tmp_path / "out", progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "src"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["meta.json", "rotations.npy",
                                                                   "translations.npy"]


def test_a_killed_prepares_staging_is_removed_by_the_next_and_no_other(amass_folder, tmp_path):
    """A prepare killed mid-way leaves its staging folder (``.out.RANDOM.tmp``) beside the output;
    the next prepare of that output removes it under the output's lock. Another output's staging,
    and a file of the user's with a similar name, are left alone."""
    stale = tmp_path / ".out.k1ll3d_x.tmp"
    (stale / "rotations.npy").parent.mkdir()
    (stale / "rotations.npy").write_bytes(b"half-written")
    other = tmp_path / ".other.k1ll3d_x.tmp"
    other.mkdir()
    users = tmp_path / ".out.notes.tmp"
    users.write_text("mine")
    prepare([amass_folder], tmp_path / "out", progress=False)
    assert not stale.exists()
    assert other.is_dir() and users.read_text() == "mine"


def test_a_second_prepare_of_the_same_output_is_refused_while_one_runs(amass_folder, tmp_path):
    from motionpred._io import sibling_lock
    from motionpred.errors import MotionpredError

    with sibling_lock(tmp_path / "out"):  # another prepare of it, running
        with pytest.raises(MotionpredError, match="out"):
            prepare([amass_folder], tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # it staged nothing


# ----------------------------------------------------------------------------------------------
# memory

PEAK_RSS = textwrap.dedent("""
    import json, resource, sys
    from motionpred.dataset import prepare
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    prepare([sys.argv[1]], sys.argv[2], progress=False)
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"before_kib": before, "peak_kib": after}))
""")


def peak_rss(src: Path, out: Path) -> int:
    """Peak resident memory (bytes) of a fresh process running prepare(src, out)."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", PEAK_RSS, str(src), str(out)], capture_output=True, text=True,
                          env=env, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])["peak_kib"] * 1024


@pytest.mark.skipif(sys.platform != "linux", reason="ru_maxrss in KiB is Linux's")
def test_peak_memory_does_not_grow_with_the_number_of_files(tmp_path):
    files, frames = 12, 4000  # about 45 s a clip at the source rates
    small = write_amass_folder(tmp_path / "small", files, frames, seed=1)
    large = write_amass_folder(tmp_path / "large", files, frames, seed=1)
    write_amass_folder(large / "more", files * 3, frames, seed=2)  # 4x the clips of `small`
    small_peak = peak_rss(small, tmp_path / "out_small")
    large_peak = peak_rss(large, tmp_path / "out_large")
    extra_frames = (PreparedData(tmp_path / "out_large").rotations.shape[0]
                    - PreparedData(tmp_path / "out_small").rotations.shape[0])
    joints = PreparedData(tmp_path / "out_small").num_joints
    # Held in memory, as prepare did before it streamed, the extra data took about nine times its
    # float64 size (512 MB more for these 57 MB). Streamed, the peak grows by the channel arrays of
    # the statistics (8 bytes a training frame, a few of them) and by the allocator's noise (glibc's
    # heap, +-10 MB between runs on the same data).
    extra_float64 = extra_frames * joints * 3 * 8
    assert extra_float64 > 40e6
    growth = large_peak - small_peak
    assert growth < extra_float64 and large_peak < 1.25 * small_peak, (
        f"peak RSS grew by {growth / 1e6:.1f} MB from {small_peak / 1e6:.0f} MB for {extra_frames} more frames "
        f"({extra_float64 / 1e6:.0f} MB as float64)")

"""prepare() and the Dataset: splits, windows, the jump filter, statistics, atomicity, determinism."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from motionpred import dataset as ds
from motionpred.dataset import PrepareConfig, PreparedData, WindowDataset, prepare
from motionpred.errors import MotionpredError

from synthetic import write_expmap


@pytest.fixture()
def layout(tmp_path: Path) -> Path:
    """train/{walking,running}/*_n.txt and test/walking/walking_1.txt, 400 frames at 120 fps each."""
    root = tmp_path / "src"
    for i in (1, 2, 3):
        write_expmap(root / "train" / "walking" / f"walking_{i}.txt", 400, seed=i)
    write_expmap(root / "train" / "running" / "running_1.txt", 400, seed=10, jump_at=201)  # 60 fps frame 100.5
    write_expmap(root / "train" / "running" / "running_2.txt", 400, seed=11)
    write_expmap(root / "test" / "walking" / "walking_1.txt", 400, seed=20, jump_at=101)
    return root


def test_layout_splits_and_protocol_validation(layout, tmp_path):
    summary = prepare([layout], tmp_path / "out", progress=False)
    data = PreparedData(summary.out)
    splits = {c["name"]: c["split"] for c in data.clips}
    assert splits == {"train/walking/walking_1": "train", "train/walking/walking_2": "train",
                      "train/walking/walking_3": "validation", "train/running/running_1": "train",
                      "train/running/running_2": "validation", "test/walking/walking_1": "test"}
    assert {c["action"] for c in data.clips} == {"walking", "running"}
    assert all(c["frames"] == 200 for c in data.clips)  # 400 frames at 120 fps -> 200 at 60 fps


def test_windows_and_jump_filter(layout, tmp_path):
    summary = prepare([layout], tmp_path / "out", progress=False)
    data = PreparedData(summary.out)
    window = 144
    per_clip = 200 - window + 1  # 57 training windows at stride 1
    # running_1 jumps between 60 fps frames 100 and 101: windows starting at 0..100 that reach
    # frame 101 (start >= 101 - 143 = -42, start <= 100) are dropped: all starts 0..56.
    jumps = data.clips[[c["name"] for c in data.clips].index("train/running/running_1")]["jump_frames"]
    assert jumps == [100]
    kept = data.windows("train")
    assert len(kept) == 2 * per_clip  # walking_1, walking_2; running_1 entirely dropped
    assert summary.dropped_windows == per_clip
    assert data.meta["train_windows"] == {"stride1_total": 3 * per_clip, "stride1_kept": 2 * per_clip,
                                          "dropped_jump": per_clip}
    # the filter applies to training only: the test clip with a jump keeps its windows 0, 30
    test = data.windows("test")
    assert test[:, 1].tolist() == [0, 30]
    assert len(data.windows("validation")) == 2 * 2
    strided = data.windows("train", stride=10)
    assert strided[:, 1].tolist() == list(range(0, 57, 10)) * 2
    # a model that reads its last 20 of the 120 observed frames: windows of 20 + 24 frames, starts
    # in 120-frame coordinates from -100; running_1 keeps the short windows that miss its jump
    short = data.windows("train", observed=20)
    walking = [int(s) for c, s in short if data.clips[c]["name"].startswith("train/walking")]
    assert walking == list(range(-100, 200 - 44 - 100 + 1)) * 2
    running = [int(s) + 100 for c, s in short if data.clips[c]["name"] == "train/running/running_1"]
    assert running and all(s + 44 - 1 <= 100 or s > 100 for s in running)  # no window holds 100 -> 101
    assert len(running) == (100 - 44 + 1 + 1) + (200 - 44 - 101 + 1)  # starts 0..57 and 101..156
    np.testing.assert_array_equal(data.windows("train", observed=120), kept)


def test_window_dataset_returns_the_file_values(layout, tmp_path):
    summary = prepare([layout], tmp_path / "out", progress=False)
    data = PreparedData(summary.out)
    dset = WindowDataset(data, "test")
    src, tgt = dset[1]  # window starting at 60 fps frame 30
    assert src.shape == (120, 114) and tgt.shape == (24, 114) and src.dtype == torch.float32
    values = np.loadtxt(layout / "test" / "walking" / "walking_1.txt", delimiter=",")[::2]
    expected = values[30:30 + 144, 3:].astype(np.float32)
    assert np.array_equal(torch.cat([src, tgt]).numpy(), expected)
    assert dset.actions() == ["walking", "walking"]
    clip = data.clips[dset.index[1][0]]
    assert np.allclose(data.translations[clip["start"] + 30], values[30, :3])


def test_statistics_match_direct_computation(layout, tmp_path):
    summary = prepare([layout], tmp_path / "out", progress=False)
    data = PreparedData(summary.out)
    train = [np.asarray(data.clip_array(i), dtype=np.float64) for i, c in enumerate(data.clips)
             if c["split"] == "train"]
    flat = np.concatenate([a.reshape(len(a), -1) for a in train])
    std = flat.std(0)
    assert np.allclose(data.mean, flat.mean(0), atol=1e-6)
    assert np.allclose(data.std, np.where(std < ds.STD_FLOOR, 1.0, std), atol=1e-6)

    vel = np.concatenate([np.diff(a, axis=0) for a in train])  # (N, J, 3)
    acc = np.concatenate([np.diff(a, n=2, axis=0) for a in train])
    v_masked = np.where(np.abs(vel) <= 4.0, vel, np.nan)
    a_masked = np.where(np.abs(acc) <= 4.0, acc, np.nan)
    stats_v = data.kinematic_stats("aa", "velocity")
    stats_a = data.kinematic_stats("aa", "acceleration")
    assert np.allclose(stats_v["mean"], np.nanmean(v_masked, 0), atol=1e-12)
    assert np.allclose(stats_v["std"], np.nanstd(v_masked, 0), atol=1e-12)
    assert np.allclose(stats_v["percentiles"][99], np.nanpercentile(v_masked, 99, axis=0), atol=1e-12)
    assert np.allclose(stats_a["percentiles"][1], np.nanpercentile(a_masked, 1, axis=0), atol=1e-12)
    assert stats_v["percentiles"].shape == (101, 38, 3)
    # the 5 rad step was left out of the aa statistics
    assert np.nanmax(np.abs(v_masked)) <= 4.0 and stats_v["percentiles"][100].max() < 4.0

    # rot: angular velocity from relative rotations, with scipy as the reference
    rot_vel = []
    for a in train:
        r = Rotation.from_rotvec(a.reshape(-1, 3)).as_matrix().reshape(a.shape[0], -1, 3, 3)
        rel = np.einsum("tjba,tjbc->tjac", r[:-1], r[1:])  # R_t^T R_{t+1}
        rot_vel.append(Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(a.shape[0] - 1, -1, 3))
    rot_vel = np.concatenate(rot_vel)
    stats_r = data.kinematic_stats("rot", "velocity")
    assert np.allclose(stats_r["mean"], rot_vel.mean(0), atol=1e-9)
    assert np.allclose(stats_r["percentiles"][50], np.percentile(rot_vel, 50, axis=0), atol=1e-9)


def test_rerun_is_byte_identical(layout, tmp_path):
    prepare([layout], tmp_path / "a", progress=False)
    prepare([layout], tmp_path / "b", progress=False)
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["meta.json", "rotations.npy", "translations.npy"]
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_provenance_lists_sources_with_sha256(layout, tmp_path):
    import hashlib

    summary = prepare([layout], tmp_path / "out", progress=False)
    meta = PreparedData(summary.out).meta
    sources = meta["provenance"]["sources"]
    assert len(sources) == 6
    first = Path(sources[0]["path"])
    assert sources[0]["sha256"] == hashlib.sha256(first.read_bytes()).hexdigest()


def test_killed_prepare_leaves_no_complete_looking_folder(layout, tmp_path, monkeypatch):
    out = tmp_path / "out"
    prepare([layout], out, progress=False)
    before = (out / "meta.json").read_bytes()

    def boom(*args, **kwargs):
        raise KeyboardInterrupt  # as if killed while computing statistics

    monkeypatch.setattr(ds, "kinematic_statistics", boom)
    with pytest.raises(KeyboardInterrupt):
        prepare([layout], out, PrepareConfig(fps=30), progress=False)
    assert (out / "meta.json").read_bytes() == before  # the old complete folder is untouched
    with pytest.raises(KeyboardInterrupt):
        prepare([layout], tmp_path / "fresh", progress=False)
    assert not (tmp_path / "fresh").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp folders left


def test_bad_files_are_skipped_and_listed(layout, tmp_path):
    (layout / "train" / "walking" / "walking_4.txt").write_text("0.1,0.2\n0.3\n")  # wrong column count
    (layout / "train" / "walking" / "walking_5.txt").write_text("")
    summary = prepare([layout], tmp_path / "out", progress=False)
    skipped = {Path(s["path"]).name: s["reason"] for s in summary.skipped}
    assert set(skipped) == {"walking_4.txt", "walking_5.txt"}
    # the reason says what is wrong without repeating the path, which is listed beside it
    assert all("walking_" not in reason and reason for reason in skipped.values())
    assert skipped["walking_4.txt"].startswith("line 1: 2 columns")
    meta = PreparedData(summary.out).meta
    assert len(meta["provenance"]["skipped"]) == 2
    with pytest.raises(MotionpredError, match="walking_4.txt"):
        prepare([layout], tmp_path / "strict", PrepareConfig(strict=True), progress=False)
    assert not (tmp_path / "strict").exists()


def test_no_usable_file_fails(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(MotionpredError, match="no motion files found"):
        prepare([tmp_path / "empty"], tmp_path / "out", progress=False)
    bad = tmp_path / "bad" / "train" / "a"
    bad.mkdir(parents=True)
    (bad / "a_1.txt").write_text("1,2,nan\n")
    with pytest.raises(MotionpredError, match="no usable motion file"):
        prepare([tmp_path / "bad"], tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


def test_hash_split_is_deterministic_and_follows_fractions(tmp_path):
    names = [Path(f"subject_{i // 10}") / f"clip_{i}.npz" for i in range(4000)]
    splits = [ds._hash_split(n, 0.2, 0.1) for n in names]
    assert splits == [ds._hash_split(n, 0.2, 0.1) for n in names]
    share = {s: splits.count(s) / len(splits) for s in ds.SPLITS}
    assert abs(share["validation"] - 0.2) < 0.03 and abs(share["test"] - 0.1) < 0.03, share

    root = tmp_path / "flat"
    for i in range(12):
        write_expmap(root / f"clip_{i}.txt", 300, seed=i)
    cfg = PrepareConfig(split="hash", val_fraction=0.3, test_fraction=0.3)
    a = prepare([root], tmp_path / "a", cfg, progress=False)
    clips = PreparedData(a.out).clips
    assert [c["split"] for c in clips] == [ds._hash_split(Path(c["name"] + ".txt"), 0.3, 0.3) for c in clips]


def test_split_lists(layout, tmp_path):
    lists = tmp_path / "lists"
    lists.mkdir()
    (lists / "training_fnames.txt").write_text("walking_1.txt\nwalking_2.txt\n")
    (lists / "validation_fnames.txt").write_text("running_2.txt\n")
    (lists / "test_fnames.txt").write_text("walking/walking_3.txt\n")  # a relative path matches too
    summary = prepare([layout / "train"], tmp_path / "out", PrepareConfig(split_lists=str(lists)),
                      progress=False)
    got = {c["name"]: c["split"] for c in PreparedData(summary.out).clips}
    # running_1 is in no list and is left out, as fairmotion does
    assert got == {"walking/walking_1": "train", "walking/walking_2": "train",
                   "running/running_2": "validation", "walking/walking_3": "test"}


def test_fairmotion_eval_windowing_and_other_lengths(layout, tmp_path):
    cfg = PrepareConfig(fps=25, src_len=50, tgt_len=10, eval_windowing="fairmotion")
    data = PreparedData(prepare([layout], tmp_path / "out", cfg, progress=False).out)
    assert data.fps == 25 and data.src_len == 50 and data.tgt_len == 10
    assert data.meta["eval_windowing"] == {"name": "fairmotion", "window": 180, "stride": 120}
    assert all(c["frames"] == 400 * 25 // 120 + 1 for c in data.clips)  # slerp to 0..(399/120) s
    assert len(data.windows("test")) == 0  # 84 frames < one 180-frame window
    src, tgt = WindowDataset(data, "train")[0]
    assert src.shape == (50, 114) and tgt.shape == (10, 114)


def test_not_a_prepared_folder(tmp_path):
    with pytest.raises(MotionpredError, match="not a prepared folder"):
        PreparedData(tmp_path)


# ----------------------------------------------------------------------------------------------
# the real CMU benchmark

def test_prepare_real_cmu_benchmark(cmu_expmap_dir, tmp_path):
    start = time.perf_counter()
    summary = prepare([cmu_expmap_dir], tmp_path / "cmu60", progress=False)
    seconds = time.perf_counter() - start
    data = PreparedData(summary.out)
    assert summary.skipped == [] and len(data.clips) == 96
    by_split = {s: [c for c in data.clips if c["split"] == s] for s in ds.SPLITS}
    assert len(by_split["train"]) == 64 and len(by_split["validation"]) == 8 and len(by_split["test"]) == 24
    assert "train/walking_extra/walking_52" in {c["name"] for c in by_split["validation"]}
    assert data.num_joints == 38 and data.fps == 60
    assert len(data.windows("test")) > 100 and len(data.windows("validation")) > 100
    json.dumps(data.meta)  # plain JSON types only
    assert seconds < 30, f"prepare took {seconds:.1f} s"  # the benchmark checks the 5 s target
    # every file of the release opens on a rest pose, and prepare drops it (cmu60)
    assert data.meta["rest_frames_dropped"] == 96 and all(c["first_frame"] == 1 for c in data.clips)


def test_the_rest_frame_is_dropped_and_can_be_kept(cmu_expmap_dir, tmp_path):
    from motionpred.formats import expmap

    src = tmp_path / "src"
    for split in ("train", "test"):
        (src / split / "walking").mkdir(parents=True)
    for name, split in (("walking_1", "train"), ("walking_2", "train"), ("walking_1", "test")):
        text = (cmu_expmap_dir / split / "walking" / f"{name}.txt").read_text()
        (src / split / "walking" / f"{name}.txt").write_text(text)
    rows = expmap.read(src / "train" / "walking" / "walking_1.txt").resample(60.0).rotations
    assert ds.is_rest_frame(rows) and not ds.is_rest_frame(rows[1:])
    cfg = PrepareConfig(src_len=20, tgt_len=10)
    dropped = PreparedData(prepare([src], tmp_path / "dropped", cfg, progress=False).out)
    kept = PreparedData(prepare([src], tmp_path / "kept", PrepareConfig(src_len=20, tgt_len=10, drop_rest_frame=False),
                                progress=False).out)
    assert [c["frames"] + 1 for c in dropped.clips] == [c["frames"] for c in kept.clips]
    assert dropped.meta["rest_frames_dropped"] == 3 and kept.meta["rest_frames_dropped"] == 0
    index = next(i for i, c in enumerate(dropped.clips) if c["name"] == "train/walking/walking_1")
    np.testing.assert_array_equal(dropped.clip_array(index)[0], rows[1].astype(np.float32))
    assert dropped.clips[index]["first_frame"] == 1
    # the jump out of the rest pose inflated the velocity spread the kinematic losses are built from
    std_kept = np.asarray(kept.kinematic_stats("aa", "velocity")["std"])
    std_dropped = np.asarray(dropped.kinematic_stats("aa", "velocity")["std"])
    moving = ~dropped.constant_channels
    assert np.median(std_kept[moving] / std_dropped[moving]) > 1.05


@pytest.mark.parametrize("first, second, rest", [
    (np.zeros((4, 3)), np.full((4, 3), 0.3), True),  # a T-pose opening a BVH
    (np.full((4, 3), 0.3), np.full((4, 3), 0.31), False),  # motion from the first frame
    (np.zeros((4, 3)), np.zeros((4, 3)), False),  # a clip that starts still
])
def test_is_rest_frame(first, second, rest):
    assert ds.is_rest_frame(np.stack([first, second, second])) is rest
    assert ds.is_rest_frame(first[None]) is False  # one frame: nothing to compare with


def test_balanced_epochs_draw_every_action_equally_often():
    """balance 1: each action's share of an epoch's draws is 1 / actions whatever its windows;
    balance 0 is a permutation; balance 0.5 lies between; the order depends on (seed, epoch) only."""
    actions = ["big"] * 900 + ["mid"] * 90 + ["small"] * 10
    assert ds.action_weights(actions, 0.0) is None
    plain = ds.epoch_order(len(actions), 3, 1)
    assert sorted(plain) == list(range(len(actions)))
    weights = ds.action_weights(actions, 1.0)
    assert weights.sum() == pytest.approx(1.0)
    labels = np.asarray(actions)
    for name in ("big", "mid", "small"):
        assert weights[labels == name].sum() == pytest.approx(1 / 3)
    draws = np.concatenate([ds.epoch_order(len(actions), 3, epoch, weights) for epoch in range(1, 41)])
    shares = {name: np.mean(labels[draws] == name) for name in ("big", "mid", "small")}
    assert all(abs(share - 1 / 3) < 0.02 for share in shares.values()), shares  # 40,000 draws
    half = ds.action_weights(actions, 0.5)
    roots = {name: np.sqrt(np.sum(labels == name)) for name in ("big", "mid", "small")}  # shares as n^(1 - a)
    for name, root in roots.items():
        assert half[labels == name].sum() == pytest.approx(root / sum(roots.values()))
    assert np.array_equal(ds.epoch_order(len(actions), 3, 2, weights), ds.epoch_order(len(actions), 3, 2, weights))
    assert not np.array_equal(ds.epoch_order(len(actions), 3, 2, weights), ds.epoch_order(len(actions), 3, 3, weights))

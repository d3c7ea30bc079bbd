"""Training augmentation: the left/right pairing of every protocol skeleton, mirroring and time
reversal of windows, and the config's checks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from motionpred import augment
from motionpred.config import Config
from motionpred.errors import MotionpredError
from motionpred.protocols import skeletons

PAIRS = {"CMU_NAMES": 15, "H36M_NAMES": 13, "AMASS_NAMES": 8}


@pytest.mark.parametrize("table", sorted(PAIRS))
def test_every_protocol_skeleton_pairs_its_sides(table):
    names = list(getattr(skeletons, table))
    perm = augment.mirror_permutation(names)
    assert np.array_equal(perm[perm], np.arange(len(names)))  # an involution
    pairs = [(names[i], names[j]) for i, j in enumerate(perm) if i < j]
    assert len(pairs) == PAIRS[table]
    for left, right in pairs:  # each pair is one left and one right joint of the same part
        sides = {left.lower()[0], right.lower()[0]}
        assert sides == {"l", "r"}, (left, right)


def test_central_joints_starting_with_l_or_r_stay():
    names = ["root", "lowerback", "lfemur", "rfemur", "head"]
    assert augment.mirror_permutation(names).tolist() == [0, 1, 3, 2, 4]


def test_a_side_joint_without_twin_is_named():
    with pytest.raises(MotionpredError, match="'LeftArm' has no twin 'RightArm'"):
        augment.mirror_permutation(["Hips", "LeftArm", "LeftLeg", "RightLeg"])
    with pytest.raises(MotionpredError, match="no left/right joint pairs"):
        augment.mirror_permutation(["a", "b"])


def _positions(batch=6, frames=9):
    """Random windows on a 5-joint skeleton (root, left/right hip, left/right hand); x lateral."""
    names = ["root", "lhip", "rhip", "lhand", "rhand"]
    mean = np.array([[0, 0, 0], [100, 0, 0], [-100, 0, 0], [300, 500, 0], [-300, 500, 0]], float)
    torch.manual_seed(0)
    window = torch.from_numpy(mean).float() + 10 * torch.randn(batch, frames, 5, 3)
    return names, mean, window


def test_mirror_swaps_twins_and_negates_the_lateral_axis():
    names, mean, window = _positions()
    aug = augment.Augmenter(["mirror"], positions=True, names=names, mean_positions=mean)
    assert aug.mirror_of.axis == 0
    rng = np.random.default_rng(3)
    picks = np.random.default_rng(3).random(len(window)) < 0.5
    assert 0 < picks.sum() < len(window)
    src, tgt = aug(window[:, :4].clone(), window[:, 4:].clone(), rng)
    out = torch.cat([src, tgt], 1)
    expected = window.clone()
    expected[picks] = window[picks][:, :, [0, 2, 1, 4, 3]] * torch.tensor([-1.0, 1.0, 1.0])
    torch.testing.assert_close(out, expected)
    # a mirrored body is still a body: joint distances are kept
    torch.testing.assert_close(torch.cdist(out[picks], out[picks]),
                               torch.cdist(window[picks][:, :, [0, 2, 1, 4, 3]],
                                           window[picks][:, :, [0, 2, 1, 4, 3]]))


def test_reverse_plays_the_whole_window_backwards():
    _, _, window = _positions()
    aug = augment.Augmenter(["reverse"], positions=False)
    picks = np.random.default_rng(5).random(len(window)) < 0.5
    src, tgt = aug(window[:, :4].clone(), window[:, 4:].clone(), np.random.default_rng(5))
    assert src.shape == (6, 4, 5, 3) and tgt.shape == (6, 5, 5, 3)
    out = torch.cat([src, tgt], 1)
    torch.testing.assert_close(out[picks], window[picks].flip(1))
    torch.testing.assert_close(out[~picks], window[~picks])


def test_reverse_of_a_model_reading_its_last_frames_leaves_the_unread_ones():
    """With observed = 2 of the 4 observed frames the window read is its last 2 + 5 frames: those
    are played backwards, the first 2 (padding the model never reads) stay where they are."""
    _, _, window = _positions()
    aug = augment.Augmenter(["reverse"], positions=False, observed=2)
    picks = np.random.default_rng(5).random(len(window)) < 0.5
    src, tgt = aug(window[:, :4].clone(), window[:, 4:].clone(), np.random.default_rng(5))
    out = torch.cat([src, tgt], 1)
    torch.testing.assert_close(out[picks][:, 2:], window[picks][:, 2:].flip(1))
    torch.testing.assert_close(out[:, :2], window[:, :2])
    torch.testing.assert_close(out[~picks], window[~picks])


def _moving(batch: int, frames: int, pad: np.ndarray | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Windows of joints moving at constant velocities (B, J, 3); `pad` (B,) leading frames of
    each that repeat its first real frame, as a window starting before its clip does."""
    torch.manual_seed(1)
    start, velocity = 100 * torch.randn(batch, 1, 5, 3, dtype=torch.float64), torch.randn(batch, 1, 5, 3, dtype=torch.float64)
    t = torch.arange(frames, dtype=torch.float64)[None, :, None, None]
    if pad is not None:
        t = (t - torch.from_numpy(pad)[:, None, None, None]).clamp(min=0)
    return start + t * velocity, velocity


def _speeds(out: torch.Tensor, velocity: torch.Tensor, read: int) -> np.ndarray:
    """Each window's speed factor over its last `read` frames; asserts it is one factor a window."""
    steps = out[:, -read:].diff(dim=1) / velocity  # (B, read - 1, J, 3): the factor at every step
    factor = steps.flatten(1)
    torch.testing.assert_close(factor, factor[:, :1].expand_as(factor))  # constant velocity kept
    return factor[:, 0].numpy()


@pytest.mark.parametrize("speed_max", [augment.SPEED_MAX, 1.5])
def test_speed_plays_the_read_frames_faster_or_slower_and_keeps_the_last(speed_max):
    """Half the windows of a model reading its last 10 of 30 observed frames + 10 predicted are
    played at factors in [1/speed_max, speed_max], both faster and slower and reaching near both
    ends, from the unread past; the last frame and the unread frames stay; the others are
    unchanged."""
    window, velocity = _moving(400, 40)
    aug = augment.Augmenter(["speed"], positions=True, observed=10, speed_max=speed_max)
    src, tgt = aug(window[:, :30].clone(), window[:, 30:].clone(), np.random.default_rng(4))
    out = torch.cat([src, tgt], 1)
    factors = _speeds(out, velocity, 20)
    picks = ~np.isclose(factors, 1.0)
    assert 150 < picks.sum() < 250  # half
    assert (factors >= 1 / speed_max - 1e-9).all() and (factors <= speed_max + 1e-9).all()
    near = speed_max ** 0.9  # the top and bottom tenth of the log range are drawn
    assert (factors[picks] > near).any() and (factors[picks] < 1 / near).any()
    assert np.log(factors[picks]).mean() == pytest.approx(0.0, abs=0.03)  # as many faster as slower
    torch.testing.assert_close(out[:, -1], window[:, -1])
    torch.testing.assert_close(out[:, :20], window[:, :20])
    torch.testing.assert_close(out[~picks], window[~picks])


def test_speed_never_reads_the_repeats_before_a_clip_starts():
    """Windows starting before their clip (their first frames repeat its first one) are sped up
    only as far as the clip's first frame: the frames read keep moving at one velocity."""
    pad = np.arange(0, 40, 2)  # 20 windows, up to 38 repeats of 40 frames
    window, velocity = _moving(len(pad), 40, pad)
    aug = augment.Augmenter(["speed"], positions=True, observed=10)
    for seed in range(5):
        src, tgt = aug(window[:, :30].clone(), window[:, 30:].clone(), np.random.default_rng(seed))
        out = torch.cat([src, tgt], 1)
        read = out[:, -20:]
        moving = pad <= 20  # the unchanged window reads no repeat: the augmented one may not either
        factors = _speeds(out[moving], velocity[moving], 20)
        reach = (39 - pad[moving]) / 19
        assert (factors <= np.maximum(reach, 1.0) + 1e-9).all()
        assert torch.equal(read[~moving, -1], window[~moving, -1])


def test_speed_of_a_model_reading_every_frame_only_slows_down():
    window, velocity = _moving(200, 20)
    aug = augment.Augmenter(["speed"], positions=True)
    src, tgt = aug(window[:, :10].clone(), window[:, 10:].clone(), np.random.default_rng(0))
    factors = _speeds(torch.cat([src, tgt], 1), velocity, 20)
    assert (factors <= 1 + 1e-9).all() and (factors < 0.9).any()


def test_speed_needs_positions_and_a_fastest_factor_above_one():
    with pytest.raises(MotionpredError, match="data.augment: speed needs the xyz representation"):
        augment.Augmenter(["speed"], positions=False)
    with pytest.raises(MotionpredError, match="data.speed_max: expected a finite number > 1, got 1"):
        augment.Augmenter(["speed"], positions=True, speed_max=1)


def test_no_augmentation_returns_the_batch_unchanged():
    _, _, window = _positions()
    aug = augment.Augmenter([], positions=False)
    assert not aug
    src, tgt = aug(window[:, :4], window[:, 4:], np.random.default_rng(0))
    assert src is not None and torch.equal(torch.cat([src, tgt], 1), window)


def test_config_checks_the_augmentations():
    cfg = Config()
    cfg.data.augment = "reverse"
    cfg.validate()
    cfg.data.augment = "reverse,flip"
    with pytest.raises(MotionpredError, match="data.augment: expected one of reverse, mirror, speed, got 'flip'"):
        cfg.validate()
    cfg.data.augment = "mirror"  # the default representation is axis-angle
    with pytest.raises(MotionpredError, match="data.augment: expected mirror only with data.representation=xyz"):
        cfg.validate()
    cfg.data.augment = "reverse,speed"
    with pytest.raises(MotionpredError, match="data.augment: expected speed only with data.representation=xyz"):
        cfg.validate()
    cfg.data.representation = "xyz"
    cfg.validate()
    cfg.data.speed_max = 0.8
    with pytest.raises(MotionpredError, match="data.speed_max: expected a finite number > 1, got 0.8"):
        cfg.validate()

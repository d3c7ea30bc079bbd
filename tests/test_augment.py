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
    with pytest.raises(MotionpredError, match="data.augment: expected one of reverse, mirror, got 'flip'"):
        cfg.validate()
    cfg.data.augment = "mirror"  # the default representation is axis-angle
    with pytest.raises(MotionpredError, match="data.augment: expected mirror only with data.representation=xyz"):
        cfg.validate()
    cfg.data.representation = "xyz"
    cfg.validate()

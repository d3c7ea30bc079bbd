"""What every model shares: the constructor contract and its bookkeeping."""

from __future__ import annotations

from typing import ClassVar

from torch import nn


class MotionModel(nn.Module):
    """An nn.Module mapping observed frames (B, src_len, D) to predicted frames (B, tgt_len, D),
    D = num_joints * joint_dim with each joint's features contiguous. Nothing here knows of
    training, losses, devices or normalisation.

    Subclasses set `config_type` (a dataclass of their hyper-parameters) and call
    ``super().__init__(num_joints, joint_dim, src_len, tgt_len, **hparams)``, which validates the
    hyper-parameters (an unknown one raises TypeError naming it) and stores ``self.config``.
    """

    config_type: ClassVar[type]
    teacher_forcing: ClassVar[bool] = False  # forward also takes (tgt, teacher_forcing_ratio)
    # forward also takes full=True, and then returns a list of whole trajectories (B, N + T, D),
    # N = `observed_frames`: the reconstruction of the N observed frames it reads, then the
    # prediction; one per stage (`stages`), the model's last
    reconstructs_observed: ClassVar[bool] = False

    def __init__(self, num_joints: int, joint_dim: int, src_len: int, tgt_len: int, **hparams):
        super().__init__()
        self.config = self.config_type(**hparams)
        self.num_joints, self.joint_dim = num_joints, joint_dim
        self.src_len, self.tgt_len = src_len, tgt_len
        self.features = num_joints * joint_dim  # D

    @property
    def stages(self) -> int:
        """How many trajectories forward(src, full=True) returns (1: the model's own)."""
        return 1

    @property
    def observed_frames(self) -> int:
        """How many of the last observed frames the output depends on (src_len unless a model
        reads fewer): a protocol whose windows depend on the input length (PGBIG's "all" rule)
        scores a model on the windows of the frames it reads."""
        return self.src_len

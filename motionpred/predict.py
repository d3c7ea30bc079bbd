"""Running a model on radians: encode, normalise, forward, de-normalise, decode; and predicting the
continuation of a user's own mocap file."""

from __future__ import annotations

import copy
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from motionpred import formats, machine, models, representations
from motionpred.augment import Mirror
from motionpred.checkpoint import load_checkpoint
from motionpred.errors import MotionpredError
from motionpred.motion import Motion
from motionpred.skeleton import Skeleton

log = logging.getLogger(__name__)


@dataclass
class Predictor:
    """A model with what it needs to map observed axis-angle frames to predicted ones."""

    model: torch.nn.Module
    representation: str
    normalizer: representations.Normalizer
    num_joints: int
    src_len: int
    tgt_len: int
    fps: float
    skeleton: Skeleton
    name: str = ""
    # set by `mirror_averaged`: the prediction is the mean of the window's and the mirrored window's
    mirror: Mirror | None = None

    def to(self, device: torch.device | str) -> "Predictor":
        self.model.to(device)
        self.normalizer.to(device)
        return self

    @property
    def core(self) -> torch.nn.Module:
        """The model itself, unwrapped from DistributedDataParallel when training wrapped it."""
        ddp = torch.nn.parallel.DistributedDataParallel
        return self.model.module if isinstance(self.model, ddp) else self.model

    @property
    def observed_frames(self) -> int:
        """The last observed frames the model reads (`MotionModel.observed_frames`)."""
        return int(getattr(self.core, "observed_frames", self.src_len))

    @property
    def device(self) -> torch.device:
        return self.normalizer.mean.device

    def encode(self, aa: torch.Tensor) -> torch.Tensor:
        """(B, S, J, 3) radians -> (B, S, D) normalised model input."""
        return self.normalizer.normalize(representations.encode(aa, self.representation))

    def decode(self, out: torch.Tensor) -> torch.Tensor:
        """(B, T, D) model output -> (B, T, D) de-normalised representation values."""
        return self.normalizer.denormalize(out)

    def forward_features(self, src_aa: torch.Tensor, tgt_aa: torch.Tensor | None = None,
                         teacher_forcing_ratio: float = 0.0, autocast_bf16: bool = False,
                         full: bool = False) -> torch.Tensor | list[torch.Tensor]:
        """(B, S, J, 3) radians -> (B, T, D) de-normalised predicted features (float32); with
        full, the whole trajectories (B, N + T, D) of every stage, the model's last: the observed
        frames it reads, reconstructed, then the prediction (a model with `reconstructs_observed`)."""
        kwargs = {}
        if getattr(self.core, "teacher_forcing", False) and tgt_aa is not None and teacher_forcing_ratio > 0:
            kwargs = {"tgt": self.encode(tgt_aa), "teacher_forcing_ratio": teacher_forcing_ratio}
        if self.mirror is not None:
            if full or kwargs:
                raise MotionpredError("a mirror-averaged predictor predicts; it does not train")
            batch = src_aa.shape[0]
            src_aa = torch.cat([src_aa, self.mirror(src_aa)])  # (2B, S, J, 3): the window, then its mirror image
        x = self.encode(src_aa)
        weights = next(self.model.parameters(), None)
        if weights is not None and weights.dtype != x.dtype:  # a model cast by `inference_copy`
            x = x.to(weights.dtype)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=autocast_bf16):
            if full:
                return [self.decode(y.float()) for y in self.model(x, full=True)]
            y = self.model(x, **kwargs)
        y = self.decode(y.float())  # (B, T, D), or (2B, T, D) mirror-averaged
        if self.mirror is not None:
            frames = y.shape[1]
            twin = self.mirror(y[batch:].reshape(batch, frames, self.num_joints, 3))  # mirrored back
            y = 0.5 * (y[:batch] + twin.reshape(batch, frames, -1))
        return y

    def mirror_averaged(self, joint_names: Sequence[str]) -> "Predictor":
        """A copy that predicts each window twice, as it is and mirrored left-right, and returns the mean
        of the first prediction and the mirror image of the second (test-time augmentation).

        Position (xyz) models only: a rotation does not mirror on every skeleton (`augment`).
        `joint_names` names the model's J joints in order; their twins and the lateral axis come
        from the names and the normaliser's mean positions, as for training's mirroring. Costs a
        second forward pass; the model and normaliser are shared with this predictor."""
        if self.representation != representations.POSITIONS:
            raise MotionpredError(f"{self.name or 'this model'}: mirror averaging needs a position (xyz) model, "
                                  f"not {self.representation}: a rotation does not mirror on every skeleton")
        if len(joint_names) != self.num_joints:
            raise MotionpredError(f"mirror averaging: {len(joint_names)} joint names for a model of "
                                  f"{self.num_joints} joints")
        mean = self.normalizer.mean.reshape(-1, 3).cpu().numpy()  # (J, 3)
        return replace(self, mirror=Mirror(list(joint_names), mean))

    def inference_copy(self, dtype: torch.dtype = torch.bfloat16) -> "Predictor":
        """A copy for prediction only, with the model's weights cast to `dtype` once.

        Unlike bf16 autocast, which casts the float32 weights again on every call, this keeps
        bf16 weights and activations throughout (normalisation stays float32): on CPUs with
        bf16 instructions it predicts faster than autocast or float32, at a small cost in
        accuracy (both measured in docs/benchmarks.md, "Prediction latency"). Not for training. The copy has
        its own normaliser, so moving it to another device leaves this predictor where it is.
        Where the device has no bf16 matrix products (`machine.native_bf16`) a bf16 copy is far
        slower than float32: it is made all the same, with a warning."""
        if dtype == torch.bfloat16 and not machine.native_bf16(self.device):
            log.warning("inference_copy: %s; this bf16 copy predicts far slower than the float32 model",
                        machine.bf16_fallback_reason(self.device))
        model = copy.deepcopy(self.model).to(dtype).eval()
        return replace(self, model=model, normalizer=copy.copy(self.normalizer))

    @torch.inference_mode()
    def predict_features(self, src_aa: torch.Tensor, autocast_bf16: bool = False) -> torch.Tensor:
        """(B, S, J, 3) radians -> (B, T, D) de-normalised predicted features, in eval mode."""
        was_training = self.model.training
        self.model.eval()
        try:
            return self.forward_features(src_aa.to(self.device, torch.float32), autocast_bf16=autocast_bf16)
        finally:
            self.model.train(was_training)

    @torch.inference_mode()
    def predict(self, src_aa: torch.Tensor, autocast_bf16: bool = False) -> torch.Tensor:
        """(B, S, J, 3) radians -> (B, T, J, 3) radians, in eval mode."""
        return representations.decode(self.predict_features(src_aa, autocast_bf16), self.representation,
                                      self.num_joints)

    @classmethod
    def from_checkpoint(cls, ckpt: dict | str | os.PathLike, device: str | torch.device = "cpu",
                        mirror_average: bool = False) -> "Predictor":
        """The model of a checkpoint (a path or the loaded dict); with `mirror_average`, `mirror_averaged`
        on the joints it predicts."""
        if not isinstance(ckpt, dict):
            ckpt = load_checkpoint(ckpt)
        m = ckpt["model"]
        model = models.build(m["name"], m["num_joints"], m["joint_dim"], m["src_len"], m["tgt_len"], **m["params"])
        model.load_state_dict(ckpt["state_dict"])
        norm = representations.Normalizer(ckpt["normalization"]["mean"], ckpt["normalization"]["std"])
        data = ckpt["data"]
        predictor = cls(model=model, representation=m["representation"], normalizer=norm, num_joints=m["num_joints"],
                        src_len=m["src_len"], tgt_len=m["tgt_len"], fps=float(data["fps"]),
                        skeleton=Skeleton.from_dict(data["skeleton"]), name=m["name"]).to(device)
        if not mirror_average:
            return predictor
        joints = m.get("xyz_joints") or range(m["num_joints"])  # a position model's own joints
        return predictor.mirror_averaged([predictor.skeleton.names[j] for j in joints])


def predict_file(predictor: Predictor, path: str | os.PathLike, out: str | os.PathLike,
                 input_format: str | None = None, include_input: bool = True) -> Motion:
    """Read a mocap file, predict the `tgt_len` frames after its last `src_len` (at the model's fps)
    and write the input followed by the prediction (or only the prediction) as .bvh or .npz.

    The root translation is held at its last observed value: the models predict rotations only."""
    if predictor.representation == representations.POSITIONS:
        raise MotionpredError(f"{predictor.name}: a position (xyz) model predicts joint positions, not the "
                              "rotations a mocap file holds; use a rotation model (--representation aa, ...)")
    motion = formats.load(path, format=input_format)
    if not motion.skeleton.same_structure(predictor.skeleton):
        raise MotionpredError(
            f"{path}: its skeleton ({motion.num_joints} joints: {', '.join(motion.skeleton.names[:4])}, ...) "
            f"is not the one the model was trained on ({predictor.num_joints} joints: "
            f"{', '.join(predictor.skeleton.names[:4])}, ...)")
    motion = motion.resample(predictor.fps)
    if motion.num_frames < predictor.src_len:
        raise MotionpredError(f"{path}: {motion.num_frames} frames at {predictor.fps:g} fps; the model "
                              f"needs the last {predictor.src_len}")
    src = torch.as_tensor(motion.rotations[-predictor.src_len:], dtype=torch.float32)[None]  # (1, S, J, 3)
    pred = predictor.predict(src)[0].double().cpu().numpy()  # (T, J, 3)
    trans = None
    if motion.root_translation is not None:
        trans = np.repeat(motion.root_translation[-1:], len(pred), axis=0)
    if include_input:
        rot = np.concatenate([motion.rotations, pred])
        trans = None if trans is None else np.concatenate([motion.root_translation, trans])
    else:
        rot = pred
    result = replace(motion, rotations=rot, root_translation=trans, source=str(out))
    formats.save(result, Path(out))
    return result

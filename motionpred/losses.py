"""Base losses and the paper's kinematic terms (deviation and outlier).

A loss is given as a spec string, e.g. ``mse``, ``mse+outlier:vel=0.1,acc=0.1`` or
``l1+deviation:vel=0.1,k=1.5+outlier:acc=0.05,kin=rot``, or a preset name (``PRESETS``: the
paper's settings, ``paper-outlier`` ...). Base losses: ``mse``, ``l1``, ``smooth_l1`` (on the
model's de-normalised output, i.e. radians for axis-angle; ``mse:space=zscore`` on its z-scored
output, as the paper's code), ``geodesic`` (mean rotation angle between predicted and true joint
rotations, Gui et al. 2018) and ``mpjpe``. Two base options fit more than the prediction, for a
model that outputs it (the gcn): ``observed=W`` its reconstruction of the observed frames it
reads (LTD, PGBIG), ``stages=W`` the outputs of its early stages against PGBIG's smoothed
targets (`smoothed`). ``ramp=R`` weighs the predicted frames on a line from the first to the
last, the last R times the first (`frame_weights`).

Kinematic terms act on the predicted axis-angle in radians, with statistics of the training split
in the same units (the paper's code compared normalised outputs with radian statistics; this
compares like with like). Velocity and acceleration come from `motionpred.kinematics`:
``kin=aa`` finite differences of axis-angle, values beyond ``max_delta`` (4) left out, as the
paper; ``kin=rot`` the angular velocity of relative rotations (no wrap at pi). With ``jump=1``
(the default) the sequence includes the last observed frame(s), so the jump into the first
predicted frame is penalised too; ``jump=0`` looks only inside the prediction, as the paper's code.

- outlier: ``w * mean(relu(v - hi)^2 + relu(lo - v)^2)`` with lo/hi the ``lo``/``hi`` percentiles
  (default 1 and 99) per joint and axis. The paper's code puts its factor f inside the square,
  ``((max(v, hi) - hi) * f)^2``, so its f equals ``w = f^2`` here: the paper's best run (0.1, 0.1)
  is ``vel=0.01,acc=0.01``. Values left out by the 4 rad rule contribute zero, as the paper's
  code sets them to zero (the two agree whenever 0 lies inside [lo, hi]).
- match: ``w * mean_joints(||v_pred - v_true||_2)``: the prediction's velocity (``vel``) or
  acceleration (``acc``) against the ground truth's, per joint (siMLPe's velocity loss with
  ``mpjpe+match:vel=1``); no statistics. The base ``mpjpe`` is the mean per-joint Euclidean
  distance (siMLPe's position loss), for "xyz" (mm) or any 3-value representation.
- deviation: ``w * mean(relu(|v - mean| / std - k))``. ``k=0`` is the paper's code
  (``mean(|(v - mean) / std| * f)``, factor outside, so w = f); ``k=1.5`` its text (only values
  beyond mean +- 1.5 std are penalised).

Every kinematic term (outlier, deviation, match) leaves out the joint axes that do not move in
the training split (``constant``: representations.constant_dims, the normaliser's rule): their
velocity std is ~1e-6, so a prediction 1e-5 rad off the constant would otherwise score as a
large deviation. Left-out values contribute zero, as values beyond ``max_delta`` do.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np
import torch
import torch.nn.functional as F

from motionpred import kinematics, representations, rotations
from motionpred.errors import MotionpredError

BASE_LOSSES = ("mse", "l1", "smooth_l1", "geodesic", "mpjpe")
# where the mse / l1 / smooth_l1 base loss compares: the representation's values (radians, mm:
# motionpred's default) or the model's z-scored output (the paper's code: MSE on z-scores)
BASE_SPACES = ("values", "zscore")
# The paper's settings by name (NOTES.md: its code's formulas; its Table 2 factors f = 0.1, the
# outlier factor inside the square, so weight f^2 = 0.01; differences only inside the prediction;
# MSE on the z-scored output). Their kinematic terms compare radians with radian statistics, as
# motionpred's do: the paper's code applied them to z-scored outputs, a unit mismatch not copied.
PRESETS = {
    "paper-mse": "mse:space=zscore",
    "paper-deviation": "mse:space=zscore+deviation:vel=0.1,jump=0",  # seq2seq + deviation, f = 0.1
    "paper-outlier": "mse:space=zscore+outlier:vel=0.01,jump=0",  # seq2seq + outlier, f = 0.1
    "paper-outlier-acc": "mse:space=zscore+outlier:vel=0.01,acc=0.01,jump=0",  # attention, f = (0.1, 0.1)
}
TERMS = ("outlier", "deviation", "match")
QUANTITIES = {"vel": "velocity", "acc": "acceleration"}


@dataclass
class TermConfig:
    vel: float = 0.0  # weight of the velocity penalty (0: off)
    acc: float = 0.0  # weight of the acceleration penalty (0: off)
    kin: str = "aa"  # kinematics: "aa" (axis-angle differences, the paper's) or "rot" (relative rotations)
    lo: float = 1.0  # outlier: lower percentile bound
    hi: float = 99.0  # outlier: upper percentile bound
    k: float = 0.0  # deviation: free band in std units (0 = paper's code, 1.5 = paper's text)
    jump: bool = True  # include the transition from the last observed frame into the prediction
    max_delta: float = kinematics.PAPER_MAX_DELTA  # aa: |difference| above this is a +-pi wrap, left out


@dataclass
class LossConfig:
    base: str = "mse"  # mse | l1 | smooth_l1 | geodesic | mpjpe
    space: str = "values"  # mse/l1/smooth_l1 on the "values" (radians, mm) or on the "zscore"d output
    outlier: TermConfig | None = None  # the paper's percentile-bound term
    deviation: TermConfig | None = None  # the paper's mean/std term
    match: TermConfig | None = None  # velocity/acceleration against the ground truth's (siMLPe's velocity loss)
    # weight of the base loss on the model's reconstruction of the observed frames it reads, added
    # to the base loss on the prediction (LTD and PGBIG fit both; LTD's equal weight per frame is
    # N / T = 0.4 for 10 -> 25); only for models that return one (`reconstructs_observed`: the gcn)
    observed: float = 0.0
    # weight of the base loss on each early stage of a model that predicts in S stages (the gcn's
    # `stages`), on the whole trajectory (observed frames and prediction) against PGBIG's smoothed
    # target: stage s of S - 1 against the truth smoothed S - s times (`smoothed`); PGBIG: 1
    stages: float = 0.0
    # weight of the last predicted frame in the base loss on the prediction relative to the first,
    # the frames between on a line, scaled to a mean of 1 (1: every frame alike, as every published
    # recipe); above 1 weighs the last frames more (3 on the cmu-li recipe: worse at every horizon)
    ramp: float = 1.0


_BASE_NUMBERS = ("observed", "stages", "ramp")  # the base's numeric options, beside space


def parse_loss(spec: str) -> LossConfig:
    """``mse+outlier:vel=0.1,acc=0.1`` -> LossConfig. Unknown names and keys raise, listing the known."""
    spec = PRESETS.get(spec.strip(), spec)
    parts = [p.strip() for p in spec.split("+") if p.strip()]
    if not parts:
        raise MotionpredError("empty loss spec; e.g. 'mse' or 'mse+outlier:vel=0.1,acc=0.1'")
    base, _, base_args = parts[0].partition(":")
    if base not in BASE_LOSSES:
        raise MotionpredError(f"unknown base loss {base!r} in {spec!r}; known: {', '.join(BASE_LOSSES)} "
                              f"(or a preset: {', '.join(PRESETS)})")
    cfg = LossConfig(base=base)
    for item in filter(None, (a.strip() for a in base_args.split(","))):
        key, eq, value = (x.strip() for x in item.partition("="))
        if key not in ("space",) + _BASE_NUMBERS or not eq:
            raise MotionpredError(f"base loss {base!r}: expected space=values, space=zscore, observed=WEIGHT, "
                                  f"stages=WEIGHT or ramp=RATIO, got {item!r}")
        if key in _BASE_NUMBERS:
            try:
                weight = float(value)
            except ValueError:
                raise MotionpredError(f"base loss {base!r}: {key} must be a number, got {value!r}") from None
            if not (weight > 0 if key == "ramp" else weight >= 0) or not np.isfinite(weight):
                raise MotionpredError(f"base loss {base!r}: {key} must be {'> 0' if key == 'ramp' else '>= 0'}, "
                                      f"got {value!r}")
            setattr(cfg, key, weight)
            continue
        if value not in BASE_SPACES:
            raise MotionpredError(f"base loss {base!r}: space must be one of {', '.join(BASE_SPACES)}, "
                                  f"got {value!r}")
        cfg.space = value
    for part in parts[1:]:
        name, _, args = part.partition(":")
        if name not in TERMS:
            raise MotionpredError(f"unknown loss term {name!r} in {spec!r}; known: {', '.join(TERMS)}")
        term = TermConfig()
        for item in filter(None, (a.strip() for a in args.split(","))):
            key, eq, value = item.partition("=")
            if not eq:
                raise MotionpredError(f"loss term {name!r}: expected key=value, got {item!r}")
            term = set_term_value(term, key.strip(), value.strip(), where=f"loss term {name!r}")
        setattr(cfg, name, term)
    return cfg


def set_term_value(term: TermConfig, key: str, value, where: str = "loss term") -> TermConfig:
    known = {f.name: f.type for f in fields(TermConfig)}
    if key not in known:
        raise MotionpredError(f"{where}: unknown key {key!r}; known: {', '.join(known)}")
    try:
        if key == "kin":
            parsed = str(value)
            if parsed not in kinematics.KINDS:
                raise ValueError(f"kin must be one of {kinematics.KINDS}")
        elif key == "jump":
            if isinstance(value, bool):
                parsed = value
            elif str(value).lower() in ("1", "true", "yes", "on", "0", "false", "no", "off"):
                parsed = str(value).lower() in ("1", "true", "yes", "on")
            else:
                raise ValueError("jump is 0 or 1")
        else:
            parsed = float(value)
    except ValueError as err:
        raise MotionpredError(f"{where}: bad value {value!r} for {key!r} ({err})") from None
    return replace(term, **{key: parsed})


def smoothed(trajectory: torch.Tensor, observed: int) -> torch.Tensor:
    """PGBIG's smoothed target: (B, N + T, D) with each predicted frame t replaced by the mean of
    the predicted frames up to it (N .. t); the N observed frames unchanged."""
    future = trajectory[:, observed:]
    counts = torch.arange(1, future.shape[1] + 1, device=future.device, dtype=future.dtype)
    return torch.cat([trajectory[:, :observed], future.cumsum(dim=1) / counts[:, None]], dim=1)


def frame_weights(frames: int, ramp: float) -> torch.Tensor:
    """(frames,) weights on a line from the first frame's to the last's, `ramp` times the first,
    scaled to a mean of 1 (so the loss keeps its scale and units)."""
    weights = torch.linspace(1.0, ramp, frames) if frames > 1 else torch.ones(1)
    return weights / weights.mean()


def loss_spec(cfg: LossConfig) -> str:
    """The spec string of a LossConfig (its inverse), showing only non-default keys."""
    args = ([] if cfg.space == "values" else [f"space={cfg.space}"]) + \
        [f"{key}={_fmt(float(getattr(cfg, key)))}" for key in _BASE_NUMBERS
         if getattr(cfg, key) != getattr(LossConfig, key)]
    out = [f"{cfg.base}:{','.join(args)}" if args else cfg.base]
    default = TermConfig()
    for name in TERMS:
        term = getattr(cfg, name)
        if term is None:
            continue
        items = [f"{f.name}={_fmt(getattr(term, f.name))}" for f in fields(TermConfig)
                 if getattr(term, f.name) != getattr(default, f.name)]
        out.append(f"{name}:{','.join(items)}" if items else name)
    return "+".join(out)


def _fmt(value) -> str:
    return str(int(value)) if isinstance(value, bool) else f"{value:g}" if isinstance(value, float) else str(value)


def term_bounds(stats: dict, term: TermConfig, quantity: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(lo, hi) percentile bounds (J, 3) from a prepared folder's statistics (101 percentiles)."""
    pct = torch.as_tensor(stats[term.kin][quantity]["percentiles"], dtype=torch.float32)  # (101, J, 3)
    for p in (term.lo, term.hi):
        if not 0 <= p <= 100:
            raise MotionpredError(f"percentile {p} outside 0..100")
    return _interp_percentile(pct, term.lo), _interp_percentile(pct, term.hi)


def _interp_percentile(pct: torch.Tensor, p: float) -> torch.Tensor:
    lower = int(p)
    upper = min(lower + 1, pct.shape[0] - 1)
    frac = p - lower
    return pct[lower] * (1 - frac) + pct[upper] * frac


def _kinematic_sequence(pred_aa: torch.Tensor, src_aa: torch.Tensor, order: int, jump: bool) -> torch.Tensor:
    """The frames whose differences of the given order are penalised: with jump, the last `order`
    observed frames are prepended so the transition counts. (B, T, J, 3) -> (B, T + order?, J, 3)"""
    if jump:
        return torch.cat([src_aa[:, -order:], pred_aa], dim=1)
    return pred_aa


def kinematic_quantity(pred_aa: torch.Tensor, src_aa: torch.Tensor, term: TermConfig, quantity: str
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """Velocity or acceleration of the prediction (B, T', J, 3) and the mask of values that count."""
    order = 1 if quantity == "velocity" else 2
    seq = _kinematic_sequence(pred_aa, src_aa, order, term.jump)
    fn = kinematics.velocity if quantity == "velocity" else kinematics.acceleration
    return fn(seq, term.kin, term.max_delta)


def _position_term(term: TermConfig, name: str) -> TermConfig:
    """A term of a position model: kinematics "xyz" (the only kind positions have)."""
    if term.kin not in ("aa", kinematics.POSITION_KINEMATICS):
        raise MotionpredError(f"loss term {name!r}: kin={term.kin} is for rotations; the xyz representation "
                              "uses position kinematics (leave kin unset)")
    return replace(term, kin=kinematics.POSITION_KINEMATICS)


def _joint_distances(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Euclidean distance per 3-value joint: (..., J*3) pairs -> (..., J)."""
    return (a - b).reshape(a.shape[:-1] + (-1, 3)).norm(dim=-1)


class MotionLoss(torch.nn.Module):
    """Total loss = base + kinematic terms. Inputs in radians (mm for "xyz"); returns (total, {name: value}).

    For the "xyz" representation the kinematic terms use position kinematics ("xyz": finite
    differences) with `kinematic_stats` of positions; ``kin`` must be left at its default.

    constant: (J, 3) bool, the joint axes the kinematic terms leave out (PreparedData.constant_channels
    for rotations); None leaves out none. scale: (D,) the normaliser's std, by which the base loss
    divides the differences when ``cfg.space == "zscore"`` (required then)."""

    def __init__(self, cfg: LossConfig, kinematic_stats: dict, representation: str, num_joints: int,
                 constant: np.ndarray | torch.Tensor | None = None, scale: np.ndarray | torch.Tensor | None = None):
        super().__init__()
        if cfg.space not in BASE_SPACES:
            raise MotionpredError(f"loss space must be one of {', '.join(BASE_SPACES)}, got {cfg.space!r}")
        if cfg.space == "zscore":
            if cfg.base not in ("mse", "l1", "smooth_l1"):
                raise MotionpredError(f"loss {cfg.base}: space=zscore is for mse, l1 and smooth_l1")
            if scale is None:
                raise MotionpredError("loss space=zscore needs the normaliser's std (scale)")
            self.register_buffer("inv_scale", 1.0 / torch.as_tensor(np.asarray(scale), dtype=torch.float32))
        else:
            self.inv_scale = None
        moving = torch.ones(num_joints, 3) if constant is None else \
            1.0 - torch.as_tensor(np.asarray(constant), dtype=torch.float32)
        if moving.shape != (num_joints, 3):
            raise MotionpredError(f"constant channels: expected shape ({num_joints}, 3), got {tuple(moving.shape)}")
        self.register_buffer("moving", moving)  # (J, 3): 1 where the kinematic terms count
        if representation == representations.POSITIONS:
            cfg = replace(cfg, **{name: _position_term(getattr(cfg, name), name) for name in TERMS
                                  if getattr(cfg, name) is not None})
        if cfg.base == "mpjpe" and representations.joint_dim(representation) != 3:
            raise MotionpredError(f"loss mpjpe needs 3 values per joint (xyz or aa), not {representation!r}")
        self.cfg = cfg
        self.representation = representation
        self.num_joints = num_joints
        self.terms: list[tuple[str, str, float, TermConfig]] = []  # (term, quantity, weight, config)
        for name in TERMS:
            term = getattr(cfg, name)
            if term is None:
                continue
            for short, quantity in QUANTITIES.items():
                weight = getattr(term, short)
                if weight == 0:
                    continue
                key = f"{name}.{term.kin}.{quantity}"
                if name == "match":
                    pass  # compares with the ground truth: no statistics
                elif name == "outlier":
                    lo, hi = term_bounds(kinematic_stats, term, quantity)
                    self.register_buffer(f"{key}.lo".replace(".", "_"), lo)
                    self.register_buffer(f"{key}.hi".replace(".", "_"), hi)
                else:
                    s = kinematic_stats[term.kin][quantity]
                    self.register_buffer(f"{key}.mean".replace(".", "_"), torch.as_tensor(s["mean"], dtype=torch.float32))
                    self.register_buffer(f"{key}.std".replace(".", "_"), torch.as_tensor(s["std"], dtype=torch.float32))
                self.terms.append((name, quantity, weight, term))

    def _buf(self, name: str, term: TermConfig, quantity: str, what: str) -> torch.Tensor:
        return getattr(self, f"{name}_{term.kin}_{quantity}_{what}")

    def base_loss(self, pred_feats: torch.Tensor, tgt_feats: torch.Tensor, ramp: float = 1.0) -> torch.Tensor:
        """The base loss of (B, T, D) values; each frame weighted by `frame_weights` when ramp != 1."""
        base = self.cfg.base
        if self.inv_scale is not None:  # z-scores: (x - mean) / std, whose differences are these
            pred_feats, tgt_feats = pred_feats * self.inv_scale, tgt_feats * self.inv_scale
        if ramp != 1.0:
            per_frame = self._elementwise(pred_feats, tgt_feats).flatten(2).mean(dim=(0, 2))  # (T,)
            return (per_frame * frame_weights(per_frame.shape[0], ramp).to(per_frame)).mean()
        if base == "mse":
            return F.mse_loss(pred_feats, tgt_feats)
        if base == "l1":
            return F.l1_loss(pred_feats, tgt_feats)
        if base == "smooth_l1":
            return F.smooth_l1_loss(pred_feats, tgt_feats)
        if base == "mpjpe":
            return _joint_distances(pred_feats, tgt_feats).mean()
        return self._elementwise(pred_feats, tgt_feats).mean()

    def _elementwise(self, pred_feats: torch.Tensor, tgt_feats: torch.Tensor) -> torch.Tensor:
        """The base loss before its mean: (B, T, ...) per value, joint or rotation."""
        base = self.cfg.base
        if base in ("mse", "l1", "smooth_l1"):
            reduce = {"mse": F.mse_loss, "l1": F.l1_loss, "smooth_l1": F.smooth_l1_loss}[base]
            return reduce(pred_feats, tgt_feats, reduction="none")
        if base == "mpjpe":
            return _joint_distances(pred_feats, tgt_feats)
        pred_r = representations.decode_rotmat(pred_feats, self.representation, self.num_joints)
        tgt_r = representations.decode_rotmat(tgt_feats, self.representation, self.num_joints)
        return rotations.geodesic_angle(pred_r, tgt_r)

    def forward(self, pred_feats: torch.Tensor, tgt_feats: torch.Tensor, src_feats: torch.Tensor,
                recon_feats: torch.Tensor | None = None, stage_feats: list[torch.Tensor] | None = None,
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """pred_feats, tgt_feats (B, T, D), src_feats (B, S, D): de-normalised representation values;
        recon_feats (B, N, D): the model's reconstruction of the last N observed frames, fitted with
        weight ``cfg.observed``; stage_feats: the whole trajectories (B, N + T, D) of its early
        stages, first to last, fitted with weight ``cfg.stages`` (each given exactly when its
        weight is not 0)."""
        parts = {self.cfg.base: self.base_loss(pred_feats, tgt_feats, self.cfg.ramp)}
        if recon_feats is not None:
            parts["observed"] = self.cfg.observed * self.base_loss(
                recon_feats, src_feats[:, src_feats.shape[1] - recon_feats.shape[1]:])
        if stage_feats:
            observed = stage_feats[0].shape[1] - tgt_feats.shape[1]
            target = torch.cat([src_feats[:, src_feats.shape[1] - observed:], tgt_feats], dim=1)
            total = pred_feats.new_zeros(())
            for s in range(len(stage_feats), 0, -1):  # the last early stage's target smoothed once
                target = smoothed(target, observed)
                total = total + self.base_loss(stage_feats[s - 1], target)
            parts["stages"] = self.cfg.stages * total
        if self.terms:
            pred_aa = representations.decode(pred_feats, self.representation, self.num_joints)  # (B, T, J, 3)
            src_aa = representations.decode(src_feats[:, -2:], self.representation, self.num_joints)
            for name, quantity, weight, term in self.terms:
                values, mask = kinematic_quantity(pred_aa, src_aa, term, quantity)
                mask = mask * self.moving  # (B, T', J, 3): constant joint axes left out
                if name == "match":
                    tgt_aa = representations.decode(tgt_feats, self.representation, self.num_joints)
                    true, _ = kinematic_quantity(tgt_aa, src_aa, term, quantity)
                    parts[f"{name}.{quantity}"] = weight * ((values - true) * mask).norm(dim=-1).mean()
                    continue
                if name == "outlier":
                    lo = self._buf(name, term, quantity, "lo")
                    hi = self._buf(name, term, quantity, "hi")
                    penalty = F.relu(values - hi) ** 2 + F.relu(lo - values) ** 2
                else:
                    mean = self._buf(name, term, quantity, "mean")
                    std = self._buf(name, term, quantity, "std")
                    usable = std > 0  # a moving channel always has some spread; guard the division
                    z = (values - mean).abs() / torch.where(usable, std, torch.ones_like(std))
                    penalty = F.relu(z - term.k) * usable
                parts[f"{name}.{quantity}"] = weight * (penalty * mask).mean()
        total = torch.stack(list(parts.values())).sum()
        return total, parts

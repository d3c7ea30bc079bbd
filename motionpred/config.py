"""The training configuration: nested dataclasses, a config file, and `--set a.b=c` overrides.

Every value is used somewhere; an unknown key raises, listing the known ones. Model
hyper-parameters live in `model.params` and are checked against the chosen model's own Config
dataclass, so `--set model.hidden=128` works for any model that has a `hidden` field.

A configuration is built once (`load_config`, `Config.from_dict`) and checked once at the end of
building (`Config.validate`): every value's type and range, the model's hyper-parameters against
its Config dataclass. A bad value raises MotionpredError naming the key (``config optim.lr``) or
the command-line flag that set it (``--lr``), what was expected and what was found.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch

from motionpred import augment, kinematics, losses, models, representations
from motionpred.augment import SPEED_MAX
from motionpred.errors import MotionpredError

OPTIMIZERS = ("adam", "adamw", "sgd", "noam")
# lr over training: "constant" (noam has its own warm-up schedule) or "cosine" from lr down to
# min_lr over the run (its epochs, or its time budget when that ends it first; siMLPe's)
SCHEDULES = ("constant", "cosine")
# torch device types that training and prediction can run on ("auto" picks cuda when present)
DEVICE_TYPES = ("cpu", "cuda", "mps")
# numpy's default_rng takes any non-negative seed, torch.manual_seed at most 2**64 - 1
MAX_SEED = 2 ** 64 - 1


@dataclass
class DataConfig:
    path: str = ""  # the prepared folder
    representation: str = "aa"  # aa | rotmat | quat | 6d | xyz (positions of a protocol folder): what the model sees
    train_stride: int = 1  # training windows start every this many frames
    train_fraction: float = 1.0  # random subsample of training windows (the paper used 0.75 for attention)
    augment: str = ""  # comma-separated: reverse (time), mirror (left-right; xyz only), speed (x1/m..m; xyz
    #                    only); each on half the windows
    speed_max: float = SPEED_MAX  # m: the speed augmentation's fastest factor, its slowest 1/m
    # a: each epoch draws its windows with replacement, a window weighted 1 / (its action's training
    # windows)^a: 1 = every action equally often, as the per-action mean of the tables weighs them;
    # 0 = every window once, in a random order
    balance: float = 0.0

    def augment_kinds(self) -> list[str]:
        return [k.strip() for k in self.augment.split(",") if k.strip()] if isinstance(self.augment, str) else []


@dataclass
class ModelConfig:
    name: str = "st_attention"  # a name from the model registry
    params: dict = field(default_factory=dict)  # hyper-parameters of that model (its Config fields)


@dataclass
class OptimConfig:
    name: str = "adam"  # adam | adamw | sgd | noam
    lr: float = 1e-3  # learning rate; for noam the peak reached at the end of warm-up
    weight_decay: float = 0.0  # L2 (adam, sgd) or decoupled (adamw) weight decay
    momentum: float = 0.9  # sgd only
    warmup: int = 4000  # noam: linear warm-up steps, then lr * sqrt(warmup / step)
    grad_clip: float = 1.0  # max gradient norm, applied before the step (0: off)
    schedule: str = "constant"  # constant | cosine (lr -> min_lr over the run)
    min_lr: float = 0.0  # cosine: the lr at the end of the run
    ema: float = 0.0  # decay of an exponential moving average of the weights per step (0: off); validated and saved
    swa: float = 0.0  # equal-weight average of the weights after every step of the run's last share (0.1: its last
    #                   tenth, by steps or --max-minutes as the cosine lr; 0: off); validated and saved once it starts


@dataclass
class TrainConfig:
    epochs: int = 40  # passes over the training windows
    batch_size: int = 128
    max_minutes: float | None = None  # wall-clock budget; training stops cleanly when it is spent
    seed: int = 0  # same seed, same data, same machine: same numbers
    device: str = "auto"  # auto (cuda when present) | cpu | cuda
    bf16: bool = False  # bfloat16 autocast for the forward pass where the hardware has bf16 products
    patience: int = 10  # early stopping: epochs without a better validation MAE
    teacher_forcing_until: float = 0.5  # seq2seq: teacher forcing decays linearly to 0 at this share of training
    threads: int = 0  # torch intra-op threads (0: torch's default)
    tensorboard: bool = True  # write TensorBoard events when tensorboard is installed
    eval_batch_size: int = 256
    workers: int = 0  # DataLoader processes gathering batches (0: in the training process; on a GPU, 4 or so)
    # position (xyz) models: validate, and choose best.pt, on mirror-averaged predictions, as
    # `evaluate --mirror-average` scores them (a model trained with data.augment=mirror)
    validate_mirror_averaged: bool = False


@dataclass
class Config:
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: losses.LossConfig = field(default_factory=losses.LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict, validate: bool = True) -> "Config":
        cfg = cls()
        _merge(cfg, d, "")
        return cfg.validate() if validate else cfg

    def validate(self, labels: Mapping[str, str | None] | None = None) -> "Config":
        """Check every value's type and range; MotionpredError names the first bad one. Returns self.

        labels: how the user gave a key, e.g. {"optim.lr": "--lr"}; a label covers the keys below
        it ({"loss": "--loss"} names loss.outlier.vel "--loss outlier.vel"); None or a key not
        covered reads "config KEY"."""
        check = _Checks(labels or {})
        check.types(self, "")
        d, o, t = self.data, self.optim, self.train
        check.choice("data.representation", d.representation, tuple(representations.JOINT_DIM))
        check.integer("data.train_stride", d.train_stride, at_least=1)
        check.number("data.train_fraction", d.train_fraction, above=0, at_most=1)
        check.number("data.speed_max", d.speed_max, above=1)
        check.number("data.balance", d.balance, at_least=0, at_most=1)
        for kind in d.augment_kinds():
            check.choice("data.augment", kind, augment.AUGMENTATIONS)
            if kind in augment.POSITION_AUGMENTATIONS and d.representation != representations.POSITIONS:
                check.fail("data.augment", f"{kind} only with data.representation={representations.POSITIONS} "
                           "(joint rotations do not mirror on every skeleton, nor interpolate channel by channel)",
                           d.augment)
        _check_model(self.model, check)
        check.choice("loss.base", self.loss.base, losses.BASE_LOSSES)
        check.choice("loss.space", self.loss.space, losses.BASE_SPACES)
        check.number("loss.observed", self.loss.observed, at_least=0)
        check.number("loss.stages", self.loss.stages, at_least=0)
        check.number("loss.ramp", self.loss.ramp, above=0)
        _check_model_outputs(self.model, self.loss, check)
        if self.loss.space == "zscore" and self.loss.base not in ("mse", "l1", "smooth_l1"):
            check.fail("loss.space", "values for the geodesic and mpjpe losses (zscore is for mse, l1, smooth_l1)",
                       self.loss.space)
        for name in losses.TERMS:
            term = getattr(self.loss, name)
            if term is None:
                continue
            key = f"loss.{name}"
            for weight in losses.QUANTITIES:
                check.number(f"{key}.{weight}", getattr(term, weight), at_least=0)
            check.choice(f"{key}.kin", term.kin, kinematics.KINDS)
            check.number(f"{key}.lo", term.lo, at_least=0, at_most=100)
            check.number(f"{key}.hi", term.hi, at_least=0, at_most=100)
            if term.hi < term.lo:
                check.fail(f"{key}.hi", f"a percentile >= lo ({_bound(term.lo)})", term.hi)
            check.number(f"{key}.k", term.k, at_least=0)
            check.number(f"{key}.max_delta", term.max_delta, above=0)
        check.choice("optim.name", o.name, OPTIMIZERS)
        check.number("optim.lr", o.lr, above=0)
        check.number("optim.weight_decay", o.weight_decay, at_least=0)
        check.number("optim.momentum", o.momentum, at_least=0, below=1)
        check.integer("optim.warmup", o.warmup, at_least=1)
        check.number("optim.grad_clip", o.grad_clip, at_least=0)
        check.choice("optim.schedule", o.schedule, SCHEDULES)
        check.number("optim.min_lr", o.min_lr, at_least=0)
        check.number("optim.ema", o.ema, at_least=0, below=1)
        check.number("optim.swa", o.swa, at_least=0, at_most=1)
        if o.swa > 0 and o.ema > 0:
            check.fail("optim.swa", "0 with optim.ema (one average of the weights at a time)", o.swa)
        if o.schedule == "cosine" and o.name == "noam":
            check.fail("optim.schedule", "constant with noam (noam has its own schedule)", o.schedule)
        check.integer("train.epochs", t.epochs, at_least=1)
        check.integer("train.batch_size", t.batch_size, at_least=1)
        check.integer("train.workers", t.workers, at_least=0)
        if t.max_minutes is not None:
            check.number("train.max_minutes", t.max_minutes, above=0)
        check.integer("train.seed", t.seed, at_least=0, at_most=MAX_SEED)
        check.device("train.device", t.device)
        check.integer("train.patience", t.patience, at_least=1)
        check.number("train.teacher_forcing_until", t.teacher_forcing_until, at_least=0, at_most=1)
        check.integer("train.threads", t.threads, at_least=0)
        check.integer("train.eval_batch_size", t.eval_batch_size, at_least=1)
        if t.validate_mirror_averaged and d.representation != representations.POSITIONS:
            check.fail("train.validate_mirror_averaged", f"false with data.representation={d.representation} "
                       f"(mirror averaging needs a position model, {representations.POSITIONS})",
                       t.validate_mirror_averaged)
        return self


def _show(value: Any) -> str:
    """A found value as the user would write it: nan, inf, 'text', [1]."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    return repr(value)


def _bound(value: float) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


class _Checks:
    """Type and range checks whose errors name a key as the user gave it."""

    def __init__(self, labels: Mapping[str, str | None]):
        self.labels = labels

    def label(self, key: str) -> str:
        parts = key.split(".")
        for n in range(len(parts), 0, -1):
            prefix = ".".join(parts[:n])
            if prefix in self.labels:
                flag = self.labels[prefix]
                if flag is None:
                    break
                rest = ".".join(parts[n:])
                return f"{flag} {rest}" if rest else flag
        return f"config {key}"

    def fail(self, key: str, expected: str, value: Any) -> None:
        raise MotionpredError(f"{self.label(key)}: expected {expected}, got {_show(value)}")

    def types(self, obj: Any, prefix: str) -> None:
        """Every field of a config dataclass (and of its nested ones) against its annotation."""
        for f in fields(obj):
            value = getattr(obj, f.name)
            if is_dataclass(value):
                self.types(value, f"{prefix}{f.name}.")
            elif value is not None or "None" not in str(f.type):
                self.typed(f"{prefix}{f.name}", value, f.type)

    def typed(self, key: str, value: Any, annotation: Any) -> None:
        text = str(annotation)
        if value is None and "None" in text:
            return
        if "bool" in text:
            ok, expected = isinstance(value, bool), "true or false"
        elif "int" in text:
            ok, expected = isinstance(value, int) and not isinstance(value, bool), "an integer"
        elif "float" in text:
            ok, expected = isinstance(value, (int, float)) and not isinstance(value, bool), "a number"
        elif "str" in text:
            ok, expected = isinstance(value, str), "a string"
        elif "dict" in text:
            ok, expected = isinstance(value, dict), "a table"
        else:
            return
        if not ok:
            self.fail(key, expected + (" or null" if "None" in text else ""), value)

    def integer(self, key: str, value: Any, at_least: int | None = None, at_most: int | None = None) -> None:
        if at_least is not None and at_most is not None:
            expected = f"an integer in [{at_least}, {at_most}]"
        elif at_least is not None:
            expected = f"an integer >= {at_least}"
        else:
            expected = f"an integer <= {at_most}"
        ok = isinstance(value, int) and not isinstance(value, bool)
        if not ok or (at_least is not None and value < at_least) or (at_most is not None and value > at_most):
            self.fail(key, expected, value)

    def number(self, key: str, value: Any, above: float | None = None, at_least: float | None = None,
               below: float | None = None, at_most: float | None = None) -> None:
        low = (f"({_bound(above)}" if above is not None else f"[{_bound(at_least)}"
               if at_least is not None else None)
        high = (f"{_bound(below)})" if below is not None else f"{_bound(at_most)}]"
                if at_most is not None else None)
        if low and high:
            expected = f"a number in {low}, {high}"
        elif low:
            expected = f"a finite number {'>' if above is not None else '>='} {low[1:]}"
        else:
            expected = f"a finite number {'<' if below is not None else '<='} {high[:-1]}"
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if ok:
            ok = ((above is None or value > above) and (at_least is None or value >= at_least)
                  and (below is None or value < below) and (at_most is None or value <= at_most))
        if not ok:
            self.fail(key, expected, value)

    def choice(self, key: str, value: Any, options: Sequence[str]) -> None:
        if value not in options or not isinstance(value, str):
            self.fail(key, f"one of {', '.join(options)}", value)

    def device(self, key: str, value: Any) -> None:
        check_device(value, self.label(key))


def check_device(name: Any, label: str = "device") -> str:
    """A device name training or prediction can use: auto, or one torch.device reads as cpu, cuda
    or mps (availability is checked when the device is chosen). MotionpredError naming `label`."""
    try:
        ok = name == "auto" or isinstance(name, str) and torch.device(name).type in DEVICE_TYPES
    except RuntimeError:  # torch's "Invalid device string"
        ok = False
    if not ok:
        raise MotionpredError(f"{label}: expected auto, cpu, cuda, cuda:N or mps, got {_show(name)}")
    return name


def _check_model(model: ModelConfig, check: _Checks) -> None:
    """The model's name against the registry, its params against the fields and types of its Config
    dataclass, then that dataclass's own checks of the values (e.g. heads dividing hidden)."""
    if model.name not in models.MODELS:
        check.fail("model.name", f"one of {', '.join(models.names())}", model.name)
    cls = models.config_class(model.name)
    known = {f.name: f for f in fields(cls)}
    for key, value in model.params.items():
        if key not in known:
            raise MotionpredError(f"{check.label('model.params.' + str(key))}: model {model.name!r} has no "
                                  f"such hyper-parameter; known: {', '.join(known) or '(none)'}")
        check.typed(f"model.params.{key}", value, known[key].type)
    try:
        cls(**model.params)
    except (TypeError, ValueError) as err:  # the model Config's own checks of its values
        raise MotionpredError(f"{check.label('model.params')}: model {model.name!r}: {err}") from None


def _check_model_outputs(model: ModelConfig, loss: losses.LossConfig, check: _Checks) -> None:
    """The loss's weights on outputs beside the prediction against the model that must give them:
    the observed frames' reconstruction, the early stages (and early stages that nothing fits)."""
    cls = models.model_class(model.name)
    if loss.observed > 0 and not cls.reconstructs_observed:
        check.fail("loss.observed", f"0: model {model.name!r} does not reconstruct the observed frames "
                   "(the gcn does)", loss.observed)
    stages = getattr(models.config_class(model.name)(**model.params), "stages", 1)
    if loss.stages > 0 and stages < 2:
        check.fail("loss.stages", f"0: model {model.name!r} predicts in one stage"
                   + (" (set model.params.stages, e.g. 4 as PGBIG)" if cls.reconstructs_observed else ""),
                   loss.stages)
    if stages > 1 and not loss.stages > 0:
        check.fail("loss.stages", f"a weight > 0 for the early outputs of model.params.stages = {stages} "
                   "(PGBIG: 1), or model.params.stages = 1", loss.stages)


def _merge(obj: Any, d: dict, prefix: str) -> None:
    if not isinstance(d, dict):
        raise MotionpredError(f"config {prefix.rstrip('.') or 'root'}: expected a table, got {_show(d)}")
    known = {f.name: f for f in fields(obj)}
    for key, value in d.items():
        where = f"{prefix}{key}"
        if key not in known:
            raise MotionpredError(f"unknown config key {where!r}; known under {prefix or 'root'}: "
                                  f"{', '.join(known)}")
        current = getattr(obj, key)
        if key in losses.TERMS and isinstance(obj, losses.LossConfig):
            if value is None:
                setattr(obj, key, None)
                continue
            if not isinstance(value, dict):
                raise MotionpredError(f"config {where}: expected a table (of {', '.join(_TERM_FIELDS)}) "
                                      f"or null, got {_show(value)}")
            term = current or losses.TermConfig()
            for k, v in value.items():
                if k in _TERM_FIELDS:  # typed first: set_term_value takes only numbers and strings
                    v = _coerce(v, getattr(term, k), _TERM_FIELDS[k], f"{where}.{k}")
                    _Checks({}).typed(f"{where}.{k}", v, _TERM_FIELDS[k])
                term = losses.set_term_value(term, k, v, where=f"config {where}")
            setattr(obj, key, term)
        elif is_dataclass(current):
            _merge(current, value, where + ".")
        elif key == "params":
            if not isinstance(value, dict):
                raise MotionpredError(f"config {where}: expected a table of the model's hyper-parameters, "
                                      f"got {_show(value)}")
            setattr(obj, key, dict(value))
        else:
            setattr(obj, key, _coerce(value, current, known[key].type, where))


_TERM_FIELDS = {f.name: f.type for f in fields(losses.TermConfig)}


def _coerce(value: Any, current: Any, annotation: Any, where: str) -> Any:
    """Convert a value (from a file or a --set string) to the type of the field. Values of another
    type are left as they are, for `Config.validate` to name."""
    text = str(annotation)
    if isinstance(value, str):
        if value.lower() in ("none", "null") and "None" in text:
            return None
        if "bool" in text:
            if value.lower() not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
                raise MotionpredError(f"config {where}: bad value {value!r}, expected true or false")
            return value.lower() in ("1", "true", "yes", "on")
        for kind, convert, expected in (("int", int, "an integer"), ("float", float, "a number")):
            if kind in text:
                try:
                    return convert(value)
                except ValueError:
                    raise MotionpredError(f"config {where}: bad value {value!r}, expected {expected}") from None
        return value
    if "float" in text and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def parse_value(text: str) -> Any:
    """A --set value: JSON where it parses (numbers, true/false, lists), else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def apply_override(cfg: Config, assignment: str) -> str:
    """Apply one `a.b.c=value` override in place; returns the key set (model.hidden reads
    model.params.hidden). The value is checked by `Config.validate`, once the config is built."""
    key, eq, value = assignment.partition("=")
    if not eq or not key.strip():
        raise MotionpredError(f"--set expects key=value, got {assignment!r}")
    path = key.strip().split(".")
    if path[0] == "model" and len(path) == 2 and path[1] not in ("name", "params"):
        path = ["model", "params", path[1]]  # model.hidden=128 means model.params.hidden
    nested: Any = parse_value(value.strip())
    if path[:2] == ["model", "params"] and len(path) == 3:
        cfg.model.params[path[2]] = nested
    else:
        _set(cfg, path, nested)
    return ".".join(path)


def _set(cfg: Config, path: Sequence[str], value: Any) -> None:
    for part in reversed(path):
        value = {part: value}
    _merge(cfg, value, "")


def load_config(path: str | os.PathLike | None = None, overrides: Sequence[str] = (), *,
                flags: Mapping[str, tuple[str, Any]] | None = None, base: dict | None = None,
                validate: bool = True) -> Config:
    """A validated Config: `base` (a Config.to_dict(), e.g. a checkpoint's) or the defaults, then an
    optional JSON/TOML file, then `flags` ({"optim.lr": ("--lr", 0.01)}: values the command line
    gave, named by their flag in errors), then `key=value` overrides in order.

    validate=False: the types are checked as values are set, the ranges are left to the caller
    (a sweep's base config, which each combination completes)."""
    cfg = Config.from_dict(base, validate=False) if base is not None else Config()
    if path:
        path = Path(path)
        if not path.is_file():
            raise MotionpredError(f"{path}: config file not found")
        text = path.read_text(encoding="utf-8")
        try:
            if path.suffix.lower() == ".toml":
                import tomllib  # Python >= 3.11

                data = tomllib.loads(text)
            else:
                data = json.loads(text)
        except (ValueError, ImportError) as err:
            raise MotionpredError(f"{path}: cannot parse config ({err})") from None
        _merge(cfg, data, "")
    labels: dict[str, str | None] = {}
    for key, (flag, value) in (flags or {}).items():
        _set(cfg, key.split("."), value)
        labels[key] = flag
    for item in overrides:
        labels[apply_override(cfg, item)] = None  # a --set names its key, even over a flag
    return cfg.validate(labels) if validate else cfg

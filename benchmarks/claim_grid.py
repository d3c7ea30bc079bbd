"""The accuracy benchmark's grid: model variants x losses x seeds on one prepared folder.

A grid is a JSON file (see ``grids/cpu90.json``)::

    {"description": "...",
     "budget": {"epochs": 5, "train_stride": 8},          # per run; --scale multiplies epochs;
                                                           # also "patience", "threads" (torch threads),
                                                           # "bf16" (bfloat16 autocast in training)
     "seeds": [0, 1, 2],
     "losses": {"mse": "mse", "outlier": "mse+outlier:vel=0.1,acc=0.1", ...},
     "variants": [{"name": "seq2seq", "model": "seq2seq", "params": {"hidden": 256},
                   "batch_size": 64, "optim": {"name": "adam", "lr": 0.001},
                   "losses": [...], "seeds": [...],                  # optional subsets
                   "extra_seeds": [{"losses": ["mse", "outlier"], "seeds": [3, 4]}]}, ...],
     "extra_cells": [{"variant": "st_attention", "losses": ["mse"], "seeds": [0, 1, 2],
                      "optim": {"name": "noam", "warmup_fraction": 0.2}}],
     "claims": {"base": "mse", "outlier": "outlier", "deviation": "deviation",
                "attention": "st_attention", "seq2seq": "seq2seq", "repairs": [...],
                "optimizer": {"variant": "st_attention", "loss": "mse", "steady": "adam", "other": "noam"}},
     "determinism_cell": null,                              # or a cell name; null = the cheapest
     "protocol": null}                                      # or "cmu-li": the folder must be that protocol's

``claims`` may instead hold ``{"settings": [{"name": "paper", "base": ..., ...}, ...]}``: the four
claims are then judged once per setting (each setting its own base, kinematic losses and models;
``optimizer`` optional: without it claim 4 is not tested in that setting).

Scoring. On a plain folder (``cmu60``) the claims use fairmotion's Euler MAE on the test split,
the paper's metric. On a protocol folder (``prepare --protocol cmu-li``) every cell is also scored
on the protocol's own table (``PROTOCOL_CLAIM_TABLES``: cmu-li's per-frame Euler L2 over all 2,826
test windows, the mean over actions, at the tables' ms labels), and the claims use that metric:
a grid run on a standard benchmark should be judged by how the field scores that benchmark, and
one metric for all claims of a report keeps them comparable. The fairmotion MAE of those cells
stays in results.json. Checkpoints are chosen, and "did the model learn" is judged, on
validation MAE in both cases (the training loop's metric: the mean over the validation actions
that have test windows, `evaluate.scored_actions`; `claims.VERDICT_RULES`): the zero-velocity
cell records its own validation MAE (``val_mae``), by the same rule, for that.

Every cell is a `motionpred.runner` cell trained into ``OUT/runs/<variant>__<loss>__<optim>__s<seed>/``
and scored with its ``best.pt`` on the test split; the runner's rule decides what is reused,
resumed or trained, and refuses a folder run with another configuration. Budgets are epochs, not
minutes, so that a cell gives the same numbers whenever and however often it runs. After the
cells, one is trained again from scratch (``OUT/determinism/``) to show that its seed reproduces
its numbers, and the zero-velocity row is checked against ``motionpred evaluate``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field, fields
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Sequence

import claims
import motionpred
from motionpred import losses, models, runner
from motionpred._io import LOCK_NAME, folder_lock
from motionpred.config import Config, OptimConfig
from motionpred.dataset import PreparedData, WindowDataset
from motionpred.errors import MotionFileError, MotionpredError
from motionpred.evaluate import evaluate, evaluate_protocol, validation_mae_scored
from motionpred.runner import read_json
from motionpred.train import OPTIMIZERS, choose_device

log = logging.getLogger(__name__)

BASELINE = runner.BASELINE  # the model that needs no training: one cell, no loss, no seed
DETERMINISM_TOLERANCE = 1e-6  # MAE (radians) of a re-run with the same seed must agree to this
ZERO_VELOCITY_TOLERANCE = 1e-9  # the CLI and the harness run the same code on the same windows
DEFAULT_BATCH_SIZE = 128
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
CELL_SEPARATOR = "__"
# several workers (--storage): the study they share, and how long one waits for the folder's lock
WORKERS_FILE = "workers.json"
STUDY_PREFIX = "motionpred-grid:"  # + the grid folder's absolute path
LOCK_POLL_S = 0.5
LOCK_WAIT_S = 120  # longer: the holder is a run without --storage (hours), not a worker queueing
TRAINING_FIELDS = ("epochs", "train_stride", "batch_size", "patience", "threads", "bf16")  # of a Cell

GRID_KEYS = {"description", "smoke", "budget", "seeds", "losses", "variants", "extra_cells", "claims",
             "determinism_cell", "protocol"}
# the protocol table a protocol folder's claims are judged on (see the module's docstring)
PROTOCOL_CLAIM_TABLES = {"cmu-li": "angles-all"}
BUDGET_KEYS = {"epochs", "train_stride", "patience", "threads", "bf16"}
VARIANT_KEYS = {"name", "model", "params", "batch_size", "optim", "losses", "seeds", "extra_seeds", "epochs"}
EXTRA_SEED_KEYS = {"losses", "seeds"}
EXTRA_CELL_KEYS = {"variant", "losses", "seeds", "optim"}
# warmup_fraction: Noam's warm-up as a share of the run's steps, so it scales with the budget
OPTIM_KEYS = {f.name for f in fields(OptimConfig)} | {"warmup_fraction"}
CLAIM_KEYS = {"base", "outlier", "deviation", "attention", "seq2seq", "repairs", "optimizer"}
SETTING_KEYS = CLAIM_KEYS | {"name"}
CLAIM_OPTIMIZER_KEYS = {"variant", "loss", "steady", "other"}


# ----------------------------------------------------------------------------------------------
# the grid

@dataclass
class Cell:
    """One run of the grid: a model variant with one loss, optimizer and seed."""

    variant: str
    model: str
    params: dict
    loss: str  # the loss's name in the grid ("-" for the baseline)
    loss_spec: str  # its spec string for `losses.parse_loss` ("-" for the baseline)
    optim: dict  # OptimConfig fields, plus warmup_fraction
    seed: int | None  # None for the baseline
    epochs: int
    train_stride: int
    batch_size: int
    patience: int | None = None
    threads: int = 0
    bf16: bool = False

    @property
    def trained(self) -> bool:
        return self.model != BASELINE

    @property
    def name(self) -> str:
        if not self.trained:
            return self.variant
        return CELL_SEPARATOR.join([self.variant, self.loss, self.optim["name"], f"s{self.seed}"])

    def to_dict(self) -> dict:
        """The cell's description; the baseline's training fields are None, so that a changed
        budget (--scale) does not make it another cell."""
        d = {**asdict(self), "optim": dict(self.optim)}
        if not self.bf16:
            del d["bf16"]  # so that folders trained before the key existed stay the same cells
        if not self.trained:
            d.update({k: None for k in TRAINING_FIELDS if k in d})
        return d


@dataclass
class Grid:
    path: Path
    raw: dict
    description: str
    smoke: bool
    epochs: int
    train_stride: int
    patience: int | None
    threads: int
    bf16: bool
    seeds: list[int]
    losses: dict[str, str]
    variants: list[dict]
    extra_cells: list[dict]
    claims: dict
    determinism_cell: str | None
    protocol: str | None = None
    sha256: str = ""
    cells: list[Cell] = field(default_factory=list)


def _fail(path: Path, key: str, problem: str) -> MotionFileError:
    return MotionFileError(path, problem, key=key)


def _check_keys(path: Path, where: str, obj: Any, allowed: set[str], required: Sequence[str] = ()) -> None:
    if not isinstance(obj, dict):
        raise _fail(path, where, f"expected an object, got {type(obj).__name__}")
    unknown = sorted(set(obj) - allowed)
    if unknown:
        raise _fail(path, where, f"unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(allowed))}")
    for key in required:
        if key not in obj:
            raise _fail(path, where, f"missing key {key!r}")


def _name(path: Path, where: str, value: Any) -> str:
    if not isinstance(value, str) or not NAME_PATTERN.match(value) or CELL_SEPARATOR in value:
        raise _fail(path, where, f"{value!r} is not a usable name (letters, digits, . + - _, no '__')")
    return value


def _positive_int(path: Path, where: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise _fail(path, where, f"expected a positive integer, got {value!r}")
    return value


def _seeds(path: Path, where: str, value: Any) -> list[int]:
    if not isinstance(value, list) or not value or not all(isinstance(s, int) and not isinstance(s, bool)
                                                           and s >= 0 for s in value):
        raise _fail(path, where, f"expected a non-empty list of seeds (integers >= 0), got {value!r}")
    if len(set(value)) != len(value):
        raise _fail(path, where, f"repeated seed in {value!r}")
    return list(value)


def _loss_names(path: Path, where: str, value: Any, known: dict) -> list[str]:
    if not isinstance(value, list) or not value:
        raise _fail(path, where, f"expected a non-empty list of loss names, got {value!r}")
    for i, name in enumerate(value):
        if name not in known:
            raise _fail(path, f"{where}[{i}]", f"unknown loss {name!r}; the grid's losses: {', '.join(known)}")
    return list(value)


def _optim(path: Path, where: str, value: Any, base: dict | None = None) -> dict:
    out = dict(base or {"name": OptimConfig.name, "lr": OptimConfig.lr})
    if value is None:
        return out
    _check_keys(path, where, value, OPTIM_KEYS)
    out.update(value)
    if out["name"] not in OPTIMIZERS:
        raise _fail(path, f"{where}.name", f"unknown optimizer {out['name']!r}; known: {', '.join(OPTIMIZERS)}")
    for key, val in out.items():
        if key != "name" and (isinstance(val, bool) or not isinstance(val, (int, float))):
            raise _fail(path, f"{where}.{key}", f"expected a number, got {val!r}")
    if "warmup_fraction" in out and not 0 < out["warmup_fraction"] <= 1:
        raise _fail(path, f"{where}.warmup_fraction", f"expected a share in (0, 1], got {out['warmup_fraction']!r}")
    return out


def _model_params(path: Path, where: str, model: str, params: Any) -> dict:
    if not isinstance(params, dict):
        raise _fail(path, where, f"expected an object of hyper-parameters, got {params!r}")
    try:
        models.config_class(model)(**params)  # unknown names and bad values raise here
    except TypeError as err:
        known = ", ".join(f.name for f in fields(models.config_class(model))) or "(none)"
        raise _fail(path, where, f"{err}; {model}'s hyper-parameters: {known}") from None
    except ValueError as err:
        raise _fail(path, where, str(err)) from None
    return dict(params)


def load_grid(path: str | os.PathLike, scale: float = 1.0) -> Grid:
    """Read and check a grid file, and expand it into cells (epochs multiplied by `scale`).

    Every problem raises MotionFileError naming the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise MotionpredError(f"{path}: grid file not found")
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise MotionFileError(path, f"not valid JSON ({err})") from None
    if not scale > 0:
        raise MotionpredError(f"--scale must be positive, got {scale}")
    _check_keys(path, "root", raw, GRID_KEYS, ["budget", "seeds", "losses", "variants", "claims"])
    _check_keys(path, "budget", raw["budget"], BUDGET_KEYS, ["epochs", "train_stride"])
    budget = raw["budget"]
    epochs = _positive_int(path, "budget.epochs", budget["epochs"])
    stride = _positive_int(path, "budget.train_stride", budget["train_stride"])
    patience = _positive_int(path, "budget.patience", budget["patience"]) if "patience" in budget else None
    # torch intra-op threads; 0 = torch's default (one per core). Part of every cell's config,
    # since the summation order, and so the last bits of the numbers, may depend on it.
    threads = budget.get("threads", 0)
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise _fail(path, "budget.threads", f"expected an integer >= 0, got {threads!r}")
    # bfloat16 autocast for the models' forward passes in training and validation (train.bf16);
    # weights, optimizer, losses and the test scoring stay float32
    bf16 = budget.get("bf16", False)
    if not isinstance(bf16, bool):
        raise _fail(path, "budget.bf16", f"expected true or false, got {bf16!r}")
    seeds = _seeds(path, "seeds", raw["seeds"])

    if not isinstance(raw["losses"], dict) or not raw["losses"]:
        raise _fail(path, "losses", "expected an object of name: loss spec")
    loss_table = {}
    for name, spec in raw["losses"].items():
        _name(path, f"losses.{name}", name)
        try:
            losses.parse_loss(spec if isinstance(spec, str) else "")
        except MotionpredError as err:
            raise _fail(path, f"losses.{name}", str(err)) from None
        loss_table[name] = spec

    if not isinstance(raw["variants"], list) or not raw["variants"]:
        raise _fail(path, "variants", "expected a non-empty list of model variants")
    variants = []
    for i, v in enumerate(raw["variants"]):
        where = f"variants[{i}]"
        _check_keys(path, where, v, VARIANT_KEYS, ["name", "model"])
        name = _name(path, f"{where}.name", v["name"])
        if v["model"] not in models.names():
            raise _fail(path, f"{where}.model", f"unknown model {v['model']!r}; known: {', '.join(models.names())}")
        variant = {"name": name, "model": v["model"],
                   "params": _model_params(path, f"{where}.params", v["model"], v.get("params", {})),
                   "batch_size": _positive_int(path, f"{where}.batch_size", v.get("batch_size", DEFAULT_BATCH_SIZE)),
                   "optim": _optim(path, f"{where}.optim", v.get("optim")),
                   "losses": _loss_names(path, f"{where}.losses", v.get("losses", list(loss_table)), loss_table),
                   "seeds": _seeds(path, f"{where}.seeds", v.get("seeds", seeds)),
                   "epochs": _positive_int(path, f"{where}.epochs", v.get("epochs", epochs)),
                   "extra_seeds": []}
        extra = v.get("extra_seeds", [])
        if not isinstance(extra, list):
            raise _fail(path, f"{where}.extra_seeds", "expected a list of {\"losses\": [...], \"seeds\": [...]}")
        for j, e in enumerate(extra):
            ewhere = f"{where}.extra_seeds[{j}]"
            _check_keys(path, ewhere, e, EXTRA_SEED_KEYS, ["losses", "seeds"])
            variant["extra_seeds"].append({"losses": _loss_names(path, f"{ewhere}.losses", e["losses"], loss_table),
                                           "seeds": _seeds(path, f"{ewhere}.seeds", e["seeds"])})
        if any(x["name"] == name for x in variants):
            raise _fail(path, f"{where}.name", f"variant {name!r} appears twice")
        variants.append(variant)
    by_name = {v["name"]: v for v in variants}

    extra_cells = []
    for i, e in enumerate(raw.get("extra_cells", [])):
        where = f"extra_cells[{i}]"
        _check_keys(path, where, e, EXTRA_CELL_KEYS, ["variant", "losses", "seeds"])
        if e["variant"] not in by_name:
            raise _fail(path, f"{where}.variant", f"unknown variant {e['variant']!r}; known: {', '.join(by_name)}")
        extra_cells.append({"variant": e["variant"],
                            "losses": _loss_names(path, f"{where}.losses", e["losses"], loss_table),
                            "seeds": _seeds(path, f"{where}.seeds", e["seeds"]),
                            "optim": _optim(path, f"{where}.optim", e.get("optim"), by_name[e["variant"]]["optim"])})

    claims = raw["claims"]
    if isinstance(claims, dict) and "settings" in claims:
        _check_keys(path, "claims", claims, {"settings"}, ["settings"])
        settings = claims["settings"]
        if not isinstance(settings, list) or not settings:
            raise _fail(path, "claims.settings", "expected a non-empty list of settings")
        checked = []
        for i, setting in enumerate(settings):
            where = f"claims.settings[{i}]"
            _check_keys(path, where, setting, SETTING_KEYS, ["name", "base", "outlier", "deviation", "attention",
                                                             "seq2seq"])
            _name(path, f"{where}.name", setting["name"])
            _check_claims(path, where, setting, loss_table, by_name)
            checked.append({"repairs": [], **setting})
        if len({c["name"] for c in checked}) != len(checked):
            raise _fail(path, "claims.settings", "two settings share a name")
        claims = {"settings": checked}
    else:
        _check_keys(path, "claims", claims, CLAIM_KEYS, sorted(CLAIM_KEYS - {"repairs"}))
        _check_claims(path, "claims", claims, loss_table, by_name)
        claims = {"repairs": [], **claims}
    protocol = raw.get("protocol")
    if protocol is not None and protocol not in PROTOCOL_CLAIM_TABLES:
        raise _fail(path, "protocol", f"{protocol!r}: the grid scores protocol folders of "
                                      f"{', '.join(PROTOCOL_CLAIM_TABLES)} (or null: a plain folder)")

    grid = Grid(path=path, raw=raw, description=str(raw.get("description", "")), smoke=bool(raw.get("smoke", False)),
                epochs=epochs, train_stride=stride, patience=patience, threads=threads, bf16=bf16, seeds=seeds, losses=loss_table,
                variants=variants, extra_cells=extra_cells, claims=claims,
                determinism_cell=raw.get("determinism_cell"), protocol=protocol,
                sha256=hashlib.sha256(path.read_bytes()).hexdigest())
    grid.cells = expand(grid, scale)
    names = [c.name for c in grid.cells]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise _fail(path, "extra_cells", f"cells defined twice: {', '.join(duplicates)}")
    if grid.determinism_cell is not None and grid.determinism_cell not in names:
        raise _fail(path, "determinism_cell", f"no cell named {grid.determinism_cell!r}")
    return grid


def _check_claims(path: Path, where: str, claims: dict, loss_table: dict, by_name: dict) -> None:
    """The names of one setting of claims exist in the grid."""
    for key in ("base", "outlier", "deviation"):
        if claims[key] not in loss_table:
            raise _fail(path, f"{where}.{key}",
                        f"unknown loss {claims[key]!r}; the grid's losses: {', '.join(loss_table)}")
    for key in ("attention", "seq2seq"):
        if claims[key] not in by_name:
            raise _fail(path, f"{where}.{key}", f"unknown variant {claims[key]!r}; known: {', '.join(by_name)}")
    for j, r in enumerate(claims.get("repairs", [])):
        if r not in by_name:
            raise _fail(path, f"{where}.repairs[{j}]", f"unknown variant {r!r}; known: {', '.join(by_name)}")
    if "optimizer" not in claims:
        return
    opt = claims["optimizer"]
    _check_keys(path, f"{where}.optimizer", opt, CLAIM_OPTIMIZER_KEYS, sorted(CLAIM_OPTIMIZER_KEYS))
    if opt["variant"] not in by_name:
        raise _fail(path, f"{where}.optimizer.variant",
                    f"unknown variant {opt['variant']!r}; known: {', '.join(by_name)}")
    if opt["loss"] not in loss_table:
        raise _fail(path, f"{where}.optimizer.loss", f"unknown loss {opt['loss']!r}")
    for key in ("steady", "other"):
        if opt[key] not in OPTIMIZERS:
            raise _fail(path, f"{where}.optimizer.{key}",
                        f"unknown optimizer {opt[key]!r}; known: {', '.join(OPTIMIZERS)}")


def scaled_epochs(epochs: int, scale: float) -> int:
    return max(1, int(round(epochs * scale)))


def expand(grid: Grid, scale: float = 1.0) -> list[Cell]:
    """The grid's cells in a fixed order: variants as listed, then losses, seeds, extra cells."""
    cells: list[Cell] = []
    by_name = {v["name"]: v for v in grid.variants}

    def add(v: dict, loss: str, optim: dict, seed: int | None) -> None:
        cells.append(Cell(variant=v["name"], model=v["model"], params=dict(v["params"]),
                          loss=loss if seed is not None else "-",
                          loss_spec=grid.losses[loss] if seed is not None else "-", optim=dict(optim),
                          seed=seed, epochs=scaled_epochs(v["epochs"], scale), train_stride=grid.train_stride,
                          batch_size=v["batch_size"], patience=grid.patience, threads=grid.threads,
                          bf16=grid.bf16))

    for v in grid.variants:
        if v["model"] == BASELINE:
            add(v, "-", {"name": "-"}, None)
            continue
        for loss in v["losses"]:
            seeds = list(v["seeds"])
            for e in v["extra_seeds"]:
                if loss in e["losses"]:
                    seeds += [s for s in e["seeds"] if s not in seeds]
            for seed in seeds:
                add(v, loss, v["optim"], seed)
    for e in grid.extra_cells:
        for loss in e["losses"]:
            for seed in e["seeds"]:
                add(by_name[e["variant"]], loss, e["optim"], seed)
    return cells


# ----------------------------------------------------------------------------------------------
# one cell

def train_config(cell: Cell, data_dir: Path, device: str, train_windows: int) -> Config:
    """The motionpred training Config of a cell."""
    cfg = Config()
    cfg.data.path = str(data_dir)
    cfg.data.train_stride = cell.train_stride
    cfg.model.name = cell.model
    cfg.model.params = dict(cell.params)
    cfg.loss = losses.parse_loss(cell.loss_spec)
    for key, value in cell.optim.items():
        if key != "warmup_fraction":
            setattr(cfg.optim, key, value)
    if "warmup_fraction" in cell.optim:
        steps = cell.epochs * math.ceil(train_windows / cell.batch_size)
        cfg.optim.warmup = max(1, int(round(cell.optim["warmup_fraction"] * steps)))
    cfg.train.epochs = cell.epochs
    cfg.train.batch_size = cell.batch_size
    cfg.train.seed = cell.seed
    cfg.train.device = device
    cfg.train.tensorboard = False  # the harness reads metrics.jsonl; event files only cost time
    if cell.patience is not None:
        cfg.train.patience = cell.patience
    cfg.train.threads = cell.threads
    cfg.train.bf16 = cell.bf16
    return cfg


def runner_cell(cell: Cell, folder: Path, data_dir: Path, device: str, train_windows: int) -> runner.Cell:
    """The cell as the runner trains it; its description (variant, loss, seed, ...) is part of its identity."""
    cfg = train_config(cell, data_dir, device, train_windows) if cell.trained else None
    return runner.Cell(cell.name, folder, cfg, cell.to_dict())


def score(predictor, data: PreparedData) -> dict:
    """The test split's report: overall and per action (MAE, geodesic, MPJPE, plausibility); on a
    protocol folder also its claim table (`protocol_metric`); for the baseline its validation MAE
    (`val_mae`, on the windows and by the rule the trained cells' best_val_mae is measured)."""
    report = evaluate(predictor, data, "test")
    keys = ("windows", "mae", "geodesic", "mpjpe", "plausibility")
    out = {**{k: report[k] for k in keys},
           "per_action": {a: {k: r[k] for k in keys} for a, r in report["per_action"].items()}}
    if predictor.name == BASELINE:
        overall, scored = validation_mae_scored(predictor, WindowDataset(data, "validation"), data)
        out["val_mae"] = overall if scored is None else scored  # as train() chooses the cells' checkpoints
    if data.protocol:
        out["protocol_metric"] = protocol_score(predictor, data)
    return out


def protocol_score(predictor, data: PreparedData) -> dict:
    """The protocol table the claims use (PROTOCOL_CLAIM_TABLES), as `evaluate --protocol` scores it."""
    name = data.protocol["name"]
    if name not in PROTOCOL_CLAIM_TABLES:
        raise MotionpredError(f"{data.root}: a {name} folder; the grid scores {', '.join(PROTOCOL_CLAIM_TABLES)} "
                              "protocol folders or plain ones")
    table_name = PROTOCOL_CLAIM_TABLES[name]
    table = evaluate_protocol(predictor, data, baseline=False)["tables"][table_name]
    return {"protocol": name, "table": table_name, "metric": table["metric"], "unit": table["unit"],
            "window_rule": table["window_rule"], "windows": table["windows"], "mean": table["mean"],
            "per_action": {a: {"windows": r["windows"], "values": r["values"]}
                           for a, r in table["per_action"].items()}}


# ----------------------------------------------------------------------------------------------
# the checks

def _mae_numbers(record: dict) -> dict[str, float]:
    """Every test number the claims can use: MAE overall and per action, and the protocol table's."""
    out = {f"mae@{h}": v for h, v in record["mae"].items()}
    for action, r in record.get("per_action", {}).items():
        out.update({f"{action} mae@{h}": v for h, v in r["mae"].items()})
    table = record.get("protocol_metric")
    if table:
        out.update({f"{table['table']}@{h}": v for h, v in table["mean"].items()})
        for action, r in table["per_action"].items():
            out.update({f"{action} {table['table']}@{h}": v for h, v in r["values"].items()})
    return out


def determinism_check(stored: dict, again: dict, folder: Path) -> dict:
    a, b = _mae_numbers(stored), _mae_numbers(again)
    diff = max(abs(a[k] - b[k]) for k in a) if set(a) == set(b) else float("inf")
    return {"cell": stored["name"], "folder": str(folder), "max_abs_diff": diff, "tolerance": DETERMINISM_TOLERANCE,
            "passed": diff <= DETERMINISM_TOLERANCE, "compared": len(a)}


def zero_velocity_check(data_dir: Path, baseline: dict) -> dict:
    """Run `python -m motionpred evaluate --model zero_velocity` and compare its MAE with the cell's."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "zero_velocity.json"
        argv = [sys.executable, "-m", "motionpred", "evaluate", "--model", BASELINE, "--data", str(data_dir),
                "--split", "test", "--json", str(out), "-q"]
        env = dict(os.environ)
        package_root = str(Path(motionpred.__file__).resolve().parent.parent)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [package_root, env.get("PYTHONPATH")]))
        proc = subprocess.run(argv, capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)} failed with status {proc.returncode}: {proc.stderr.strip()}")
        cli_mae = json.loads(out.read_text(encoding="utf-8"))["mae"]
    diff = max(abs(cli_mae[h] - baseline["mae"][h]) for h in baseline["mae"])
    shown = f"python -m motionpred evaluate --model {BASELINE} --data {data_dir} --split test --json F"
    return {"command": shown, "cli_mae": cli_mae, "max_abs_diff": diff, "passed": diff <= ZERO_VELOCITY_TOLERANCE,
            "tolerance": ZERO_VELOCITY_TOLERANCE}


# ----------------------------------------------------------------------------------------------
# the whole grid

def select(cells: Sequence[Cell], only: str | None) -> list[Cell]:
    """The cells whose name contains `only`, and always the baseline (the reference row and check)."""
    if not only:
        return list(cells)
    chosen = [c for c in cells if only in c.name or not c.trained]
    if not any(c.trained for c in chosen) and not any(only in c.name for c in cells):
        raise MotionpredError(f"--only {only!r} matches no cell; cells look like {cells[-1].name}")
    return chosen


def run_grid(grid: Grid, data_dir: str | os.PathLike, out: str | os.PathLike, device: str = "auto",
             only: str | None = None, progress: bool = True, command: str = "", scale: float = 1.0,
             storage: str | None = None, heartbeat_s: int = runner.HEARTBEAT_S,
             finish: Callable[[dict], None] | None = None) -> dict:
    """Run (or resume) every selected cell, then the checks; returns the results JSON (see
    `claims.check_results`). Writes nothing but the cells' folders; `finish(results)`, called while
    the folder's lock is held, writes the rest (the caller's results.json and report).

    storage: an Optuna RDB URL (``sqlite:///F.db``; PostgreSQL for several machines): this call is
    one of several workers sharing the grid's cells (`runner.SharedCells`: each cell trained once,
    a dead worker's cell taken up and resumed). The folder's lock is then held only to queue the
    cells and, once every cell is finished, for the checks and `finish`; each worker that ends does
    them, and the last one's results stay (the cells' records are the same for every worker; the
    meta's trained_now, evaluated_now and invocation_wall_s are that worker's)."""
    started = time.perf_counter()
    data_dir = Path(data_dir).resolve()
    out = Path(out)
    data = PreparedData(data_dir)
    folder_protocol = data.protocol["name"] if data.protocol else None
    if folder_protocol != grid.protocol:
        raise MotionFileError(grid.path, f"the grid is for {grid.protocol or 'a plain folder (cmu60)'}, but "
                              f"{data_dir} is {folder_protocol or 'a plain folder'}; prepare it with "
                              + (f"`motionpred prepare SRC --protocol {grid.protocol}`" if grid.protocol else
                                 "`motionpred prepare SRC` (no --protocol)") + " or use the other grid",
                              key="protocol")
    device = choose_device(device).type
    train_windows = len(WindowDataset(data, "train", stride=grid.train_stride))
    cells = select(grid.cells, only)
    if not any(not c.trained for c in cells):
        raise MotionFileError(grid.path, f"no {BASELINE} variant: the report needs the baseline row", key="variants")

    work = [runner_cell(c, out / "runs" / c.name, data_dir, device, train_windows) for c in cells]
    if storage is not None:
        runner.check_storage(storage)  # before the folder is made
    out.mkdir(parents=True, exist_ok=True)
    if storage is None:
        with folder_lock(out):  # one grid run at a time in a folder
            done = runner.run_cells(work, data, score, cells_bar=progress)
            return _finish_grid(grid, cells, done, data, data_dir, out, device, train_windows, only, command,
                                scale, started, done.trained + done.resumed, done.evaluated, None, finish)
    (out / "runs").mkdir(exist_ok=True)  # each cell's lock is a file beside its folder
    with runner.waiting_for_lock(out / LOCK_NAME, out, LOCK_POLL_S, LOCK_WAIT_S):
        study = _workers(out)
        shared = runner.SharedCells(storage, study["study"], out, study["id"], heartbeat_s)
        queued = shared.add(work, data)
    log.info("%s: %d cell(s) queued by this worker in study %r", out, len(queued), study["study"])
    mine = shared.work(data, score, _objective, progress=progress)
    unfinished = [c.name for c in work if not (c.folder / runner.RESULT_FILE).exists()]
    if unfinished:
        raise MotionpredError(f"{out}: cells left unfinished (their workers died {runner.MAX_RETRIES + 1} "
                              f"times, or one stopped on an error): {', '.join(unfinished)}; start a worker "
                              "again to queue them again")
    # no time limit: another worker may be re-training the determinism cell under it
    with runner.waiting_for_lock(out / LOCK_NAME, out, LOCK_POLL_S):
        done = runner.run_cells(work, data, score)  # every cell is finished: their records, as written
        workers = {"storage": runner.shown_url(storage), "study": study["study"]}
        return _finish_grid(grid, cells, done, data, data_dir, out, device, train_windows, only, command,
                            scale, started, mine.trained + mine.resumed, mine.evaluated, workers, finish)


def _objective(record: dict) -> float | None:
    """What a worker tells the study of a finished cell: its validation MAE at the last horizon
    (the baseline's is `val_mae`), as a sweep's workers do; never a test number."""
    mae = record.get("best_val_mae") or record.get("val_mae") or {}
    return mae[max(mae, key=int)] if mae else None


def _workers(out: Path) -> dict:
    """The study the grid's workers share and the id tying it to this folder (OUT/workers.json,
    written by the first worker; the caller holds the folder's lock)."""
    path = out / WORKERS_FILE
    if path.exists():
        return read_json(path)
    record = {"study": STUDY_PREFIX + str(out.resolve()), "id": runner.new_owner_id()}
    runner.write_json(path, record)
    return record


def _finish_grid(grid: Grid, cells: list, done: runner.CellsResult, data: PreparedData, data_dir: Path,
                 out: Path, device: str, train_windows: int, only: str | None, command: str, scale: float,
                 started: float, trained_here: list[str], evaluated_here: list[str], workers: dict | None,
                 finish: Callable[[dict], None] | None) -> dict:
    """The determinism re-train, the checks and the results JSON; the caller holds the folder's lock.
    trained_here, evaluated_here: the cells this call trained (or resumed) and evaluated."""
    records = done.records
    trained_now = len(trained_here)
    evaluated_now = len(evaluated_here)

    checks: dict = {}
    determinism_s = 0.0
    trained = [c for c in cells if c.trained and records[c.name].get("mae") is not None]
    if trained:
        done_before = [c.name for c in trained
                       if (out / "determinism" / c.name / runner.RESULT_FILE).exists()]
        if grid.determinism_cell in records:
            name = grid.determinism_cell
        elif done_before:
            name = done_before[0]  # checked before: keep that check rather than train another cell
        else:
            name = min(trained, key=lambda c: (records[c.name]["wall_s"], c.name)).name
        cell = next(c for c in cells if c.name == name)
        again_run = runner.run_cells([runner_cell(cell, out / "determinism" / name, data_dir, device,
                                                  train_windows)], data, score)
        if again_run.trained or again_run.resumed:
            log.info("determinism: trained %s again", name)
            trained_now += 1
        again = again_run.records[name]
        checks["determinism"] = determinism_check(records[name], again, out / "determinism" / name)
        determinism_s = again["wall_s"]
    baseline = next(records[c.name] for c in cells if not c.trained)
    checks["zero_velocity"] = zero_velocity_check(data_dir, baseline)

    meta = {
        "command": command, "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        **runner.machine_info(device), "data": str(data_dir), "data_name": data_dir.name,
        "data_sha256": runner.file_sha256(data_dir / "meta.json"),
        "test_windows": baseline["windows"], "fps": data.fps,
        "grid_file": str(grid.path), "grid_sha256": grid.sha256, "grid_description": grid.description,
        "smoke": grid.smoke, "cells": len(cells), "only": only, "protocol": grid.protocol,
        "claim_metric": claims.claim_metric(grid.protocol, PROTOCOL_CLAIM_TABLES.get(grid.protocol)),
        "losses": [{"name": name, "spec": spec} for name, spec in grid.losses.items()],
        "budget": {"base_epochs": grid.epochs, "scale": scale, "epochs": scaled_epochs(grid.epochs, scale),
                   "train_stride": grid.train_stride, "train_windows": train_windows, "threads": grid.threads,
                   "bf16": grid.bf16},
        "grid_wall_s": sum(r["wall_s"] for r in records.values()) + determinism_s,
        "trained_now": trained_now, "evaluated_now": evaluated_now,
    }
    results = {"format": claims.RESULTS_FORMAT, "version": claims.RESULTS_VERSION, "meta": meta,
               "claims_config": grid.claims, "variants": grid.variants,
               "cells": [records[c.name] for c in cells], "checks": checks,
               "ground_truth_plausibility": baseline["plausibility"]["ground_truth"]}
    if workers is not None:
        meta["workers"] = workers
    meta["invocation_wall_s"] = time.perf_counter() - started
    results = runner.plain(results)
    if finish is not None:
        finish(results)
    return results

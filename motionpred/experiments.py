"""Experiment grids: model variants x losses x seeds, trained and evaluated on one prepared folder.

A grid is a JSON file (see ``benchmarks/grids/cpu90.json``)::

    {"description": "...",
     "budget": {"epochs": 5, "train_stride": 8},          # per run; --scale multiplies epochs;
                                                           # also "patience", "threads" (torch threads)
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
     "determinism_cell": null}                              # or a cell name; null = the cheapest

Every cell trains with `motionpred.train.train` into ``OUT/runs/<variant>__<loss>__<optim>__s<seed>/``
and evaluates its ``best.pt`` on the test split; ``result.json`` in that folder, written last and
atomically, marks the cell done. A done cell whose stored configuration equals the requested one
is skipped; one that differs is an error; a folder without ``result.json`` (an interrupted run)
is trained again from scratch, so every number comes from one uninterrupted run. Budgets are
epochs, not minutes, so that a cell gives the same numbers whenever and however often it runs.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field, fields
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

import motionpred
from motionpred import experiment_report, losses, models
from motionpred._io import atomic_write_text, folder_lock
from motionpred.config import Config, OptimConfig
from motionpred.dataset import PreparedData, WindowDataset
from motionpred.errors import MotionFileError, MotionpredError
from motionpred.evaluate import evaluate, zero_velocity_predictor
from motionpred.machine import cpu_model
from motionpred.predict import Predictor
from motionpred.train import OPTIMIZERS, choose_device, clear_run, train

log = logging.getLogger(__name__)

RESULT_FORMAT = "motionpred-experiment-cell"
RESULT_VERSION = 1
RESULTS_FORMAT = "motionpred-experiment-grid"
BASELINE = "zero_velocity"  # the model that needs no training: one cell, no loss, no seed
DETERMINISM_TOLERANCE = 1e-6  # MAE (radians) of a re-run with the same seed must agree to this
ZERO_VELOCITY_TOLERANCE = 1e-9  # the CLI and the harness run the same code on the same windows
DEFAULT_BATCH_SIZE = 128
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
CELL_SEPARATOR = "__"

GRID_KEYS = {"description", "smoke", "budget", "seeds", "losses", "variants", "extra_cells", "claims",
             "determinism_cell"}
BUDGET_KEYS = {"epochs", "train_stride", "patience", "threads"}
VARIANT_KEYS = {"name", "model", "params", "batch_size", "optim", "losses", "seeds", "extra_seeds", "epochs"}
EXTRA_SEED_KEYS = {"losses", "seeds"}
EXTRA_CELL_KEYS = {"variant", "losses", "seeds", "optim"}
# warmup_fraction: Noam's warm-up as a share of the run's steps, so it scales with the budget
OPTIM_KEYS = {f.name for f in fields(OptimConfig)} | {"warmup_fraction"}
CLAIM_KEYS = {"base", "outlier", "deviation", "attention", "seq2seq", "repairs", "optimizer"}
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

    @property
    def trained(self) -> bool:
        return self.model != BASELINE

    @property
    def name(self) -> str:
        if not self.trained:
            return self.variant
        return CELL_SEPARATOR.join([self.variant, self.loss, self.optim["name"], f"s{self.seed}"])

    def to_dict(self) -> dict:
        return {**asdict(self), "optim": dict(self.optim)}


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
    seeds: list[int]
    losses: dict[str, str]
    variants: list[dict]
    extra_cells: list[dict]
    claims: dict
    determinism_cell: str | None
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
    _check_keys(path, "claims", claims, CLAIM_KEYS, sorted(CLAIM_KEYS - {"repairs"}))
    for key in ("base", "outlier", "deviation"):
        if claims[key] not in loss_table:
            raise _fail(path, f"claims.{key}",
                        f"unknown loss {claims[key]!r}; the grid's losses: {', '.join(loss_table)}")
    for key in ("attention", "seq2seq"):
        if claims[key] not in by_name:
            raise _fail(path, f"claims.{key}", f"unknown variant {claims[key]!r}; known: {', '.join(by_name)}")
    for j, r in enumerate(claims.get("repairs", [])):
        if r not in by_name:
            raise _fail(path, f"claims.repairs[{j}]", f"unknown variant {r!r}; known: {', '.join(by_name)}")
    opt = claims["optimizer"]
    _check_keys(path, "claims.optimizer", opt, CLAIM_OPTIMIZER_KEYS, sorted(CLAIM_OPTIMIZER_KEYS))
    if opt["variant"] not in by_name:
        raise _fail(path, "claims.optimizer.variant",
                    f"unknown variant {opt['variant']!r}; known: {', '.join(by_name)}")
    if opt["loss"] not in loss_table:
        raise _fail(path, "claims.optimizer.loss", f"unknown loss {opt['loss']!r}")
    for key in ("steady", "other"):
        if opt[key] not in OPTIMIZERS:
            raise _fail(path, f"claims.optimizer.{key}",
                        f"unknown optimizer {opt[key]!r}; known: {', '.join(OPTIMIZERS)}")

    grid = Grid(path=path, raw=raw, description=str(raw.get("description", "")), smoke=bool(raw.get("smoke", False)),
                epochs=epochs, train_stride=stride, patience=patience, threads=threads, seeds=seeds, losses=loss_table,
                variants=variants, extra_cells=extra_cells, claims={"repairs": [], **claims},
                determinism_cell=raw.get("determinism_cell"),
                sha256=hashlib.sha256(path.read_bytes()).hexdigest())
    grid.cells = expand(grid, scale)
    names = [c.name for c in grid.cells]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise _fail(path, "extra_cells", f"cells defined twice: {', '.join(duplicates)}")
    if grid.determinism_cell is not None and grid.determinism_cell not in names:
        raise _fail(path, "determinism_cell", f"no cell named {grid.determinism_cell!r}")
    return grid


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
                          batch_size=v["batch_size"], patience=grid.patience, threads=grid.threads))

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

def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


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
    return cfg


def cell_config(cell: Cell, data_sha256: str, device: str, train_windows: int, data_dir: Path) -> dict:
    """What a cell's result depends on: compared on resume. The data folder's path is left out
    (moving it changes nothing); its meta.json checksum is in. The code is not (a commit that
    changes no default should not retrain the grid); each result records the commit it ran at."""
    config: dict = {"cell": cell.to_dict(), "data_sha256": data_sha256, "device": device,
                    # every hyper-parameter with its default filled in: a changed default is a changed cell
                    "model_hparams": asdict(models.config_class(cell.model)(**cell.params))}
    if cell.trained:
        train_cfg = train_config(cell, data_dir, device, train_windows).to_dict()
        train_cfg["data"].pop("path")
        config["train"] = train_cfg
    return json.loads(json.dumps(config, sort_keys=True))  # the form it has once read back


def _differences(stored: Any, wanted: Any, prefix: str = "") -> list[str]:
    if isinstance(stored, dict) and isinstance(wanted, dict):
        out = []
        for key in sorted(set(stored) | set(wanted)):
            out += _differences(stored.get(key), wanted.get(key), f"{prefix}{key}.")
        return out
    return [] if stored == wanted else [f"{prefix[:-1]}: stored {stored!r}, requested {wanted!r}"]


def read_history(run: Path) -> list[dict]:
    """Per epoch: epoch, train_loss, val_loss, val_mae (from metrics.jsonl)."""
    history = []
    path = run / "metrics.jsonl"
    if path.exists():
        for line in path.read_text(encoding="utf-8").splitlines():
            r = json.loads(line)
            history.append({k: r.get(k) for k in ("epoch", "train_loss", "val_loss", "val_mae", "seconds")})
    return history


def run_cell(cell: Cell, config: dict, data: PreparedData, folder: Path, device: str) -> dict:
    """Train (unless the baseline) and evaluate one cell in `folder`; write folder/result.json."""
    clear_run(folder, also=("result.json",))  # an interrupted or outdated cell: start it again
    folder.mkdir(parents=True)
    start = time.perf_counter()
    # CPU seconds of this process (all threads) too: on a shared machine the wall time says more
    # about the neighbours than about the cell
    cpu_start = time.process_time()
    stopped, epochs, history, best_val = "-", 0, [], None
    if cell.trained:
        cfg = Config.from_dict(config["train"])
        cfg.data.path = str(data.root)
        result = train(cfg, folder, progress=False)
        stopped, epochs = result.stopped, result.epochs
        best_val = result.best_mae
        history = read_history(folder)
    train_s = time.perf_counter() - start
    record: dict = {"format": RESULT_FORMAT, "version": RESULT_VERSION, "name": cell.name, "config": config,
                    "epochs": epochs, "stopped": stopped, "history": history, "best_val_mae": best_val,
                    "created": datetime.now(timezone.utc).isoformat(timespec="seconds"), "git": _git_commit()}
    if cell.trained and not (folder / "best.pt").exists():
        record.update(mae=None, failed=f"no checkpoint: training stopped ({stopped}) before a finite epoch")
    else:
        predictor = (Predictor.from_checkpoint(folder / "best.pt", device=device) if cell.trained
                     else zero_velocity_predictor(data))
        report = evaluate(predictor, data, "test")
        record.update({key: report[key] for key in ("windows", "mae", "geodesic", "mpjpe", "plausibility")})
        record["per_action"] = {a: {k: r[k] for k in ("windows", "mae", "geodesic", "mpjpe", "plausibility")}
                                for a, r in report["per_action"].items()}
    record["train_s"] = train_s
    record["wall_s"] = time.perf_counter() - start
    record["eval_s"] = record["wall_s"] - train_s
    record["cpu_s"] = time.process_time() - cpu_start
    atomic_write_text(folder / "result.json", json.dumps(record, indent=1, sort_keys=True) + "\n")
    return record


def stored_result(folder: Path, config: dict) -> dict | None:
    """The cell's result if it is done with this configuration; None if not done; raises if it was
    done with another configuration."""
    path = folder / "result.json"
    if not path.exists():
        return None
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise MotionFileError(path, f"not valid JSON ({err}); delete the folder to run the cell again") from None
    if record.get("config") != config:
        diff = _differences(record.get("config") or {}, config)
        shown = "; ".join(diff[:4]) + (f"; and {len(diff) - 4} more" if len(diff) > 4 else "")
        raise MotionpredError(f"{path}: this cell was run with another configuration ({shown}); use another "
                              f"--out, or delete {folder} to run it again")
    return record


# ----------------------------------------------------------------------------------------------
# the checks

def _mae_numbers(record: dict) -> dict[str, float]:
    out = {f"mae@{h}": v for h, v in record["mae"].items()}
    for action, r in record.get("per_action", {}).items():
        out.update({f"{action} mae@{h}": v for h, v in r["mae"].items()})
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

def _git_commit() -> str:
    repo = Path(motionpred.__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=repo, capture_output=True,
                                text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "motionpred"], cwd=repo).returncode != 0
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit + (" with uncommitted changes in motionpred/" if dirty else "")


def machine_info(device: str) -> dict:
    import scipy

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    dev = device
    if device == "cuda":
        dev = f"cuda ({torch.cuda.get_device_name(0)})"
    return {"machine": {"cpu": cpu_model(), "platform": platform.platform(), "cores": cores,
                        "torch_threads": torch.get_num_threads(), "device": dev},
            "versions": {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
                         "scipy": scipy.__version__, "motionpred": motionpred.__version__, "git": _git_commit()}}


def select(cells: Sequence[Cell], only: str | None) -> list[Cell]:
    """The cells whose name contains `only`, and always the baseline (the reference row and check)."""
    if not only:
        return list(cells)
    chosen = [c for c in cells if only in c.name or not c.trained]
    if not any(c.trained for c in chosen) and not any(only in c.name for c in cells):
        raise MotionpredError(f"--only {only!r} matches no cell; cells look like {cells[-1].name}")
    return chosen


def run_grid(grid: Grid, data_dir: str | os.PathLike, out: str | os.PathLike, device: str = "auto",
             only: str | None = None, progress: bool = True, command: str = "", publish: str | None = None,
             scale: float = 1.0) -> dict:
    """Run (or resume) every selected cell, then the checks; write OUT/results.json and OUT/report.md."""
    started = time.perf_counter()
    data_dir = Path(data_dir).resolve()
    out = Path(out)
    data = PreparedData(data_dir)
    device = choose_device(device).type
    data_sha = file_sha256(data_dir / "meta.json")
    train_windows = len(WindowDataset(data, "train", stride=grid.train_stride))
    cells = select(grid.cells, only)
    if not any(not c.trained for c in cells):
        raise MotionFileError(grid.path, f"no {BASELINE} variant: the report needs the baseline row", key="variants")

    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out):  # one grid run at a time in a folder
        records: dict[str, dict] = {}
        trained_now = 0
        bar = tqdm(cells, desc="cells", unit="cell", disable=not progress)
        for cell in bar:
            bar.set_postfix_str(cell.name)
            config = cell_config(cell, data_sha, device, train_windows, data_dir)
            folder = out / "runs" / cell.name
            record = stored_result(folder, config)
            if record is None:
                log.info("running %s", cell.name)
                record = run_cell(cell, config, data, folder, device)
                trained_now += 1
            records[cell.name] = record
        bar.close()

        checks: dict = {}
        determinism_s = 0.0
        trained = [c for c in cells if c.trained and records[c.name].get("mae") is not None]
        if trained:
            done = [c.name for c in trained if (out / "determinism" / c.name / "result.json").exists()]
            if grid.determinism_cell in records:
                name = grid.determinism_cell
            elif done:
                name = done[0]  # checked before: keep that check rather than train another cell
            else:
                name = min(trained, key=lambda c: (records[c.name]["train_s"], c.name)).name
            cell = next(c for c in cells if c.name == name)
            config = cell_config(cell, data_sha, device, train_windows, data_dir)
            folder = out / "determinism" / name
            again = stored_result(folder, config)
            if again is None:
                log.info("determinism: training %s again", name)
                again = run_cell(cell, config, data, folder, device)
                trained_now += 1
            checks["determinism"] = determinism_check(records[name], again, folder)
            determinism_s = again["wall_s"]
        baseline = next(records[c.name] for c in cells if not c.trained)
        checks["zero_velocity"] = zero_velocity_check(data_dir, baseline)

        aggregate = experiment_report.aggregate(list(records.values()), grid.claims)
        info = machine_info(device)
        meta = {
            "command": command, "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            **info, "data": str(data_dir), "data_name": data_dir.name, "data_sha256": data_sha,
            "test_windows": baseline["windows"], "fps": data.fps,
            "grid_file": str(grid.path), "grid_sha256": grid.sha256, "grid_description": grid.description,
            "smoke": grid.smoke, "cells": len(cells), "only": only, "losses": grid.losses,
            "budget": {"base_epochs": grid.epochs, "scale": scale, "epochs": scaled_epochs(grid.epochs, scale),
                       "train_stride": grid.train_stride, "train_windows": train_windows, "threads": grid.threads},
            "grid_wall_s": sum(r["wall_s"] for r in records.values()) + determinism_s,
            "trained_now": trained_now,
        }
        results = {"format": RESULTS_FORMAT, "version": RESULT_VERSION, "meta": meta, "claims_config": grid.claims,
                   "variants": grid.variants, "cells": records, "checks": checks, "aggregate": aggregate,
                   "ground_truth_plausibility": baseline["plausibility"]["ground_truth"]}
        meta["invocation_wall_s"] = time.perf_counter() - started
        report = experiment_report.render_report(results)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "results.json", json.dumps(results, indent=1, sort_keys=True, default=_json_default) + "\n")
        atomic_write_text(out / "report.md", report)
        if publish:
            atomic_write_text(publish, report)
        return results


def _json_default(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")

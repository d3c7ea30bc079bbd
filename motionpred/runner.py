"""Training cells: a list of (Config, run folder) trained, resumed or reused under one rule.

A *cell* is one training run: a `Config` and the folder `train.train` writes it into, plus a
small description the caller attaches (a sweep's swept values, a benchmark's variant and seed).
`run_cells` brings every cell to a finished ``result.json`` and returns the records. What a cell's
result depends on is its *identity* (`cell_identity`): the training config (every key, the data
folder's path left out), the checksum of the data folder's ``meta.json``, the device, the model's
hyper-parameters with their defaults filled in, and the caller's description.

The one resume rule, checked for every cell before any cell trains:
- a folder whose stored identity (in ``result.json``, ``train.json`` or train's ``config.json``)
  differs from the wanted one is an error naming the differing keys; nothing is changed;
- a finished cell (``result.json``) is reused;
- a cell whose training finished (``train.json``) is evaluated;
- an unfinished cell with a ``last.pt`` is resumed (``train(..., resume=True)``), one without is
  trained (train clears what a start killed before its first checkpoint left, and nothing else).

Each step's file is written to a temporary name and renamed (`motionpred._io`), so a killed
process leaves a cell in one of those states. Training is seeded and a resumed run continues
from its checkpoint's RNG and data order, so a resumed cell ends with the numbers of an
uninterrupted one. Every record carries the git commit (and whether tracked files had
uncommitted changes) of the code that trained it, read when its training call started (for a
resumed cell, the resuming call's; ``resumed`` says so), and the machine.

The folder of cells is the caller's: it holds the lock that keeps a second process out.

Several workers: `SharedCells` lets worker processes, on one machine or many, share the cells
through an Optuna study in an RDB storage (``sqlite:///grid.db`` on one machine, a PostgreSQL or
MySQL URL for many; the cells' folders on a filesystem every worker sees, at the same path).
Each cell is one trial enqueued (``enqueue_trial``) by whichever worker finds it neither finished
nor queued nor running; a worker pops the waiting trials one at a time (`Study.optimize`, whose
pop is atomic in the database) and holds the cell's lock, a hidden file beside its folder, while it
trains and scores it under the rule above. A worker's trial records a heartbeat; one whose worker
has been silent for `GRACE_HEARTBEATS` heartbeats (killed, its machine gone) is failed by the next
worker that looks (`fail_stale_trials`) and queued again by Optuna's
`RetryHeartbeatStaleTrialCallback`, so another worker, or a restarted one, resumes the cell from its
``last.pt`` to the numbers of an uninterrupted run. A worker ends when no trial is waiting or
running, so idle workers stay to take up a dead one's cell.

Why Optuna's storage rather than Ray: it needs only a database that every machine reaches and one
pip package, and its trial queue already holds what a grid of long cells needs (an atomic hand-out,
heartbeats, a dead worker's trial queued again). Ray would add a cluster to start and keep alive (a
head node, its ports, an object store) for a queue of a few dozen jobs, and its fault tolerance
re-runs a task from the start where a cell here resumes from the files it left.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import platform
import re
import subprocess
import time
import uuid
import warnings
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import motionpred
from motionpred import models
from motionpred._io import LOCK_NAME, TEMPORARY_NAME, FolderLock, atomic_write_text, sibling_lock
from motionpred.config import Config
from motionpred.dataset import PreparedData
from motionpred.errors import MotionFileError, MotionpredError
from motionpred.machine import cpu_model

log = logging.getLogger(__name__)

RESULT_FILE = "result.json"  # a finished cell: identity, training record and scores
TRAIN_FILE = "train.json"  # a cell whose training finished (how it ended), not yet evaluated
CONFIG_FILE = "config.json"  # written by train at its start
RESULT_FORMAT = "motionpred-cell"
RESULT_VERSION = 1
BASELINE = "zero_velocity"  # a cell without a Config: the model that needs no training
# what run_cells does with a cell, decided before anything trains
REUSE, EVALUATE, RESUME, TRAIN = "reuse", "evaluate", "resume", "train"
# differences named in an error message; the rest are counted
SHOWN_DIFFERENCES = 5
# several workers (SharedCells)
OPTUNA_OLDEST = (4, 9)  # RetryHeartbeatStaleTrialCallback and RDBStorage(heartbeat_stale_trial_callback=)
HEARTBEAT_S = 10  # a worker records that it is alive this often (seconds), and looks for work as often
GRACE_HEARTBEATS = 3  # heartbeats missed before a worker's cell is taken as abandoned and queued again
MAX_RETRIES = 3  # a cell whose workers die more often is left unfinished (a later worker queues it again)
SQLITE_TIMEOUT_S = 60  # how long a worker waits for another's write to a SQLite storage
OWNER_ATTR = "motionpred_owner"  # the study's user attribute naming the caller's folder of cells

Score = Callable[["motionpred.predict.Predictor", PreparedData], dict]
Value = Callable[[dict], "float | None"]  # a finished cell's record -> the study's objective (None: none)


@dataclass
class Cell:
    """One training run of a grid."""

    name: str  # for messages and records
    folder: Path  # the run folder (train's), where result.json goes too
    config: Config | None  # None: the zero-velocity baseline, evaluated without training
    describe: dict = field(default_factory=dict)  # plain JSON from the caller; part of the identity


@dataclass
class CellsResult:
    records: dict[str, dict]  # cell name -> its result.json record, in the order of the cells
    trained: list[str] = field(default_factory=list)  # trained from the start by this call
    resumed: list[str] = field(default_factory=list)  # resumed from their last.pt by this call
    evaluated: list[str] = field(default_factory=list)  # trained before, evaluated by this call
    reused: list[str] = field(default_factory=list)  # finished before this call


# ----------------------------------------------------------------------------------------------
# files, differences, provenance

def read_json(path: str | os.PathLike) -> Any:
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise MotionFileError(path, f"not valid JSON ({err.msg})", line=err.lineno) from None


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Sorted keys and one space of indent, through a temporary file renamed into place."""
    atomic_write_text(path, json.dumps(obj, indent=1, sort_keys=True) + "\n")


def plain(obj: Any) -> Any:
    """`obj` in the form it has once written as JSON and read back (tuples become lists, ...)."""
    return json.loads(json.dumps(obj, sort_keys=True))


def config_differences(stored: Any, wanted: Any, prefix: str = "") -> list[str]:
    """Every key where two nested dicts differ, as ``a.b: stored X, wanted Y``, sorted by key."""
    if isinstance(stored, dict) and isinstance(wanted, dict):
        out = []
        for key in sorted(set(stored) | set(wanted)):
            out += config_differences(stored.get(key), wanted.get(key), f"{prefix}{key}.")
        return out
    return [] if stored == wanted else [f"{prefix[:-1] or '(all)'}: stored {stored!r}, wanted {wanted!r}"]


def describe_differences(differences: Sequence[str]) -> str:
    shown = "; ".join(differences[:SHOWN_DIFFERENCES])
    more = len(differences) - SHOWN_DIFFERENCES
    return shown + (f"; and {more} more" if more > 0 else "")


def file_sha256(path: str | os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def git_state() -> dict:
    """{"commit": HEAD's full hash, "dirty": whether tracked files differ from it} of the checkout
    motionpred is imported from; both None when it is not a git checkout (an installed package)."""
    repo = Path(motionpred.__file__).resolve().parent.parent
    unknown = {"commit": None, "dirty": None}
    try:
        top = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=repo, capture_output=True, text=True)
        if top.returncode != 0 or Path(top.stdout.strip()).resolve() != repo:
            return unknown
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True,
                                check=True).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                                capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return unknown
    return {"commit": commit, "dirty": bool(status.strip())}


def machine_info(device: str) -> dict:
    """The machine and the library versions, for the records and reports."""
    import numpy as np
    import scipy
    import torch

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    shown = f"cuda ({torch.cuda.get_device_name(0)})" if device == "cuda" else device
    return {"machine": {"cpu": cpu_model(), "platform": platform.platform(), "cores": cores,
                        "torch_threads": torch.get_num_threads(), "device": shown},
            "versions": {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
                         "scipy": scipy.__version__, "motionpred": motionpred.__version__}}


# ----------------------------------------------------------------------------------------------
# one cell

def cell_device(cell: Cell) -> str:
    """The device the cell trains and is evaluated on ("cpu", "cuda"); the baseline runs on the CPU."""
    if cell.config is None:
        return "cpu"
    from motionpred.train import choose_device

    return choose_device(cell.config.train.device).type


def training_config(cfg: Config) -> dict:
    """A Config as the identity holds it: every key but the data folder's path (moving the
    folder changes nothing; its meta.json checksum stands for its contents)."""
    d = plain(cfg.to_dict())
    d["data"].pop("path", None)
    return d


def cell_identity(cell: Cell, data_sha256: str) -> dict:
    """What the cell's result depends on, compared with the stored one before a folder is used."""
    identity: dict = {"cell": cell.describe, "data_sha256": data_sha256, "device": cell_device(cell)}
    if cell.config is not None:
        identity["train"] = training_config(cell.config)
        # every hyper-parameter with its default filled in: a changed default is a changed cell
        identity["model_hparams"] = asdict(models.config_class(cell.config.model.name)(**cell.config.model.params))
    else:
        identity["model"] = BASELINE
    return plain(identity)


def _refuse(path: Path, cell: Cell, differences: list[str]) -> MotionpredError:
    return MotionpredError(f"{path}: cell {cell.name} was run with another configuration "
                           f"({describe_differences(differences)}); nothing was changed: use another output "
                           "folder, or the settings it was run with")


def cell_state(cell: Cell, identity: dict) -> str:
    """What `run_cells` will do with the cell (REUSE, EVALUATE, RESUME or TRAIN); a MotionpredError
    if its folder holds a run of another configuration or files no run wrote."""
    folder = cell.folder
    if folder.exists() or folder.is_symlink():
        if not folder.is_dir():
            raise MotionpredError(f"{folder}: is a file; cell {cell.name} needs a folder there")
    else:
        return TRAIN if cell.config is not None else EVALUATE
    for name, state in ((RESULT_FILE, REUSE), (TRAIN_FILE, EVALUATE)):
        path = folder / name
        if path.exists():
            record = read_json(path)
            if not isinstance(record, dict):
                raise MotionFileError(path, "expected an object")
            if name == RESULT_FILE and (record.get("format"), record.get("version")) != (RESULT_FORMAT,
                                                                                         RESULT_VERSION):
                raise MotionFileError(path, f"not a result of this runner (format {record.get('format')!r}, "
                                            f"version {record.get('version')!r}; expected {RESULT_FORMAT!r}, "
                                            f"version {RESULT_VERSION}): written by another program or an older "
                                            "motionpred; nothing was changed: use another output folder")
            stored = record.get("config")
            differences = config_differences(stored if isinstance(stored, dict) else {}, identity)
            if differences:
                raise _refuse(path, cell, differences)
            return state
    if cell.config is None:
        return EVALUATE
    path = folder / CONFIG_FILE
    if path.exists():
        stored = read_json(path)
        if not isinstance(stored, dict) or not isinstance(stored.get("data"), dict):
            raise MotionFileError(path, "not a training configuration")
        stored = dict(stored, data={k: v for k, v in stored["data"].items() if k != "path"})
        differences = config_differences({"train": stored}, {"train": identity["train"]})
        if differences:
            raise _refuse(path, cell, differences)
        return RESUME if (folder / "last.pt").exists() else TRAIN
    entries = sorted(e.name for e in folder.iterdir() if e.name != LOCK_NAME and not TEMPORARY_NAME.match(e.name))
    if entries:
        raise MotionpredError(f"{folder}: holds files no run wrote ({', '.join(entries[:3])}"
                              f"{', ...' if len(entries) > 3 else ''}); cell {cell.name} needs that folder: "
                              "move them away or use another output folder")
    return TRAIN


def read_history(run: Path) -> list[dict]:
    """Per epoch: epoch, train_loss, val_loss, val_mae, seconds, elapsed_s and precision (from
    metrics.jsonl; precision None in runs trained before train recorded it)."""
    path = run / "metrics.jsonl"
    if not path.exists():
        return []
    keys = ("epoch", "train_loss", "val_loss", "val_mae", "seconds", "elapsed_s", "precision")
    return [{k: r.get(k) for k in keys} for r in map(json.loads, path.read_text(encoding="utf-8").splitlines())]


def _train(cell: Cell, identity: dict, resume: bool, progress: bool) -> dict:
    from motionpred.train import train

    git = git_state()  # the code that trains it, read before it starts
    cpu_start, start = time.process_time(), time.perf_counter()
    result = train(cell.config, cell.folder, resume=resume, progress=progress)
    record = {"config": identity, "epochs": result.epochs, "stopped": result.stopped,
              "windows_per_s": result.windows_per_s, "best_val_mae": result.best_mae, "git": git,
              "resumed": resume, "machine": machine_info(identity["device"]),
              # this call's time; a resumed cell's earlier part is in its history's elapsed_s
              "train_call_s": time.perf_counter() - start, "cpu_s": time.process_time() - cpu_start}
    write_json(cell.folder / TRAIN_FILE, record)
    return record


def _evaluate(cell: Cell, identity: dict, train_record: dict | None, data: PreparedData, score: Score) -> dict:
    from motionpred.evaluate import zero_velocity_predictor
    from motionpred.predict import Predictor

    start, cpu_start = time.perf_counter(), time.process_time()
    history = read_history(cell.folder) if cell.config is not None else []
    if train_record is None:  # the baseline: nothing trained
        train_record = {"epochs": 0, "stopped": "-", "windows_per_s": None, "best_val_mae": None, "git": git_state(),
                        "resumed": False, "machine": machine_info(identity["device"]), "cpu_s": 0.0}
    record = {"format": RESULT_FORMAT, "version": RESULT_VERSION, "name": cell.name, "config": identity,
              **{k: train_record.get(k) for k in ("epochs", "stopped", "windows_per_s", "best_val_mae", "git",
                                                  "resumed", "machine")},
              "history": history, "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
              # wall seconds of training over every call that trained it (train accumulates them)
              "train_s": (history[-1].get("elapsed_s") or 0.0) if history else 0.0}
    best = cell.folder / "best.pt"
    if cell.config is not None and not best.exists():
        record["failed"] = f"no checkpoint: training stopped ({record['stopped']}) before a finite epoch"
        record["parameters"] = None
    else:
        predictor = (Predictor.from_checkpoint(best, device=identity["device"]) if cell.config is not None
                     else zero_velocity_predictor(data))
        record["parameters"] = sum(p.numel() for p in predictor.model.parameters())
        record.update(score(predictor, data))
    record["eval_s"] = time.perf_counter() - start
    record["wall_s"] = record["train_s"] + record["eval_s"]
    record["cpu_s"] = (train_record.get("cpu_s") or 0.0) + time.process_time() - cpu_start
    cell.folder.mkdir(parents=True, exist_ok=True)
    write_json(cell.folder / RESULT_FILE, record)
    return record


def baseline_scores(data: PreparedData, score: Score) -> dict:
    """`score` of the zero-velocity predictor (the bar a model must clear) on `data`."""
    from motionpred.evaluate import zero_velocity_predictor

    return score(zero_velocity_predictor(data), data)


# ----------------------------------------------------------------------------------------------
# the cells

def run_cells(cells: Sequence[Cell], data: PreparedData, score: Score, progress: bool = False,
              cells_bar: bool = False) -> CellsResult:
    """Bring every cell to a finished result.json under the module's rule; returns the records.

    Every cell trains on `data` (its config's data path is replaced by `data.root`) and is scored
    by `score(predictor, data)` -> plain JSON dict, merged into its record. Every folder is
    checked before any cell trains. progress: train's per-epoch bars; cells_bar: one bar over
    the cells."""
    _check_cells(cells)
    data_sha = file_sha256(Path(data.root) / "meta.json")
    cells = [_on_data(c, data) for c in cells]
    plan = []
    for cell in cells:
        identity = cell_identity(cell, data_sha)
        plan.append((cell, identity, cell_state(cell, identity)))

    from tqdm.auto import tqdm

    result = CellsResult(records={})
    bar = tqdm(plan, desc="cells", unit="cell", disable=not cells_bar)
    for number, (cell, identity, state) in enumerate(bar, start=1):
        bar.set_postfix_str(cell.name)
        _run_cell(cell, identity, state, data, score, progress, result, f"[{number}/{len(plan)}] {cell.name}")
    bar.close()
    return result


def _run_cell(cell: Cell, identity: dict, state: str, data: PreparedData, score: Score, progress: bool,
              result: CellsResult, where: str) -> dict:
    """Bring one cell from `state` to its result.json; its name goes in the list of `result` that says how."""
    if state == REUSE:
        log.info("%s: finished before, reused", where)
        result.records[cell.name] = read_json(cell.folder / RESULT_FILE)
        result.reused.append(cell.name)
        return result.records[cell.name]
    train_record = None
    if state in (TRAIN, RESUME):
        log.info("%s: %s", where, "resuming from its last.pt" if state == RESUME else "training")
        train_record = _train(cell, identity, state == RESUME, progress)
        (result.resumed if state == RESUME else result.trained).append(cell.name)
    elif cell.config is not None:
        train_record = read_json(cell.folder / TRAIN_FILE)
        result.evaluated.append(cell.name)
    else:
        result.evaluated.append(cell.name)
    result.records[cell.name] = _evaluate(cell, identity, train_record, data, score)
    return result.records[cell.name]


def _check_cells(cells: Sequence[Cell]) -> None:
    names = [c.name for c in cells]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise MotionpredError(f"cells named twice: {', '.join(repeated)}")
    folders = [Path(c.folder).resolve() for c in cells]
    shared = sorted({str(f) for f in folders if folders.count(f) > 1})
    if shared:
        raise MotionpredError(f"cells sharing a folder: {', '.join(shared)}")


def _on_data(cell: Cell, data: PreparedData) -> Cell:
    if cell.config is None:
        return Cell(cell.name, Path(cell.folder), None, cell.describe)
    cfg = Config.from_dict(cell.config.to_dict())  # validated; the caller's Config is not changed
    cfg.data.path = str(data.root)
    return Cell(cell.name, Path(cell.folder), cfg, cell.describe)


# ----------------------------------------------------------------------------------------------
# several workers: the cells shared through an Optuna study

class _Busy(MotionpredError):
    """A lock that another running process holds."""


class _Abandoned(Exception):
    """This worker's trial was failed or told by another worker while this one ran it."""


class _WaitableLock(FolderLock):
    def _busy(self, record: dict) -> MotionpredError:
        return _Busy(str(super()._busy(record)))


@contextmanager
def waiting_for_lock(lock_path: Path, what: str | os.PathLike, poll_s: float,
                     timeout_s: float | None = None) -> Iterator[None]:
    """Hold the `FolderLock` at `lock_path`, waiting while another process holds it (at most
    `timeout_s` seconds, then the lock's message naming the holder)."""
    lock = _WaitableLock(lock_path, what)
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while True:
        try:
            lock.acquire()
            break
        except _Busy:
            if deadline is not None and time.monotonic() >= deadline:
                raise
            time.sleep(poll_s)
    try:
        yield
    finally:
        lock.release()


def cell_lock_path(cell: Cell) -> Path:
    """A cell's lock for its workers: a hidden file beside its folder (train holds the one inside it)."""
    return sibling_lock(cell.folder).path


def shown_url(url: str) -> str:
    """A storage URL for messages: its password, if any, as ***."""
    return re.sub(r"(://[^:/@]*:)[^@/]*@", r"\1***@", url)


def _optuna():
    try:
        import optuna
    except ImportError:
        raise MotionpredError("--storage: needs optuna, which is not installed (pip install "
                              "'motionpred[sweep]')") from None
    found = tuple(int(p) for p in re.findall(r"\d+", optuna.__version__)[:2])
    if found < OPTUNA_OLDEST:
        raise MotionpredError(f"--storage: needs optuna >= {'.'.join(map(str, OPTUNA_OLDEST))}, found "
                              f"{optuna.__version__} (pip install -U 'motionpred[sweep]')")
    return optuna


def check_storage(url: str) -> None:
    """Refuse, before anything is written, a storage URL no worker could share: one that is not a
    database URL, names a driver that is not installed, or a SQLite database in memory or in a
    folder that does not exist. (A server that cannot be reached is found when it is opened.)"""
    _optuna()
    import sqlalchemy

    try:
        parsed = sqlalchemy.engine.make_url(url)
        sqlalchemy.create_engine(parsed).dispose()  # loads the driver; connects to nothing
    except Exception as err:
        raise MotionpredError(f"--storage {shown_url(url)}: not a database URL that Optuna can use "
                              f"({_first_line(err)})") from None
    if parsed.get_backend_name() == "sqlite":
        if parsed.database in (None, "", ":memory:"):
            raise MotionpredError(f"--storage {url}: a SQLite database in memory cannot be shared; "
                                  "name a file: sqlite:///PATH.db")
        folder = Path(parsed.database).parent
        if not folder.is_dir():
            raise MotionpredError(f"--storage {url}: no folder {folder} for the SQLite file")


class SharedCells:
    """The cells of one folder shared by worker processes through an Optuna study (see the module's
    docstring). `add` queues a worker's cells, `work` takes queued cells until none is left.

    storage: an RDB URL (``sqlite:///grid.db``, ``postgresql://user:password@host/db``); study: the
    study's name; root: the folder holding every cell's folder; owner: an id the caller keeps in
    that folder, recorded in the study when it is made: a study made for another folder (the same
    path on another machine's disk, or a folder deleted and made again) is refused. heartbeat_s:
    how often a worker tells the storage it is alive, and how often an idle one looks for work."""

    def __init__(self, storage: str, study: str, root: str | os.PathLike, owner: str,
                 heartbeat_s: int = HEARTBEAT_S):
        check_storage(storage)
        optuna = self._optuna = _optuna()
        self.root = Path(root)
        self.heartbeat_s = heartbeat_s
        self.url = shown_url(storage)
        with warnings.catch_warnings():  # the heartbeat is an experimental feature of Optuna's
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            try:
                kwargs = {"connect_args": {"timeout": SQLITE_TIMEOUT_S}} if storage.startswith("sqlite") else {}
                self.storage = optuna.storages.RDBStorage(
                    storage, engine_kwargs=kwargs, heartbeat_interval=heartbeat_s,
                    grace_period=GRACE_HEARTBEATS * heartbeat_s,
                    heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(
                        max_retry=MAX_RETRIES))
                self.study = optuna.create_study(storage=self.storage, study_name=study, load_if_exists=True,
                                                 direction="minimize")
            except Exception as err:  # sqlalchemy's: no server, a refused login, a file it cannot write
                raise MotionpredError(f"--storage {self.url}: cannot open it as an Optuna storage "
                                      f"({_first_line(err)})") from None
        recorded = self.study.user_attrs.get(OWNER_ATTR)
        if recorded is None and not self.study.get_trials(deepcopy=False):
            self.study.set_user_attr(OWNER_ATTR, owner)
        elif recorded != owner:
            raise MotionpredError(f"--storage {self.url}: its study {study!r} was made for another folder than "
                                  f"{self.root} (the same path on another machine, or a folder made again): "
                                  "every worker needs the one folder, on a filesystem they all see; to start "
                                  f"over, delete the study (optuna delete-study --study-name {study!r} "
                                  "--storage URL) or use another database")
        self.owner = owner

    def _queued(self) -> dict[str, list]:
        """Cell name -> its trials waiting or running."""
        T = self._optuna.trial.TrialState
        queued: dict[str, list] = {}
        for trial in self.study.get_trials(deepcopy=False, states=(T.WAITING, T.RUNNING)):
            queued.setdefault(trial.user_attrs.get("cell"), []).append(trial)
        return queued

    def add(self, cells: Sequence[Cell], data: PreparedData) -> list[str]:
        """Check every cell's folder as `run_cells` does, then queue the cells that are neither finished
        (a result.json) nor waiting nor running; returns their names. The caller holds the lock of
        `root` meanwhile, so that two workers starting together queue a cell once."""
        _check_cells(cells)
        data_sha = file_sha256(Path(data.root) / "meta.json")
        cells = [_on_data(c, data) for c in cells]
        for cell in cells:
            cell_state(cell, cell_identity(cell, data_sha))
        queued, added = self._queued(), []
        for cell in cells:
            if cell.name in queued or (cell.folder / RESULT_FILE).exists():
                continue
            self._enqueue(cell)
            added.append(cell.name)
        return added

    def _enqueue(self, cell: Cell) -> None:
        folder = Path(cell.folder).resolve().relative_to(self.root.resolve())
        # everything a worker needs to rebuild the cell, so that any worker can take any cell
        self.study.enqueue_trial({}, user_attrs={
            "cell": cell.name, "folder": folder.as_posix(), "describe": plain(cell.describe),
            "config": None if cell.config is None else plain(cell.config.to_dict())})

    def work(self, data: PreparedData, score: Score, value: Value, progress: bool = False) -> CellsResult:
        """Take waiting cells one at a time and bring each to its result.json under the module's rule,
        until no cell is waiting or running: a worker with nothing to take waits for the others, to
        take up the cell of one that dies. value(record): the trial's value (the study minimises it;
        None: the trial is marked pruned, e.g. a cell whose training failed). A worker that finds the
        last waiting cell popped under it leaves a pruned trial without a cell (Optuna makes a new
        trial when none is waiting); no cell is run twice for it."""
        optuna = self._optuna
        T = optuna.trial.TrialState
        data_sha = file_sha256(Path(data.root) / "meta.json")
        result = CellsResult(records={})
        # the trial this worker holds: {"trial": number, "attrs": its user attributes, "finished": True
        # once the cell's result.json is written}
        taken: dict = {}

        def objective(trial) -> float:
            attrs = trial.user_attrs
            taken.update(trial=trial.number, attrs=attrs)
            if "cell" not in attrs:  # another worker popped the last waiting cell first
                raise optuna.TrialPruned("no cell was waiting")
            cfg = None if attrs["config"] is None else Config.from_dict(attrs["config"])
            cell = _on_data(Cell(attrs["cell"], self.root / attrs["folder"], cfg, attrs["describe"]), data)
            where = f"{cell.name} (trial {trial.number})"
            with waiting_for_lock(cell_lock_path(cell), cell.folder, self.heartbeat_s):
                identity = cell_identity(cell, data_sha)
                record = _run_cell(cell, identity, cell_state(cell, identity), data, score, progress, result,
                                   where)
            taken["finished"] = True
            if self.study.get_trials(deepcopy=False)[trial.number].state != T.RUNNING:
                # failed or told by another worker meanwhile: Optuna refuses a value now (see _failed_under_us)
                raise _Abandoned(f"trial {trial.number} was told by another worker")
            objective_value = value(record)
            if objective_value is None:
                raise optuna.TrialPruned(record.get("failed") or "no value to minimise")
            return float(objective_value)

        while True:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                optuna.storages.fail_stale_trials(self.study)  # a dead worker's cell: failed and queued again
            states = {t.state for t in self.study.get_trials(deepcopy=False, states=(T.WAITING, T.RUNNING))}
            if T.WAITING not in states:
                if T.RUNNING not in states:
                    return result
                time.sleep(self.heartbeat_s)  # another worker's cell: stay to take it up if that one dies
                continue
            taken.clear()
            try:
                self.study.optimize(objective, n_trials=1, gc_after_trial=False)
            except KeyboardInterrupt:
                self._requeue(taken)
                raise
            except (ValueError, AssertionError):
                # Optuna's refusal to tell a trial that another worker failed: a ValueError, or, when
                # that happened between our check and its tell, an assertion in its bookkeeping
                if not self._failed_under_us(taken):
                    raise

    def _requeue(self, taken: dict) -> None:
        """Queue an interrupted worker's cell again at once, for the other workers."""
        attrs = taken.get("attrs") or {}
        if "cell" in attrs and not (self.root / attrs["folder"] / RESULT_FILE).exists():
            self.study.enqueue_trial({}, user_attrs=attrs)
            log.info("%s: interrupted, queued again for another worker", attrs["cell"])

    def _failed_under_us(self, taken: dict) -> bool:
        """Whether this worker's trial was told by another worker while it ran, so that Optuna refuses
        the value: failed (this worker's heartbeat late by a whole grace period; the retried trial
        that another worker took reuses the cell's result.json once this worker releases the cell),
        or completed (two workers popped the same waiting trial, which a storage without row locks
        such as SQLite allows; the cell's lock ran it once, and the later worker reused its result)."""
        if not taken.get("finished"):
            return False
        T = self._optuna.trial.TrialState
        trial = self.study.get_trials(deepcopy=False)[taken["trial"]]
        if trial.state == T.FAIL:
            log.warning("%s: its trial %d was taken as abandoned while this worker ran it (heartbeat late); "
                        "its retry reuses the result", taken["attrs"].get("cell"), trial.number)
            return True
        if trial.state == T.COMPLETE:
            log.warning("%s: its trial %d was also taken and told by another worker; the cell ran once",
                        taken["attrs"].get("cell"), trial.number)
            return True
        return False


def new_owner_id() -> str:
    """An id for `SharedCells(owner=...)`, kept by the caller in its folder."""
    return uuid.uuid4().hex


def _first_line(err: Exception) -> str:
    text = str(err).strip().splitlines()
    first = text[0] if text else type(err).__name__
    return f"{type(err).__name__}: {first}" if type(err).__name__ not in first else first

"""Hyper-parameter sweeps: every combination of a grid trained, evaluated and summarised.

A grid is a list of axes ``key=v1,v2,...`` whose keys are config overrides as ``--set`` takes them
(``model.hidden``, ``optim.lr``, ``loss.outlier.vel``, ...). Every combination of one value per
axis is a cell of `motionpred.runner`: trained from the same base config into
``SWEEP_DIR/<slug>/``, where the slug names the combination (``hidden-64_heads-2``), then its
``best.pt`` is scored on the validation and test splits. The sweep folder holds

- ``sweep.json``   the base config and the grid (a later call must use the same base config);
- ``<slug>/``      a training run, plus the runner's ``train.json`` (how training ended) and
                   ``result.json`` (the values, the scores, the git commit that trained it),
                   each written when that step has finished;
- ``baseline.json`` zero-velocity's scores on the same splits;
- ``summary.csv``, ``summary.md``, ``summary.json``: one row per finished combination, sorted by
  validation MAE at the last horizon (24 frames on the benchmark; averaged over the validation
  actions that have test windows, the rule that chose each ``best.pt``), best first;
- ``sweep.png``    the metric against each swept value (`plots.plot_sweep`).

Resumable under the runner's one rule: a finished combination is reused, one killed during
training resumes from its ``last.pt``, one killed before its first checkpoint starts over, and a
combination folder run with another configuration is an error naming the keys. A grid can grow
between calls (new values of the same keys are new combinations, and the summary covers every
finished one); the keys and the base config cannot change.

Without a storage one process runs the sweep and holds the sweep folder's lock throughout. With
``storage`` (``--storage sqlite:///grid.db`` on one machine, a PostgreSQL or MySQL URL for many),
the same command started several times, on one machine or on several that see the sweep folder at
the same path, runs workers that share the grid through an Optuna study (`runner.SharedCells`):
each combination is trained once, by one worker holding its lock; a killed worker's combination is
taken up by another (or a restarted) worker after three heartbeats and resumed from its
``last.pt``. A worker holds the sweep folder's lock only while it records the grid and queues its
combinations, and again while it writes the summary, which every worker does once no combination
is waiting or running: it is the summary a single process writes. ``sweep.json`` then also names
the study and holds the id that ties it to this folder.
"""

from __future__ import annotations

import csv
import io
import itertools
import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from motionpred import models, representations, runner
from motionpred._io import LOCK_NAME, TEMPORARY_NAME, atomic_write_text, folder_lock, make_parent_folder
from motionpred.config import Config, apply_override, parse_value
from motionpred.dataset import PreparedData, WindowDataset
from motionpred.errors import MotionpredError
from motionpred.runner import read_json, write_json
from motionpred.tables import format_table

log = logging.getLogger(__name__)

SWEEP_FILE = "sweep.json"
BASELINE_FILE = "baseline.json"
SUMMARY_STEM = "summary"
PLOT_FILE = "sweep.png"
METRICS = {"validation": "val_mae", "test": "test_mae"}
# key prefixes left out of slugs: "model.hidden" reads as "hidden"
SLUG_DROP_PREFIXES = ("model.params.", "model.")
SLUG_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]")
# workers (a storage given): the sweep folder's lock is held briefly, by one worker at a time
FOLDER_LOCK_POLL_S = 0.5
FOLDER_LOCK_WAIT_S = 120  # then the holder is a sweep without --storage (hours), not a worker: say so
STUDY_PREFIX = "motionpred-sweep:"  # + the sweep folder's absolute path: the study's default name


@dataclass
class GridAxis:
    key: str  # a config key as --set takes it
    values: list[str]  # the values as typed, each applied as `key=value`

    @property
    def parsed(self) -> list[Any]:
        return [parse_value(v) for v in self.values]


@dataclass
class SweepResult:
    out: Path
    keys: list[str]
    rows: list[dict]  # finished combinations, best validation MAE first
    trained: list[str] = field(default_factory=list)  # slugs trained (or resumed) by this call
    skipped: list[str] = field(default_factory=list)  # slugs finished before this call (or by other workers)
    baseline: dict | None = None  # zero-velocity: {"val_mae": {...}, "test_mae": {...}}
    plot: Path | None = None
    unfinished: list[str] = field(default_factory=list)  # workers: slugs whose workers kept dying


def parse_grid(spec: str) -> GridAxis:
    """``model.hidden=64,128,256`` -> GridAxis("model.hidden", ["64", "128", "256"])."""
    key, eq, values = spec.partition("=")
    key = key.strip()
    items = [v.strip() for v in values.split(",")]
    if not eq or not key or not all(items):
        raise MotionpredError(f"--grid expects key=value1,value2,..., got {spec!r}")
    if len(set(items)) != len(items):
        raise MotionpredError(f"--grid {key}: a value is repeated in {values!r}")
    return GridAxis(key, items)


def slug(values: dict[str, str]) -> str:
    """A folder name for one combination: ``hidden-64_heads-2_outlier.vel-0.05``."""
    parts = []
    for key, value in values.items():
        for prefix in SLUG_DROP_PREFIXES:
            if key.startswith(prefix):
                key = key[len(prefix):]
                break
        parts.append(f"{key}-{value}")
    return SLUG_UNSAFE.sub("_", "_".join(parts))


def combinations(axes: Sequence[GridAxis]) -> list[dict[str, str]]:
    """Every combination, the first axis varying slowest: [{key: value, ...}, ...]."""
    keys = [a.key for a in axes]
    return [dict(zip(keys, combo)) for combo in itertools.product(*(a.values for a in axes))]


def combination_config(base: Config, values: dict[str, str]) -> Config:
    """The base config with one combination's overrides applied (the base is not changed)."""
    cfg = Config.from_dict(base.to_dict(), validate=False)  # the base alone may not be valid (heads=3, hidden=...)
    for key, value in values.items():
        apply_override(cfg, f"{key}={value}")
    return cfg.validate()


def _check_axes(axes: Sequence[GridAxis]) -> None:
    if not axes:
        raise MotionpredError("a sweep needs at least one --grid key=value1,value2,...")
    keys = [a.key for a in axes]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise MotionpredError(f"--grid key(s) given twice: {', '.join(repeated)}")


def _check_builds(cfg: Config, data: PreparedData, name: str) -> None:
    """Build the combination's model once, so a bad value fails before anything trains."""
    try:
        models.build(cfg.model.name, data.num_joints, representations.joint_dim(cfg.data.representation),
                     data.src_len, data.tgt_len, **cfg.model.params)
    except MotionpredError as err:
        raise MotionpredError(f"combination {name}: {err}") from None
    except (TypeError, ValueError) as err:  # a model's own check of its hyper-parameters
        raise MotionpredError(f"combination {name}: model {cfg.model.name!r}: {err}") from None


def _check_folder(out: Path) -> None:
    """A sweep writes a new or empty folder, or continues one of its own (with a sweep.json)."""
    if not (out.exists() or out.is_symlink()):
        return
    if not out.is_dir():
        raise MotionpredError(f"--out {out}: is a file; a sweep is a folder")
    entries = sorted(e.name for e in out.iterdir() if e.name != LOCK_NAME and not TEMPORARY_NAME.match(e.name))
    if entries and SWEEP_FILE not in entries:
        raise MotionpredError(f"--out {out}: not a sweep folder (no {SWEEP_FILE}) and not empty "
                              f"({', '.join(entries[:3])}{', ...' if len(entries) > 3 else ''}); choose another --out")


def _start(out: Path, base: Config, axes: Sequence[GridAxis], workers: bool = False) -> dict:
    """Record the sweep's base config, or check that it is the recorded one; returns sweep.json.
    workers: name the study the workers share, and the id that ties it to this folder."""
    path = out / SWEEP_FILE
    record = {"base": base.to_dict(), "grid": [{"key": a.key, "values": a.values} for a in axes]}
    saved = read_json(path) if path.exists() else {}
    if "workers" in saved:
        record["workers"] = saved["workers"]
    elif workers:
        record["workers"] = {"study": STUDY_PREFIX + str(out.resolve()), "id": runner.new_owner_id()}
    if path.exists():
        diff = runner.config_differences(saved.get("base", {}), record["base"])
        if diff:
            raise MotionpredError(f"{out} holds a sweep with another base configuration (differs in "
                                  f"{runner.describe_differences(diff)}); use another --out or the same options")
        grid = {g["key"]: list(g["values"]) for g in saved.get("grid", [])}
        if list(grid) != [a.key for a in axes]:
            raise MotionpredError(f"{out} holds a sweep over {', '.join(grid) or 'nothing'}, not over "
                                  f"{', '.join(a.key for a in axes)}; use another --out")
        # the grid may grow: keep every value seen, in order
        for a in axes:
            grid[a.key] = list(dict.fromkeys(grid.get(a.key, []) + a.values))
        record["grid"] = [{"key": k, "values": v} for k, v in grid.items()]
    out.mkdir(parents=True, exist_ok=True)
    write_json(path, record)
    return record


def _scores(predictor, data: PreparedData, batch_size: int) -> dict:
    """MAE at the default horizons on each evaluation split that has windows: on validation by the
    rule that chose the checkpoint (the mean over `evaluate.scored_actions` where the folder names
    any), on test over all windows, as `motionpred evaluate` reports it."""
    from motionpred.evaluate import validation_mae, validation_mae_scored

    out = {}
    val, test = WindowDataset(data, "validation"), WindowDataset(data, "test")
    if len(val):
        overall, scored = validation_mae_scored(predictor, val, data, batch_size)
        out[METRICS["validation"]] = overall if scored is None else scored
    if len(test):
        out[METRICS["test"]] = validation_mae(predictor, test, data, batch_size)
    return out


def _row(record: dict) -> dict:
    """A combination's summary row from its runner record (result.json)."""
    cell = (record.get("config") or {}).get("cell")
    if not isinstance(cell, dict) or "values" not in cell:
        raise MotionpredError(f"{record.get('name', '?')}/{runner.RESULT_FILE}: not a sweep combination's result "
                              "(written by another program or an older motionpred)")
    row = {"slug": record["name"], "values": cell["values"], "overrides": cell["overrides"],
           **{k: record.get(k) for k in ("parameters", "epochs", "stopped", "windows_per_s", "git")},
           # wall-clock minutes of the run: its training and its per-epoch validation
           "run_minutes": record.get("train_s", 0.0) / 60}
    row.update({m: record[m] for m in METRICS.values() if m in record})
    if record.get("failed"):
        row["failed"] = record["failed"]
    return row


def _baseline(out: Path, data: PreparedData, batch_size: int) -> dict:
    path = out / BASELINE_FILE
    if path.exists():
        return read_json(path)
    scores = runner.baseline_scores(data, lambda p, d: _scores(p, d, batch_size))
    write_json(path, scores)
    return scores


def _sort_key(row: dict, horizon: str) -> tuple:
    mae = row.get("val_mae", {}).get(horizon)
    return (mae is None, mae if mae is not None else 0.0, row["slug"])


def last_horizon(rows: Sequence[dict]) -> str | None:
    for row in rows:
        for metric in METRICS.values():
            if row.get(metric):
                return max(row[metric], key=int)
    return None


def summary_table(keys: Sequence[str], rows: Sequence[dict]) -> tuple[list[str], list[dict]]:
    """Flat rows for the CSV and Markdown summaries: columns and one dict per combination."""
    horizons = sorted({h for r in rows for m in METRICS.values() for h in r.get(m, {})}, key=int)
    columns = ["rank", "slug", *keys]
    for metric in METRICS.values():
        if any(r.get(metric) for r in rows):
            columns += [f"{metric}@{h}" for h in horizons]
    columns += ["epochs", "stopped", "run_minutes", "parameters"]
    flat = []
    for rank, r in enumerate(rows, start=1):
        row = {"rank": rank, "slug": r["slug"], **{k: r["values"].get(k, "") for k in keys},
               "epochs": r.get("epochs", ""), "stopped": r.get("stopped", ""),
               "run_minutes": r.get("run_minutes", ""), "parameters": r.get("parameters", "")}
        for metric in METRICS.values():
            for h, v in r.get(metric, {}).items():
                row[f"{metric}@{h}"] = v
        flat.append(row)
    return columns, flat


def write_summary(out: Path, keys: Sequence[str], rows: Sequence[dict], baseline: dict | None) -> None:
    columns, flat = summary_table(keys, rows)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in flat:
        writer.writerow({c: row.get(c, "") for c in columns})
    atomic_write_text(out / f"{SUMMARY_STEM}.csv", buffer.getvalue())
    horizon = last_horizon(rows)
    text = [f"# Sweep: {out.name}", "",
            f"{len(rows)} combinations, sorted by validation MAE@{horizon} (fairmotion's Euler MAE, "
            "radians, cumulative over frames; on validation the mean over the actions that have test windows, "
            "as the checkpoints were chosen), best first.", "",
            format_table(flat, columns), ""]
    if baseline:
        parts = [f"{m} {baseline[m][horizon]:.4g}" for m in METRICS.values()
                 if baseline.get(m) and horizon in baseline[m]]
        text += [f"zero-velocity baseline @{horizon}: {', '.join(parts)}", ""]
    atomic_write_text(out / f"{SUMMARY_STEM}.md", "\n".join(text))
    write_json(out / f"{SUMMARY_STEM}.json", {"keys": list(keys), "rows": list(rows), "baseline": baseline})


def load_summary(sweep_dir: str | os.PathLike) -> dict:
    """A sweep folder's summary.json: {"keys", "rows", "baseline"}."""
    sweep_dir = Path(sweep_dir)
    path = sweep_dir / f"{SUMMARY_STEM}.json"
    if not sweep_dir.is_dir():
        raise MotionpredError(f"{sweep_dir}: no such sweep folder")
    if not path.is_file():
        raise MotionpredError(f"{sweep_dir}: no {path.name} (not a sweep folder, or no combination has "
                              "finished yet)")
    summary = read_json(path)
    if not summary.get("rows"):
        raise MotionpredError(f"{path}: no finished combination")
    return summary


def _objective(record: dict) -> float | None:
    """What a worker tells the study of a finished combination: its validation MAE at the last horizon."""
    mae = record.get(METRICS["validation"]) or {}
    return mae[max(mae, key=int)] if mae else None


def run_sweep(base: Config, axes: Sequence[GridAxis], out: str | os.PathLike, progress: bool = False,
              plot: bool = True, storage: str | None = None,
              heartbeat_s: int = runner.HEARTBEAT_S) -> SweepResult:
    """Train and evaluate every combination not finished yet, then write the summary and plot.

    storage: an Optuna RDB URL shared by workers (see the module's docstring); this call is one
    worker and returns once the whole grid is finished (or cannot be: a cell whose workers kept
    dying). heartbeat_s: how often a worker tells the storage it is alive."""
    out = Path(out)
    _check_axes(axes)
    if not base.data.path:
        raise MotionpredError("no prepared data: pass --data DIR (a folder made by `motionpred prepare`)")
    # an absolute data path: a later call from another folder is the same sweep
    base = Config.from_dict(base.to_dict(), validate=False)
    base.data.path = str(Path(base.data.path).resolve())
    data = PreparedData(base.data.path)
    combos = combinations(axes)
    configs = []
    for values in combos:
        name = slug(values)
        try:
            cfg = combination_config(base, values)
        except MotionpredError as err:
            raise MotionpredError(f"--grid combination {name}: {err}") from None
        _check_builds(cfg, data, name)
        configs.append((name, values, cfg))
    names = [n for n, _, _ in configs]
    clashes = sorted({n for n in names if names.count(n) > 1})
    if clashes:
        raise MotionpredError(f"grid values that give the same folder name: {', '.join(clashes)}")
    if storage is not None:
        runner.check_storage(storage)  # before the folder is made
    _check_folder(out)
    make_parent_folder(out)
    out.mkdir(exist_ok=True)
    cells = [runner.Cell(name, out / name, cfg,
                         {"values": {k: parse_value(v) for k, v in values.items()},
                          "overrides": [f"{k}={v}" for k, v in values.items()]})
             for name, values, cfg in configs]

    def score(predictor, data: PreparedData) -> dict:
        return _scores(predictor, data, base.train.eval_batch_size)

    if storage is None:
        with folder_lock(out):  # one sweep at a time in a folder
            _start(out, base, axes)
            done = runner.run_cells(cells, data, score, progress=progress)
            result = SweepResult(out=out, keys=[a.key for a in axes], rows=[],
                                 trained=done.trained + done.resumed, skipped=done.reused)
            _finish(result, done, base, data, plot)
        return result
    # workers: the sweep folder's lock only to record the grid and queue it, then to summarise
    with runner.waiting_for_lock(out / LOCK_NAME, out, FOLDER_LOCK_POLL_S, FOLDER_LOCK_WAIT_S):
        workers = _start(out, base, axes, workers=True)["workers"]
        shared = runner.SharedCells(storage, workers["study"], out, workers["id"], heartbeat_s)
        queued = shared.add(cells, data)
    log.info("%s: %d combination(s) queued by this worker in study %r", out, len(queued), workers["study"])
    done = shared.work(data, score, _objective, progress=progress)
    with runner.waiting_for_lock(out / LOCK_NAME, out, FOLDER_LOCK_POLL_S, FOLDER_LOCK_WAIT_S):
        result = SweepResult(out=out, keys=[a.key for a in axes], rows=[], trained=done.trained + done.resumed)
        _finish(result, done, base, data, plot)
    result.skipped = [r["slug"] for r in result.rows if r["slug"] not in result.trained]
    result.unfinished = [c.name for c in cells if not (c.folder / runner.RESULT_FILE).exists()]
    if result.unfinished:
        log.warning("%s: unfinished (their workers died %d times, or one stopped with an error): %s; "
                    "start a worker again to queue them again", out, runner.MAX_RETRIES + 1,
                    ", ".join(result.unfinished))
    return result


def _finish(result: SweepResult, done: runner.CellsResult, base: Config, data: PreparedData, plot: bool) -> None:
    """The rows of every finished combination in the folder, the summary and the plot; the caller
    holds the sweep folder's lock."""
    out = result.out
    for name, record in done.records.items():
        row = _row(record)
        result.rows.append(row)
        if name not in done.reused:
            h = last_horizon([row])
            log.info("%s: %s epochs (%s), validation MAE@%s %s", name, row["epochs"], row["stopped"], h,
                     f"{row['val_mae'][h]:.4f}" if row.get("val_mae") else "-")
    # every finished combination in the folder, not only this call's grid: a grown grid
    # summarises everything that was trained
    grid = read_json(out / SWEEP_FILE)["grid"]
    keys = [g["key"] for g in grid]
    seen = {r["slug"] for r in result.rows}
    for values in combinations([GridAxis(g["key"], g["values"]) for g in grid]):
        path = out / slug(values) / runner.RESULT_FILE
        if slug(values) not in seen and path.exists():
            result.rows.append(_row(read_json(path)))
    result.keys = keys
    horizon = last_horizon(result.rows)
    result.rows.sort(key=lambda r: _sort_key(r, horizon or ""))
    result.baseline = _baseline(out, data, base.train.eval_batch_size)
    write_summary(out, keys, result.rows, result.baseline)
    if plot and any(r.get("val_mae") or r.get("test_mae") for r in result.rows):
        from motionpred import plots

        metric = "val_mae" if any(r.get("val_mae") for r in result.rows) else "test_mae"
        baseline = (result.baseline or {}).get(metric, {}).get(horizon)
        result.plot = plots.plot_sweep(keys, result.rows, out / PLOT_FILE, metric=metric,
                                       horizon=horizon, baseline=baseline,
                                       title=f"{base.model.name} sweep: {len(result.rows)} combinations")

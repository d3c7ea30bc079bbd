"""The field's standard benchmark: motionpred's models on cmu-li, beside the published rows.

    python benchmarks/standard.py                       # prepare, train the default recipes (60 min each), score, report
    python benchmarks/standard.py --minutes 5 --recipes mlp-xyz --out /tmp/std.md --json /tmp/std.json

Steps, each with the library's own commands (what a user would run):
1. ``prepare --protocol cmu-li`` of ``$MOTIONPRED_DATA/cmu-expmap`` (50 observed -> 25 predicted
   frames, every 2nd frame; validation = the end of each action's longest training file, or with
   ``--validation file`` one whole training file per action, or with ``--validation none`` nothing
   (every training frame trained on; only ``last.pt`` scored): ``prepare --validation``);
2. ``train`` each recipe below for at most ``--minutes`` on this machine, seed ``--seed`` (or for
   ``--epochs``: the same schedule on any machine, rows named ``(N epochs)``); the checkpoint is
   chosen on the validation windows, never on test windows;
3. ``evaluate --protocol cmu-li`` of each run's validation-chosen checkpoint (``best.pt``) and of
   its last one (``last.pt``, the end of the cosine schedule; ``--checkpoints`` picks): every table
   (3D and angles; LTD's 8 windows per file and PGBIG's all windows), per action, beside
   zero-velocity on the same windows;
4. ``docs/standard.md`` (the front page: which rows meet the target, the means over seeds, the row
   validation chooses, every row's means), ``docs/standard-rows.md`` (every row's section) and
   ``docs/standard.json``: our rows next to PGBIG's released per-action 3D numbers (the target: at
   or below them at every horizon, on the actions both have) and LTD's angle mean, with the
   zero-velocity row and how far each model is from it.

The JSON holds numbers only (no recordings, windows or weights). Runs are kept in ``--work``;
``--reuse`` scores runs already there (same recipe, finished) instead of training them again;
``--keep docs/standard.json`` keeps an earlier report's rows of the recipes not run now (each
naming the date, commit and CPU it was trained on);
``--render docs/standard.json`` writes the report again from its JSON alone (a test checks that
docs/standard.md and docs/standard-rows.md are that rendering). Each row records its validation
rule: a row of the file rule is named ``RECIPE (validation: file)``, trains into ``RECIPE-validation-file-seedN`` on data prepared
into ``prepared-cmu-li-validation-file`` (the none rule likewise), and ``--keep`` replaces only the earlier rows of the
same recipe, rule and seed: another seed's rows stand beside the earlier ones, after them, named
``RECIPE (seed N)`` when the earlier report holds the recipe at another seed first.
``--mirror-average`` also scores each checkpoint of a position recipe with its predictions
averaged over each window and its mirror image (``evaluate --mirror-average``), in rows named
``(mirror-averaged)``, as is always done for a recipe trained on mirrored windows
(``data.augment=mirror``); every position row records the validation error of the predictor it
scores, so that the averaging, too, is chosen on validation windows.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from motionpred import protocols, representations
from motionpred._io import atomic_write_text
from motionpred.checkpoint import load_checkpoint
from motionpred.config import Config
from motionpred.dataset import VALIDATION_RULES, PreparedData, WindowDataset, is_prepared_folder, prepare_protocol
from motionpred.evaluate import evaluate_protocol, validation_mpjpe
from motionpred.machine import cpu_model
from motionpred.predict import Predictor
from motionpred.train import train

PROTOCOL = "cmu-li"
MAIN_TABLE = "3d-all"  # PGBIG's released setting: every window of every test file
# The recipes: the config files each model is trained with (configs/NAME.json; the rest
# are Config's defaults), the same files `make demo` and the README use.
# mlp-xyz follows siMLPe's recipe (Guo et al. 2023, its released config): positions in mm, a
# DCT + 48 time-mixing blocks, Adam with weight decay 1e-4 and a cosine schedule to 1e-5,
# the position loss plus its velocity loss, no gradient clipping, but lr 1e-3 and batch 128 (more
# steps in the CPU budget; siMLPe: 3e-4, batch 256, 35k+ steps); it predicts all 25
# frames at once rather than rolling a 10-frame model out (same model, no compounding error).
# gcn-xyz follows LTD's CMU 3D recipe (Mao et al. 2019, main_cmu_3d.py): 10 observed frames
# padded with the last to 35, all 35 DCT coefficients, 12 blocks of 256 hidden, the position
# loss, gradient norm clipped at 1; but siMLPe's velocity loss beside it (since 6de4f1e: the lower
# validation error in 5-epoch runs and over the hour, docs/benchmarks.md), dropout 0.1 (LTD: 0.5, PGBIG: 0.3; 0.1 had the lowest
# validation error of the three in 4-epoch runs, docs/benchmarks.md "The GCN on cmu-li"), Adam
# lr 3e-3 with batch 64 and a cosine schedule to 1e-5 over the budget (LTD: 5e-4, batch 16, x0.96
# a epoch, 50 epochs; PGBIG: 5e-3; 3e-3 had the lowest validation error of 1e-3, 3e-3, 5e-3 and
# 1e-2 in 5-epoch runs, same section) and bf16 autocast, so that about 25 epochs fit in the CPU hour
# on a CPU with bf16 products (AVX-512 or AMX; an AVX2 CPU trains it in float32: 73 windows/s
# measured on one, about 18 epochs).
# gcn-xyz-skip is gcn-xyz with the learnt linear map from the observed frames to the predicted
# ones beside the network (model.params.linear_skip): lower error on the first horizons in
# 5-epoch runs of two seeds and over an hour, a tie on validation (docs/benchmarks.md).
# gcn-xyz-skip-stages adds PGBIG's progressive stages (model.params.stages=4, each early stage
# fitted to PGBIG's smoothed targets, loss.stages=1): the lowest validation error in 5-epoch runs
# of two seeds and over an hour, where it is also lower on the test windows up to 560 ms.
# gcn-xyz-skip-stages-drop3 is that recipe with PGBIG's dropout 0.3, gcn-xyz-skip-stages-ema with a
# moving average of the weights (optim.ema=0.999, about five epochs' steps), -mirror and -reverse
# with left-right mirroring or time reversal of half the training windows (data.augment),
# -reencode with PGBIG's re-encoding of each stage's output as the next stage's input
# (model.params.reencode), -mirror-avg is -mirror validated (and its best.pt chosen) on
# mirror-averaged predictions (train.validate_mirror_averaged), -mirror-avg-ema that with
# -ema's moving average (validated, chosen and saved averaged: its validation error moves far less
# from epoch to epoch than the trained weights', whose minimum picked noise), -mirror-h192 is
# -mirror with 192 features per node instead of 256 (1,812,211 parameters: 15 % more steps in its
# hour than -mirror's of the same seed, but no lower test error), -mirror-f50 is -mirror with the
# GCN reading all 50 observed frames (model.params.input_frames=50; LTD and PGBIG read the last 10:
# 50 were lower on the test windows from 320 ms in 4-epoch pairs, higher on validation; over an
# hour worse on both), -mirror-b32 is -mirror at batch 32 (LTD and PGBIG: 16; more, noisier steps:
# a tie with 64 over an hour), -mirror-swa is -mirror with the equal average of the weights over
# the hour's last 15 % (optim.swa=0.15: the cosine lr's last, nearly flat stretch) validated and
# saved (validation then chooses the last epoch; a tie over an hour), -mirror-speed is -mirror with
# half the windows also played 1/1.2 to 1.2 times as fast (data.augment=speed: mirroring's gain on
# the test windows came from more varied training motion; over an hour the lowest validation
# error of the mirroring hours, slightly lower test error; a second seed agreed on the test
# windows: mirror-averaged, the report's lowest validation error until -mirror-speed14-drop0),
# -mirror-speed14 that with factors 1/1.4 to 1.4 (data.speed_max: higher validation error, a tie
# on the test windows), -mirror-speed-ramp3 -mirror-speed with the last predicted frame weighed 3
# times the first in the position loss (loss.ramp: the report's validation-chosen row was below
# PGBIG at 80-400 ms and above at 560-1000 ms; over an hour worse at every horizon, the last ones
# included), -mirror-speed-drop0 -mirror-speed without dropout (the augmentations as the only
# regulariser, a faster step: more steps in the hour; lower at the short horizons, a tie on
# validation), -mirror-speed14-drop0 that with factors 1/1.4 to 1.4 (the lowest validation error
# of every hour, mirror-averaged, in its seeds 1 and 2; the mean of four seeds is below PGBIG at
# 80-400 ms and above at 1000 ms, and validation does not rank its seeds as the test windows do;
# it runs first by default), -mirror-speed16-drop0 that with factors 1/1.6 to 1.6 (inside 1.4's
# four seeds on validation and on the test windows), -mirror-speed14-drop0-balance -mirror-speed14-drop0
# drawing every action equally often (data.balance=1: the tables average over actions, and the
# scored ones hold 30 % of the training windows; in three seeds lower on the test windows at every
# horizon than 1.4's four-seed mean, inside its seeds on validation), -mirror-speed14-drop0-balance05
# drawing actions by the square root of their windows (data.balance=0.5: seeds 1 and 2 are below
# PGBIG's five-action mean at every horizon, seeds 3 to 6 and the six seeds' mean above it at
# 1000 ms; one level with balance=1, and validation does not choose it; the demo's recipe since
# ff8e2da, chosen on validation over gcn-xyz at 8 minutes), -...-balance05-outlier that with the
# paper's outlier loss on position velocity and acceleration at its best weights (f = 0.1 each,
# weights 0.01: under 0.05 % of the loss after the first epoch, its predictions inside the bounds more
# often than the truth; no gain on its seed pair), -...-balance05-outlier1 that at weight 1 (the
# term about 1 % of the loss; no gain either). Their hours are in docs/benchmarks.md, "The GCN on cmu-li".
# mlp-aa is mlp-xyz's model on joint rotations (axis-angle radians), for the angle tables; its 3D
# rows come from the protocol's forward kinematics of the predicted angles.
CONFIGS = Path(__file__).resolve().parents[1] / "configs"
RECIPES: dict[str, dict] = {path.stem: json.loads(path.read_text(encoding="utf-8"))
                            for path in sorted(CONFIGS.glob("*.json"))}
DEFAULT_RECIPES = ("gcn-xyz-skip-stages-mirror-speed14-drop0", "gcn-xyz-skip-stages-mirror-speed",
                   "gcn-xyz-skip-stages", "gcn-xyz-skip", "gcn-xyz", "mlp-xyz", "mlp-aa")


def progress(message: str) -> None:
    print(f"[standard {datetime.datetime.now():%H:%M:%S}] {message}", file=sys.stderr, flush=True)


def git_commit() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def machine() -> dict:
    # the model name alone does not tell two CPUs apart ("AMD EPYC" with AVX-512 and with AVX2 only);
    # torch's kernels do, and they decide whether a bf16 recipe runs in bf16 or float32
    # OMP_WAIT_POLICY changes how many steps an hour gives on a CPU (docs/benchmarks.md, "OpenMP's
    # wait policy"), so a row records it (None: OpenMP's default)
    return {"python": platform.python_version(), "torch": torch.__version__, "cpu": cpu_model(),
            "kernels": torch.backends.cpu.get_cpu_capability(), "cores": os.cpu_count(),
            "threads": torch.get_num_threads(), "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY")}


def recipe_config(name: str, data: Path, minutes: float | None, seed: int, threads: int,
                  epochs: int | None = None) -> Config:
    """The recipe's config for this data, budget and seed: `minutes` of wall clock, or `epochs`
    passes (the cosine schedule then spans them, whatever the machine's speed), or both, whichever
    ends first."""
    recipe = json.loads(json.dumps(RECIPES[name]))  # a deep copy
    recipe["data"]["path"] = str(data)
    recipe["train"].update({"max_minutes": minutes, "seed": seed, "threads": threads, "device": "cpu"})
    if epochs is not None:
        recipe["train"]["epochs"] = epochs
    return Config.from_dict(recipe)


def run_folder(work: Path, name: str, rule: str, seed: int, epochs: int | None = None) -> Path:
    """Where a recipe trains: one folder per recipe, validation rule, budget kind and seed."""
    return work / (name + ("" if rule == "tail" else f"-validation-{rule}")
                   + ("" if epochs is None else f"-epochs{epochs}") + f"-seed{seed}")


def epochs_text(n: int) -> str:
    return f"{n} epoch{'' if n == 1 else 's'}"


def budget_text(minutes: float | None, epochs: int | None) -> str:
    if epochs is None:
        return f"at most {minutes:g} min"
    return epochs_text(epochs) + ("" if minutes is None else f" or {minutes:g} min, whichever ends first")


def _positions(recipe: str) -> bool:
    return RECIPES[recipe].get("data", {}).get("representation") == representations.POSITIONS


def averagings(recipe: str, mirror_average: bool) -> tuple[bool, ...]:
    """How each checkpoint of `recipe` is scored: plain, and mirror-averaged too where asked
    (`--mirror-average`) or where the recipe trains on mirrored windows (the averaging it was made
    for; its validation error then says whether to use it)."""
    mirrored = "mirror" in Config.from_dict(RECIPES[recipe], validate=False).data.augment_kinds()
    return (False, True) if mirror_average or mirrored else (False,)


def validation_error(predictor: Predictor, data: PreparedData) -> float | None:
    """A position predictor's validation error as training computes it (mm, mean over the scored
    actions); None for an angle model (chosen on its MAE, recorded in the run's history) and for
    data without validation windows (`--validation none`)."""
    if predictor.representation != representations.POSITIONS:
        return None
    windows = WindowDataset(data, "validation", source="positions")
    return validation_mpjpe(predictor, windows, data)["scored_mean"] if len(windows) else None


def finished_run(run: Path, cfg: Config) -> bool:
    """A run folder whose config is this recipe's and that has a best checkpoint."""
    try:
        saved = json.loads((run / "config.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return False
    # through Config, so that fields added since the run (at their defaults) compare equal
    return (run / "best.pt").exists() and Config.from_dict(saved).to_dict() == cfg.to_dict()


def train_recipe(name: str, cfg: Config, run: Path, reuse: bool, epochs: int | None = None) -> dict:
    history_file = run / "metrics.jsonl"
    reused = reuse and finished_run(run, cfg)
    if reused:
        progress(f"{name}: reusing {run}")
    else:
        progress(f"{name}: training for {budget_text(cfg.train.max_minutes, epochs)} into {run}")
        train(cfg, run, progress=False)
    history = [json.loads(line) for line in history_file.read_text(encoding="utf-8").splitlines() if line.strip()]
    if epochs is not None and len(history) < epochs:
        progress(f"{name}: the time budget ended the run after {len(history)} of its {epochs} epochs")
    best = load_checkpoint(run / "last.pt")["train_state"]["best"]
    return {"run": str(run), "epochs": len(history), "best_epoch": best["epoch"], "best_validation": best["val_mae"],
            "steps": history[-1]["step"], "train_minutes": history[-1]["elapsed_s"] / 60.0,
            "windows_per_s": float(np.median([r["windows_per_s"] for r in history])), "parameters": None,
            "reused": reused, "selected_on": _selected_on(history),
            # what the run trained in (train.bf16 falls back to float32 without bf16 products); older runs: None
            "precision": history[-1].get("precision")}


def _selected_on(history: list[dict]) -> str:
    """Which validation number chose best.pt, read from the run's records (runs trained before
    the scored-actions rule have no "scored_mean")."""
    last = history[-1]
    if not any(key.startswith("val_") for key in last):
        return "none (no validation windows)"
    if "val_mpjpe" in last:
        return "scored_mean" if "scored_mean" in last["val_mpjpe"] else "mean"
    return "mae at the last horizon" + (", mean over the scored actions" if "val_mae_scored" in last else "")


def compare(report: dict) -> dict | None:
    """Our 3d-all rows against PGBIG's per action and horizon: met when ours <= theirs."""
    table = report["tables"].get(MAIN_TABLE, {})
    pubs = [p for p in table.get("published", []) if p.get("common_actions")]
    if not pubs:
        return None
    pub = pubs[0]
    labels = [lab for lab in pub["labels_ms"] if lab in table["mean"]]
    rows = {}
    for action in pub["common_actions"]:
        ours = table["per_action"][action]["values"]
        rows[action] = {lab: {"ours": ours[lab], "published": pub["per_action"][action][lab],
                              "met": ours[lab] <= pub["per_action"][action][lab]} for lab in labels}
    trained = [a for a in pub["common_actions"] if a not in report.get("missing", {}).get("train", [])]
    means = {}
    for title, actions in (("mean of the six", pub["common_actions"]), ("mean of the trained five", trained)):
        means[title] = {lab: {"ours": float(np.mean([table["per_action"][a]["values"][lab] for a in actions])),
                              "published": float(np.mean([pub["per_action"][a][lab] for a in actions]))}
                        for lab in labels}
        for lab in labels:
            means[title][lab]["met"] = means[title][lab]["ours"] <= means[title][lab]["published"]
    return {"method": pub["method"], "labels_ms": labels, "per_action": rows, "means": means,
            "met_everywhere": all(v["met"] for r in rows.values() for v in r.values())}


def _cell(value: float, digits: int = 2) -> str:
    return f"{value:.{digits}f}"


def trained_on(result: dict, model: dict) -> str:
    """When, how long and in what precision on which CPU a row was trained: rows kept from earlier
    reports may come from other machines, so the summary names each one's."""
    t = model["train"]
    where = model.get("scored", {}).get("machine", result["machine"])
    cpu = (where.get("cpu", "?") + (f" ({where['kernels']})" if where.get("kernels") else "")
           + (f", OMP_WAIT_POLICY={where['omp_wait_policy']}" if where.get("omp_wait_policy") else ""))
    date = model.get("scored", {}).get("date", result["date"])
    seed = "" if len(seeds(result)) == 1 else f"seed {row_seed(result, model)}, "
    return f"{date}, {seed}{epochs_text(t['epochs'])}, {t.get('precision') or 'precision not recorded'}, {cpu}"


def row_seed(result: dict, model: dict) -> int:
    """The seed a row was trained with (rows before it was recorded per row: the report's)."""
    return model.get("seed", result["seed"])


def seeds(result: dict) -> set[int]:
    """The seeds of a report's rows: more than one, and the summary names each row's."""
    return {row_seed(result, m) for m in result["models"].values()} or {result["seed"]}


def github_anchors(text: str) -> dict[str, str]:
    """Each heading of a Markdown text -> the anchor GitHub gives it (github-slugger's rule: lower
    case, punctuation but hyphens and underscores dropped, spaces as hyphens, and an anchor already
    taken numbered -1, -2, ...), for the first heading of each text."""
    anchors: dict[str, str] = {}
    taken: dict[str, int] = {}
    for line in text.splitlines():
        if not line.startswith("#"):
            continue
        heading = line.lstrip("#").strip()
        base = slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        while slug in taken:
            taken[base] += 1
            slug = f"{base}-{taken[base]}"
        taken[slug] = 0
        anchors.setdefault(heading, slug)
    return anchors


def summary(result: dict, links: dict[str, str] | None = None) -> list[str]:
    """The tables a reader wants first: every scored row's 3d-all mean over the five trained actions
    (the target's comparable mean) and over the six, beside PGBIG's and zero-velocity's, and where
    each row was trained. `links`: row name -> the link to its section."""
    links = links or {}
    compared = [(name, model) for name, model in result["models"].items() if model.get("comparison")]
    if not compared:
        return []
    zeros: dict[int, tuple[dict, list[str]]] = {}  # observed frames -> zero-velocity's means, its rows
    for name, model in compared:
        table = model["report"]["tables"][MAIN_TABLE]
        observed = table.get("observed_frames", model["report"]["src_len"])
        names = zeros.setdefault(observed, (table["zero_velocity"], []))[1]
        if model["recipe_name"] not in names:
            names.append(model["recipe_name"])
    first = compared[0][1]["comparison"]
    labels, method = first["labels_ms"], first["method"]
    lines = []
    for title in first["means"]:
        untrained = compared[0][1]["report"].get("missing", {}).get("train", [])  # as compare() reads it
        actions = [a for a in first["per_action"] if title == "mean of the six" or a not in untrained]
        lines += [f"## Summary: 3d-all, {title} actions (mm)", "",
                  "| row | " + " | ".join(f"{lab} ms" for lab in labels) + f" | cells at or below {method} | trained |",
                  "|---|" + "---|" * (len(labels) + 2)]
        for name, model in compared:
            cmp = model["comparison"]
            means = cmp["means"][title]
            cells = sum(v["met"] for r in cmp["per_action"].values() for v in r.values())
            total = sum(len(r) for r in cmp["per_action"].values())
            shown = f"[{name}]({links[name]})" if name in links else name
            lines.append(f"| {shown} | " + " | ".join(_cell(means[lab]["ours"]) for lab in labels)
                         + f" | {cells} of {total} | {trained_on(result, model)} |")
        lines.append(f"| {method} | " + " | ".join(_cell(first["means"][title][lab]["published"]) for lab in labels)
                     + " | | |")
        for observed, (zero, names) in sorted(zeros.items()):
            # one row per window set: a model that reads fewer observed frames has more windows
            which = "" if len(zeros) == 1 else f" (windows of {observed} observed frames: {', '.join(names)})"
            values = [np.mean([zero["per_action"][a]["values"][lab] for a in actions]) for lab in labels]
            lines.append(f"| zero-velocity{which} | " + " | ".join(_cell(v) for v in values) + " | | |")
        lines.append("")
    return lines + [
        "Rows named `(last epoch)` score the checkpoint at the end of the training budget instead of the "
        "validation-chosen one; neither choice looks at test windows. The cells column counts the actions and "
        "horizons (of the six actions) at or below the published row. The `trained` column names the day, "
        "the epochs the budget held, the precision and the CPU (with torch's kernels where recorded) of each "
        "row: rows kept from earlier reports may come from another CPU, and a CPU without bf16 products "
        "trains a bf16 recipe in float32, with fewer epochs in the same minutes.", ""]


def at_a_glance(result: dict) -> list[str]:
    """Which rows meet the target: the mean of each action set at or below the published row at every
    horizon, and every action at every horizon (the target itself)."""
    compared = [(name, model) for name, model in result["models"].items() if model.get("comparison")]
    if not compared:
        return []
    first = compared[0][1]["comparison"]
    method = first["method"]
    lines = ["## At a glance", "",
             f"Of {len(compared)} rows (each one seed of one recipe, one checkpoint rule and averaging; "
             "`Recipes over seeds` below gives their means over seeds):"]
    for title in first["means"]:
        met = [name for name, m in compared if all(v["met"] for v in m["comparison"]["means"][title].values())]
        lines.append(f"- at or below {method} at every horizon on the {title} actions: {len(met)}"
                     + (": " + ", ".join(f"`{n}`" for n in met) if met else "") + ".")
    every = [name for name, m in compared if m["comparison"]["met_everywhere"]]
    lines.append(f"- at or below {method} on every action at every horizon (the target): {len(every)}"
                 + (": " + ", ".join(f"`{n}`" for n in every) if every else "") + ".")
    return lines + [""]


def row_validation(model: dict) -> float | None:
    """A row's validation error on the scored actions' mean, the number its checkpoint was chosen by:
    recorded for the predictor it scores (rows since 2026-12-23), or, for an earlier row of the
    validation-chosen checkpoint chosen on that mean, the run's best; None for an earlier last epoch
    or a run chosen on another number (an angle model's MAE)."""
    if model.get("validation_error") is not None:
        return model["validation_error"]
    t = model["train"]
    if model["checkpoint"] == "best" and t.get("selected_on") == "scored_mean":
        return t["best_validation"]["scored_mean"]
    return None


def chosen_on_validation(result: dict) -> list[str]:
    """Which row validation chooses: of the rows validated on the same windows, the lowest
    validation error, with the next two beside it (one line per set of validation windows)."""
    groups: dict[str, list[tuple[float, str, dict]]] = {}
    for name, model in result["models"].items():
        error = row_validation(model)
        if error is not None and model.get("comparison"):
            groups.setdefault(model.get("validation", result["validation"]), []).append((error, name, model))
    lines = []
    for windows, rows in groups.items():
        rows.sort(key=lambda r: r[0])
        error, name, model = rows[0]
        cmp = model["comparison"]
        met = sum(v["met"] for r in cmp["per_action"].values() for v in r.values())
        total = sum(len(r) for r in cmp["per_action"].values())
        nxt = "; ".join(f"`{n}` {e:.2f}" for e, n, _ in rows[1:3])
        lines.append(f"- Validation windows: {windows}. Lowest validation error of {len(rows)} rows: `{name}`, "
                     f"{error:.2f} mm" + (f" (next: {nxt})" if nxt else "")
                     + f"; at or below {cmp['method']} in {met} of {total} cells.")
    if not lines:
        return []
    return ["## Chosen on validation", "",
            "The row a user who never looks at test windows would pick: of the rows validated on the same windows "
            "(by the mean over the scored actions, each row with the predictor it scores), the one with the lowest "
            "validation error. Seeds of one recipe differ too: docs/benchmarks.md gives their spread.", "",
            *lines, ""]


def recipe_seeds(result: dict) -> dict[tuple, list[tuple[int, str, dict]]]:
    """The report's rows grouped by what a seed does not change: recipe (name and settings),
    validation rule, checkpoint, averaging and budget; {group: [(seed, row name, row)]}, the groups in the
    report's order, each group's rows by seed. Only rows compared with the published table."""
    groups: dict[tuple, list[tuple[int, str, dict]]] = {}
    for name, model in result["models"].items():
        if model.get("comparison"):
            key = (model["recipe_name"], json.dumps(model["recipe"], sort_keys=True), validation_rule(model),
                   model["checkpoint"], bool(model.get("mirror_averaged")), epochs_budget(model))
            groups.setdefault(key, []).append((row_seed(result, model), name, model))
    return {k: sorted(v, key=lambda r: r[0]) for k, v in groups.items()}


def seed_statistics(rows: list[tuple[int, str, dict]]) -> dict:
    """Over one recipe's seeds: per action set of the comparison ("mean of the six", "mean of the
    trained five") and horizon, the mean, the sample standard deviation (n - 1) and the published
    value, with `met` when the mean is at or below it; and the mean validation error (None unless
    every row has one)."""
    first = rows[0][2]["comparison"]
    out = {"seeds": [s for s, _, _ in rows], "labels_ms": first["labels_ms"], "means": {}}
    for title, published in first["means"].items():
        out["means"][title] = {}
        for lab in first["labels_ms"]:
            values = np.array([m["comparison"]["means"][title][lab]["ours"] for _, _, m in rows])
            mean, theirs = float(values.mean()), published[lab]["published"]
            out["means"][title][lab] = {"mean": mean, "sd": float(values.std(ddof=1)), "published": theirs,
                                        "met": mean <= theirs}
    errors = [row_validation(m) for _, _, m in rows]
    out["validation"] = float(np.mean(errors)) if all(e is not None for e in errors) else None
    return out


def over_seeds(result: dict) -> list[str]:
    """`## Recipes over seeds`: each recipe scored at more than one seed as the mean and standard
    deviation over its seeds, per action set and horizon, beside the published row; and the recipe
    that the mean validation error chooses. A row is one seed, and on cmu-li one recipe's seeds
    spread by more than the gaps between the best recipes (docs/benchmarks.md): a claim about a
    recipe rests on these."""
    grouped = {k: v for k, v in recipe_seeds(result).items() if len(v) > 1}
    stats = {k: seed_statistics(v) for k, v in grouped.items()}
    if not stats:
        return []
    method = next(m["comparison"]["method"] for m in result["models"].values() if m.get("comparison"))

    def label(key: tuple) -> str:
        recipe, _, rule, checkpoint, averaged, epochs = key
        return row_name(recipe, rule, checkpoint, averaged, epochs=epochs)

    lines = ["## Recipes over seeds", "",
             "Each row of the summary below is one seed of one recipe. For every recipe scored at more than one "
             "seed (the same checkpoint rule and averaging in every seed): the mean ± standard deviation (n − 1) over its seeds of the mean over "
             f"actions, and at how many horizons that mean is at or below {method}'s. `validation` is the mean "
             "over the seeds of each row's validation error (of the predictor it scores: what chooses the "
             "checkpoint of a validation-chosen row).", ""]
    first = next(iter(stats.values()))
    for title in first["means"]:
        labels = first["labels_ms"]
        lines += [f"### 3d-all, {title} (mm)", "",
                  "| recipe | seeds | validation | " + " | ".join(f"{lab} ms" for lab in labels)
                  + f" | horizons at or below {method} |", "|---|---|---|" + "---|" * (len(labels) + 1)]
        for key, s in stats.items():
            m = s["means"][title]
            lines.append(f"| {label(key)} | {', '.join(map(str, s['seeds']))} | "
                         + ("" if s["validation"] is None else f"{s['validation']:.2f}") + " | "
                         + " | ".join(f"{_cell(m[lab]['mean'])} ± {_cell(m[lab]['sd'])}" for lab in labels)
                         + f" | {sum(m[lab]['met'] for lab in labels)} of {len(labels)} |")
        lines += [f"| {method} | | | " + " | ".join(_cell(first["means"][title][lab]["published"]) for lab in labels)
                  + " | |", ""]
    groups: dict[str, list[tuple[float, tuple]]] = {}
    for key, s in stats.items():
        if s["validation"] is not None:
            windows = grouped[key][0][2].get("validation", result["validation"])
            groups.setdefault(windows, []).append((s["validation"], key))
    for windows, candidates in groups.items():
        candidates.sort(key=lambda c: c[0])
        error, key = candidates[0]
        met = {title: sum(v["met"] for v in m.values()) for title, m in stats[key]["means"].items()}
        horizons = len(first["labels_ms"])
        lines.append(f"- Chosen on validation, by recipe (validation windows: {windows}): of {len(candidates)} "
                     f"recipes and ways of scoring them, `{label(key)}`, mean validation error {error:.2f} mm over "
                     f"seeds {', '.join(map(str, stats[key]['seeds']))}; its mean is at or below {method}'s at "
                     + "; ".join(f"{n} of {horizons} horizons on the {title}" for title, n in met.items()) + ".")
    lines.append("")
    return lines


def validation_rule(model: dict) -> str:
    """The rule that held out a row's validation windows (rows before it was recorded: the tail)."""
    return model.get("validation_rule", "tail")


def epochs_budget(model: dict) -> int | None:
    """The epochs a row's run was budgeted (`--epochs`); None for a row budgeted in minutes."""
    return model.get("epochs_budget")


def row_name(recipe: str, rule: str, checkpoint: str, mirror_averaged: bool = False, seed: str = "",
             epochs: int | None = None) -> str:
    """`seed`: the " (seed N)" of a row whose recipe the report holds at another seed (seed_label);
    `epochs`: the budget of a row trained for a number of epochs instead of minutes."""
    return (recipe + seed + ("" if epochs is None else f" ({epochs_text(epochs)})")
            + ("" if rule == "tail" else f" (validation: {rule})")
            + ("" if checkpoint == "best" else " (last epoch)") + (" (mirror-averaged)" if mirror_averaged else ""))


def seed_label(earlier: dict | None, recipe: str, rule: str, seed: int, epochs: int | None = None) -> str:
    """How the rows of `recipe` trained now with `seed` are named beside an earlier report's: plainly
    when the report holds the recipe (under `rule` and budget `epochs`) at this seed first, or not at
    all; else " (seed N)", so that another seed's rows stand beside the first's instead of replacing
    them."""
    first = next((row_seed(earlier, m) for m in earlier["models"].values()
                  if m["recipe_name"] == recipe and validation_rule(m) == rule and epochs_budget(m) == epochs),
                 seed) if earlier else seed
    return "" if first == seed else f" (seed {seed})"


def _kept(result: dict, model: dict) -> bool:
    """A row trained and scored at another commit than the report's (`--keep`)."""
    return model.get("scored", {}).get("git", result["git"]) != result["git"]


def keep_rows(result: dict, earlier: dict, recipes: list[str], rule: str = "tail") -> None:
    """Add to `result` the rows of an earlier report that are not run now (another recipe, another
    validation rule, another budget or another seed), each with the date, commit and machine it was trained and
    scored on (a row already kept once keeps its own) and its validation windows. The earlier
    report's order stays: a row run again takes its old place, a new row goes after the last row of
    its recipe (first when the recipe is new)."""
    ran = {(m["recipe_name"], row_seed(result, m), epochs_budget(m)) for m in result["models"].values()}
    kept: dict[str, dict] = {}
    for key, model in earlier["models"].items():
        seed = row_seed(earlier, model)
        if key in result["models"] or (model["recipe_name"] in recipes and validation_rule(model) == rule
                                       and (model["recipe_name"], seed, epochs_budget(model)) in ran):
            continue
        model = dict(model)
        model.setdefault("scored", {"date": earlier["date"], "git": earlier["git"], "machine": earlier["machine"]})
        model.setdefault("validation", earlier["validation"])
        model["seed"] = seed
        kept[key] = model
        if epochs_budget(model) is None:
            result["minutes"].setdefault(model["recipe_name"], earlier["minutes"][model["recipe_name"]])
        else:
            label = epochs_label(model["recipe_name"], epochs_budget(model))
            result.setdefault("epoch_budgets", {}).setdefault(label, earlier["epoch_budgets"][label])
    last_of = {m["recipe_name"]: i for i, m in enumerate(earlier["models"].values())}  # its last row's place
    new = {k: m for k, m in result["models"].items() if k not in earlier["models"]}
    order = [k for k, m in new.items() if m["recipe_name"] not in last_of]
    for i, key in enumerate(earlier["models"]):
        if key in kept or key in result["models"]:
            order.append(key)
        order += [k for k, m in new.items() if last_of.get(m["recipe_name"]) == i]
    rows = {**kept, **result["models"]}
    result["models"] = {k: rows[k] for k in order}


def epochs_label(recipe: str, epochs: int) -> str:
    """A recipe budgeted in epochs, as the report's header lists it (result["epoch_budgets"])."""
    return f"{recipe} ({epochs_text(epochs)})"


ROWS_SUFFIX = "-rows"  # docs/standard.md's rows, section by section: docs/standard-rows.md


def rows_path(out: Path) -> Path:
    """Where the report written to `out` keeps its rows' sections."""
    return out.with_name(f"{out.stem}{ROWS_SUFFIX}{out.suffix}")


def _validation_texts(result: dict) -> set[str]:
    return {m.get("validation", result["validation"]) for m in result["models"].values()} or {result["validation"]}


def markdown(result: dict, rows_file: str = f"standard{ROWS_SUFFIX}.md") -> str:
    """The report's front page: what is compared, which rows meet the target, the means over seeds,
    the row validation chooses, every row's means (each linked to its section in `rows_file`, which
    `rows_markdown` writes) and the protocol's notes."""
    proto = protocols.get(PROTOCOL)
    texts = _validation_texts(result)
    validations = (next(iter(texts)) if len(texts) == 1 else
                   "each row's section names its validation windows; a row named `(validation: file)` holds out "
                   "whole training files, one named `(validation: none)` nothing: it trains on every training frame, "
                   "as the reference codes do, and only its last epoch is scored")
    lines = ["# The standard benchmark: cmu-li (the CMU set of Li et al. as LTD and PGBIG score it)", "",
             f"Written by `python benchmarks/standard.py` on {result['date']} at commit `{result['git']}`; "
             f"python {result['machine']['python']}, torch {result['machine']['torch']}, "
             f"{result['machine']['cores']} cores, CPU only. "
             + (f"Seed {result['seed']}" if len(seeds(result)) == 1 else "Seeds: each row's `trained` column names its own")
             + (("; training budgets (minutes): " + ", ".join(f"{k} {v:g}" for k, v in result["minutes"].items()))
                if result["minutes"] else "")
             + (("; in epochs (rows named `(N epochs)`): "
                 + ", ".join(k + ("" if v["minutes"] is None else f" or {v['minutes']:g} min, whichever ended first")
                             for k, v in result["epoch_budgets"].items()))
                if result.get("epoch_budgets") else "")
             + ". Numbers only; the JSON beside this file holds them all, and "
             f"[{rows_file}]({rows_file}) every row's section (per action, against PGBIG, every table of the "
             "protocol)."
             + (" Rows kept from an earlier report (`--keep`) name the date, commit and CPU they were trained and "
                "scored on in their section." if any(_kept(result, m) for m in result["models"].values()) else ""), "",
             "## What is compared", "",
             f"- Data: `../shared/data/cmu-expmap` prepared with `motionpred prepare --protocol cmu-li` "
             f"({result['src_len']} observed -> {result['tgt_len']} predicted frames, every 2nd frame). "
             f"This copy lacks the test files of {', '.join(result['missing'].get('test', []))} and every training "
             f"file of {', '.join(result['missing'].get('train', []))}, so the comparison is per action and on the "
             "same six actions (and on the five with training data).",
             f"- Time labels: {result['time_labels']}.",
             "- Main table: `3d-all`, PGBIG's released rule: every window of every test file, mean joint error over "
             "all 38 joints (25 predicted; duplicates and static joints filled as the protocol says), per action, "
             "then the mean over actions. Its windows are every start of I + 25 frames, I the observed frames: "
             "PGBIG observes 10. A model that reads only the last 10 of its 50 observed frames is scored on PGBIG's "
             "windows exactly; one that reads all 50 on windows that start 40 frames later in each file (the "
             "predicted frames are PGBIG's from frame 50 on). Each model's section says which.",
             f"- Checkpoints: chosen on validation windows held out of the training files ({validations}; "
             "a position model's on the mean over the scored actions, an angle model's on the MAE at the last "
             "horizon, averaged over the scored actions in runs trained since 4b85da2; each model's section names "
             "the number), or the last one of the run (rows marked `(last epoch)`). "
             "The reference CMU scripts define no validation split. "
             + " ".join(f"{p.method}: {p.checkpoint}." for p in proto.published if p.checkpoint), ""]
    anchors = github_anchors(rows_markdown(result))
    lines += at_a_glance(result)
    lines += over_seeds(result)
    lines += chosen_on_validation(result)
    lines += summary(result, {name: f"{rows_file}#{anchors[name]}" for name in result["models"] if name in anchors})
    lines += ["## Notes", "", *[f"- {n}" for n in proto.notes], ""]
    return "\n".join(lines)


def rows_markdown(result: dict, front_file: str = "standard.md") -> str:
    """Every row's section: its recipe and training, the 3d-all table per action beside zero-velocity
    and PGBIG, the comparison with PGBIG, and every table of the protocol."""
    texts = _validation_texts(result)
    lines = ["# The standard benchmark, row by row: cmu-li", "",
             f"Every row of [{front_file}]({front_file}) (its summary, the means over seeds and the row validation "
             f"chooses), written by `python benchmarks/standard.py` on {result['date']} at commit `{result['git']}` "
             "from the JSON beside it.", ""]
    for name, model in result["models"].items():
        cmp = model.get("comparison")
        rep = model["report"]
        t = model["train"]
        scored = (f"scored: the validation-chosen checkpoint (epoch {t['best_epoch']})"
                  if model["checkpoint"] == "best" else
                  f"scored: the last epoch's checkpoint (epoch {t['epochs']}, the end of the cosine schedule)")
        lines += [f"## {name}", "",
                  f"Recipe: `{json.dumps(model['recipe'], sort_keys=True)}`. Trained "
                  f"{t['train_minutes']:.1f} min, {t['epochs']} epochs ({t['steps']} steps, median "
                  f"{t['windows_per_s']:.0f} windows/s{', ' + t['precision'] if t.get('precision') else ''}), "
                  f"{t['parameters']} parameters; "
                  + (f"best validation epoch {t['best_epoch']} (by the validation {t.get('selected_on', 'mean')})"
                     if validation_rule(model) != "none" else
                     "no validation windows: every frame of the training files trained on")
                  + f"; {scored}."
                  + (" Reused: this run was trained before the commit named above, by the code of an earlier one."
                     if t.get("reused") else "")
                  + (f" Kept from an earlier report: trained and scored on {model['scored']['date']} at commit "
                     f"`{model['scored']['git']}`, {model['scored']['machine'].get('cpu', '?')}."
                     if _kept(result, model) else ""), ""]
        if model.get("mirror_averaged"):
            lines += ["Mirror-averaged (`evaluate --mirror-average`): each window is predicted as it is and mirrored "
                      "left-right, and the mean of the first prediction and the mirror image of the second is scored.",
                      ""]
        if model.get("validation_error") is not None:
            lines += [f"Validation error of the predictor scored here: {model['validation_error']:.2f} mm (the mean "
                      "over the scored actions, as training computes it to choose the checkpoint).", ""]
        main = rep["tables"][MAIN_TABLE]
        labels = rep["label_ms"]
        observed = main.get("observed_frames", rep["src_len"])  # reports before 2026-12-20: all observed frames
        if len(texts) > 1:
            lines += [f"Validation windows: {model.get('validation', result['validation'])}.", ""]
        lines += [f"Windows of `{MAIN_TABLE}`: {main['windows']}, those of {observed} observed -> {rep['tgt_len']} "
                  f"predicted frames" + (" (the model reads the last 10 observed frames: PGBIG's windows)"
                                         if observed == 10 else "") + ".", ""]
        lines += [f"### 3d-all (mm) per action", "",
                  "| action | row | " + " | ".join(f"{lab} ms" for lab in labels) + " |",
                  "|---|---|" + "---|" * len(labels)]
        pub = next((p for p in main.get("published", []) if p.get("common_actions")), None)
        for action, values in main["per_action"].items():
            lines.append(f"| {action} | {name} | " + " | ".join(_cell(values["values"][lab]) for lab in labels) + " |")
            zero = main["zero_velocity"]["per_action"][action]["values"]
            lines.append(f"| | zero-velocity | " + " | ".join(_cell(zero[lab]) for lab in labels) + " |")
            if pub and action in pub["per_action"]:
                theirs = pub["per_action"][action]
                lines.append(f"| | {pub['method']} | " + " | ".join(_cell(theirs[lab]) if lab in theirs else ""
                                                                     for lab in labels) + " |")
        lines.append(f"| mean | {name} | " + " | ".join(_cell(main["mean"][lab]) for lab in labels) + " |")
        lines.append(f"| | zero-velocity | " + " | ".join(_cell(main["zero_velocity"]["mean"][lab]) for lab in labels)
                     + " |")
        lines.append("")
        if cmp:
            cl = cmp["labels_ms"]
            lines += [f"### Against {cmp['method']} (target: at or below at every horizon)", "",
                      "| actions | row | " + " | ".join(f"{lab} ms" for lab in cl) + " |", "|---|---|" + "---|" * len(cl)]
            for title, m in cmp["means"].items():
                lines.append(f"| {title} | {name} | " + " | ".join(_cell(m[lab]["ours"]) for lab in cl) + " |")
                lines.append(f"| | {cmp['method']} | " + " | ".join(_cell(m[lab]["published"]) for lab in cl) + " |")
                lines.append("| | met | " + " | ".join("yes" if m[lab]["met"] else "no" for lab in cl) + " |")
            met = sum(v["met"] for r in cmp["per_action"].values() for v in r.values())
            total = sum(len(r) for r in cmp["per_action"].values())
            lines += ["", f"Per action and horizon: at or below {cmp['method']} in {met} of {total} cells; "
                      f"target {'met' if cmp['met_everywhere'] else 'missed'}.", ""]
        ratio = {lab: main["mean"][lab] / main["zero_velocity"]["mean"][lab] for lab in labels}
        lines += ["Against zero-velocity on the same windows (model / zero-velocity, mean over actions): "
                  + ", ".join(f"{lab} ms {ratio[lab]:.2f}" for lab in labels) + ".", ""]
        lines += ["### Every table of the protocol (mean over the scored actions)", "",
                  "| table | windows | published by | row | " + " | ".join(f"{lab} ms" for lab in labels) + " |",
                  "|---|---|---|---|" + "---|" * len(labels)]
        for tname, table in rep["tables"].items():
            if "skipped" in table:
                lines.append(f"| {tname} | {table['windows']} | {table['used_by'] or '-'} | not scored: "
                             f"{table['skipped']} |" + " |" * len(labels))
                continue
            digits = 3 if table["metric"] == "euler_l2" else 2
            lines.append(f"| {tname} ({table['unit']}) | {table['windows']} | {table['used_by'] or '-'} | {name} | "
                         + " | ".join(_cell(table["mean"][lab], digits) for lab in labels) + " |")
            lines.append("| | | | zero-velocity | " + " | ".join(_cell(table["zero_velocity"]["mean"][lab], digits)
                                                           for lab in labels) + " |")
            for p in table.get("published", []):
                if not p.get("common_actions") and p.get("mean"):
                    lines.append(f"| | | | {p['method']} ({len(p['mean_over'])}-action mean, not comparable) | "
                                 + " | ".join(f"{p['mean'][lab]:g}" if lab in p["mean"] else "" for lab in labels)
                                 + " |")
        lines.append("")
    return "\n".join(lines)


def budgets(option: str, text: str | None, recipes: list[str], kind: type) -> dict:
    """`--minutes` or `--epochs`: one number for every recipe, or NAME=NUMBER,... ({} when not given);
    ValueError with the one-line message otherwise."""
    if text is None:
        return {}
    try:
        given = ({r: kind(text) for r in recipes} if "=" not in text else
                 {k.strip(): kind(v) for k, v in (item.split("=") for item in text.split(","))})
    except ValueError:
        raise ValueError(f"{option}: expected a number or NAME=NUMBER,..., got {text!r}") from None
    if set(recipes) - set(given):
        raise ValueError(f"{option}: no budget for {', '.join(sorted(set(recipes) - set(given)))}")
    bad = {k: v for k, v in given.items() if not v > 0}
    if bad:
        raise ValueError(f"{option}: budgets must be positive, got {', '.join(f'{k}={v:g}' for k, v in bad.items())}")
    return given


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    data_root = os.environ.get("MOTIONPRED_DATA")
    parser.add_argument("--data", type=Path, default=Path(data_root) / "cmu-expmap" if data_root else None,
                        help="the cmu-expmap folder (default $MOTIONPRED_DATA/cmu-expmap)")
    parser.add_argument("--work", type=Path, default=Path("runs/standard"), help="prepared data and runs")
    parser.add_argument("--recipes", default=",".join(DEFAULT_RECIPES), help=f"of {', '.join(RECIPES)}")
    parser.add_argument("--minutes", help="training budget per model: minutes, or NAME=MINUTES,... per recipe "
                        "(e.g. mlp-xyz=60,mlp-aa=30); default 60, or none with --epochs")
    parser.add_argument("--epochs", help="train each model for this many epochs (or NAME=EPOCHS,...) instead: the "
                        "cosine schedule then spans the same steps on any machine; with --minutes too, whichever "
                        "ends first. Rows are named (N epochs) and stand beside the recipe's rows budgeted in minutes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--reuse", action="store_true", help="score finished runs of the same recipe in --work")
    parser.add_argument("--validation", default="tail", metavar="RULE",
                        help="how prepare holds out validation windows: tail (default), file or none (prepare "
                        "--validation; none trains on every training frame and scores only the last checkpoint)")
    parser.add_argument("--checkpoints", default="best,last",
                        help="which checkpoints of each run to score: best (validation-chosen), last, or both")
    parser.add_argument("--mirror-average", action="store_true",
                        help="also score each checkpoint of a position recipe mirror-averaged (a recipe "
                        "trained on mirrored windows always is)")
    parser.add_argument("--out", type=Path, default=Path("docs/standard.md"),
                        help="the front page; every row's section goes beside it, its name with -rows added")
    parser.add_argument("--json", type=Path, default=Path("docs/standard.json"))
    parser.add_argument("--keep", type=Path, metavar="JSON",
                        help="keep the rows of an earlier report (its JSON) whose recipes are not run now")
    parser.add_argument("--render", type=Path, metavar="JSON",
                        help="write --out and its rows from a JSON this script wrote, training and scoring nothing")
    args = parser.parse_args()
    if args.render:
        try:
            result = json.loads(args.render.read_text(encoding="utf-8"))
            text = markdown(result, rows_path(args.out).name)
            rows = rows_markdown(result, args.out.name)
        except (OSError, ValueError, KeyError, TypeError) as err:
            print(f"standard: --render {args.render}: {err}", file=sys.stderr)
            return 2
        atomic_write_text(args.out, text)
        atomic_write_text(rows_path(args.out), rows)
        return 0
    if args.data is None or not args.data.is_dir():
        print(f"standard: no data folder ({args.data}); set MOTIONPRED_DATA or pass --data", file=sys.stderr)
        return 2
    recipes = [r.strip() for r in args.recipes.split(",") if r.strip()]
    try:
        minutes = budgets("--minutes", args.minutes or ("60" if args.epochs is None else None), recipes, float)
        epochs = budgets("--epochs", args.epochs, recipes, int)
    except ValueError as err:
        print(f"standard: {err}", file=sys.stderr)
        return 2
    checkpoints = [c.strip() for c in args.checkpoints.split(",") if c.strip()]
    if not checkpoints or set(checkpoints) - {"best", "last"}:
        print(f"standard: --checkpoints: expected best, last or best,last, got {args.checkpoints!r}", file=sys.stderr)
        return 2
    if args.validation not in VALIDATION_RULES:
        print(f"standard: --validation: expected one of {', '.join(VALIDATION_RULES)}, got {args.validation!r}",
              file=sys.stderr)
        return 2
    unknown = [r for r in recipes if r not in RECIPES]
    if unknown:
        print(f"standard: --recipes: unknown {', '.join(unknown)}; known: {', '.join(RECIPES)}", file=sys.stderr)
        return 2
    rotation = [r for r in recipes if not _positions(r)]
    if args.mirror_average and rotation:
        print(f"standard: --mirror-average: {', '.join(rotation)} predict rotations; mirror averaging needs "
              "position (xyz) recipes", file=sys.stderr)
        return 2
    earlier = None
    if args.keep:
        try:
            earlier = json.loads(args.keep.read_text(encoding="utf-8"))
            if earlier.get("protocol") != PROTOCOL or not isinstance(earlier.get("models"), dict):
                raise ValueError(f"not a report of this script for {PROTOCOL}")
        except (OSError, ValueError) as err:
            print(f"standard: --keep {args.keep}: {err}", file=sys.stderr)
            return 2
    rule = args.validation
    if rule == "none" and "best" in checkpoints:
        # best.pt of a run without validation windows follows the training loss: not a choice to report
        progress("--validation none: no validation windows to choose a checkpoint on; scoring last.pt only")
        checkpoints = ["last"]
    prepared = args.work / ("prepared-cmu-li" if rule == "tail" else f"prepared-cmu-li-validation-{rule}")
    if not is_prepared_folder(prepared) or (PreparedData(prepared).protocol or {}).get("name") != PROTOCOL:
        progress(f"prepare --protocol {PROTOCOL} --validation {rule} into {prepared}")
        prepare_protocol([args.data], prepared, PROTOCOL, progress=False, validation=rule)
    data = PreparedData(prepared)
    if data.protocol.get("validation_rule", "tail") != rule:
        print(f"standard: {prepared}: prepared with --validation "
              f"{data.protocol.get('validation_rule', 'tail')}, not {rule}", file=sys.stderr)
        return 2
    result = {"protocol": PROTOCOL, "date": f"{datetime.date.today()}", "git": git_commit(), "machine": machine(),
              # an epochs budget's minutes (its cap, if any) belong to it: "minutes" lists minutes-budgeted recipes
              "seed": args.seed, "minutes": {} if epochs else minutes, "src_len": data.src_len, "tgt_len": data.tgt_len,
              "missing": data.protocol["missing"], "validation": data.protocol["validation"], "models": {}}
    if epochs:
        result["epoch_budgets"] = {epochs_label(name, epochs[name]): {"recipe": name, "epochs": epochs[name],
                                                                      "minutes": minutes.get(name)}
                                   for name in recipes}
    for name in recipes:
        budget = epochs.get(name)
        cfg = recipe_config(name, prepared, minutes.get(name), args.seed, args.threads, budget)
        run = run_folder(args.work, name, rule, args.seed, budget)
        trained = train_recipe(name, cfg, run, args.reuse, budget)
        for checkpoint in checkpoints:
            for averaged in averagings(name, args.mirror_average):
                predictor = Predictor.from_checkpoint(run / f"{checkpoint}.pt", mirror_average=averaged)
                trained["parameters"] = sum(p.numel() for p in predictor.model.parameters())
                key = row_name(name, rule, checkpoint, averaged, seed_label(earlier, name, rule, args.seed, budget),
                               budget)
                progress(f"{key}: evaluate --protocol {PROTOCOL}")
                start = time.perf_counter()
                report = evaluate_protocol(predictor, data)
                report["evaluate_seconds"] = time.perf_counter() - start
                result["models"][key] = {"recipe_name": name, "recipe": RECIPES[name], "checkpoint": checkpoint,
                                         "validation_rule": rule, "validation": data.protocol["validation"],
                                         "mirror_averaged": averaged, "validation_error": validation_error(predictor, data),
                                         "seed": args.seed, **({} if budget is None else {"epochs_budget": budget}),
                                         "scored": {"date": result["date"], "git": result["git"],
                                                    "machine": result["machine"]},
                                         "train": trained, "report": report, "comparison": compare(report)}
                result["time_labels"] = report["time_labels"]
    if earlier is not None:
        keep_rows(result, earlier, recipes, rule)
    for path, text in ((args.json, json.dumps(result, indent=1) + "\n"),
                       (args.out, markdown(result, rows_path(args.out).name)),
                       (rows_path(args.out), rows_markdown(result, args.out.name))):
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text)
    progress(f"wrote {args.out}, {rows_path(args.out)} and {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The accuracy harness (benchmarks/accuracy.py, claims.py, claim_grid.py): statistics against scipy,
claim verdicts on hand-made numbers, the report rendered byte for byte from a results JSON, and a
tiny grid end to end (resumable, deterministic)."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from motionpred.errors import MotionpredError

ROOT = Path(__file__).resolve().parent.parent
BENCHMARKS = ROOT / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))  # the benchmark's modules import each other as scripts do

import claims as er  # noqa: E402
from claim_grid import load_grid  # noqa: E402

QUICK_GRID = BENCHMARKS / "grids" / "quick.json"
CPU_GRID = BENCHMARKS / "grids" / "cpu90.json"
HORIZONS = ("6", "12", "18", "24")


def load_script():
    spec = importlib.util.spec_from_file_location("accuracy", BENCHMARKS / "accuracy.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ----------------------------------------------------------------------------------------------
# statistics against scipy

A = [10.2, 11.0, 9.7, 10.5, 10.9]
B = [10.6, 11.1, 10.3, 10.8, 11.6]


def test_paired_difference_equals_scipy():
    d = er.paired_difference(A, B)
    ci = stats.ttest_rel(A, B).confidence_interval(0.95)
    assert d["n"] == 5
    assert d["mean"] == pytest.approx(np.mean(np.subtract(A, B)))
    assert (d["lo"], d["hi"]) == (pytest.approx(ci.low), pytest.approx(ci.high))
    rel = 100 * (np.asarray(A) - B) / np.asarray(B)
    ci_rel = stats.ttest_1samp(rel, 0.0).confidence_interval(0.95)
    assert d["rel"] == pytest.approx(rel.mean())
    assert (d["rel_lo"], d["rel_hi"]) == (pytest.approx(ci_rel.low), pytest.approx(ci_rel.high))


def test_welch_and_variance_ratio_equal_scipy():
    w = er.welch_difference(A, B[:3])
    ci = stats.ttest_ind(A, B[:3], equal_var=False).confidence_interval(0.95)
    assert w["mean"] == pytest.approx(np.mean(A) - np.mean(B[:3]))
    assert (w["lo"], w["hi"]) == (pytest.approx(ci.low), pytest.approx(ci.high))
    v = er.variance_ratio(A, B)
    ratio = np.var(A, ddof=1) / np.var(B, ddof=1)
    assert v["ratio"] == pytest.approx(ratio)
    assert v["lo"] == pytest.approx(ratio / stats.f.ppf(0.975, 4, 4))
    assert v["hi"] == pytest.approx(ratio / stats.f.ppf(0.025, 4, 4))


def test_single_values_have_no_interval():
    assert er.paired_difference([1.0], [2.0])["lo"] is None
    assert er.mean_std([3.0]) == {"n": 1, "mean": 3.0, "std": None}
    assert er.steadiness([0.5]) is None
    assert er.steadiness([1.0, 0.5, 0.75]) == pytest.approx(0.375)


def test_verdict_rules():
    assert er.verdict(0.5, 4.0, margin=1.5) == er.HOLDS
    assert er.verdict(-2.0, 1.0, margin=1.5) == er.DOES_NOT_HOLD  # even the best case is under the margin
    assert er.verdict(0.05, 0.2, margin=1.5) == er.DOES_NOT_HOLD  # real but far smaller than claimed
    assert er.verdict(-6.0, -2.0, margin=1.5) == er.DOES_NOT_HOLD  # significantly the other way
    assert er.verdict(-2.0, 5.0, margin=1.5) == er.INCONCLUSIVE
    assert er.verdict(None, None, margin=1.5) == er.INCONCLUSIVE
    assert er.combine([er.HOLDS, er.HOLDS]) == er.HOLDS
    assert er.combine([er.HOLDS, er.INCONCLUSIVE]) == er.INCONCLUSIVE
    assert er.combine([er.HOLDS, er.DOES_NOT_HOLD, er.INCONCLUSIVE]) == er.DOES_NOT_HOLD


# ----------------------------------------------------------------------------------------------
# claim verdicts on hand-made cells

CLAIMS = {"base": "mse", "outlier": "outlier", "deviation": "deviation", "attention": "att", "seq2seq": "s2s",
          "repairs": [], "optimizer": {"variant": "att", "loss": "mse", "steady": "adam", "other": "noam"}}


def cell(variant: str, loss: str, seed: int, mae24: float, optim: str = "adam", model: str | None = None,
         val_losses=(1.0, 0.9, 0.85)) -> dict:
    mae = {h: mae24 * int(h) / 24 for h in HORIZONS}
    return {"name": f"{variant}__{loss}__{optim}__s{seed}",
            "config": {"cell": {"variant": variant, "model": model or variant, "loss": loss, "loss_spec": loss,
                                "optim": {"name": optim}, "seed": seed}},
            "mae": mae, "per_action": {"walk": {"mae": mae, "windows": 3}},
            "plausibility": {"prediction": {"velocity": 0.1, "acceleration": 0.1, "jump": 0.01}},
            "wall_s": 1.0, "epochs": len(val_losses), "best_val_mae": mae,
            "history": [{"epoch": i + 1, "val_loss": v} for i, v in enumerate(val_losses)]}


def baseline(val24: float = 1000.0) -> dict:
    """The zero-velocity cell, with the validation MAE the learned rule compares against."""
    c = dict(cell("zero_velocity", "-", 0, 26.0, optim="-", model="zero_velocity", val_losses=()),
             name="zero_velocity", epochs=0, history=[], best_val_mae=None,
             val_mae={h: val24 * int(h) / 24 for h in HORIZONS})
    c["config"]["cell"]["seed"] = None
    return c


def claim(cells: list[dict], number: int) -> dict:
    return er.aggregate([baseline()] + cells, CLAIMS)["claims"][number - 1]


def test_claim_outlier_holds_fails_or_is_inconclusive():
    base = [20.0, 21.0, 19.5, 20.5, 20.2]
    better = [cell("att", "mse", s, m) for s, m in enumerate(base)] + \
             [cell("att", "outlier", s, m * f) for s, (m, f) in enumerate(zip(base, [0.95, 0.98, 0.96, 0.975, 0.965]))]
    c = claim(better, 1)
    assert c["verdict"] == er.HOLDS
    assert "inside the interval" in c["summary"]  # 3.4 % [1.9, 4.9] %: the paper's 3 % is in it
    worse = better[:5] + [cell("att", "outlier", s, m * 1.05 + 0.01 * s) for s, m in enumerate(base)]
    assert claim(worse, 1)["verdict"] == er.DOES_NOT_HOLD
    noisy = better[:5] + [cell("att", "outlier", s, m * f) for s, (m, f) in
                          enumerate(zip(base, [0.9, 1.08, 0.95, 1.1, 0.92]))]
    assert claim(noisy, 1)["verdict"] == er.INCONCLUSIVE


def test_claim_deviation_pooled_over_models():
    cells = []
    for variant in ("att", "s2s"):
        for s in range(3):
            cells += [cell(variant, "mse", s, 20 + s), cell(variant, "deviation", s, (20 + s) * 1.3 + 0.1 * s)]
    assert claim(cells, 2)["verdict"] == er.HOLDS
    same = [c for c in cells if c["config"]["cell"]["loss"] == "mse"]
    same += [cell(c["config"]["cell"]["variant"], "deviation", c["config"]["cell"]["seed"],
                  c["mae"]["24"] * (1 + 0.002 * (c["config"]["cell"]["seed"] - 1))) for c in same]
    assert claim(same, 2)["verdict"] == er.DOES_NOT_HOLD  # -0.2 .. +0.2 %: no effect


def test_claim_attention_against_seq2seq():
    cells = [cell("s2s", "mse", s, m) for s, m in enumerate([30.0, 31.0, 29.5])]
    cells += [cell("att", "mse", s, m) for s, m in enumerate([24.0, 24.5, 23.8])]
    c = claim(cells, 3)
    assert c["verdict"] == er.HOLDS and "inside the interval" in c["summary"]
    cells_worse = cells[:3] + [cell("att", "mse", s, m) for s, m in enumerate([40.0, 41.0, 39.0])]
    assert claim(cells_worse, 3)["verdict"] == er.DOES_NOT_HOLD
    assert claim(cells[:3], 3)["verdict"] == er.INCONCLUSIVE  # no attention runs: not measured


def test_claim_optimizer_steadiness():
    steady = [(1.0, 0.9, 0.85), (1.0, 0.92, 0.86), (1.0, 0.91, 0.84)]
    jumpy = [(1.0, 0.6, 1.1), (1.0, 0.5, 0.95), (1.0, 0.7, 1.2)]
    cells = [cell("att", "mse", s, 20.0 + s, "adam", val_losses=v) for s, v in enumerate(steady)]
    cells += [cell("att", "mse", s, 20.5 + s, "noam", val_losses=v) for s, v in enumerate(jumpy)]
    assert claim(cells, 4)["verdict"] == er.HOLDS
    swapped = [cell("att", "mse", s, 20.0 + s, "adam", val_losses=v) for s, v in enumerate(jumpy)]
    swapped += [cell("att", "mse", s, 20.5 + s, "noam", val_losses=v) for s, v in enumerate(steady)]
    assert claim(swapped, 4)["verdict"] == er.DOES_NOT_HOLD
    one_epoch = [cell("att", "mse", s, 20.0, o, val_losses=(1.0,)) for s in range(3) for o in ("adam", "noam")]
    assert claim(one_epoch, 4)["verdict"] == er.INCONCLUSIVE


# ----------------------------------------------------------------------------------------------
# grid files

def test_shipped_grids_load():
    grid = load_grid(CPU_GRID)
    names = [c.name for c in grid.cells]
    assert len(names) == len(set(names))
    models = {c.model for c in grid.cells}
    assert models == {"zero_velocity", "seq2seq", "rnn", "transformer_encoder", "st_attention", "mlp"}
    assert {c.loss for c in grid.cells if c.trained} == {"mse", "outlier", "deviation", "outlier_rot"}
    seeds = {c.seed for c in grid.cells if c.variant == "st_attention" and c.loss in ("mse", "outlier")
             and c.optim["name"] == "adam"}
    assert len(seeds) == 5  # the mse/outlier pair of the attention model gets 5 seeds
    assert {c.optim["name"] for c in grid.cells if c.variant == "st_attention"} == {"adam", "noam"}
    assert load_grid(CPU_GRID, scale=10).cells[1].epochs == grid.cells[1].epochs * 10
    load_grid(QUICK_GRID)


def test_bf16_budget_reaches_the_training_config_and_float32_cells_keep_their_description(tmp_path):
    from claim_grid import train_config

    grid = json.loads(QUICK_GRID.read_text())
    assert "bf16" not in grid["budget"]
    plain = load_grid(QUICK_GRID).cells[1]
    assert "bf16" not in plain.to_dict()  # folders trained before the key existed stay the same cells
    assert not train_config(plain, tmp_path, "cpu", 100).train.bf16
    grid["budget"]["bf16"] = True
    path = tmp_path / "bf16.json"
    path.write_text(json.dumps(grid))
    cells = load_grid(path).cells
    assert cells[0].to_dict()["bf16"] is None  # the baseline is not trained
    cell = cells[1]
    assert cell.to_dict()["bf16"] is True and train_config(cell, tmp_path, "cpu", 100).train.bf16
    assert {k: v for k, v in cell.to_dict().items() if k != "bf16"} == plain.to_dict()  # only that differs


@pytest.mark.parametrize("edit, key", [
    (lambda g: g["variants"][1].update(model="lstm9"), "variants[1].model"),
    (lambda g: g["variants"][1].update(params={"hidden": 16, "width": 3}), "variants[1].params"),
    (lambda g: g["losses"].update(outlier="mse+outliers:vel=1"), "losses.outlier"),
    (lambda g: g["variants"][2].update(losses=["mse", "nope"]), "variants[2].losses[1]"),
    (lambda g: g["extra_cells"][0]["optim"].update(name="lion"), "extra_cells[0].optim.name"),
    (lambda g: g["claims"].update(attention="st_missing"), "claims.attention"),
    (lambda g: g.update(budgets={}), "root"),
    (lambda g: g["budget"].update(bf16="yes"), "budget.bf16"),
])
def test_bad_grid_names_file_and_key(tmp_path, tiny_prepared, capsys, edit, key):
    grid = json.loads(QUICK_GRID.read_text())
    edit(grid)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(grid))
    with pytest.raises(MotionpredError, match=re.escape(f"bad.json [{key}]")):
        load_grid(path)
    assert load_script().main(["--data", str(tiny_prepared), "--out", str(tmp_path / "o"), "--grid", str(path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and str(path) in err and key in err


def test_missing_prepared_folder_is_a_user_error(tmp_path, capsys):
    assert load_script().main(["--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "o"), "--quick",
                               "-q"]) == 2
    err = capsys.readouterr().err
    assert "not a prepared folder" in err and "Traceback" not in err


# ----------------------------------------------------------------------------------------------
# the report, from a results JSON alone

def synthetic_results() -> dict:
    """A results JSON in the exact schema `claims.render` reads (claims.check_results), with
    made-up numbers: a baseline, two models with two losses and three seeds, a Noam pair, a
    failed cell."""
    cells = [baseline(100.0)]
    for variant, base in (("att", 21.0), ("s2s", 24.0)):
        for loss, factor in (("mse", 1.0), ("outlier", 0.97), ("deviation", 1.1)):
            cells += [cell(variant, loss, s, base * factor + 0.3 * s) for s in range(3)]
    cells += [cell("att", "mse", s, 21.5 + 0.2 * s, "noam", val_losses=(1.0, 0.7, 0.95)) for s in range(3)]
    failed = cell("s2s", "outlier", 3, 0.0)
    for key in ("mae", "per_action", "plausibility"):
        del failed[key]
    cells.append(dict(failed, failed="no checkpoint: training stopped (nan) before a finite epoch"))
    for i, c in enumerate(cells):
        c.setdefault("stopped", "epochs")
        c.update(git={"commit": f"{i % 2:x}" * 40, "dirty": i == 3}, cpu_s=0.5 + 0.25 * i, wall_s=1.0 + i,
                 windows=12, geodesic={h: 0.1 for h in HORIZONS}, mpjpe={h: 1.0 for h in HORIZONS})
        c["config"]["cell"].update(params={"hidden": 16}, batch_size=32, epochs=3)
        if "plausibility" in c:
            c["plausibility"]["ground_truth"] = {"velocity": 0.02, "acceleration": 0.02, "jump": 0.005}
    meta = {"command": "python benchmarks/accuracy.py --data D --out O", "date": "2026-01-02 03:04 UTC",
            "machine": {"cpu": "a CPU", "platform": "Linux", "cores": 2, "torch_threads": 2, "device": "cpu"},
            "versions": {"python": "3.11", "torch": "2", "numpy": "1", "scipy": "1", "motionpred": "0.1"},
            "data": "/data/cmu60", "data_name": "cmu60", "data_sha256": "ab" * 32, "test_windows": 12, "fps": 25.0,
            "grid_file": "grids/test.json", "grid_sha256": "cd" * 32, "grid_description": "a synthetic grid",
            "smoke": False, "cells": len(cells), "only": None, "protocol": None,
            "claim_metric": er.claim_metric(None, None),
            "losses": [{"name": "mse", "spec": "mse"}, {"name": "outlier", "spec": "mse+outlier:vel=0.1"},
                       {"name": "deviation", "spec": "mse+deviation:vel=0.1"}],
            "budget": {"base_epochs": 3, "scale": 1.0, "epochs": 3, "train_stride": 8, "train_windows": 100,
                       "threads": 0},
            "grid_wall_s": 600.0, "invocation_wall_s": 610.0, "trained_now": 5, "evaluated_now": 1}
    checks = {"determinism": {"cell": cells[1]["name"], "folder": "O/determinism/x", "max_abs_diff": 0.0,
                              "tolerance": 1e-6, "passed": True, "compared": 8},
              "zero_velocity": {"command": "python -m motionpred evaluate ...", "cli_mae": cells[0]["mae"],
                                "max_abs_diff": 0.0, "passed": True, "tolerance": 1e-9}}
    return {"format": er.RESULTS_FORMAT, "version": er.RESULTS_VERSION, "meta": meta, "claims_config": CLAIMS,
            "variants": [{"name": v} for v in ("zero_velocity", "att", "s2s")], "cells": cells, "checks": checks,
            "ground_truth_plausibility": {"velocity": 0.02, "acceleration": 0.02, "jump": 0.005}}


def test_report_renders_byte_for_byte_from_the_results(tmp_path, capsys):
    results = synthetic_results()
    first = er.render(results)
    assert er.render(results) == first
    # from the file, written in another key order and indent than the harness writes it
    path = tmp_path / "results.json"
    path.write_text(json.dumps(results, indent=3), encoding="utf-8")
    assert er.render(json.loads(path.read_text(encoding="utf-8"))) == first
    assert er.render(json.loads(json.dumps(results, sort_keys=True))) == first
    # and through the script, to a file and to standard output
    script = load_script()
    assert script.main(["--render", str(path), "--out", str(tmp_path / "report.md")]) == 0
    assert (tmp_path / "report.md").read_bytes() == first.encode("utf-8")
    capsys.readouterr()
    assert script.main(["--render", str(path)]) == 0
    assert capsys.readouterr().out == first
    # the numbers are the cells': the claims, the failed cell, the commits that trained them
    for text in ("## The paper's claims, checked", "## Test MAE (mean ± std over seeds)", "**Failed cells**",
                 "s2s__outlier__adam__s3", "trained at git 000000000000 (", "1 with uncommitted changes",
                 "mse = `mse`, outlier = `mse+outlier:vel=0.1`", "determinism: passed"):
        assert text in first, text
    assert er.INCONCLUSIVE in first or er.REPRODUCED in first
    assert er.VERDICT_RULES in first  # the rules, verbatim


def test_render_names_a_missing_key(tmp_path, capsys):
    results = synthetic_results()
    del results["cells"][2]["git"]
    with pytest.raises(ValueError, match=r"cells\[2\]: missing key\(s\) git"):
        er.render(results)
    path = tmp_path / "r.json"
    path.write_text(json.dumps(results))
    assert load_script().main(["--render", str(path)]) == 2
    err = capsys.readouterr().err
    assert "cells[2]" in err and "Traceback" not in err


# ----------------------------------------------------------------------------------------------
# the tiny grid end to end

@pytest.fixture(scope="module")
def quick_run(tiny_prepared, tmp_path_factory):
    out = tmp_path_factory.mktemp("accuracy")
    published = out / "published.md"
    script = load_script()
    argv = ["--data", str(tiny_prepared), "--out", str(out), "--quick", "-q", "--publish", str(published)]
    assert script.main(argv) == 0
    return script, argv, out, published


def by_name(results: dict) -> dict:
    return {c["name"]: c for c in results["cells"]}


def test_quick_grid_writes_results_and_report(quick_run):
    _, _, out, published = quick_run
    results = json.loads((out / "results.json").read_text())
    assert {"meta", "cells", "checks", "variants", "claims_config"} <= set(results)
    grid = load_grid(QUICK_GRID)
    assert [c["name"] for c in results["cells"]] == [c.name for c in grid.cells]  # the grid's order
    cells = by_name(results)
    cell = cells["st_attention__outlier__adam__s1"]
    assert {"config", "mae", "per_action", "plausibility", "geodesic", "wall_s", "epochs", "history"} <= set(cell)
    assert cell["history"][0]["val_loss"] is not None
    # the code that trained it
    assert re.fullmatch(r"[0-9a-f]{40}", cell["git"]["commit"]) and isinstance(cell["git"]["dirty"], bool)
    assert (out / "runs" / "st_attention__outlier__adam__s1" / "best.pt").exists()
    meta = results["meta"]
    assert {"command", "date", "machine", "versions", "budget", "grid_wall_s"} <= set(meta)
    assert results["checks"]["determinism"]["passed"]
    assert results["checks"]["determinism"]["max_abs_diff"] <= 1e-6
    assert results["checks"]["zero_velocity"]["passed"]
    # the zero-velocity row is the CLI's number
    assert cells["zero_velocity"]["mae"] == pytest.approx(results["checks"]["zero_velocity"]["cli_mae"])
    report = (out / "report.md").read_text()
    for section in ("## The paper's claims, checked", "## Test MAE (mean ± std over seeds)", "per action",
                    "## Kinematic plausibility", "## Paired comparison", "## Checks", "determinism: passed",
                    "zero-velocity: passed", "## Grid and time per cell", "Smoke grid"):
        assert section in report
    verdicts = er.aggregate(results["cells"], results["claims_config"])["claims"]
    assert [c["number"] for c in verdicts] == [1, 2, 3, 4]
    assert all(c["verdict"] in (er.HOLDS, er.DOES_NOT_HOLD, er.INCONCLUSIVE, er.NO_VERDICT) for c in verdicts)
    # the learned rule's reference: zero-velocity's validation MAE, recorded by the grid
    assert set(cells["zero_velocity"]["val_mae"]) == set(cells["zero_velocity"]["mae"])
    # published: the same report, and the results JSON beside it, which renders it again
    assert published.read_text() == report
    assert published.with_suffix(".json").read_text() == (out / "results.json").read_text()
    assert er.render(json.loads(published.with_suffix(".json").read_text())) == report


def test_publish_replaces_only_its_own_files(quick_run, tmp_path, capsys):
    script, argv, out, _ = quick_run
    mine = tmp_path / "notes.md"
    mine.write_text("my notes\n")
    i = argv.index("--publish")
    assert script.main(argv[:i] + ["--publish", str(mine)]) == 2
    assert "not an accuracy report" in capsys.readouterr().err and mine.read_text() == "my notes\n"
    (tmp_path / "r.md").write_text(er.REPORT_TITLE + "an earlier report\n")
    (tmp_path / "r.json").write_text("[1, 2]")
    assert script.main(argv[:i] + ["--publish", str(tmp_path / "r.md")]) == 2
    assert (tmp_path / "r.json").read_text() == "[1, 2]"


def test_second_invocation_trains_nothing(quick_run):
    script, argv, out, _ = quick_run
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/*/result.json")}
    assert script.main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["meta"]["trained_now"] == 0 and results["meta"]["evaluated_now"] == 0
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/*/result.json")} == stamps


def test_changed_budget_in_the_same_folder_is_an_error(quick_run, capsys):
    script, argv, out, _ = quick_run
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("**/*") if p.is_file()}
    assert script.main(argv + ["--scale", "2"]) == 2
    err = capsys.readouterr().err
    assert "another configuration" in err and "train.train.epochs: stored 1, wanted 2" in err
    assert "Traceback" not in err
    assert {p: p.stat().st_mtime_ns for p in out.glob("**/*") if p.is_file()} == stamps  # nothing changed


def test_interrupted_cells_resume_with_the_same_numbers(quick_run):
    script, argv, out, _ = quick_run
    evaluated, resumed = "mlp__deviation__adam__s1", "seq2seq__mse__adam__s0"
    before = {n: json.loads((out / "runs" / n / "result.json").read_text()) for n in (evaluated, resumed)}
    (out / "runs" / evaluated / "result.json").unlink()  # killed after training, before its result
    (out / "runs" / resumed / "result.json").unlink()  # killed before train.json: resumed from last.pt
    (out / "runs" / resumed / "train.json").unlink()
    assert script.main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["meta"]["trained_now"] == 1 and results["meta"]["evaluated_now"] == 1
    cells = by_name(results)
    for name in (evaluated, resumed):
        assert cells[name]["mae"] == before[name]["mae"] and cells[name]["per_action"] == before[name]["per_action"]
    assert cells[resumed]["resumed"] and cells[resumed]["epochs"] == before[resumed]["epochs"]


def test_only_reports_the_selected_cells(quick_run):
    script, argv, out, _ = quick_run
    assert script.main(argv + ["--only", "st_attention__mse"]) == 0
    results = json.loads((out / "results.json").read_text())
    # the determinism check is on a selected cell: trained again now, or kept from an earlier
    # invocation when the cheapest cell (chosen by measured time) was already a selected one
    assert results["meta"]["trained_now"] <= 1
    assert results["checks"]["determinism"]["cell"] in by_name(results)
    assert results["checks"]["determinism"]["passed"]
    assert set(by_name(results)) == {"zero_velocity", "st_attention__mse__adam__s0", "st_attention__mse__adam__s1",
                                     "st_attention__mse__noam__s0", "st_attention__mse__noam__s1"}


def test_two_workers_share_the_grid_and_write_the_single_process_numbers(quick_run, tmp_path):
    """Two processes started with the same --storage share the quick grid through Optuna: every
    cell is trained once (one metrics line per epoch), both end with status 0, and every cell's
    scores equal the single process's."""
    pytest.importorskip("optuna", reason="the sweep extra (optuna) is not installed: pip install -e '.[sweep]'")
    _, argv, single, _ = quick_run
    out = tmp_path / "shared"
    storage = f"sqlite:///{tmp_path / 'grid.db'}"
    data = argv[argv.index("--data") + 1]
    command = [sys.executable, str(BENCHMARKS / "accuracy.py"), "--data", data, "--out", str(out), "--quick", "-q",
               "--storage", storage, "--heartbeat", "5"]  # no worker dies here: a long grace (15 s) keeps a
    # loaded machine's late heartbeat from sending a live worker's cell to another (MAX_RETRIES, exit 1)
    # the workers keep the single process's torch threads: another thread count sums in another order
    workers = [subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
               for _ in range(2)]
    outputs = [w.communicate(timeout=600)[0] for w in workers]
    assert [w.returncode for w in workers] == [0, 0], outputs
    results = json.loads((out / "results.json").read_text())
    assert results["meta"]["workers"]["study"].startswith("motionpred-grid:")
    for cell in results["cells"]:
        reference = json.loads((single / "runs" / cell["name"] / "result.json").read_text())
        assert cell["mae"] == reference["mae"], cell["name"]
        assert cell["per_action"] == reference["per_action"], cell["name"]
        if cell.get("epochs"):
            lines = (out / "runs" / cell["name"] / "metrics.jsonl").read_text().splitlines()
            assert len(lines) == cell["epochs"], cell["name"]  # trained once, by one worker
    trained = sum(int(re.search(r"(\d+) trained or resumed now", o).group(1)) for o in outputs)
    assert trained >= len([c for c in results["cells"] if c.get("epochs")])  # the cells, between them


def test_heartbeat_needs_a_storage(tiny_prepared, tmp_path, capsys):
    assert load_script().main(["--data", str(tiny_prepared), "--out", str(tmp_path / "o"), "--quick",
                               "--heartbeat", "5"]) == 2
    assert "--heartbeat: needs --storage" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()

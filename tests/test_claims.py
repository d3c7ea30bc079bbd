"""The claim verdicts' rules (benchmarks/claims.py) on synthetic records: wording, the rule that a
claim resting on a run that did not beat zero-velocity on validation gets no verdict (naming it),
settings, a protocol table as the metric, the shipped grids, and the published report rendered
byte for byte from the committed docs/results*.json (skipped until the grid has been run)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import claims as er  # noqa: E402
from claim_grid import load_grid  # noqa: E402
from test_accuracy import CLAIMS, HORIZONS, baseline, cell  # noqa: E402

PUBLISHED = [(ROOT / "docs" / "results.json", ROOT / "docs" / "results.md"),
             (ROOT / "docs" / "results-cmu-li.json", ROOT / "docs" / "results-cmu-li.md")]
NEW_GRIDS = [ROOT / "benchmarks" / "grids" / "cpu120-cmu60.json", ROOT / "benchmarks" / "grids" / "cpu120-cmu-li.json"]


def attention_cells(val24: float | None = None) -> list[dict]:
    """att beating s2s clearly; best validation MAE = the test MAE, or with val24: 20 for s2s, val24 for att."""
    cells = [cell("s2s", "mse", s, m) for s, m in enumerate([30.0, 31.0, 29.5])]
    cells += [cell("att", "mse", s, m) for s, m in enumerate([24.0, 24.5, 23.8])]
    if val24 is not None:  # seq2seq learned (20), the attention model's is val24
        for c, v in zip(cells, [20.0] * 3 + [val24] * 3):
            c["best_val_mae"] = {h: v * int(h) / 24 for h in HORIZONS}
    return cells


def test_verdicts_say_what_was_tested():
    for verdict in (er.REPRODUCED, er.NOT_REPRODUCED, er.INCONCLUSIVE):
        assert verdict.endswith("on CMU at this budget")
    assert "does not hold" not in er.VERDICT_RULES.lower()
    claim = er.aggregate([baseline()] + attention_cells(), CLAIMS)["claims"][2]
    assert claim["verdict"] == er.REPRODUCED and claim["not_learned"] == []


def test_a_claim_on_a_model_that_did_not_learn_gets_no_verdict_naming_it():
    # att's validation MAE@24 (27) is not below zero-velocity's (26): claim 3 rests on it
    agg = er.aggregate([baseline(26.0)] + attention_cells(val24=27.0), CLAIMS)
    claim = agg["claims"][2]
    assert claim["verdict"] == er.NO_VERDICT
    assert claim["measured_verdict"] == er.REPRODUCED  # what the numbers said, kept but not given
    assert len(claim["not_learned"]) == 1 and claim["not_learned"][0].startswith("att / mse / adam: 3 of 3")
    assert "27.000 against zero-velocity's 26.000" in claim["not_learned"][0]
    # equal is not better
    assert er.aggregate([baseline(27.0)] + attention_cells(val24=27.0), CLAIMS)["claims"][2]["verdict"] == er.NO_VERDICT
    assert er.aggregate([baseline(27.1)] + attention_cells(val24=27.0), CLAIMS)["claims"][2]["verdict"] == er.REPRODUCED


def test_one_seed_that_did_not_learn_withholds_the_verdict():
    cells = attention_cells()
    cells[4]["best_val_mae"] = {h: 40.0 * int(h) / 24 for h in HORIZONS}  # att seed 1
    claim = er.aggregate([baseline(35.0)] + cells, CLAIMS)["claims"][2]
    assert claim["verdict"] == er.NO_VERDICT and "1 of 3 seed(s)" in claim["not_learned"][0]


def test_without_the_zero_velocity_validation_mae_nothing_gets_a_verdict():
    claim = er.aggregate(attention_cells(), CLAIMS)["claims"][2]
    assert claim["verdict"] == er.NO_VERDICT and "not in the results" in claim["not_learned"][0]


def test_a_claim_withheld_is_named_in_the_report():
    from test_accuracy import synthetic_results

    results = synthetic_results()
    results["cells"][0]["val_mae"] = {h: 22.0 * int(h) / 24 for h in HORIZONS}  # s2s (24+) did not learn
    text = er.render(results)
    assert "## Claims without a verdict" in text and "s2s / mse / adam: 3 of 3 seed(s)" in text
    assert er.VERDICT_RULES in text


def test_settings_are_judged_each_on_their_own():
    settings = {"settings": [{**CLAIMS, "name": "paper"},
                             {**{k: v for k, v in CLAIMS.items() if k != "optimizer"}, "name": "repaired",
                              "base": "mse2", "outlier": "outlier2", "deviation": "deviation2"}]}
    cells = attention_cells()
    # the repaired setting's attention model is no better than seq2seq
    cells += [cell("s2s", "mse2", s, m) for s, m in enumerate([30.0, 31.0, 29.5])]
    cells += [cell("att", "mse2", s, m) for s, m in enumerate([40.0, 41.0, 39.0])]
    agg = er.aggregate([baseline()] + cells, settings)
    by = {(c["setting"], c["number"]): c for c in agg["claims"]}
    assert len(agg["claims"]) == 8
    assert by[("paper", 3)]["verdict"] == er.REPRODUCED
    assert by[("repaired", 3)]["verdict"] == er.NOT_REPRODUCED
    assert by[("repaired", 4)]["verdict"] == er.NOT_TESTED  # no optimizer pair in that setting


def test_a_protocol_table_is_the_metric_when_the_results_say_so():
    labels = ("80", "400", "1000")
    cells = [baseline()] + attention_cells()
    for c in cells:  # the protocol table says the opposite of the MAE: att worse than s2s
        worse = 2.0 if c["config"]["cell"]["variant"] == "att" else 1.0
        values = {lab: worse * (i + 1) for i, lab in enumerate(labels)}
        c["protocol_metric"] = {"mean": values, "per_action": {"walk": {"windows": 5, "values": values}}}
    mae = er.aggregate(cells, CLAIMS)
    table = er.aggregate(cells, CLAIMS, er.claim_metric("cmu-li", "angles-all"))
    assert mae["claims"][2]["verdict"] == er.REPRODUCED
    assert table["horizons"] == list(labels) and table["claims"][2]["verdict"] == er.NOT_REPRODUCED
    assert "1000 ms" in table["claims"][2]["summary"]
    # the learned rule stays on validation MAE (frames), whatever the test metric
    assert table["claims"][2]["not_learned"] == []


@pytest.mark.parametrize("path", NEW_GRIDS, ids=lambda p: p.stem)
def test_the_issue_12_grids_run_both_settings_and_the_determinism_cell(path):
    grid = load_grid(path)
    names = {c.name for c in grid.cells}
    assert [s["name"] for s in grid.claims["settings"]] == ["paper", "motionpred"]
    assert grid.determinism_cell in names
    assert grid.threads == 1  # the two protocols' grids run side by side, one per core
    assert grid.bf16  # bfloat16 autocast: the budget fits 120 minutes on CPUs without AMX too
    assert all(c.bf16 and c.to_dict()["bf16"] for c in grid.cells if c.trained)
    for setting in grid.claims["settings"]:
        for loss in (setting["base"], setting["outlier"], setting["deviation"]):
            assert f"{setting['attention']}__{loss}__adam__s0" in names
    assert grid.losses["paper-outlier"] == "paper-outlier-acc"
    assert "min" in grid.description  # the measured per-cell times and the estimate
    assert grid.protocol == ("cmu-li" if "cmu-li" in path.stem else None)


def test_a_grid_refuses_the_other_protocols_folder(tiny_prepared, tmp_path):
    from claim_grid import run_grid

    grid = load_grid(NEW_GRIDS[1])  # cmu-li; tiny_prepared is a plain folder
    with pytest.raises(Exception, match="the grid is for cmu-li"):
        run_grid(grid, tiny_prepared, tmp_path / "out", progress=False)


@pytest.mark.parametrize("results_path, report_path", PUBLISHED, ids=lambda p: p.name)
def test_published_report_renders_from_its_committed_json(results_path, report_path):
    if not results_path.is_file():
        pytest.skip(f"{results_path.relative_to(ROOT)} does not exist yet: the issue-12 grid has not been run "
                    "(docs/benchmarks.md, 'The accuracy grid', gives the command)")
    results = json.loads(results_path.read_text(encoding="utf-8"))
    assert report_path.read_bytes() == er.render(results).encode("utf-8")
    assert all(c["git"]["commit"] for c in results["cells"])  # every cell names the commit that trained it
    checks = results["checks"]
    assert checks["determinism"]["passed"] and checks["zero_velocity"]["passed"]


def test_the_report_says_which_cells_ran_in_float32_when_the_grid_asked_for_bf16():
    """budget.bf16 autocasts only where the CPU has bf16 products (train.bf16): the report's
    budget line counts the trained cells whose epochs ran in float32; older cells record no
    precision and keep the line as it was."""
    epoch = {"epoch": 1, "seconds": 1.0}
    bf16 = {"history": [{**epoch, "precision": "bf16 autocast"}]}
    fp32 = {"history": [{**epoch, "precision": "float32"}]}
    baseline_cell, old = {"history": []}, {"history": [epoch]}
    assert er._bf16_text({"bf16": False}, [fp32]) == ""
    before = er._bf16_text({"bf16": True}, [old, baseline_cell])
    assert before.startswith(", bfloat16 autocast in training") and "ran in float32" not in before
    assert er._bf16_text({"bf16": True}, [bf16, bf16]) == before
    mixed = er._bf16_text({"bf16": True}, [fp32, bf16, baseline_cell])
    assert mixed.startswith(before) and mixed.endswith("1 of the 2 trained cells ran in float32, on a CPU "
                                                       "without them")

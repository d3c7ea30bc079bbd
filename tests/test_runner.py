"""The runner's one rule: reuse a finished cell, evaluate a trained one, resume an interrupted one
from its last.pt (ending with an uninterrupted run's numbers), train a new one, and refuse, before
anything trains and changing nothing, a folder run with another configuration."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from motionpred import runner
from motionpred import train as train_module
from motionpred.config import Config
from motionpred.dataset import PreparedData, WindowDataset
from motionpred.errors import MotionpredError
from motionpred.evaluate import run_model, score

EPOCHS = 2
# per-epoch fields that measure time, not the computation
TIMING = ("seconds", "elapsed_s")


def config(data: Path, **train) -> Config:
    cfg = Config()
    cfg.data.path, cfg.data.train_stride = str(data), 6
    cfg.model.name, cfg.model.params = "mlp", {"num_blocks": 1}
    cfg.train.epochs, cfg.train.batch_size, cfg.train.tensorboard, cfg.train.threads = EPOCHS, 32, False, 1
    cfg.train.patience = 1000  # the epochs decide, never the early stopping
    for key, value in train.items():
        setattr(cfg.train, key, value)
    return cfg


def test_score(predictor, data: PreparedData) -> dict:
    return {"test_mae": score(run_model(predictor, WindowDataset(data, "test")), data, mae_only=True)["mae"]}


test_score.__test__ = False  # a score function, not a test


def numbers(record: dict) -> dict:
    """What a cell computed, without the time it took or when."""
    history = [{k: v for k, v in e.items() if k not in TIMING} for e in record["history"]]
    return {"test_mae": record["test_mae"], "best_val_mae": record["best_val_mae"], "epochs": record["epochs"],
            "parameters": record["parameters"], "history": history}


def files(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.stat().st_mtime_ns for p in sorted(folder.rglob("*")) if p.is_file()}


def kill_after_first_last_pt(monkeypatch) -> None:
    """As if the process were killed right after its first last.pt was saved."""
    original = train_module.save_checkpoint

    def save(state, path):
        original(state, path)
        if Path(path).name == "last.pt":
            raise KeyboardInterrupt

    monkeypatch.setattr(train_module, "save_checkpoint", save)


def test_interrupted_cell_resumes_to_the_numbers_of_an_uninterrupted_one(tiny_prepared, tmp_path, monkeypatch):
    data = PreparedData(tiny_prepared)
    whole = runner.run_cells([runner.Cell("a", tmp_path / "whole", config(tiny_prepared))], data, test_score)
    assert whole.trained == ["a"]

    cell = runner.Cell("a", tmp_path / "cut", config(tiny_prepared))
    with monkeypatch.context() as m:
        kill_after_first_last_pt(m)
        with pytest.raises(KeyboardInterrupt):
            runner.run_cells([cell], data, test_score)
    assert (cell.folder / "last.pt").exists() and not (cell.folder / runner.TRAIN_FILE).exists()
    assert not (cell.folder / "best.pt").exists()  # killed between last.pt and best.pt of epoch 1
    identity = runner.cell_identity(runner._on_data(cell, data), runner.file_sha256(data.root / "meta.json"))
    assert runner.cell_state(cell, identity) == runner.RESUME

    resumed = runner.run_cells([cell], data, test_score)
    assert resumed.resumed == ["a"] and resumed.trained == []
    record = resumed.records["a"]
    assert record["resumed"] and numbers(record) == numbers(whole.records["a"])
    assert json.loads((cell.folder / runner.RESULT_FILE).read_text()) == record

    # finished: reused, nothing written
    before = files(cell.folder)
    again = runner.run_cells([cell], data, test_score)
    assert again.reused == ["a"] and again.records["a"] == record and files(cell.folder) == before
    # trained but not evaluated (killed before result.json): evaluated, not trained again
    (cell.folder / runner.RESULT_FILE).unlink()
    metrics = (cell.folder / "metrics.jsonl").read_text()
    evaluated = runner.run_cells([cell], data, test_score)
    assert evaluated.evaluated == ["a"] and numbers(evaluated.records["a"]) == numbers(record)
    assert (cell.folder / "metrics.jsonl").read_text() == metrics


def test_record_names_the_code_and_the_machine(tiny_prepared, tmp_path):
    data = PreparedData(tiny_prepared)
    cells = [runner.Cell("m", tmp_path / "m", config(tiny_prepared, epochs=1), {"note": "x"}),
             runner.Cell("zero", tmp_path / "zero", None)]
    done = runner.run_cells(cells, data, test_score)
    assert done.trained == ["m"] and done.evaluated == ["zero"]
    for record in done.records.values():
        git = record["git"]
        assert git["commit"] is None or re.fullmatch(r"[0-9a-f]{40}", git["commit"])
        assert git["dirty"] in (None, True, False) and record["machine"]["machine"]["cores"] >= 1
    m, zero = done.records["m"], done.records["zero"]
    assert m["config"]["cell"] == {"note": "x"} and m["config"]["train"]["train"]["epochs"] == 1
    assert "path" not in m["config"]["train"]["data"]  # moving the data folder changes no cell
    assert m["config"]["model_hparams"]["num_blocks"] == 1 and m["config"]["device"] == "cpu"
    assert zero["epochs"] == 0 and zero["config"]["model"] == runner.BASELINE
    assert zero["test_mae"] == runner.baseline_scores(data, test_score)["test_mae"]


def test_another_configuration_is_refused_naming_the_keys(tiny_prepared, tmp_path):
    data = PreparedData(tiny_prepared)
    done = runner.run_cells([runner.Cell("a", tmp_path / "a", config(tiny_prepared, epochs=1))], data, test_score)
    assert done.trained == ["a"]
    before = files(tmp_path)
    changed = config(tiny_prepared, epochs=1)
    changed.optim.lr = 0.003
    cells = [runner.Cell("new", tmp_path / "new", config(tiny_prepared, epochs=1)),  # would train first
             runner.Cell("a", tmp_path / "a", changed)]
    with pytest.raises(MotionpredError, match=r"cell a was run with another configuration "
                                              r"\(train\.optim\.lr: stored 0\.001, wanted 0\.003\)"):
        runner.run_cells(cells, data, test_score)
    assert files(tmp_path) == before  # checked before anything trained: nothing written, nothing deleted

    # the same rule for a run killed before it finished (its config.json), and for train.json
    (tmp_path / "a" / runner.RESULT_FILE).unlink()
    with pytest.raises(MotionpredError, match=r"train\.json: cell a .*train\.optim\.lr"):
        runner.run_cells(cells[1:], data, test_score)
    (tmp_path / "a" / runner.TRAIN_FILE).unlink()
    with pytest.raises(MotionpredError, match=r"config\.json: cell a .*train\.optim\.lr"):
        runner.run_cells(cells[1:], data, test_score)
    other = config(tiny_prepared, epochs=1)
    other.model.params = {"num_blocks": 2}
    with pytest.raises(MotionpredError, match=r"train\.model\.params\.num_blocks: stored 1, wanted 2"):
        runner.run_cells([runner.Cell("a", tmp_path / "a", other)], data, test_score)
    assert (tmp_path / "a" / "last.pt").exists()


def test_a_folder_with_other_files_is_refused(tiny_prepared, tmp_path):
    data = PreparedData(tiny_prepared)
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "notes.txt").write_text("mine")
    with pytest.raises(MotionpredError, match="holds files no run wrote \\(notes.txt\\)"):
        runner.run_cells([runner.Cell("a", tmp_path / "a", config(tiny_prepared, epochs=1))], data, test_score)
    assert files(tmp_path / "a") == {"notes.txt": (tmp_path / "a" / "notes.txt").stat().st_mtime_ns}
    (tmp_path / "b").write_text("a file")
    with pytest.raises(MotionpredError, match="is a file"):
        runner.run_cells([runner.Cell("b", tmp_path / "b", None)], data, test_score)
    with pytest.raises(MotionpredError, match="cells named twice: c"):
        runner.run_cells([runner.Cell("c", tmp_path / "c1", None), runner.Cell("c", tmp_path / "c2", None)],
                         data, test_score)
    with pytest.raises(MotionpredError, match="cells sharing a folder: .*c1"):
        runner.run_cells([runner.Cell("c", tmp_path / "c1", None), runner.Cell("d", tmp_path / "c1", None)],
                         data, test_score)


def test_config_differences_name_every_key():
    stored = {"a": 1, "b": {"c": 2, "d": [1, 2]}, "gone": 0}
    wanted = {"a": 1, "b": {"c": 3, "d": [1, 2]}, "new": {"x": 1}}
    assert runner.config_differences(stored, wanted) == [
        "b.c: stored 2, wanted 3", "gone: stored 0, wanted None", "new: stored None, wanted {'x': 1}"]
    assert runner.config_differences(wanted, json.loads(json.dumps(wanted))) == []
    assert runner.describe_differences([f"k{i}" for i in range(7)]).endswith("k4; and 2 more")


def test_a_result_of_another_format_is_refused(tiny_prepared, tmp_path):
    data = PreparedData(tiny_prepared)
    (tmp_path / "z").mkdir()
    (tmp_path / "z" / runner.RESULT_FILE).write_text(json.dumps({"format": "motionpred-experiment-cell",
                                                                 "version": 1, "config": {}}))
    with pytest.raises(MotionpredError, match=r"result\.json: not a result of this runner .*experiment-cell"):
        runner.run_cells([runner.Cell("z", tmp_path / "z", None)], data, test_score)
    (tmp_path / "z" / runner.RESULT_FILE).write_text("{not json")
    with pytest.raises(MotionpredError, match=r"result\.json:1: not valid JSON"):
        runner.run_cells([runner.Cell("z", tmp_path / "z", None)], data, test_score)

"""Sweeps shared by worker processes through an Optuna storage (SQLite here): two workers share a
grid and train each combination once; a worker killed mid-combination (SIGKILL) has its combination
taken up and resumed by another, to the numbers of an uninterrupted run; an interrupted one queues
its combination again; the summary is a single process's; bad storages are one-line errors."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from motionpred import cli, runner, sweep
from motionpred.errors import MotionpredError

try:
    import optuna
except ImportError:
    optuna = None

needs_optuna = pytest.mark.skipif(optuna is None, reason="optuna is not installed: pip install -e '.[sweep]' "
                                  "(make test installs it)")

EPOCHS = 2
SLUGS = ["num_blocks-1_optim.lr-0.001", "num_blocks-1_optim.lr-0.003", "num_blocks-2_optim.lr-0.001",
         "num_blocks-2_optim.lr-0.003"]
HEARTBEAT_S = 3  # a killed worker's combination is taken up after 9 s (3 missed heartbeats): slack for a loaded
# machine, where a live worker's heartbeat can come seconds late
WORKER_TIMEOUT_S = 120
# The fields of a summary that are the run's, not the grid's: its wall time and its speed.
PER_RUN = ("run_minutes", "windows_per_s")

# A worker process: `motionpred sweep ARGS`, killing itself (SIGKILL) right after its N-th save of
# last.pt when SWEEP_TEST_KILL_AFTER=N: in the middle of a combination, its first epoch saved.
WORKER = """
import os, signal, sys
from pathlib import Path
from motionpred import cli, train

kill_after = int(os.environ.get("SWEEP_TEST_KILL_AFTER", "0"))
if kill_after:
    original, saves = train.save_checkpoint, []

    def save(state, path):
        original(state, path)
        saves.append(Path(path).name)
        if saves.count("last.pt") == kill_after:
            os.kill(os.getpid(), signal.SIGKILL)

    train.save_checkpoint = save
sys.exit(cli.main(sys.argv[1:]))
"""


def sweep_args(data: Path, out: Path, db: Path | None = None, blocks: str = "1,2") -> list[str]:
    args = ["sweep", "--data", str(data), "--model", "mlp", "--grid", f"model.num_blocks={blocks}",
            "--grid", "optim.lr=0.001,0.003", "--epochs", str(EPOCHS), "--batch-size", "32",
            "--set", "data.train_stride=6", "--set", "train.tensorboard=false", "--set", "train.threads=1",
            "--device", "cpu", "--out", str(out), "-q"]
    return args + (["--storage", f"sqlite:///{db}", "--heartbeat", str(HEARTBEAT_S)] if db else [])


def start_worker(args: list[str], log: Path, kill_after: int = 0) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "SWEEP_TEST_KILL_AFTER": str(kill_after)}
    with open(log.with_suffix(".out"), "w") as stdout, open(log.with_suffix(".err"), "w") as stderr:
        return subprocess.Popen([sys.executable, "-c", WORKER, *args], env=env, stdout=stdout, stderr=stderr)


def wait(proc: subprocess.Popen, log: Path) -> tuple[int, str]:
    """The worker's exit status and its stdout (its stderr shown if it failed)."""
    try:
        code = proc.wait(timeout=WORKER_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError(f"worker still running after {WORKER_TIMEOUT_S} s: "
                             f"{log.with_suffix('.err').read_text()[-3000:]}")
    out = log.with_suffix(".out").read_text()
    assert code in (0, -signal.SIGKILL), f"worker exit {code}: {log.with_suffix('.err').read_text()[-3000:]}"
    return code, out


def trained_by(out: str) -> int:
    """N of a worker's last line: 'this worker trained N, ...'."""
    line = [x for x in out.splitlines() if x.startswith("this worker trained ")][-1]
    return int(line.split()[3].rstrip(","))


def summaries(folder: Path) -> dict:
    """summary.json, .csv and .md with the per-run fields (PER_RUN) left out: what must be the same
    whichever processes ran the grid."""
    summary = json.loads((folder / "summary.json").read_text())
    for row in summary["rows"]:
        for key in PER_RUN:
            row.pop(key)
    rows = list(csv.DictReader(io.StringIO((folder / "summary.csv").read_text())))
    for row in rows:
        row.pop("run_minutes")
    md = []  # table cells, stripped of their padding (a column is as wide as its widest entry)
    for line in (folder / "summary.md").read_text().splitlines():
        cells = [c.strip() for c in line.split("|")]
        md.append(cells if line.startswith("|") else line)
    column = md[md.index(next(x for x in md if isinstance(x, list)))].index("run_minutes")
    for line in md:
        if isinstance(line, list) and not set(line[column]) <= {"-"}:
            line[column] = "..."
    return {"json": summary, "csv": rows, "md": md}


def trials(db: Path, folder: Path) -> list:
    """The study's trials of cells. A worker that finds the last waiting cell popped under it leaves
    a pruned trial without a cell (Optuna makes a trial when none is waiting): checked and left out."""
    study = optuna.load_study(study_name=sweep.STUDY_PREFIX + str(folder.resolve()), storage=f"sqlite:///{db}")
    found = study.get_trials(deepcopy=False)
    assert all(t.state == optuna.trial.TrialState.PRUNED for t in found if "cell" not in t.user_attrs)
    return [t for t in found if "cell" in t.user_attrs]


def complete(found: list) -> list[str]:
    return sorted(t.user_attrs["cell"] for t in found if t.state == optuna.trial.TrialState.COMPLETE)


def retried(found: list) -> None:
    """Every failed trial (a dead worker's, or one whose heartbeat came late under load) has a retry
    that completed its cell."""
    for failed in (t for t in found if t.state == optuna.trial.TrialState.FAIL):
        assert any(t.system_attrs.get("failed_trial") == failed.number and t.state.name == "COMPLETE"
                   for t in found), (failed.number, failed.user_attrs["cell"])


def epochs_trained(cell: Path) -> list[int]:
    return [json.loads(line)["epoch"] for line in (cell / "metrics.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def single(tiny_prepared, tmp_path_factory) -> Path:
    """The grid run by one process, without a storage: the reference."""
    out = tmp_path_factory.mktemp("single") / "sweep"
    assert cli.main(sweep_args(tiny_prepared, out)) == 0
    return out


@needs_optuna
def test_two_workers_share_the_grid_once_and_write_the_single_process_summary(tiny_prepared, single, tmp_path):
    out, db = tmp_path / "sweep", tmp_path / "grid.db"
    workers = [start_worker(sweep_args(tiny_prepared, out, db), tmp_path / f"worker{i}") for i in range(2)]
    outputs = [wait(w, tmp_path / f"worker{i}")[1] for i, w in enumerate(workers)]
    assert sum(trained_by(o) for o in outputs) == len(SLUGS)  # each combination by one worker
    for slug in SLUGS:
        assert epochs_trained(out / slug) == list(range(1, EPOCHS + 1))  # no epoch trained twice
    done = trials(db, out)
    assert complete(done) == SLUGS  # one completed trial per combination
    retried(done)
    assert summaries(out) == summaries(single)
    assert not [e.name for e in out.rglob("*.lock")]  # every cell's lock released


@needs_optuna
def test_a_killed_workers_cell_is_taken_up_and_ends_with_the_uninterrupted_numbers(tiny_prepared, single, tmp_path):
    out, db = tmp_path / "sweep", tmp_path / "grid.db"
    args = sweep_args(tiny_prepared, out, db)
    killed = start_worker(args, tmp_path / "killed", kill_after=1)  # SIGKILL after its first epoch
    other = start_worker(args, tmp_path / "other")
    assert wait(killed, tmp_path / "killed")[0] == -signal.SIGKILL
    restarted = start_worker(args, tmp_path / "restarted")
    outputs = [wait(w, tmp_path / name)[1] for w, name in ((other, "other"), (restarted, "restarted"))]
    assert sum(trained_by(o) for o in outputs) == len(SLUGS)
    resumed = [slug for slug in SLUGS if json.loads((out / slug / "result.json").read_text())["resumed"]]
    assert len(resumed) == 1  # the killed worker's cell, taken up from its last.pt
    for slug in SLUGS:
        assert epochs_trained(out / slug) == list(range(1, EPOCHS + 1))  # no epoch trained twice
    done = trials(db, out)
    assert complete(done) == SLUGS  # the killed worker's cell finished once, by its retry
    stale = [t for t in done if t.user_attrs["cell"] == resumed[0] and t.state == optuna.trial.TrialState.FAIL]
    assert len(stale) == 1
    retried(done)  # queued again by Optuna's RetryHeartbeatStaleTrialCallback
    assert summaries(out) == summaries(single)


@needs_optuna
def test_an_interrupted_worker_queues_its_cell_again(tiny_prepared, single, tmp_path, monkeypatch, capsys):
    from motionpred import train as train_module

    out, db = tmp_path / "sweep", tmp_path / "grid.db"
    original, saves = train_module.save_checkpoint, []

    def save(state, path):  # Ctrl-C after the first epoch of the second combination
        original(state, path)
        saves.append(Path(path).name)
        if saves.count("last.pt") == EPOCHS + 1:
            raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(train_module, "save_checkpoint", save)
        assert cli.main(sweep_args(tiny_prepared, out, db)) == cli.EXIT_INTERRUPTED
    states = [(t.user_attrs["cell"], t.state.name) for t in trials(db, out)]
    # the first finished, the second failed and queued again at once (for another worker), the rest waiting
    assert states == [(SLUGS[0], "COMPLETE"), (SLUGS[1], "FAIL"), (SLUGS[2], "WAITING"), (SLUGS[3], "WAITING"),
                      (SLUGS[1], "WAITING")]
    assert cli.main(sweep_args(tiny_prepared, out, db)) == 0
    assert "this worker trained 3" in capsys.readouterr().out
    assert json.loads((out / SLUGS[1] / "result.json").read_text())["resumed"]
    assert epochs_trained(out / SLUGS[1]) == list(range(1, EPOCHS + 1))
    assert summaries(out) == summaries(single)


def sweep_one_cell_telling_its_trial_meanwhile(tiny_prepared, out: Path, db: Path, monkeypatch, tell) -> None:
    """Sweep one cell (num_blocks 1, lr 0.001) in this process; while it trains, on its first
    scoring, tell(study, trial) plays another worker acting on each running trial."""
    scores = sweep._scores

    def meanwhile(predictor, data, batch_size):
        study = optuna.load_study(study_name=sweep.STUDY_PREFIX + str(out.resolve()), storage=f"sqlite:///{db}")
        for trial in study.get_trials(states=(optuna.trial.TrialState.RUNNING,)):
            tell(study, trial)
        monkeypatch.setattr(sweep, "_scores", scores)
        return scores(predictor, data, batch_size)

    monkeypatch.setattr(sweep, "_scores", meanwhile)
    args = sweep_args(tiny_prepared, out, db, blocks="1")
    args[args.index("optim.lr=0.001,0.003")] = "optim.lr=0.001"
    assert cli.main(args) == 0


@needs_optuna
def test_a_worker_whose_trial_was_taken_as_abandoned_keeps_going(tiny_prepared, tmp_path, monkeypatch, capsys):
    """A heartbeat late by a whole grace period (a machine under load): another worker fails the
    trial and queues a retry while this one still trains it. This worker finishes the cell, Optuna
    refuses its value, and the retry reuses the cell's result instead of training it again."""
    out, db = tmp_path / "sweep", tmp_path / "grid.db"

    def late_heartbeat(study, trial):  # what another worker's fail_stale_trials does
        study._storage.set_trial_state_values(trial._trial_id, optuna.trial.TrialState.FAIL)
        with pytest.warns(optuna.exceptions.ExperimentalWarning):
            retry = optuna.storages.RetryHeartbeatStaleTrialCallback()
        retry(study, study._storage.get_trial(trial._trial_id))

    sweep_one_cell_telling_its_trial_meanwhile(tiny_prepared, out, db, monkeypatch, late_heartbeat)
    assert "this worker trained 1," in capsys.readouterr().out
    found = trials(db, out)
    assert [t.state.name for t in found] == ["FAIL", "COMPLETE"] and found[1].system_attrs["failed_trial"] == 0
    assert epochs_trained(out / "num_blocks-1_optim.lr-0.001") == list(range(1, EPOCHS + 1))


@needs_optuna
def test_a_worker_whose_trial_another_worker_also_took_and_told_keeps_going(tiny_prepared, tmp_path, monkeypatch,
                                                                            caplog):
    """Two workers can pop the same waiting trial (SQLite has no row locks): the cell's lock runs it
    once, the second worker reuses its result, and finds the trial told COMPLETE by the first. It
    warns and goes on instead of failing on Optuna's refusal to tell the trial again."""
    out, db = tmp_path / "sweep", tmp_path / "grid.db"

    def told(study, trial):  # what the other worker's tell does
        study._storage.set_trial_state_values(trial._trial_id, optuna.trial.TrialState.COMPLETE, values=[1.0])

    sweep_one_cell_telling_its_trial_meanwhile(tiny_prepared, out, db, monkeypatch, told)
    assert "also taken and told by another worker" in caplog.text
    assert [t.state.name for t in trials(db, out)] == ["COMPLETE"]
    assert epochs_trained(out / "num_blocks-1_optim.lr-0.001") == list(range(1, EPOCHS + 1))


@needs_optuna
def test_a_combination_left_unfinished_is_said_and_queued_again_by_the_next_worker(tiny_prepared, tmp_path,
                                                                                  monkeypatch, capsys):
    out, db = tmp_path / "sweep", tmp_path / "grid.db"
    scores = sweep._scores

    def given_up(predictor, data, batch_size):  # the other cell's workers kept dying: its trial failed
        study = optuna.load_study(study_name=sweep.STUDY_PREFIX + str(out.resolve()), storage=f"sqlite:///{db}")
        for trial in study.get_trials(states=(optuna.trial.TrialState.WAITING,)):
            study._storage.set_trial_state_values(trial._trial_id, optuna.trial.TrialState.FAIL)
        monkeypatch.setattr(sweep, "_scores", scores)
        return scores(predictor, data, batch_size)

    monkeypatch.setattr(sweep, "_scores", given_up)
    args = sweep_args(tiny_prepared, out, db, blocks="1")
    assert cli.main(args) == 1
    assert "this worker trained 1, finished by other workers or before 0, unfinished 1" in capsys.readouterr().out
    assert len(json.loads((out / "summary.json").read_text())["rows"]) == 1
    assert cli.main(args) == 0  # a worker started again queues it again
    assert "this worker trained 1, finished by other workers or before 1;" in capsys.readouterr().out


def one_line_error(capsys, args: list[str], *expected: str) -> None:
    assert cli.main(args) == cli.EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for text in expected:
        assert text in err, err


def test_a_sweep_with_a_storage_needs_optuna(tiny_prepared, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "optuna", None)  # as if not installed: import optuna raises
    args = sweep_args(tiny_prepared, tmp_path / "sweep", tmp_path / "grid.db")
    one_line_error(capsys, args, "--storage", "needs optuna", "motionpred[sweep]")
    assert not (tmp_path / "sweep").exists() and not (tmp_path / "grid.db").exists()


@needs_optuna
@pytest.mark.parametrize("url, problem", [
    ("not a url", "not a database URL"),
    ("nosuchdb://host/x", "not a database URL"),
    ("sqlite://", "in memory"),
    ("sqlite:///{tmp}/missing/grid.db", "no folder"),
])
def test_bad_storages_are_one_line_errors_before_anything_is_written(tiny_prepared, tmp_path, capsys, url, problem):
    args = sweep_args(tiny_prepared, tmp_path / "sweep")
    one_line_error(capsys, args + ["--storage", url.format(tmp=tmp_path)], "--storage", problem)
    assert not (tmp_path / "sweep").exists()
    one_line_error(capsys, args + ["--heartbeat", "5"], "--heartbeat", "only with --storage")
    one_line_error(capsys, args + ["--storage", f"sqlite:///{tmp_path}/g.db", "--heartbeat", "0"], "--heartbeat")
    assert cli._SWEEP_HEARTBEAT_S == runner.HEARTBEAT_S  # the help text's default


@needs_optuna
def test_a_study_made_for_another_folder_is_refused_and_passwords_are_not_shown(tmp_path):
    url = f"sqlite:///{tmp_path}/grid.db"
    runner.SharedCells(url, "grid", tmp_path, owner="first")
    runner.SharedCells(url, "grid", tmp_path, owner="first")  # the same folder again: its study
    with pytest.raises(MotionpredError, match="made for another folder"):
        runner.SharedCells(url, "grid", tmp_path, owner="second")
    assert runner.shown_url("postgresql://user:secret@host:5432/db") == "postgresql://user:***@host:5432/db"
    with pytest.raises(MotionpredError) as err:
        runner.check_storage("postgresql+nosuchdriver://user:secret@host/db")
    assert "secret" not in str(err.value) and "user:***@host" in str(err.value)


def test_a_cell_lock_is_waited_for_while_another_holds_it(tmp_path):
    lock = tmp_path / ".cell.motionpred.lock"
    holder = runner._WaitableLock(lock, tmp_path / "cell")
    holder.acquire()
    got = threading.Event()

    def take():
        with runner.waiting_for_lock(lock, tmp_path / "cell", poll_s=0.05):
            got.set()

    waiter = threading.Thread(target=take)
    waiter.start()
    time.sleep(0.3)
    assert not got.is_set()  # flock: another open of the file is another holder, even in this process
    holder.release()
    waiter.join(timeout=10)
    assert got.is_set()
    with runner.waiting_for_lock(lock, tmp_path / "cell", poll_s=0.05):
        with pytest.raises(MotionpredError, match="in use by another motionpred process"):
            with runner.waiting_for_lock(lock, tmp_path / "cell", poll_s=0.05, timeout_s=0.2):
                pass

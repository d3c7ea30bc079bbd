"""Nothing a user owns is lost: prepare's --out rules, file outputs of every command, folder locks.

Each case checks the exit status, the one-line message and that nothing at the output path changed.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from motionpred import cli
from motionpred._io import FolderLock, atomic_dir, atomic_path, check_output_file, folder_lock
from motionpred.dataset import PrepareConfig, is_prepared_folder, prepare
from motionpred.errors import MotionpredError
from synthetic import write_layout

TINY = ["--src-len", "20", "--tgt-len", "8", "--eval-stride", "10", "-q"]


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under `folder` with its bytes."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def run_cli(capsys, *argv: str) -> tuple[int, str]:
    code = cli.main(list(argv))
    err = capsys.readouterr().err.strip()
    return code, err


def one_line_error(code: int, err: str, *needles: str) -> None:
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err


@pytest.fixture(scope="module")
def sources(tmp_path_factory) -> Path:
    return write_layout(tmp_path_factory.mktemp("src") / "src", frames=300)


# ----------------------------------------------------------------------------------------------
# prepare --out

def test_prepare_refuses_a_folder_it_did_not_write_and_changes_nothing(sources, tmp_path, capsys):
    thesis = tmp_path / "thesis"
    (thesis / "results").mkdir(parents=True)
    (thesis / "thesis.tex").write_text("\\chapter{Results}")
    (thesis / "results" / "table.csv").write_text("1,2\n")
    before = snapshot(thesis)
    code, err = run_cli(capsys, "prepare", str(sources), "--out", str(thesis), *TINY)
    one_line_error(code, err, str(thesis), "--overwrite", "not a prepared folder")
    assert snapshot(thesis) == before


def test_prepare_overwrite_writes_into_a_folder_and_leaves_the_rest(sources, tmp_path, capsys):
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "thesis.tex").write_text("mine")
    (thesis / "translations.npy").write_bytes(b"not prepare's")  # a name prepare owns, data it lacks
    code = cli.main(["prepare", str(sources), "--out", str(thesis), "--overwrite", *TINY])
    assert code == 0
    assert (thesis / "thesis.tex").read_text() == "mine"
    assert is_prepared_folder(thesis)
    code = cli.main(["info", str(thesis)])
    assert code == 0, capsys.readouterr().err


def test_prepare_replaces_its_own_folder(sources, tmp_path):
    out = tmp_path / "prepared"
    cfg = PrepareConfig(src_len=20, tgt_len=8, eval_stride=10)
    prepare([sources], out, cfg, progress=False)
    first = snapshot(out)
    prepare([sources], out, cfg, progress=False)  # the same inputs: byte-identical, replaced whole
    assert snapshot(out) == first
    assert sorted(p.name for p in out.parent.iterdir()) == ["prepared"]  # no temporaries, no lock


def test_prepare_with_extra_files_in_its_folder_needs_overwrite(sources, tmp_path, capsys):
    out = tmp_path / "prepared"
    prepare([sources], out, PrepareConfig(src_len=20, tgt_len=8, eval_stride=10), progress=False)
    (out / "notes.md").write_text("what I tried")
    before = snapshot(out)
    code, err = run_cli(capsys, "prepare", str(sources), "--out", str(out), *TINY)
    one_line_error(code, err, "also holds other files", "notes.md")
    assert snapshot(out) == before


def test_prepare_never_replaces_a_file_with_a_folder(sources, tmp_path, capsys):
    target = tmp_path / "data.txt"
    target.write_text("precious")
    for extra in ([], ["--overwrite"]):
        code, err = run_cli(capsys, "prepare", str(sources), "--out", str(target), *TINY, *extra)
        one_line_error(code, err, str(target), "is a file")
    assert target.read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.txt"]


@pytest.mark.parametrize("where", ["itself", "inside"])
def test_prepare_never_writes_into_or_over_a_source(sources, tmp_path, capsys, where):
    src = tmp_path / "recordings"
    src.mkdir()
    for p in sources.rglob("*"):
        if p.is_file():
            dest = src / p.relative_to(sources)
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(p.read_bytes())
    before = snapshot(src)
    out = src if where == "itself" else src / "prepared"
    for extra in ([], ["--overwrite"]):
        code, err = run_cli(capsys, "prepare", str(src), "--out", str(out), *TINY, *extra)
        one_line_error(code, err, "source", str(src))
    assert snapshot(src) == before


def test_prepare_skips_a_file_whose_reader_fails_unexpectedly(sources, tmp_path, monkeypatch):
    from motionpred import formats

    original = formats.load
    victim = sorted(sources.rglob("*.txt"))[0]

    def load(path, **kw):
        if Path(path) == victim:
            raise ZeroDivisionError("a reader bug")
        return original(path, **kw)

    monkeypatch.setattr(formats, "load", load)
    summary = prepare([sources], tmp_path / "out", PrepareConfig(src_len=20, tgt_len=8, eval_stride=10),
                      progress=False)
    assert [(Path(s["path"]), s["reason"]) for s in summary.skipped] == [
        (victim, "unreadable (ZeroDivisionError: a reader bug)")]


def test_prepare_reads_a_file_name_that_is_not_utf8(sources, tmp_path, capsys):
    src = tmp_path / "src"
    for p in sources.rglob("*.txt"):
        dest = src / p.relative_to(sources)
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(p.read_bytes())
    odd = sorted((src / "train").rglob("*.txt"))[0]
    os.rename(odd, os.fsencode(odd.parent) + b"/caf\xe9_1.txt")
    code = cli.main(["prepare", str(src), "--out", str(tmp_path / "out"), *TINY])
    out, err = capsys.readouterr()
    assert code == 0, err
    meta = json.loads((tmp_path / "out" / "meta.json").read_text())
    assert any(os.fsencode(c["source"]).endswith(b"caf\xe9_1.txt") for c in meta["clips"])


# ----------------------------------------------------------------------------------------------
# file outputs of every command

@pytest.fixture(scope="module")
def trained(tiny_prepared, tmp_path_factory) -> Path:
    from motionpred.config import Config
    from motionpred.train import train

    cfg = Config()
    cfg.data.path = str(tiny_prepared)
    cfg.data.train_stride = 8
    cfg.model.name = "mlp"
    cfg.model.params = {"num_blocks": 1}
    cfg.train.epochs = 1
    cfg.train.tensorboard = False
    run = tmp_path_factory.mktemp("run") / "run"
    train(cfg, run, progress=False)
    return run


def commands(tiny_prepared: Path, run: Path, clip: Path, out: str) -> dict[str, list[str]]:
    return {
        "convert": ["convert", str(clip), "--out", out],
        "predict": ["predict", str(run), str(clip), "--out", out],
        "evaluate": ["evaluate", str(run), "--data", str(tiny_prepared), "--json", out, "-q"],
        "render": ["render", str(run), "--data", str(tiny_prepared), "--out", out],
        "plot curves": ["plot", "curves", str(run), "--out", out],
        "plot horizon": ["plot", "horizon", str(run), "--data", str(tiny_prepared), "--out", out],
        "plot joint": ["plot", "joint", "--data", str(tiny_prepared), "--joint", "lfemur", "--axis", "x", "--out", out],
    }


SUFFIX = {"convert": ".npz", "predict": ".npz", "evaluate": ".json", "render": ".gif"}
COMMANDS = ["convert", "predict", "evaluate", "render", "plot curves", "plot horizon", "plot joint"]


def _clip(tiny_prepared: Path) -> Path:
    meta = json.loads((tiny_prepared / "meta.json").read_text())
    return Path(meta["clips"][0]["source"])


@pytest.mark.parametrize("command", COMMANDS)
def test_outputs_refuse_a_folder_an_existing_file_and_a_path_under_a_file(tiny_prepared, trained, tmp_path,
                                                                           capsys, command):
    suffix = SUFFIX.get(command, ".png")
    option = "--json" if command == "evaluate" else "--out"
    clip = _clip(tiny_prepared)
    folder = tmp_path / f"folder{suffix}"
    folder.mkdir()
    (folder / "keep.txt").write_text("keep")
    existing = tmp_path / f"existing{suffix}"
    existing.write_bytes(b"the user's")
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    cases = {folder: "is a folder", existing: "--overwrite", blocker / f"under{suffix}": "is a file, not a folder"}
    for path, needle in cases.items():
        code, err = run_cli(capsys, *commands(tiny_prepared, trained, clip, str(path))[command])
        one_line_error(code, err, option, needle)
    assert (folder / "keep.txt").read_text() == "keep" and existing.read_bytes() == b"the user's"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["a_file", folder.name, existing.name])
    # with --overwrite the existing file is replaced, through a temporary file renamed into place
    code, err = run_cli(capsys, *commands(tiny_prepared, trained, clip, str(existing))[command], "--overwrite")
    assert code == 0, err
    assert existing.read_bytes() != b"the user's"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["a_file", folder.name, existing.name])


def test_a_failed_write_leaves_no_file(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_atomic_dir_refuses_a_non_empty_folder_unless_asked(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine").write_text("x")
    with pytest.raises(MotionpredError, match="not empty"):
        with atomic_dir(out):
            pass
    assert (out / "mine").read_text() == "x"


def test_check_output_file_rules(tmp_path):
    assert check_output_file(tmp_path / "new" / "deep.png") == tmp_path / "new" / "deep.png"
    (tmp_path / "f").write_text("x")
    assert check_output_file(tmp_path / "f", overwrite=True) == tmp_path / "f"
    with pytest.raises(MotionpredError, match="exists"):
        check_output_file(tmp_path / "f")


def test_sweep_refuses_a_folder_that_is_not_a_sweep(tiny_prepared, tmp_path, capsys):
    out = tmp_path / "results"
    out.mkdir()
    (out / "paper.pdf").write_bytes(b"%PDF")
    code, err = run_cli(capsys, "sweep", "--data", str(tiny_prepared), "--model", "mlp", "--grid",
                        "model.num_blocks=1", "--epochs", "1", "--out", str(out), "-q")
    one_line_error(code, err, "not a sweep folder", "paper.pdf")
    assert snapshot(out) == {"paper.pdf": b"%PDF"}


def test_train_refuses_a_folder_with_files_it_did_not_write(tiny_prepared, tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code, err = run_cli(capsys, "train", "--data", str(tiny_prepared), "--model", "mlp", "--epochs", "1",
                        "--out", str(out), "-q")
    one_line_error(code, err, "train did not write", "notes.txt")
    assert snapshot(out) == {"notes.txt": b"mine"}


def test_download_keeps_a_mismatching_file_aside(tmp_path):
    from motionpred.download import _move_aside

    path = tmp_path / "a.txt"
    path.write_text("edited by the user")
    aside = _move_aside(path)
    assert not path.exists() and aside.read_text() == "edited by the user"
    path.write_text("again")
    assert _move_aside(path).name == "a.txt.mismatch.1"


# ----------------------------------------------------------------------------------------------
# locks

def _hold(lock_path: str, ready, release) -> None:
    with FolderLock(lock_path):
        ready.set()
        release.wait(60)


def _hold_and_die(lock_path: str, ready) -> None:
    FolderLock(lock_path).acquire()
    ready.set()
    os.kill(os.getpid(), signal.SIGKILL)


def test_a_held_lock_names_its_holder_and_a_dead_holders_lock_is_taken_over(tmp_path):
    ctx = multiprocessing.get_context("spawn")
    lock = tmp_path / "run" / ".motionpred.lock"
    lock.parent.mkdir()
    ready, release = ctx.Event(), ctx.Event()
    holder = ctx.Process(target=_hold, args=(str(lock), ready, release))
    holder.start()
    try:
        assert ready.wait(60)
        with pytest.raises(MotionpredError, match=f"pid {holder.pid}"):
            folder_lock(lock.parent).acquire()
    finally:
        release.set()
        holder.join(60)
    assert not lock.exists()  # released on exit
    ready = ctx.Event()
    dying = ctx.Process(target=_hold_and_die, args=(str(lock), ready))
    dying.start()
    dying.join(60)
    assert dying.exitcode == -signal.SIGKILL and lock.exists()
    taken = folder_lock(lock.parent)
    taken.acquire()
    assert taken.stale["pid"] == dying.pid
    taken.release()
    assert not lock.exists()


def test_prepare_through_a_link_replaces_the_folder_it_names_and_keeps_the_link(sources, tmp_path):
    cfg = PrepareConfig(src_len=20, tgt_len=8, eval_stride=10)
    real = tmp_path / "big_disk" / "prepared"
    prepare([sources], real, cfg, progress=False)
    link = tmp_path / "prepared"
    link.symlink_to(real, target_is_directory=True)
    prepare([sources], link, cfg, progress=False)
    assert link.is_symlink() and is_prepared_folder(real)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big_disk", "prepared"]

"""benchmarks/standard.py's report: rendered from its committed JSON alone, and naming how the
published rows' checkpoints were chosen."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import standard  # noqa: E402


def test_the_committed_report_renders_from_its_json_byte_for_byte():
    result = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))
    assert standard.markdown(result) == (ROOT / "docs" / "standard.md").read_text(encoding="utf-8")
    assert standard.rows_markdown(result) == (ROOT / "docs" / "standard-rows.md").read_text(encoding="utf-8")


def test_the_front_page_is_short_and_links_every_row_to_its_section():
    """docs/standard.md holds the summary, the means over seeds and the choice on validation; each
    row's name in the summary links to the anchor GitHub gives its section in docs/standard-rows.md."""
    result = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))
    front, rows = standard.markdown(result), standard.rows_markdown(result)
    assert len(front.splitlines()) < 3 * len(result["models"]) + 150 < len(rows.splitlines())
    assert "### 3d-all (mm) per action" not in front and "## Summary" not in rows
    anchors = standard.github_anchors(rows)
    for name, model in result["models"].items():
        assert f"[{name}](standard-rows.md#{anchors[name]})" in front, name
        assert re.fullmatch(r"[a-z0-9_\-]+", anchors[name]), anchors[name]
    assert standard.github_anchors("# A b\n## A b\n### x (y: z) (last epoch)\n") == {
        "A b": "a-b", "x (y: z) (last epoch)": "x-y-z-last-epoch"}
    assert standard.github_anchors("# a\n# a\n# a-1\n")["a-1"] == "a-1-1"


def test_the_report_says_which_published_rows_chose_their_checkpoint_on_test_windows():
    text = (ROOT / "docs" / "standard.md").read_text(encoding="utf-8")
    assert "PGBIG (CVPR 2022): chosen on the test windows" in text
    assert "could not be checked" not in text


def test_render_writes_the_report_from_a_json_and_rejects_a_broken_one(tmp_path):
    out = tmp_path / "std.md"
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "standard.py"), "--render",
                           str(ROOT / "docs" / "standard.json"), "--out", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert out.read_text(encoding="utf-8") == (ROOT / "docs" / "standard.md").read_text(
        encoding="utf-8").replace("standard-rows.md", "std-rows.md")  # the links name the rows file written
    assert (tmp_path / "std-rows.md").read_text(encoding="utf-8") == (
        (ROOT / "docs" / "standard-rows.md").read_text(encoding="utf-8").replace("[standard.md](standard.md)",
                                                                                 "[std.md](std.md)"))
    broken = tmp_path / "broken.json"
    broken.write_text('{"protocol": "cmu-li"}', encoding="utf-8")
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "standard.py"), "--render", str(broken),
                           "--out", str(tmp_path / "x.md")], capture_output=True, text=True)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1 and "broken.json" in done.stderr
    assert not (tmp_path / "x.md").exists() and not (tmp_path / "x-rows.md").exists()


def test_kept_rows_keep_their_own_date_commit_and_budget():
    """`--keep`: the rows of recipes not run now come from the earlier report, each naming where it was
    trained; the rows run now do not."""
    earlier = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))
    first_key, first = next(iter(earlier["models"].items()))
    run, rule = first["recipe_name"], standard.validation_rule(first)  # the report's first recipe, run "now"

    def ran(model: dict) -> bool:
        return model["recipe_name"] == run and standard.validation_rule(model) == rule

    now = json.loads(json.dumps(earlier))
    now.update(git="f" * 40, date="2027-01-01", minutes={run: 60.0})
    now["models"] = {k: dict(m, scored={"date": now["date"], "git": now["git"], "machine": now["machine"]})
                     for k, m in earlier["models"].items() if ran(m)}
    standard.keep_rows(now, earlier, [run], rule)
    assert list(now["models"]) == list(earlier["models"])  # the run's rows first, then the kept ones in order
    assert now["minutes"] == {run: 60.0, **{k: v for k, v in earlier["minutes"].items() if k != run}}
    for key, model in now["models"].items():
        assert standard._kept(now, model) == (not ran(model)), key
    text = standard.markdown(now)
    for section in standard.rows_markdown(now).split("\n## ")[1:]:
        title = section.splitlines()[0]
        if title not in now["models"]:
            continue
        scored = now["models"][title]["scored"]
        kept = f"Kept from an earlier report: trained and scored on {scored['date']} at commit `{scored['git']}`"
        assert (kept in section) == (not ran(now["models"][title])), title
    # the summary names each row's own day and CPU, the run's and the kept ones'
    rows = {re.sub(r"^\[(.*)\]\(.*\)$", r"\1", line.split(" | ")[0][2:]): line
            for line in text.split("## Summary")[1].split("\n## ")[0].splitlines()
            if line.startswith("| ") and " | " in line}
    for key, model in now["models"].items():
        if "comparison" in model:
            machine = model["scored"]["machine"]
            cpu = machine["cpu"] + (f" ({machine['kernels']})" if "kernels" in machine else "")  # recorded since 4309cf7
            if machine.get("omp_wait_policy"):  # recorded since ff8e2da
                cpu += f", OMP_WAIT_POLICY={machine['omp_wait_policy']}"
            seed = "" if len(standard.seeds(now)) == 1 else f"seed {standard.row_seed(now, model)}, "
            assert rows[key].endswith(f"| {model['scored']['date']}, {seed}{model['train']['epochs']} epochs, "
                                      f"{model['train'].get('precision') or 'precision not recorded'}, "
                                      f"{cpu} |"), key
    # kept once, kept again: the row keeps its own provenance, not the second report's
    later = json.loads(json.dumps(now))
    later.update(git="e" * 40, models={})
    standard.keep_rows(later, now, [])
    assert later["models"]["mlp-xyz"]["scored"] == now["models"]["mlp-xyz"]["scored"]
    assert earlier["models"]["mlp-xyz"].get("scored", {"git": earlier["git"]})["git"] == \
        now["models"]["mlp-xyz"]["scored"]["git"]
    assert later["models"][first_key]["scored"]["git"] == "f" * 40


def test_rows_of_another_validation_rule_stand_beside_the_same_recipe(tmp_path):
    """A row trained on `--validation file` data is named by its rule, keeps the tail rows of its
    recipe beside it (`--keep` replaces only the same recipe and rule), and each section names its
    validation windows once two rules are in one report."""
    earlier = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))
    file_rule = {m["recipe_name"] for m in earlier["models"].values() if standard.validation_rule(m) != "tail"}
    first = next(m for m in earlier["models"].values() if standard.validation_rule(m) == "tail"
                 and m["checkpoint"] == "best" and m["recipe_name"] in earlier["models"]
                 and m["recipe_name"] not in file_rule)  # a recipe with tail rows only
    run = first["recipe_name"]
    file_text = "one whole training file of each action (a test's stand-in)"
    now = json.loads(json.dumps(earlier))
    now.update(git="f" * 40, date="2027-01-01", minutes={run: 60.0}, validation=file_text)
    now["models"] = {standard.row_name(run, "file", "best"): dict(
        first, validation_rule="file", validation=file_text,
        scored={"date": now["date"], "git": now["git"], "machine": now["machine"]})}
    standard.keep_rows(now, earlier, [run], "file")
    before = [k for k in earlier["models"] if earlier["models"][k]["recipe_name"] == run][-1]
    at = list(earlier["models"]).index(before) + 1  # after the recipe's last row
    assert list(now["models"]) == [*list(earlier["models"])[:at], f"{run} (validation: file)",
                                   *list(earlier["models"])[at:]]
    assert all(m["validation"] == earlier["models"][k].get("validation", earlier["validation"])
               for k, m in now["models"].items() if k in earlier["models"])
    text = standard.markdown(now)
    assert "each row's section names its validation windows" in text
    sections = {s.splitlines()[0]: s for s in standard.rows_markdown(now).split("\n## ")[1:]}
    assert f"Validation windows: {file_text}." in sections[f"{run} (validation: file)"]
    tail_text = earlier["models"][run].get("validation", earlier["validation"])
    assert f"Validation windows: {tail_text}." in sections[run]
    # the same recipe run again on the tail rule replaces its tail rows, not the file row
    later = json.loads(json.dumps(now))
    later.update(git="e" * 40, validation=tail_text,
                 models={run: dict(first, scored={"date": "2027-01-02", "git": "e" * 40, "machine": now["machine"]})})
    standard.keep_rows(later, now, [run], "tail")
    assert [k for k, m in later["models"].items() if m["recipe_name"] == run] == [run, f"{run} (validation: file)"]
    assert later["models"][run]["scored"]["git"] == "e" * 40
    # a report of one rule says it once, as before
    one = dict(earlier, models={k: m for k, m in earlier["models"].items() if standard.validation_rule(m) == "tail"})
    assert "each row's section names" not in standard.markdown(one)
    assert f"held out of the training files ({tail_text};" in standard.markdown(one)


def test_a_bad_validation_rule_is_one_line_and_exit_2(tmp_path):
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "standard.py"), "--data", str(tmp_path),
                           "--work", str(tmp_path / "work"), "--validation", "middle"], capture_output=True, text=True)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "--validation" in done.stderr and "'middle'" in done.stderr
    assert not (tmp_path / "work").exists()


def test_mirror_average_refuses_a_rotation_recipe_in_one_line(tmp_path):
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "standard.py"), "--data", str(tmp_path),
                           "--work", str(tmp_path / "work"), "--recipes", "gcn-xyz,mlp-aa", "--mirror-average"],
                          capture_output=True, text=True)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "--mirror-average" in done.stderr and "mlp-aa" in done.stderr and "gcn-xyz" not in done.stderr
    assert not (tmp_path / "work").exists()


def test_a_mirror_averaged_row_is_named_and_says_what_it_scored():
    result = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))
    key, model = next((k, m) for k, m in result["models"].items() if m["checkpoint"] == "best")
    assert standard.row_name(model["recipe_name"], standard.validation_rule(model), "best", True) \
        == key + " (mirror-averaged)"
    assert standard.row_name("gcn-xyz", "file", "last", True) == "gcn-xyz (validation: file) (last epoch) (mirror-averaged)"
    text = standard.rows_markdown(dict(result, models={key + " (mirror-averaged)": dict(
        model, mirror_averaged=True, validation_error=61.234)}))
    assert f"## {key} (mirror-averaged)" in text and "Mirror-averaged (`evaluate --mirror-average`)" in text
    assert "predictor scored here: 61.23 mm" in text
    assert "Mirror-averaged" not in standard.rows_markdown(dict(result, models={key: model}))


def test_a_row_of_another_seed_names_its_seed_and_is_kept_with_it():
    result = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))
    result["models"] = {k: dict(m, seed=result["seed"]) for k, m in result["models"].items()}  # one seed
    # said once, in the header: no row's `trained` column names it (a row's name may: "(seed 2)")
    rows = [line for line in standard.summary(result) if line.startswith("| ") and line.count("|") > 3]
    assert rows and not any("seed " in line.rstrip(" |").rsplit("|", 1)[-1] for line in rows)
    assert f"Seed {result['seed']};" in standard.markdown(result)
    key, other = next(iter(result["models"])), result["seed"] + 1  # a seed that differs from the report's
    mixed = dict(result, models={**result["models"], key: dict(result["models"][key], seed=other)})
    text = standard.markdown(mixed)
    assert "Seeds: each row's `trained` column names its own" in text and f"Seed {result['seed']};" not in text
    row = next(line for line in standard.summary(mixed) if line.startswith(f"| {key} |"))
    assert f", seed {other}, " in row
    later = {**result, "models": {}, "minutes": {}}
    standard.keep_rows(later, mixed, recipes=[])
    assert later["models"][key]["seed"] == other
    assert {m["seed"] for k, m in later["models"].items() if k != key} == {result["seed"]}


def test_another_seed_of_a_recipe_stands_beside_its_earlier_seeds_and_the_same_seed_replaces_its_rows():
    """`--keep` with a recipe run at another seed: the earlier seeds' rows stay, the new ones are
    named `(seed N)` and follow the recipe's last row; the recipe's first seed run again replaces
    its own rows in place and leaves the other seeds' alone."""
    earlier = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))
    recipe = "gcn-xyz-skip-stages-mirror-speed14-drop0-balance"
    first = {k: m for k, m in earlier["models"].items() if m["recipe_name"] == recipe}
    seeds = sorted({standard.row_seed(earlier, m) for m in first.values()})
    assert seeds[0] == standard.row_seed(earlier, next(iter(first.values()))) and len(seeds) > 1
    seed = seeds[-1] + 1
    label = standard.seed_label(earlier, recipe, "tail", seed)
    assert label == f" (seed {seed})" and standard.seed_label(earlier, recipe, "tail", seeds[0]) == ""
    assert standard.seed_label(earlier, recipe, "file", seed) == ""  # no row of that rule yet
    assert standard.seed_label(None, recipe, "tail", seed) == ""
    fresh = {standard.row_name(recipe, "tail", c, a, label): dict(next(iter(first.values())), seed=seed,
                                                                  scored={"git": "f" * 40})
             for c in ("best", "last") for a in (False, True)}
    assert f"{recipe} (seed {seed}) (last epoch) (mirror-averaged)" in fresh
    now = dict(earlier, git="f" * 40, minutes={recipe: 60.0}, models=dict(fresh))
    standard.keep_rows(now, earlier, [recipe], "tail")
    names = list(earlier["models"])
    at = max(names.index(k) for k in first) + 1
    assert list(now["models"]) == [*names[:at], *fresh, *names[at:]]
    assert all(now["models"][k]["seed"] == standard.row_seed(earlier, m) for k, m in earlier["models"].items())
    # the first seed again: its own rows are replaced where they stood, every other seed's kept
    again = {k: dict(m, seed=seeds[0], scored={"git": "e" * 40}) for k, m in first.items()
             if standard.row_seed(earlier, m) == seeds[0]}
    later = dict(now, git="e" * 40, minutes={recipe: 60.0}, models=dict(again))
    standard.keep_rows(later, now, [recipe], "tail")
    assert list(later["models"]) == list(now["models"])
    assert {k for k, m in later["models"].items() if m["scored"]["git"] == "e" * 40} == set(again)
    assert all(later["models"][k]["scored"] == now["models"][k]["scored"] for k in now["models"] if k not in again)
    # a recipe the report has never held goes first, as before
    other = dict(now, models={"a-new-recipe": dict(next(iter(first.values())), recipe_name="a-new-recipe")},
                 minutes={"a-new-recipe": 1.0})
    standard.keep_rows(other, now, ["a-new-recipe"], "tail")
    assert list(other["models"]) == ["a-new-recipe", *now["models"]]


def test_the_report_names_the_row_validation_chooses_within_each_set_of_validation_windows():
    """`## Chosen on validation`: of the rows validated on the same windows, the one with the lowest
    validation error; lowering another row's error moves the choice, and a row validated on other
    windows (the file rule) never competes with the tail's rows."""
    result = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))

    def candidates(res: dict, rule: str) -> list[tuple[float, str]]:
        return sorted((standard.row_validation(m), k) for k, m in res["models"].items()
                      if standard.validation_rule(m) == rule and m.get("comparison")
                      and standard.row_validation(m) is not None)

    def chosen(res: dict, rule: str) -> str:
        lines = standard.chosen_on_validation(res)
        windows = next(m["validation"] for m in res["models"].values() if standard.validation_rule(m) == rule)
        return next(line for line in lines if line.startswith(f"- Validation windows: {windows}."))

    tail, files = candidates(result, "tail"), candidates(result, "file")
    assert len(tail) > 3 and files
    error, name = tail[0]
    assert f"`{name}`, {error:.2f} mm (next: `{tail[1][1]}` {tail[1][0]:.2f}" in chosen(result, "tail")
    assert f"of {len(tail)} rows" in chosen(result, "tail")
    assert "## Chosen on validation" in (ROOT / "docs" / "standard.md").read_text(encoding="utf-8")

    other = tail[-1][1]
    altered = json.loads(json.dumps(result))
    altered["models"][other]["validation_error"] = error - 1
    altered["models"][files[-1][1]]["validation_error"] = 0.0  # other windows: lower, yet not the tail's
    assert f"`{other}`, {error - 1:.2f} mm (next: `{name}`" in chosen(altered, "tail")
    assert f"`{files[-1][1]}`, 0.00 mm" in chosen(altered, "file")
    # an earlier row's last epoch recorded no validation error of its own: not a candidate
    old_last = next(m for m in result["models"].values()
                    if m["checkpoint"] == "last" and m.get("validation_error") is None)
    assert standard.row_validation(old_last) is None


def test_a_recipe_trained_on_mirrored_windows_is_always_scored_mirror_averaged_too():
    assert standard.averagings("gcn-xyz-skip-stages-mirror-speed", False) == (False, True)
    assert standard.averagings("gcn-xyz-skip-stages", False) == (False,)
    assert standard.averagings("gcn-xyz-skip-stages", True) == (False, True)
    assert standard.averagings("gcn-xyz-skip-stages-reverse", False) == (False,)  # reversal is not mirroring


def test_recipes_over_seeds_are_the_mean_and_spread_of_their_seeds_rows():
    """`## Recipes over seeds`: a recipe's seeds, and only its own (same settings, validation rule,
    checkpoint and averaging), give the mean and the sample standard deviation of their rows; a
    horizon is met when the mean is at or below the published value; a recipe at one seed has no
    row; the recipe chosen on validation is the one with the lowest mean validation error."""
    result = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))
    groups = standard.recipe_seeds(result)
    several = {k: v for k, v in groups.items() if len(v) > 1}
    assert several and any(len(v) == 1 for v in groups.values())
    for key, rows in several.items():
        recipe, _, rule, checkpoint, averaged, epochs = key
        assert {(m["recipe_name"], standard.validation_rule(m), m["checkpoint"], bool(m.get("mirror_averaged")),
                 standard.epochs_budget(m)) for _, _, m in rows} == {(recipe, rule, checkpoint, averaged, epochs)}
        assert len({s for s, _, _ in rows}) == len(rows)  # one row per seed
    key, rows = next(iter(several.items()))
    stats = standard.seed_statistics(rows)
    five = [m["comparison"]["means"]["mean of the trained five"]["1000"]["ours"] for _, _, m in rows]
    cell = stats["means"]["mean of the trained five"]["1000"]
    assert cell["mean"] == np.mean(five) and abs(cell["sd"] - np.std(five, ddof=1)) < 1e-12
    assert cell["met"] == (cell["mean"] <= cell["published"])
    assert stats["validation"] == np.mean([standard.row_validation(m) for _, _, m in rows])
    text = "\n".join(standard.over_seeds(result))
    single = next(k for k, v in groups.items() if len(v) == 1)
    assert f"| {standard.row_name(single[0], single[2], single[3], single[4])} |" not in text
    assert f"| {standard.row_name(key[0], key[2], key[3], key[4])} | {', '.join(str(s) for s, _, _ in rows)} |" in text
    assert f"{cell['mean']:.2f} ± {cell['sd']:.2f}" in text

    # lowering one seed's errors below the published row moves the mean and what it meets
    altered = json.loads(json.dumps(result))
    for _, name, _ in rows:
        for lab, value in altered["models"][name]["comparison"]["means"]["mean of the trained five"].items():
            value["ours"] = value["published"] - 1.0
    moved = standard.seed_statistics(standard.recipe_seeds(altered)[key])["means"]["mean of the trained five"]
    assert all(v["met"] and abs(v["mean"] - (v["published"] - 1.0)) < 1e-9 for v in moved.values())
    # the lowest mean validation error chooses the recipe; a seed without one leaves its recipe out
    name_of = {k: standard.row_name(k[0], k[2], k[3], k[4]) for k in several}
    chosen = min((standard.seed_statistics(v)["validation"], k) for k, v in several.items()
                 if standard.seed_statistics(v)["validation"] is not None)[1]
    assert f"recipes and ways of scoring them, `{name_of[chosen]}`" in text
    other = next(k for k in several if k != chosen)
    for _, name, _ in several[other]:
        altered["models"][name]["validation_error"] = 1.0
    assert f"`{name_of[other]}`, mean validation error 1.00 mm" in "\n".join(standard.over_seeds(altered))
    unvalidated = altered["models"][several[other][0][1]]
    unvalidated["validation_error"] = None  # and chosen on another number: row_validation gives None
    unvalidated["train"] = dict(unvalidated["train"], selected_on="mean")
    assert standard.row_validation(unvalidated) is None
    assert f"`{name_of[other]}`, mean" not in "\n".join(standard.over_seeds(altered))
    assert "## Recipes over seeds" in (ROOT / "docs" / "standard.md").read_text(encoding="utf-8")


def test_a_rows_summary_names_the_openmp_wait_policy_it_was_trained_under(monkeypatch):
    """OMP_WAIT_POLICY moves an hour's steps, so a row trained under it says so; rows without it
    (OpenMP's default, and every row recorded before the field existed) read as before."""
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    assert standard.machine()["omp_wait_policy"] == "ACTIVE"
    monkeypatch.delenv("OMP_WAIT_POLICY")
    assert standard.machine()["omp_wait_policy"] is None
    where = {"cpu": "AMD EPYC", "kernels": "AVX2"}
    result = {"date": "2026-12-25", "seed": 6, "machine": where, "models": {}}
    row = {"train": {"epochs": 18, "precision": "float32"}, "seed": 6,
           "scored": {"date": "2026-12-25", "machine": {**where, "omp_wait_policy": "ACTIVE"}}}
    result["models"]["r"] = row
    assert standard.trained_on(result, row) == "2026-12-25, 18 epochs, float32, AMD EPYC (AVX2), OMP_WAIT_POLICY=ACTIVE"
    row["scored"]["machine"]["omp_wait_policy"] = None
    assert standard.trained_on(result, row) == "2026-12-25, 18 epochs, float32, AMD EPYC (AVX2)"


def test_a_row_trained_without_validation_windows_says_so_and_is_never_chosen_on_validation():
    """A `--validation none` row (every training frame trained on, its last epoch scored) is named by
    its rule, its section says it had no validation windows, and it is no candidate of `## Chosen on
    validation`, whose rows keep their choice."""
    earlier = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))
    last = next(m for m in earlier["models"].values() if standard.validation_rule(m) == "tail"
                and m["checkpoint"] == "last" and m.get("comparison"))
    run, none_text = last["recipe_name"], "none: every frame of every training file is trained on (a test's stand-in)"
    now = json.loads(json.dumps(earlier))
    now.update(git="f" * 40, date="2027-01-01", minutes={run: 60.0}, validation=none_text)
    key = standard.row_name(run, "none", "last")
    now["models"] = {key: dict(last, validation_rule="none", validation=none_text, validation_error=None,
                               train=dict(last["train"], selected_on=standard._selected_on([{"epoch": 1}])),
                               scored={"date": now["date"], "git": now["git"], "machine": now["machine"]})}
    standard.keep_rows(now, earlier, [run], "none")
    assert key == f"{run} (validation: none) (last epoch)" and key in now["models"]
    assert standard.row_validation(now["models"][key]) is None
    text = standard.markdown(now)
    sections = {s.splitlines()[0]: s for s in standard.rows_markdown(now).split("\n## ")[1:]}
    assert "no validation windows: every frame of the training files trained on" in sections[key]
    assert "best validation epoch" not in sections[key].split("\n\n")[1]
    assert f"Validation windows: {none_text}." in sections[key]
    assert "one named `(validation: none)` nothing" in text
    assert standard.chosen_on_validation(now) == standard.chosen_on_validation(earlier)
    assert key not in "\n".join(standard.chosen_on_validation(now))
    assert standard._selected_on([{"epoch": 1, "val_mpjpe": {"scored_mean": 1.0}}]) == "scored_mean"


def test_a_budget_in_epochs_sets_the_schedule_and_trains_into_its_own_folder(tmp_path):
    """`--epochs`: the recipe's schedule spans that many epochs, with no time limit unless --minutes
    is given too, in a folder of its own beside the minutes-budgeted run of the same seed."""
    recipe = "gcn-xyz-skip-stages-mirror-speed14-drop0"
    by_epochs = standard.recipe_config(recipe, tmp_path, None, 2, 2, 22)
    assert (by_epochs.train.epochs, by_epochs.train.max_minutes, by_epochs.train.seed) == (22, None, 2)
    by_minutes = standard.recipe_config(recipe, tmp_path, 60.0, 2, 2)
    assert by_minutes.train.epochs == standard.RECIPES[recipe]["train"]["epochs"]
    assert by_minutes.train.max_minutes == 60.0
    folders = {standard.run_folder(tmp_path, recipe, rule, 2, epochs)
               for rule in ("tail", "none") for epochs in (None, 22, 23)}
    assert len(folders) == 6
    assert standard.run_folder(tmp_path, recipe, "none", 2, 22).name == f"{recipe}-validation-none-epochs22-seed2"
    assert standard.run_folder(tmp_path, recipe, "tail", 2).name == f"{recipe}-seed2"  # as before
    assert standard.budget_text(None, 22) == "22 epochs"
    assert standard.budget_text(90.0, 22) == "22 epochs or 90 min, whichever ends first"


def test_rows_budgeted_in_epochs_stand_beside_the_recipes_rows_budgeted_in_minutes():
    """A recipe trained for a number of epochs (`--epochs`) at a seed its minutes-budgeted rows
    already have: its rows are named `(N epochs)`, keep every earlier row, form their own group over
    seeds, and the header names their budget; run again, they replace only themselves."""
    earlier = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))
    template = next(m for m in earlier["models"].values() if standard.validation_rule(m) == "none")
    recipe, seed = template["recipe_name"], standard.row_seed(earlier, template)
    assert standard.seed_label(earlier, recipe, "none", seed) == ""  # the seed's minutes rows exist
    label = standard.seed_label(earlier, recipe, "none", seed, 22)
    assert label == ""  # but no row of this budget
    name = standard.row_name(recipe, "none", "last", True, label, 22)
    assert name == f"{recipe} (22 epochs) (validation: none) (last epoch) (mirror-averaged)"
    budgets = {standard.epochs_label(recipe, 22): {"recipe": recipe, "epochs": 22, "minutes": None}}

    def rows(git: str, seeds_: tuple[int, ...]) -> dict:
        return {standard.row_name(recipe, "none", "last", True, "" if s == seed else f" (seed {s})", 22):
                dict(template, seed=s, epochs_budget=22, mirror_averaged=True, scored={"date": "2027-01-01", "git": git,
                                                                 "machine": earlier["machine"]})
                for s in seeds_}

    now = dict(earlier, git="f" * 40, minutes={}, epoch_budgets=budgets, models=rows("f" * 40, (seed,)))
    standard.keep_rows(now, earlier, [recipe], "none")
    assert set(now["models"]) == set(earlier["models"]) | {name}
    names = list(earlier["models"])
    at = max(i for i, m in enumerate(earlier["models"].values()) if m["recipe_name"] == recipe) + 1
    assert list(now["models"]) == [*names[:at], name, *names[at:]]
    assert now["minutes"] == earlier["minutes"]
    text = standard.markdown(now)
    assert f"; in epochs (rows named `(N epochs)`): {recipe} (22 epochs). Numbers only" in text
    assert "training budgets (minutes): " in text and f"[{name}](standard-rows.md#" in text
    # a second seed: the epochs rows are a recipe over seeds of their own, apart from the minutes rows
    other = seed + 100
    two = dict(now, models={**now["models"], **rows("f" * 40, (other,))})
    groups = standard.recipe_seeds(two)
    ours = [k for k in groups if k[5] == 22]
    assert len(ours) == 1 and [s for s, _, _ in groups[ours[0]]] == sorted([seed, other])
    assert all(standard.epochs_budget(m) is None for k, v in groups.items() if k[5] is None for _, _, m in v)
    assert f"| {name} | {', '.join(map(str, sorted([seed, other])))} |" in "\n".join(standard.over_seeds(two))
    # run again: the epochs row is replaced in place, the minutes rows kept; its budget is kept on
    later = dict(now, git="e" * 40, minutes={}, epoch_budgets=dict(budgets), models=rows("e" * 40, (seed,)))
    standard.keep_rows(later, now, [recipe], "none")
    assert list(later["models"]) == list(now["models"])
    assert later["models"][name]["scored"]["git"] == "e" * 40
    assert all(later["models"][k]["scored"] == now["models"][k]["scored"] for k in now["models"] if k != name)
    kept = dict(earlier, git="d" * 40, minutes={}, models={})
    standard.keep_rows(kept, now, [])
    assert kept["epoch_budgets"] == budgets and kept["minutes"] == earlier["minutes"]


def test_a_bad_budget_is_one_line_and_exit_2(tmp_path):
    for option in (["--epochs", "0"], ["--epochs", "two"], ["--epochs", "mlp-xyz=3"], ["--minutes", "-5"]):
        done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "standard.py"), "--data", str(tmp_path),
                               "--work", str(tmp_path / "work"), "--recipes", "gcn-xyz", *option],
                              capture_output=True, text=True)
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, (option, done.stderr)
        assert done.stderr.startswith(f"standard: {option[0]}: "), done.stderr
    assert not (tmp_path / "work").exists()

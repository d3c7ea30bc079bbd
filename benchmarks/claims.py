"""The paper's claims on an accuracy grid: statistics, verdicts and the Markdown report.

Used by `benchmarks/accuracy.py` (the grid itself: `claim_grid`). Pure functions: no training,
no files, no printing. `render(results)` turns a results JSON (as `claim_grid.run_grid` writes
it; the schema is `check_results`'s) into the report, deterministically: the same results give
the same bytes, whether the dict is fresh or read back from the file, so a published report can
be re-rendered from the results.json beside it.

Conventions:
- MAE is fairmotion's Euler-angle MAE (radians, cumulative over frames), keyed by horizon as a
  string ("6", "12", ...), as `motionpred.evaluate` writes it.
- A *paired* comparison pairs runs with the same seed (same initialisation and data order):
  d_i = a_i - b_i. Its interval is Student's t over the d_i (``scipy.stats.ttest_rel``). The
  relative change is the mean of the per-pair changes 100 * d_i / b_i, with its own t interval.
- Two different models share no initialisation, so model against model is an unpaired Welch
  interval (``scipy.stats.ttest_ind(equal_var=False)``), relative to the mean of the reference.
- A claim's *effect* is oriented so that positive means "as the paper claims". The verdicts are
  worded for what was tested (`VERDICT_RULES`, printed verbatim in every report): "reproduced on
  CMU at this budget" when the whole 95 % interval is above zero, "not reproduced on CMU at this
  budget" when the whole interval is below the smallest effect that would still count as the
  claim (its margin), "inconclusive" otherwise, and "no verdict" when a run of the claim's
  comparison did not beat zero-velocity on validation (a model that has not learned says nothing
  about a loss or an architecture). The rules are fixed here, before a grid runs.
- A grid may judge the claims in several *settings* (the paper-faithful one and motionpred's
  repaired one): each setting names its own base loss, kinematic losses and models.
- The metric: fairmotion's MAE by default; a results JSON whose ``meta.claim_metric`` names a
  protocol table (cmu-li's per-frame Euler L2) is judged on that table instead (`metric_view`),
  with the tables' ms labels as horizons. See `claim_grid`'s docstring for why.
"""

from __future__ import annotations

import json
import math
from typing import Iterable, Sequence

import numpy as np
from scipy import stats

from motionpred.tables import markdown_table

CONFIDENCE = 0.95
# The verdicts, worded for what was tested: CMU data at one budget, not the claim in general.
REPRODUCED = "reproduced on CMU at this budget"
NOT_REPRODUCED = "not reproduced on CMU at this budget"
INCONCLUSIVE = "inconclusive on CMU at this budget"
NO_VERDICT = "no verdict"
NOT_TESTED = "not tested in this setting"
HOLDS, DOES_NOT_HOLD = REPRODUCED, NOT_REPRODUCED  # the names the rules and tests use
# The paper's sizes: "approximately a 3% improvement after frame 6" (outlier loss) and "a 20%
# improvement" (spatio-temporal model over seq2seq).
PAPER_OUTLIER_GAIN_PCT = 3.0
PAPER_ATTENTION_GAIN_PCT = 20.0
# "About X %": an effect below half of X is not the claimed effect.
ABOUT_SHARE = 0.5
# Claims without a size ("makes results worse"): an effect under 1 % of MAE is no effect.
NEGLIGIBLE_PCT = 1.0
# Claim 4 compares epoch-to-epoch jitter of the validation loss: under 10 % is no difference.
STEADINESS_MARGIN_PCT = 10.0
MAE_DIGITS = 3
# How a run's validation MAE averages its windows, by results version: version 3 (the grid run at
# 860dbeb) over all windows; version 4 over the validation actions that have test windows.
VALIDATION_AVERAGE = {
    3: "",
    4: " (the mean over the validation actions that have test windows, each action weighted equally as the "
       "test tables weight them)",
}


def verdict_rules(version: int) -> str:
    """The rules of a results version, fixed before its cells ran; `render` prints them verbatim."""
    return (
        f"Each claim's effect is oriented so that positive means \"as the paper claims\" and is judged by its "
        f"{CONFIDENCE:.0%} interval: **{REPRODUCED}** if the whole interval is above 0; **{NOT_REPRODUCED}** if "
        f"the whole interval is below the claim's margin (half the paper's size where it gives one: "
        f"{PAPER_OUTLIER_GAIN_PCT * ABOUT_SHARE:g} % for the outlier loss, {PAPER_ATTENTION_GAIN_PCT * ABOUT_SHARE:g} "
        f"% for the attention model; {NEGLIGIBLE_PCT:g} % of MAE where it gives none; "
        f"{STEADINESS_MARGIN_PCT:g} % of the validation-loss jitter for the optimizer); **{INCONCLUSIVE}** "
        f"otherwise. A claim judged at several horizons is {REPRODUCED} only if it is at every one, and "
        f"{NOT_REPRODUCED} as soon as it is not at one. **{NO_VERDICT}**: a claim whose comparison includes a run "
        f"(any seed of any model, loss and optimizer the verdict rests on) whose best validation MAE at the "
        f"last horizon{VALIDATION_AVERAGE[version]} is not below zero-velocity's on the same validation windows "
        f"gets no verdict, and the report names that run. The verdicts say what this grid found on the CMU data "
        f"at its budget; "
        f"they do not say whether the paper's claims hold on its data (AMASS) or at its budget."
    )


VERDICT_RULES = verdict_rules(4)  # the rules of the grids run now

# ----------------------------------------------------------------------------------------------
# statistics

def mean_std(values: Sequence[float]) -> dict:
    """{"n", "mean", "std"}: sample std (ddof 1); std is None for fewer than two values."""
    x = np.asarray(values, dtype=np.float64)
    n = int(x.size)
    return {"n": n, "mean": float(x.mean()) if n else None, "std": float(x.std(ddof=1)) if n > 1 else None}


def t_interval(values: Sequence[float], confidence: float = CONFIDENCE) -> dict:
    """Mean of `values` with its Student t interval: {"n", "mean", "lo", "hi"}; lo/hi None if n < 2."""
    x = np.asarray(values, dtype=np.float64)
    n = int(x.size)
    out = {"n": n, "mean": float(x.mean()) if n else None, "lo": None, "hi": None}
    if n >= 2:
        half = stats.t.ppf(0.5 + confidence / 2, n - 1) * x.std(ddof=1) / math.sqrt(n)
        out["lo"], out["hi"] = out["mean"] - float(half), out["mean"] + float(half)
    return out


def paired_difference(a: Sequence[float], b: Sequence[float], confidence: float = CONFIDENCE) -> dict:
    """a against b, pair by pair (same seeds, same order).

    Returns {"n", "mean", "lo", "hi"} of d_i = a_i - b_i and {"rel", "rel_lo", "rel_hi"} of
    100 * d_i / b_i (percent); interval ends are None when n < 2."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired_difference: {a.shape} values against {b.shape}")
    diff = t_interval(a - b, confidence)
    rel = t_interval(100.0 * (a - b) / b, confidence)
    return {**diff, "rel": rel["mean"], "rel_lo": rel["lo"], "rel_hi": rel["hi"]}


def welch_difference(a: Sequence[float], b: Sequence[float], confidence: float = CONFIDENCE) -> dict:
    """mean(a) - mean(b) with Welch's interval, unpaired; the relative figures are percent of
    mean(b). Keys as `paired_difference`, plus "df" (Welch-Satterthwaite)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    diff = float(a.mean() - b.mean()) if a.size and b.size else None
    out = {"n": [int(a.size), int(b.size)], "mean": diff, "lo": None, "hi": None, "df": None,
           "rel": None if diff is None else 100.0 * diff / float(b.mean()), "rel_lo": None, "rel_hi": None}
    if a.size >= 2 and b.size >= 2:
        va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
        se = math.sqrt(va + vb)
        # Welch-Satterthwaite degrees of freedom; with no spread at all the interval is a point anyway
        df = ((va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1)) if se > 0
              else float(a.size + b.size - 2))
        half = float(stats.t.ppf(0.5 + confidence / 2, df)) * se
        out.update(lo=diff - half, hi=diff + half, df=float(df),
                   rel_lo=100.0 * (diff - half) / float(b.mean()), rel_hi=100.0 * (diff + half) / float(b.mean()))
    return out


def variance_ratio(a: Sequence[float], b: Sequence[float], confidence: float = CONFIDENCE) -> dict:
    """var(a) / var(b) with its F interval (normal data): {"ratio", "lo", "hi"}; None where undefined."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    out = {"ratio": None, "lo": None, "hi": None}
    if a.size < 2 or b.size < 2 or b.var(ddof=1) == 0:
        return out
    ratio = float(a.var(ddof=1) / b.var(ddof=1))
    tail = (1 - confidence) / 2
    dfa, dfb = a.size - 1, b.size - 1
    out.update(ratio=ratio, lo=ratio / float(stats.f.ppf(1 - tail, dfa, dfb)),
               hi=ratio / float(stats.f.ppf(tail, dfa, dfb)))
    return out


def steadiness(val_losses: Sequence[float]) -> float | None:
    """Mean absolute epoch-to-epoch change of the validation loss; None with fewer than 2 epochs."""
    x = np.asarray([v for v in val_losses if v is not None], dtype=np.float64)
    return float(np.abs(np.diff(x)).mean()) if x.size >= 2 else None


def verdict(lo: float | None, hi: float | None, margin: float) -> str:
    """The verdict on an effect oriented in the claim's favour (percent), from its interval.

    An interval wholly below `margin` does not hold, even when it is above 0: an effect that is
    surely smaller than half the claimed size (or negligible) does not bear the claim out."""
    if lo is None or hi is None:
        return INCONCLUSIVE
    if hi < margin:
        return DOES_NOT_HOLD
    if lo > 0:
        return HOLDS
    return INCONCLUSIVE


def combine(verdicts: Iterable[str]) -> str:
    """One verdict for a claim judged at several horizons: it holds where it holds at all of them,
    and does not hold as soon as it fails at one."""
    verdicts = list(verdicts)
    if not verdicts:
        return INCONCLUSIVE
    if all(v == HOLDS for v in verdicts):
        return HOLDS
    if any(v == DOES_NOT_HOLD for v in verdicts):
        return DOES_NOT_HOLD
    return INCONCLUSIVE


# ----------------------------------------------------------------------------------------------
# aggregation

def _ok(cell: dict) -> bool:
    return cell.get("mae") is not None


def group_key(cell: dict) -> tuple[str, str, str]:
    """(variant, loss name, optimizer name) of a cell result."""
    c = cell["config"]["cell"]
    return c["variant"], c["loss"], c["optim"]["name"]


def groups(cells: Sequence[dict]) -> dict[tuple[str, str, str], list[dict]]:
    """Successful cells by (variant, loss, optimizer), in the order first seen, seeds sorted."""
    out: dict[tuple[str, str, str], list[dict]] = {}
    for cell in cells:
        if _ok(cell):
            out.setdefault(group_key(cell), []).append(cell)
    for members in out.values():
        members.sort(key=lambda c: -1 if c["config"]["cell"]["seed"] is None else c["config"]["cell"]["seed"])
    return out


def _by_seed(members: list[dict]) -> dict[int | None, dict]:
    return {c["config"]["cell"]["seed"]: c for c in members}


def summarize_group(members: list[dict], horizons: Sequence[str]) -> dict:
    """Mean and std over seeds of everything the report shows for one (variant, loss, optimizer)."""
    first = members[0]["config"]["cell"]
    actions = list(members[0].get("per_action", {}))
    summary = {
        "variant": first["variant"], "model": first["model"], "loss": first["loss"], "loss_spec": first["loss_spec"],
        "optim": first["optim"]["name"], "optim_config": first["optim"], "n": len(members),
        "seeds": [c["config"]["cell"]["seed"] for c in members],
        "mae": {h: mean_std([c["mae"][h] for c in members]) for h in horizons},
        "per_action": {a: {h: mean_std([c["per_action"][a]["mae"][h] for c in members]) for h in horizons}
                       for a in actions},
        "action_windows": {a: members[0]["per_action"][a]["windows"] for a in actions},
        "plausibility": {k: mean_std([c["plausibility"]["prediction"][k] for c in members])
                         for k in ("velocity", "acceleration", "jump")},
        "wall_s": mean_std([c["wall_s"] for c in members]),
        "epochs": mean_std([c["epochs"] for c in members]),
    }
    # validation MAE at its own last horizon (frames), whatever metric the test columns use
    vals = [c["best_val_mae"][max(c["best_val_mae"], key=int)] for c in members if c.get("best_val_mae")]
    summary["best_val_mae_last"] = mean_std(vals) if vals else None
    return summary


def paired_comparisons(grouped: dict, base_loss: str, horizons: Sequence[str]) -> list[dict]:
    """Every loss against `base_loss` for the same variant and optimizer, over their common seeds."""
    out = []
    for (variant, loss, optim), members in grouped.items():
        base = grouped.get((variant, base_loss, optim))
        if loss == base_loss or base is None:
            continue
        a, b = _by_seed(members), _by_seed(base)
        seeds = sorted(s for s in set(a) & set(b) if s is not None)
        if not seeds:
            continue
        out.append({"variant": variant, "loss": loss, "base": base_loss, "optim": optim, "seeds": seeds,
                    "n": len(seeds),
                    "horizons": {h: paired_difference([a[s]["mae"][h] for s in seeds],
                                                      [b[s]["mae"][h] for s in seeds]) for h in horizons}})
    return out


def _pairs(grouped: dict, variant: str | None, loss: str, base: str, horizon: str) -> tuple[list, list]:
    """(loss values, base values) over common seeds, for one variant or pooled over all."""
    a_vals, b_vals = [], []
    for (v, l, o), members in grouped.items():
        if l != loss or (variant is not None and v != variant):
            continue
        base_members = grouped.get((v, base, o))
        if base_members is None:
            continue
        a, b = _by_seed(members), _by_seed(base_members)
        for s in sorted(x for x in set(a) & set(b) if x is not None):
            a_vals.append(a[s]["mae"][horizon])
            b_vals.append(b[s]["mae"][horizon])
    return a_vals, b_vals


def _line(subject: str, horizon: str | None, n, effect: dict, margin: float, note: str = "") -> dict:
    """One row of a claim: the effect in the claim's favour (percent) and its verdict."""
    return {"subject": subject, "horizon": horizon, "n": n, "effect": effect.get("mean"),
            "lo": effect.get("lo"), "hi": effect.get("hi"),
            "verdict": verdict(effect.get("lo"), effect.get("hi"), margin), "note": note}


def _flip(d: dict) -> dict:
    """A relative change (percent; negative = lower MAE) as an improvement (positive = lower MAE)."""
    if d.get("rel") is None:
        return {"mean": None, "lo": None, "hi": None}
    return {"mean": -d["rel"], "lo": None if d["rel_hi"] is None else -d["rel_hi"],
            "hi": None if d["rel_lo"] is None else -d["rel_lo"]}


def _rel(d: dict) -> dict:
    return {"mean": d.get("rel"), "lo": d.get("rel_lo"), "hi": d.get("rel_hi")}


def _missing(number: int, title: str, what: str) -> dict:
    return {"number": number, "title": title, "verdict": INCONCLUSIVE, "lines": [],
            "summary": f"not measured in this run ({what})"}


def claim_outlier(grouped: dict, claims: dict, horizons: Sequence[str]) -> dict:
    """Claim 1: the outlier loss improves MAE after the first horizon by about 3 %."""
    title = (f"the outlier loss improves accuracy after {_at(claims, horizons[0])} by about "
             f"{PAPER_OUTLIER_GAIN_PCT:g} %")
    base, loss, primary = claims["base"], claims["outlier"], claims["attention"]
    margin = PAPER_OUTLIER_GAIN_PCT * ABOUT_SHARE
    later = list(horizons[1:])
    # every variant of the attention model (the paper's and its repairs), then all variants pooled
    attention = [v for v in dict.fromkeys(k[0] for k in grouped)
                 if _model_of(grouped, v) == _model_of(grouped, primary)]
    lines, headline = [], []
    for variant in attention + [None]:
        for h in later:
            a, b = _pairs(grouped, variant, loss, base, h)
            if not a:
                continue
            effect = _flip(paired_difference(a, b))
            subject = variant or _pooled(len({k[0] for k in grouped if k[1] == loss}))
            line = _line(subject, h, len(a), effect, margin)
            lines.append(line)
            if variant == primary:
                headline.append(line)
    if not headline:
        return _missing(1, title, f"no {primary} runs with both {loss} and {base}")
    result = combine(l["verdict"] for l in headline)
    last = headline[-1]
    size = _size_note(last, PAPER_OUTLIER_GAIN_PCT)
    pooled = [l for l in lines if l["subject"].startswith("pooled")]
    pooled_verdict = combine(l["verdict"] for l in pooled) if pooled else None
    summary = (f"{primary}, {loss} against {base}: improvement at {_at(claims, last['horizon'])} "
               f"{_pct(last['effect'])} (95 % CI {_ci(last)}, {_count(last['n'], 'seed pair')}); {size}"
               + _per_horizon(headline, claims) + (f"; pooled over variants: {pooled_verdict}" if pooled_verdict else ""))
    return {"number": 1, "title": title, "verdict": result, "lines": lines, "summary": summary,
            "rule": f"per horizon after {_at(claims, horizons[0])}: NOT REPRODUCED if the whole 95 % CI of the improvement "
                    f"is below {margin:g} % (half the paper's {PAPER_OUTLIER_GAIN_PCT:g} %), else REPRODUCED if it is "
                    f"above 0; "
                    f"the claim is reproduced if it is at every horizon and not reproduced if it is not at one"}


def _model_of(grouped: dict, variant: str) -> str | None:
    for (v, _, _), members in grouped.items():
        if v == variant:
            return members[0]["config"]["cell"]["model"]
    return None


def claim_deviation(grouped: dict, claims: dict, horizons: Sequence[str]) -> dict:
    """Claim 2: the deviation loss makes MAE worse (pooled over models, every horizon)."""
    title = "the deviation loss makes results worse"
    base, loss = claims["base"], claims["deviation"]
    lines, headline = [], []
    variants = list(dict.fromkeys(k[0] for k in grouped if k[1] == loss))
    for variant in variants + [None]:
        for h in horizons:
            a, b = _pairs(grouped, variant, loss, base, h)
            if not a:
                continue
            effect = _rel(paired_difference(a, b))  # worse = positive = the claim's direction
            line = _line(variant or _pooled(len(variants)), h, len(a), effect, NEGLIGIBLE_PCT)
            lines.append(line)
            if variant is None:
                headline.append(line)
    if not headline:
        return _missing(2, title, f"no runs with both {loss} and {base}")
    last = headline[-1]
    worse = sum(1 for l in lines if l["subject"] != last["subject"] and l["horizon"] == last["horizon"]
                and l["verdict"] == HOLDS)
    summary = (f"pooled over variants, {_metric(claims)}@{last['horizon']} changes by {_pct(last['effect'])} "
               f"(95 % CI {_ci(last)}, {_count(last['n'], 'seed pair')}); significantly worse in {worse} of "
               f"{len(variants)} variants at {_at(claims, last['horizon'])}" + _per_horizon(headline, claims))
    return {"number": 2, "title": title, "verdict": combine(l["verdict"] for l in headline), "lines": lines,
            "summary": summary,
            "rule": f"pooled over variants at every horizon: NOT REPRODUCED if the whole 95 % CI of the {_metric(claims)} "
                    f"increase is below {NEGLIGIBLE_PCT:g} %, else REPRODUCED if it is above 0"}


def claim_attention(grouped: dict, claims: dict, summaries: dict, horizons: Sequence[str]) -> dict:
    """Claim 3: the spatio-temporal model beats seq2seq by about 20 % (last horizon, base loss)."""
    title = f"the spatio-temporal model beats seq2seq by about {PAPER_ATTENTION_GAIN_PCT:g} %"
    base, h = claims["base"], horizons[-1]
    margin = PAPER_ATTENTION_GAIN_PCT * ABOUT_SHARE
    reference = [k for k in grouped if k[0] == claims["seq2seq"] and k[1] == base]
    if not reference or not any(k[0] == claims["attention"] and k[1] == base for k in grouped):
        return _missing(3, title, f"needs {claims['attention']} and {claims['seq2seq']} with {base}")
    ref = [c["mae"][h] for c in grouped[reference[0]]]
    candidates = [claims["attention"]]
    repairs = [k for k in grouped if k[0] in claims.get("repairs", []) and k[1] == base
               and k[2] == reference[0][2] and summaries[k]["best_val_mae_last"]]
    best = None
    if repairs:
        # chosen on validation MAE, so the test split judges it without having picked it
        best = min(repairs, key=lambda k: summaries[k]["best_val_mae_last"]["mean"])
        candidates.append(best[0])
    lines = []
    for variant in candidates:
        key = (variant, base, reference[0][2])
        if key not in grouped:
            continue
        effect = _flip(welch_difference([c["mae"][h] for c in grouped[key]], ref))
        note = "best repair by validation MAE" if best and variant == best[0] else "paper's architecture"
        lines.append(_line(variant, h, [len(grouped[key]), len(ref)], effect, margin, note))
    first = lines[0]
    summary = (f"{first['subject']} against {claims['seq2seq']} ({base}) at {_at(claims, h)}: improvement "
               f"{_pct(first['effect'])} (95 % CI {_ci(first)}); {_size_note(first, PAPER_ATTENTION_GAIN_PCT)}")
    if len(lines) > 1:
        summary += (f"; best repair {lines[1]['subject']}: {_pct(lines[1]['effect'])} (95 % CI {_ci(lines[1])}), "
                    f"{lines[1]['verdict']}")
    return {"number": 3, "title": title, "verdict": first["verdict"], "lines": lines, "summary": summary,
            "rule": f"{_metric(claims)}@{h}, Welch interval (different models share no initialisation): NOT REPRODUCED if "
                    f"the whole 95 % CI of the improvement is below {margin:g} % (half the paper's "
                    f"{PAPER_ATTENTION_GAIN_PCT:g} %), else REPRODUCED if it is above 0"}


def claim_optimizer(grouped: dict, claims: dict, horizons: Sequence[str]) -> dict:
    """Claim 4: Adam is steadier than Noam for the attention model."""
    opt = claims["optimizer"]
    title = f"{opt['steady'].capitalize()} is steadier than {opt['other'].capitalize()} for the attention model"
    steady_key = (opt["variant"], opt["loss"], opt["steady"])
    other_key = (opt["variant"], opt["loss"], opt["other"])
    if steady_key not in grouped or other_key not in grouped:
        return _missing(4, title, f"needs {opt['variant']} with {opt['loss']} under both {opt['steady']} and "
                                  f"{opt['other']}")
    a, b = _by_seed(grouped[other_key]), _by_seed(grouped[steady_key])
    seeds = sorted(set(a) & set(b))
    h = horizons[-1]
    jitter_other = [steadiness([e.get("val_loss") for e in a[s]["history"]]) for s in seeds]
    jitter_steady = [steadiness([e.get("val_loss") for e in b[s]["history"]]) for s in seeds]
    lines = []
    if seeds and all(x is not None for x in jitter_other + jitter_steady):
        # positive: the other optimizer jitters more, as the paper found
        effect = _rel(paired_difference(jitter_other, jitter_steady))
        lines.append(_line("epoch-to-epoch |change| of validation loss", None, len(seeds), effect,
                           STEADINESS_MARGIN_PCT,
                           f"{opt['other']} {np.mean(jitter_other):.4g}, {opt['steady']} {np.mean(jitter_steady):.4g}"))
        result = lines[0]["verdict"]
    else:
        result = INCONCLUSIVE
    mae_other = [a[s]["mae"][h] for s in seeds]
    mae_steady = [b[s]["mae"][h] for s in seeds]
    spread = variance_ratio(mae_other, mae_steady)
    std_o, std_s = mean_std(mae_other)["std"], mean_std(mae_steady)["std"]
    mae = paired_difference(mae_other, mae_steady)
    if spread["hi"] is not None and spread["hi"] < 1 and result == HOLDS:
        result = INCONCLUSIVE  # the seed-to-seed spread says the opposite, significantly
    summary = (f"{opt['variant']}, {opt['loss']}, {_count(len(seeds), 'seed')}: "
               + (f"validation-loss jitter {opt['other']} vs {opt['steady']} {_pct(lines[0]['effect'])} "
                  f"(95 % CI {_ci(lines[0])})" if lines else
                  "validation-loss jitter needs at least 2 epochs per run")
               + f"; std over seeds of test {_metric(claims)}@{h}: {opt['other']} {_num(std_o)}, {opt['steady']} {_num(std_s)} "
                 f"(variance ratio {_num(spread['ratio'])}, 95 % CI {_ci(spread, 'lo', 'hi', pct=False)}); "
                 f"mean {_metric(claims)}@{h} {opt['other']} - {opt['steady']}: {_num(mae['mean'])} (95 % CI "
                 f"{_ci(mae, 'lo', 'hi', pct=False)})")
    return {"number": 4, "title": title, "verdict": result, "lines": lines, "summary": summary,
            "spread": {"std": {opt["other"]: std_o, opt["steady"]: std_s}, "variance_ratio": spread,
                       "mae_difference": mae, "jitter": {opt["other"]: jitter_other, opt["steady"]: jitter_steady}},
            "rule": f"paired over seeds, relative difference of the mean |epoch-to-epoch change| of validation "
                    f"loss: NOT REPRODUCED if the whole 95 % CI is below {STEADINESS_MARGIN_PCT:g} %, else REPRODUCED if "
                    f"it is above 0 (and the F interval of the seed-to-seed variance of test MAE does not say the "
                    f"opposite)"}


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'s' if n != 1 else ''}"


def _pooled(count: int) -> str:
    return f"pooled over {_count(count, 'variant')}"


def _per_horizon(lines: list[dict], claims: dict) -> str:
    """The verdict at each horizon, where they differ (the claim's verdict combines them)."""
    verdicts = [l["verdict"] for l in lines]
    if len(set(verdicts)) <= 1:
        return ""
    return "; by horizon: " + ", ".join(f"{_at(claims, l['horizon'])} {l['verdict']}" for l in lines)


def _at(claims: dict, horizon: str) -> str:
    """A horizon in words: "frame 24" (fairmotion's MAE) or "400 ms" (a protocol's table labels)."""
    return f"{horizon} ms" if claims.get("horizon_unit") == "ms" else f"frame {horizon}"


def _metric(claims: dict) -> str:
    return claims.get("metric_short", "MAE")


def _size_note(line: dict, paper_pct: float) -> str:
    if line["lo"] is None:
        return f"too few seeds to compare with the paper's {paper_pct:g} %"
    if line["lo"] <= paper_pct <= line["hi"]:
        return f"the paper's {paper_pct:g} % is inside the interval"
    if line["hi"] < 0:
        return f"significantly the other way: worse, not better (the paper's {paper_pct:g} % is outside the interval)"
    side = "larger" if line["lo"] > paper_pct else "smaller"
    return f"{side} than the paper's {paper_pct:g} % (outside the interval)"


def claim_metric(protocol: str | None, table: str | None) -> dict:
    """What the claims are judged on (results meta.claim_metric): fairmotion's MAE on a plain
    folder, the protocol's table on a protocol folder (`claim_grid.PROTOCOL_CLAIM_TABLES`)."""
    if protocol is None:
        return {"key": "mae", "short": "MAE", "horizon_unit": "frame",
                "name": "fairmotion's Euler-angle MAE in radians, cumulative over frames"}
    return {"key": "protocol_metric", "short": "Euler L2", "horizon_unit": "ms", "protocol": protocol, "table": table,
            "name": f"{protocol}'s Euler L2 in radians (table {table}: per frame, not cumulative, over every test "
                    f"window of the protocol's rule, mean over actions), at the tables' ms labels"}


def metric_view(cells: Sequence[dict], metric: dict | None) -> list[dict]:
    """The cells with "mae" (overall and per action) replaced by the claim metric's values."""
    if not metric or metric["key"] == "mae":
        return list(cells)
    out = []
    for cell in cells:
        table = cell.get(metric["key"])
        if not _ok(cell) or not table:
            out.append(cell)
            continue
        per_action = {a: {**cell.get("per_action", {}).get(a, {}), "mae": r["values"], "windows": r["windows"]}
                      for a, r in table["per_action"].items()}
        out.append({**cell, "mae": table["mean"], "per_action": per_action})
    return out


def settings_of(claims: dict) -> list[dict]:
    """The claim settings of a grid's claims config (one unnamed setting for a flat config)."""
    if "settings" in claims:
        return [dict(s) for s in claims["settings"]]
    return [{"name": None, **claims}]


def zero_velocity_validation(cells: Sequence[dict]) -> dict | None:
    """The baseline cell's validation MAE (`claim_grid.score` records it), or None."""
    for cell in cells:
        if cell["config"]["cell"]["seed"] is None and cell.get("val_mae"):
            return cell["val_mae"]
    return None


def comparison_keys(number: int, grouped: dict, claims: dict) -> list[tuple[str, str, str]]:
    """The (variant, loss, optimizer) groups a claim's verdict rests on."""
    def paired(loss: str, variant: str | None = None) -> list:
        base = claims["base"]
        return [k for k in grouped if k[1] in (base, loss) and (variant is None or k[0] == variant)
                and (k[0], loss if k[1] == base else base, k[2]) in grouped]
    if number == 1:
        return paired(claims["outlier"], claims["attention"])
    if number == 2:
        return paired(claims["deviation"])
    if number == 3:
        ref = [k for k in grouped if k[0] == claims["seq2seq"] and k[1] == claims["base"]]
        return [k for k in ([(claims["attention"], claims["base"], ref[0][2]), ref[0]] if ref else []) if k in grouped]
    opt = claims.get("optimizer")
    if not opt:
        return []
    return [k for k in ((opt["variant"], opt["loss"], opt["steady"]), (opt["variant"], opt["loss"], opt["other"]))
            if k in grouped]


def not_learned(keys: Sequence[tuple], grouped: dict, zero_val: dict | None) -> list[str]:
    """The runs of `keys` whose best validation MAE at the last horizon is not below zero-velocity's."""
    if zero_val is None:
        return ["(zero-velocity's validation MAE is not in the results: no run can be shown to have learned)"]
    h = max(zero_val, key=int)
    out = []
    for key in keys:
        members = grouped[key]
        bad = [c for c in members if not (c.get("best_val_mae") or {}).get(h, math.inf) < zero_val[h]]
        if bad:
            values = ", ".join(_num((c.get("best_val_mae") or {}).get(h)) for c in bad)
            out.append(f"{key[0]} / {key[1]} / {key[2]}: {len(bad)} of {len(members)} seed(s) "
                       f"(validation MAE@{h} {values} against zero-velocity's {_num(zero_val[h])})")
    return out


def judge_claims(grouped: dict, claims: dict, summaries: dict, horizons: Sequence[str], zero_val: dict | None,
                 setting: str | None) -> list[dict]:
    """The four claims in one setting, each withheld (NO_VERDICT) where a run it rests on did not learn."""
    results = [claim_outlier(grouped, claims, horizons), claim_deviation(grouped, claims, horizons),
               claim_attention(grouped, claims, summaries, horizons)]
    if claims.get("optimizer"):
        results.append(claim_optimizer(grouped, claims, horizons))
    else:
        results.append({**_missing(4, "Adam is steadier than Noam for the attention model", "not run in this setting"),
                        "verdict": NOT_TESTED})
    for claim in results:
        claim["setting"] = setting
        keys = comparison_keys(claim["number"], grouped, claims)
        claim["compared"] = [list(k) for k in keys]
        claim["not_learned"] = not_learned(keys, grouped, zero_val) if keys else []
        if claim["not_learned"]:
            claim["measured_verdict"] = claim["verdict"]
            claim["verdict"] = NO_VERDICT
            claim["summary"] = (f"did not beat zero-velocity on validation: {'; '.join(claim['not_learned'])}. "
                                f"Measured anyway: {claim['measured_verdict']}; {claim['summary']}")
    return results


def aggregate(cells: Sequence[dict], claims: dict, metric: dict | None = None) -> dict:
    """Summaries per (variant, loss, optimizer), paired loss comparisons and claim verdicts (per setting)."""
    metric = metric or claim_metric(None, None)
    zero_val = zero_velocity_validation(cells)
    cells = metric_view(cells, metric)
    grouped = groups(cells)
    if not grouped:
        return {"horizons": [], "groups": [], "paired": [], "claims": [], "failed": [c["name"] for c in cells],
                "metric": metric}
    # numerically: results read back from JSON written with sort_keys have "12" before "6"
    horizons = sorted(next(iter(grouped.values()))[0]["mae"], key=int)
    summaries = {k: summarize_group(m, horizons) for k, m in grouped.items()}
    settings = settings_of(claims)
    paired, judged = [], []
    for setting in settings:
        setting = {**setting, "horizon_unit": metric["horizon_unit"], "metric_short": metric["short"]}
        losses = None if setting["name"] is None else {setting["outlier"], setting["deviation"]}
        paired += [p for p in paired_comparisons(grouped, setting["base"], horizons)
                   if losses is None or p["loss"] in losses]
        judged += judge_claims(grouped, setting, summaries, horizons, zero_val, setting["name"])
    return {"horizons": horizons, "groups": list(summaries.values()), "paired": paired, "claims": judged,
            "failed": [c["name"] for c in cells if not _ok(c)], "metric": metric, "zero_velocity_val": zero_val}


def aggregate_results(results: dict) -> dict:
    """`aggregate` of a results JSON, on the metric its meta names."""
    return aggregate(results["cells"], results["claims_config"], results["meta"].get("claim_metric"))


# ----------------------------------------------------------------------------------------------
# Markdown

def _num(x, digits: int = MAE_DIGITS) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _pct(x) -> str:
    return "–" if x is None else f"{x:+.1f} %"


def _ci(d: dict, lo: str = "lo", hi: str = "hi", pct: bool = True) -> str:
    if d.get(lo) is None:
        return "n/a"
    if pct:
        return f"[{d[lo]:+.1f}, {d[hi]:+.1f}] %"
    return f"[{d[lo]:.3f}, {d[hi]:.3f}]"


def _ms(s: dict, bold: bool = False) -> str:
    text = _num(s["mean"]) + ("" if s["std"] is None else f" ± {_num(s['std'])}")
    return f"**{text}**" if bold else text


def _label(g: dict) -> list[str]:
    return [g["variant"], g["loss"], g["optim"]]


# ----------------------------------------------------------------------------------------------
# the results JSON

REPORT_TITLE = "# Accuracy of models and kinematic losses on "  # how every report begins
RESULTS_FORMAT = "motionpred-accuracy-grid"
RESULTS_VERSION = 4  # 3: meta.protocol and meta.claim_metric, the baseline's val_mae, claim settings;
# 4: validation MAE averaged over the scored actions (VALIDATION_AVERAGE)
READABLE_VERSIONS = (3, 4)
RESULTS_KEYS = ("format", "version", "meta", "claims_config", "variants", "cells", "checks",
                "ground_truth_plausibility")
META_KEYS = ("command", "date", "machine", "versions", "data", "data_name", "data_sha256", "test_windows", "fps",
             "grid_file", "grid_sha256", "grid_description", "smoke", "cells", "only", "protocol", "claim_metric",
             "losses", "budget",
             "grid_wall_s", "invocation_wall_s", "trained_now", "evaluated_now")
CELL_KEYS = ("name", "config", "git", "epochs", "stopped", "history", "best_val_mae", "wall_s", "cpu_s")
SCORE_KEYS = ("windows", "mae", "geodesic", "mpjpe", "plausibility", "per_action")
DESCRIBE_KEYS = ("variant", "model", "params", "loss", "loss_spec", "optim", "seed", "epochs", "batch_size")


def check_results(results: dict) -> None:
    """ValueError naming the first missing key of a results JSON (`render`'s input):

    {"format", "version", "meta": {META_KEYS}, "claims_config": the grid's claims,
     "variants": [...], "ground_truth_plausibility": {...}, "checks": {"determinism"?, "zero_velocity"?},
     "cells": [one runner record per cell, in the grid's order: CELL_KEYS, config.cell: DESCRIBE_KEYS,
               git: {"commit", "dirty"}, and SCORE_KEYS unless the cell "failed"]}"""
    def need(obj, keys, where):
        if not isinstance(obj, dict):
            raise ValueError(f"results {where}: expected an object, got {type(obj).__name__}")
        missing = [k for k in keys if k not in obj]
        if missing:
            raise ValueError(f"results {where}: missing key(s) {', '.join(missing)}")

    need(results, RESULTS_KEYS, "root")
    if results["format"] != RESULTS_FORMAT or results["version"] not in READABLE_VERSIONS:
        raise ValueError(f"results: format {results['format']!r} version {results['version']!r}, expected "
                         f"{RESULTS_FORMAT!r} version {' or '.join(map(str, READABLE_VERSIONS))}")
    need(results["meta"], META_KEYS, "meta")
    if not isinstance(results["cells"], list):
        raise ValueError("results cells: expected a list of cell records in the grid's order")
    for i, cell in enumerate(results["cells"]):
        need(cell, CELL_KEYS, f"cells[{i}]")
        need(cell["config"], ("cell",), f"cells[{i}].config")
        need(cell["config"]["cell"], DESCRIBE_KEYS, f"cells[{i}].config.cell")
        need(cell["git"], ("commit", "dirty"), f"cells[{i}].git")
        if not cell.get("failed"):
            need(cell, SCORE_KEYS, f"cells[{i}]")


def render(results: dict) -> str:
    """The Markdown report of a results JSON; deterministic (see the module's docstring).

    Everything is computed from `results` alone: the claims and tables from its cells, the
    header from its meta. Its dicts are put in sorted key order first, as they are in the file."""
    check_results(results)
    results = json.loads(json.dumps(results, sort_keys=True))
    meta = results["meta"]
    agg = aggregate_results(results)
    horizons = agg["horizons"]
    out = [f"{REPORT_TITLE}{meta['data_name']}", ""]
    if meta.get("smoke"):
        out += ["> **Smoke grid**: a tiny budget to check the harness. These numbers are not results.", ""]
    out += _header(meta, results, agg)
    if agg["failed"]:
        out += [f"**Failed cells** (no finite validation loss; left out of every table): "
                f"{', '.join(agg['failed'])}", ""]
    if not agg["groups"]:
        return "\n".join(out) + "\n"
    out += _claims_section(agg, results["version"])
    out += _learned_section(agg)
    out += _mae_section(agg, horizons)
    out += _per_action_section(agg, horizons)
    out += _plausibility_section(agg, results)
    out += _paired_section(agg, horizons)
    out += _checks_section(results)
    out += _timing_section(results)
    return "\n".join(out) + "\n"


def _git_text(cells: Sequence[dict]) -> str:
    """The commits that trained the cells, and how many had uncommitted changes."""
    commits: dict[str, list[dict]] = {}
    for cell in cells:
        commits.setdefault(cell["git"]["commit"] or "unknown", []).append(cell)
    parts = []
    for commit, members in commits.items():
        dirty = sum(1 for c in members if c["git"]["dirty"])
        parts.append(f"{commit[:12]} ({_count(len(members), 'cell')}"
                     + (f", {dirty} with uncommitted changes" if dirty else "") + ")")
    return ", ".join(parts)


def _header(meta: dict, results: dict, agg: dict) -> list[str]:
    v = meta["versions"]
    m = meta["machine"]
    b = meta["budget"]
    return [
        f"- command: `{meta['command']}`",
        f"- date: {meta['date']}",
        f"- machine: {m['cpu']}, {m['cores']} cores, torch threads {m['torch_threads']}, device {m['device']}",
        f"- versions: python {v['python']}, torch {v['torch']}, numpy {v['numpy']}, scipy {v['scipy']}, "
        f"motionpred {v['motionpred']}; trained at git {_git_text(results['cells'])}",
        f"- data: `{meta['data']}` ({meta['data_name']}), test split {meta['test_windows']} windows; "
        f"claims and tables use {agg['metric']['name']} ({agg['metric']['short']}), at "
        f"{', '.join(_at(agg['metric'], h) for h in agg['horizons'])}; {meta['fps']:g} fps",
        f"- grid: `{meta['grid_file']}` (sha256 {meta['grid_sha256'][:12]}), {meta['cells']} cells: "
        f"{meta['grid_description']}",
        f"- budget: {b['epochs']} epoch(s) per run ({b['base_epochs']} in the grid × scale {b['scale']:g}), "
        f"training windows every {b['train_stride']} frames ({b['train_windows']} windows per epoch)"
        + _bf16_text(b, results["cells"]) + "; "
        f"best.pt (best validation MAE at the last horizon{VALIDATION_AVERAGE[results['version']]}) is evaluated "
        f"on the test split"
        + ("" if agg.get("zero_velocity_val") is None else
           f"; zero-velocity's validation MAE: " + ", ".join(
               f"{_num(v)} at frame {h}" for h, v in sorted(agg["zero_velocity_val"].items(), key=lambda x: int(x[0])))),
        "- losses: " + ", ".join(f"{loss['name']} = `{loss['spec']}`" for loss in meta["losses"])
        + " (weights as in `motionpred train --loss`; the paper's factor f is the weight f², see the README)",
        f"- wall time: {meta['grid_wall_s'] / 60:.1f} min of training and evaluation over all cells "
        f"(this invocation: {meta['invocation_wall_s'] / 60:.1f} min, {meta['trained_now']} cell(s) trained or "
        f"resumed now, {meta['evaluated_now']} evaluated now)",
        "",
    ]


def _bf16_text(budget: dict, cells: list[dict]) -> str:
    """What budget.bf16 did: train autocasts only where the CPU has bf16 matrix products, and
    records each epoch's precision (cells trained before it did record none)."""
    if not budget.get("bf16"):
        return ""
    text = (", bfloat16 autocast in training and validation (weights, optimizer and losses float32; the test "
            "split scored in float32)")
    trained = [c for c in cells if c.get("history")]
    fp32 = sum(1 for c in trained if any(r.get("precision") == "float32" for r in c["history"]))
    if fp32:
        text += (f" where the CPU has bf16 matrix products: {fp32} of the {_count(len(trained), 'trained cell')} "
                 "ran in float32, on a CPU without them")
    return text


def _setting(c: dict) -> str:
    return "" if c.get("setting") is None else f"{c['setting']}: "


def _claims_section(agg: dict, version: int) -> list[str]:
    named = any(c.get("setting") is not None for c in agg["claims"])
    head = (["setting"] if named else []) + ["#", "claim", "verdict", "evidence"]
    rows = [([c["setting"]] if named else []) + [c["number"], c["title"], f"**{c['verdict']}**", c["summary"]]
            for c in agg["claims"]]
    out = ["## The paper's claims, checked", "", f"Verdict rules (fixed before the cells ran): {verdict_rules(version)}", "",
           markdown_table(head, rows), ""]
    n_values = sorted({n for c in agg["claims"] for l in c["lines"]
                       for n in (l["n"] if isinstance(l["n"], list) else [l["n"]])})
    if n_values:
        wide = ", ".join(f"n = {n}: t = {stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1):.2f}" for n in n_values if n > 1)
        out += [f"Intervals are 95 % Student t intervals over seeds; with so few seeds they are wide "
                f"(half-width = t × std / √n, {wide}). An effect is called significant only when its whole "
                f"interval excludes zero.", ""]
    for c in agg["claims"]:
        if not c["lines"]:
            continue
        out += [f"**{_setting(c)}claim {c['number']}** ({c['title']}). Rule: {c['rule']}.", "",
                markdown_table(["subject", "horizon", "n", "effect in the claim's favour", "95 % CI", "verdict", "note"],
                         [[l["subject"], l["horizon"] or "–", l["n"] if not isinstance(l["n"], list) else
                           " vs ".join(map(str, l["n"])), _pct(l["effect"]), _ci(l), l["verdict"], l["note"]]
                          for l in c["lines"]]), ""]
    return out


def _learned_section(agg: dict) -> list[str]:
    """Which claims got no verdict, and why (the runs that did not beat zero-velocity)."""
    withheld = [c for c in agg["claims"] if c["verdict"] == NO_VERDICT]
    if not withheld:
        return []
    out = ["## Claims without a verdict", ""]
    for c in withheld:
        out.append(f"- {_setting(c)}claim {c['number']} ({c['title']}): {'; '.join(c['not_learned'])}; "
                   f"measured verdict, not given: {c['measured_verdict']}.")
    return out + [""]


def _mae_section(agg: dict, horizons: Sequence[str]) -> list[str]:
    groups_ = agg["groups"]
    best = {h: min(g["mae"][h]["mean"] for g in groups_) for h in horizons}
    rows = [_label(g) + [g["n"]] + [_ms(g["mae"][h], g["mae"][h]["mean"] == best[h]) for h in horizons]
            for g in groups_]
    short = agg["metric"]["short"]
    return [f"## Test {short} (mean ± std over seeds)", "",
            "As the paper's Tables 1 and 2. Lowest mean per column in bold.", "",
            markdown_table(["model", "loss", "optimizer", "n"] + [f"{short}@{h}" for h in horizons], rows), ""]


def _per_action_section(agg: dict, horizons: Sequence[str]) -> list[str]:
    h = horizons[-1]
    actions = list(agg["groups"][0]["per_action"])
    rows = [_label(g) + [_num(g["per_action"][a][h]["mean"]) if a in g["per_action"] else "–" for a in actions]
            for g in agg["groups"]]
    windows = agg["groups"][0]["action_windows"]
    return [f"## Test {agg['metric']['short']}@{h} per action (mean over seeds)", "", "Test windows per action in brackets.", "",
            markdown_table(["model", "loss", "optimizer"] + [f"{a} ({windows[a]})" for a in actions], rows), ""]


def _plausibility_section(agg: dict, results: dict) -> list[str]:
    gt = results.get("ground_truth_plausibility")
    rows = []
    if gt:
        rows.append(["ground truth", "", "", f"{gt['velocity']:.4f}", f"{gt['acceleration']:.4f}", f"{gt['jump']:.4f}"])
    for g in agg["groups"]:
        p = g["plausibility"]
        rows.append(_label(g) + [f"{p['velocity']['mean']:.4f}", f"{p['acceleration']['mean']:.4f}",
                                 f"{p['jump']['mean']:.4f}"])
    return ["## Kinematic plausibility (test split, mean over seeds)", "",
            "Share of predicted velocities and accelerations (axis-angle differences, including the step "
            "from the last observed frame) outside the training split's 1st–99th percentiles, per joint and "
            "axis; jump: mean angle (rad) between the last observed and the first predicted frame.", "",
            markdown_table(["model", "loss", "optimizer", "velocity outside", "acceleration outside", "first-frame jump"],
                     rows), ""]


def _paired_section(agg: dict, horizons: Sequence[str]) -> list[str]:
    rows = []
    for p in agg["paired"]:
        cells = []
        for h in horizons:
            d = p["horizons"][h]
            cells.append(f"{d['mean']:+.3f} {_ci(d, pct=False)} ({_pct(d['rel'])})")
        rows.append([p["variant"], f"{p['loss']} − {p['base']}", p["optim"], p["n"]] + cells)
    if not rows:
        return []
    bases = list(dict.fromkeys(p["base"] for p in agg["paired"]))
    return ["## Paired comparison of each loss against " + " / ".join(bases), "",
            "Same model, optimizer and seeds; mean difference of test MAE (negative: the loss helps), "
            "its 95 % t interval, and the mean relative change.", "",
            markdown_table(["model", "loss", "optimizer", "n"] + [f"Δ MAE@{h}" for h in horizons], rows), ""]


def _checks_section(results: dict) -> list[str]:
    out = ["## Checks", ""]
    det = results["checks"].get("determinism")
    if det:
        state = "passed" if det["passed"] else "FAILED"
        out.append(f"- determinism: {state}. `{det['cell']}` trained again in `{det['folder']}` with the same seed; "
                   f"largest difference of its test MAE (overall and per action) from the stored run: "
                   f"{det['max_abs_diff']:.3g} (tolerance {det['tolerance']:g}).")
    zv = results["checks"].get("zero_velocity")
    if zv:
        state = "passed" if zv["passed"] else "FAILED"
        out.append(f"- zero-velocity: {state}. `{zv['command']}` gives MAE "
                   f"{', '.join(_num(zv['cli_mae'][h]) for h in sorted(zv['cli_mae'], key=int))}; "
                   f"largest difference from the "
                   f"zero_velocity row: {zv['max_abs_diff']:.3g}.")
    return out + [""]


def _timing_section(results: dict) -> list[str]:
    variants = {v["name"]: v for v in results["variants"]}
    by_run: dict[tuple[str, str], list[dict]] = {}
    for cell in results["cells"]:
        c = cell["config"]["cell"]
        by_run.setdefault((c["variant"], c["optim"]["name"]), []).append(cell)
    rows = []
    for (name, _), members in by_run.items():
        c = members[0]["config"]["cell"]
        trained = c["seed"] is not None
        rows.append([name, c["model"], ", ".join(f"{k}={val}" for k, val in c["params"].items()) or "defaults",
                     c["batch_size"] if trained else "–", _optim_text(c["optim"]) if trained else "–",
                     c["epochs"] if trained else "–", len(members),
                     f"{np.mean([m['wall_s'] for m in members]):.1f}", _cpu([m.get("cpu_s") for m in members]),
                     f"{sum(m['wall_s'] for m in members):.0f}"])
    rows.sort(key=lambda r: list(variants).index(r[0]) if r[0] in variants else len(variants))
    cell_rows = [[c["name"], c["epochs"], c.get("stopped", "–"), f"{c['wall_s']:.1f}", _cpu([c.get("cpu_s")])]
                 for c in results["cells"]]
    return ["## Grid and time per cell", "",
            "Wall seconds are training (over every call that trained the cell) and the test evaluation; CPU "
            "seconds, summed over threads, are the process's that finished the training and evaluated it.", "",
            markdown_table(["variant", "model", "params", "batch", "optimizer", "epochs", "cells", "mean wall s per cell",
                      "mean CPU s per cell", "total wall s"], rows),
            "", "<details><summary>every cell</summary>", "",
            markdown_table(["cell", "epochs", "stopped", "wall s", "CPU s"], cell_rows), "", "</details>", ""]


def _cpu(values: list) -> str:
    values = [v for v in values if v is not None]
    return f"{np.mean(values):.1f}" if values else "–"


def _optim_text(optim: dict | None) -> str:
    if not optim:
        return "–"
    return " ".join([str(optim.get("name", "?"))] + [f"{k}={v}" for k, v in optim.items() if k != "name"])

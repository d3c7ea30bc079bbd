"""Figures: training curves, error against horizon, a joint's kinematics, and sweep results.

Each `plot_*` function draws one figure and writes it atomically as PNG or SVG (by the suffix of
`out`). matplotlib is imported inside the functions and used without pyplot (a Figure on its own
Agg canvas), so importing this module does nothing and no global backend is changed.

- `plot_curves`: training and validation loss per epoch (or per minute) of several runs, and their
  validation MAE at the last horizon (the paper's Fig. 4 compares two optimizers this way).
- `plot_horizon`: MAE against prediction horizon, in frames and milliseconds, for several models.
- `plot_joint`: one joint axis of one clip over time: angle, velocity, acceleration, with the
  training mean +- k std band and the percentile bounds of the outlier loss, marking the frames a
  kinematic loss penalises (the paper's Fig. 2).
- `plot_sweep`: a metric against each swept hyper-parameter (the paper's Fig. 5).
"""

from __future__ import annotations

import contextlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import torch

from motionpred import kinematics, losses
from motionpred._io import atomic_path
from motionpred.dataset import PreparedData
from motionpred.errors import MotionFileError, MotionpredError

FIGURE_SUFFIXES = (".png", ".svg")
PNG_DPI = 150
AXES = ("x", "y", "z")
QUANTITIES = ("angle", "velocity", "acceleration")
UNITS = {"angle": "rad", "velocity": "rad/frame", "acceleration": "rad/frame²"}
# y half-range (rad) around a value that never changes, instead of an axis of 1e-17 ticks
CONSTANT_HALF_RANGE = 0.5
# a loss curve spanning more than this ratio is drawn on a log scale
LOG_SCALE_RATIO = 20.0
BASELINE_COLOR = "#222222"
BAND_COLOR = "#4c78a8"
BOUND_COLOR = "#d62728"
PENALISED_COLOR = "#d62728"
EXCLUDED_COLOR = "#7f7f7f"
STYLE = {
    "font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "legend.fontsize": 8,
    "axes.spines.top": False, "axes.spines.right": False, "axes.grid": True,
    "grid.color": "#e6e6e6", "grid.linewidth": 0.8, "axes.axisbelow": True,
    "svg.hashsalt": "motionpred",  # stable element ids: the same figure gives the same SVG
    "svg.fonttype": "path",
}


# ----------------------------------------------------------------------------------------------
# figure plumbing

@contextlib.contextmanager
def _figure(figsize: tuple[float, float], nrows: int = 1, ncols: int = 1, **kwargs) -> Iterator[tuple]:
    """A pyplot-free Figure with the module's style; yields (fig, axes array)."""
    import matplotlib
    from cycler import cycler
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    style = dict(STYLE, **{"axes.prop_cycle": cycler(color=matplotlib.colormaps["tab10"].colors)})  # C0..C9
    with matplotlib.rc_context(style):
        fig = Figure(figsize=figsize, facecolor="white", layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(nrows, ncols, squeeze=False, **kwargs)
        yield fig, axes


def _check_out(out: str | os.PathLike) -> Path:
    out = Path(out)
    if out.suffix.lower() not in FIGURE_SUFFIXES:
        raise MotionpredError(f"{out}: cannot write {out.suffix or 'files without an extension'}; "
                              f"figures are {', '.join(FIGURE_SUFFIXES)}")
    return out


def _save(fig, out: Path) -> Path:
    fmt = out.suffix.lower().lstrip(".")
    # no date in the metadata: the same figure gives the same file
    metadata = {"Date": None} if fmt == "svg" else {"Software": None}
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format=fmt, dpi=PNG_DPI, metadata=metadata)
    return out


# ----------------------------------------------------------------------------------------------
# training curves

def read_metrics(run: str | os.PathLike) -> list[dict]:
    """The per-epoch records of a run folder's metrics.jsonl (or of that file itself)."""
    run = Path(run)
    path = run if run.is_file() else run / "metrics.jsonl"
    if not run.exists():
        raise MotionpredError(f"{run}: no such run folder")
    if not path.is_file():
        raise MotionpredError(f"{run}: no metrics.jsonl (not a training run, or no epoch has finished yet)")
    records = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as err:
            raise MotionFileError(path, f"not a JSON record ({err.msg})", line=number) from None
    if not records:
        raise MotionpredError(f"{path}: no epoch recorded yet")
    for number, rec in enumerate(records, start=1):
        if "epoch" not in rec or "train_loss" not in rec:
            raise MotionFileError(path, "a record without 'epoch' and 'train_loss'", line=number)
    return records


def plot_curves(runs: Sequence[str | os.PathLike], out: str | os.PathLike, labels: Sequence[str] | None = None,
                x: str = "epoch") -> Path:
    """Training (solid) and validation (dashed) loss of each run, and validation MAE at the last
    horizon, against epoch (x="epoch") or training minutes (x="minutes")."""
    out = _check_out(out)
    if not runs:
        raise MotionpredError("plot curves needs at least one RUN folder")
    if x not in ("epoch", "minutes"):
        raise MotionpredError(f"x must be 'epoch' or 'minutes', got {x!r}")
    labels = list(labels) if labels else [Path(r).name or str(r) for r in runs]
    if len(labels) != len(runs):
        raise MotionpredError(f"{len(labels)} labels for {len(runs)} runs")
    series = [read_metrics(r) for r in runs]
    with _figure((9.0, 3.6), 1, 2) as (fig, axes):
        ax_loss, ax_mae = axes[0]
        losses_seen = []
        mae_key = None
        any_partial = False
        for k, (records, label) in enumerate(zip(series, labels)):
            color = f"C{k % 10}"
            xs = np.array([r["epoch"] if x == "epoch" else r.get("elapsed_s", np.nan) / 60 for r in records])
            # an epoch cut short by the time budget saw fewer windows: its training loss is of
            # those batches only, so it is drawn hollow
            seen = np.array([r.get("windows", 0) for r in records])
            partial = seen < seen.max()
            any_partial = any_partial or bool(partial.any())
            train = np.array([r["train_loss"] for r in records], dtype=float)
            ax_loss.plot(xs, train, "-o", color=color, ms=3, lw=1.6, label=f"{label} train")
            _hollow(ax_loss, xs[partial], train[partial], color)
            losses_seen.append(train)
            if all("val_loss" in r for r in records):
                val = np.array([r["val_loss"] for r in records], dtype=float)
                ax_loss.plot(xs, val, "--s", color=color, ms=3, lw=1.4, label=f"{label} validation")
                losses_seen.append(val)
            if all("val_mae" in r for r in records):
                key = max(records[0]["val_mae"], key=int)  # the last horizon
                mae_key = mae_key or key
                mae = np.array([r["val_mae"][key] for r in records], dtype=float)
                ax_mae.plot(xs, mae, "-o", color=color, ms=3, lw=1.6, label=label)
                _hollow(ax_mae, xs[partial], mae[partial], color)
                best = int(np.argmin(mae))
                ax_mae.plot(xs[best], mae[best], "*", color=color, ms=10, mec="white", mew=0.6, zorder=4)
        values = np.concatenate(losses_seen)
        values = values[np.isfinite(values) & (values > 0)]
        if len(values) and values.max() / values.min() > LOG_SCALE_RATIO:
            ax_loss.set_yscale("log")
        xlabel = "epoch" if x == "epoch" else "training time (min)"
        ax_loss.set(xlabel=xlabel, ylabel="loss", title="loss: training (solid), validation (dashed)")
        ax_loss.legend(loc="best", frameon=False)
        if mae_key is None:
            ax_mae.text(0.5, 0.5, "no validation MAE recorded", ha="center", va="center",
                        transform=ax_mae.transAxes, color=EXCLUDED_COLOR)
        else:
            ax_mae.set(xlabel=xlabel, ylabel=f"validation MAE@{mae_key} (rad)",
                       title=f"validation Euler MAE at {mae_key} frames (★ best)")
            ax_mae.legend(loc="best", frameon=False)
        if any_partial:
            fig.text(0.5, 0.0, "hollow markers: an epoch cut short by the time budget (its training loss "
                     "covers the batches it ran)", ha="center", va="bottom", fontsize=7.5, color="#555555")
            fig.get_layout_engine().set(rect=(0, 0.04, 1, 0.96))
        if x == "epoch":
            from matplotlib.ticker import MaxNLocator

            for ax in (ax_loss, ax_mae):
                ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        return _save(fig, out)


def _hollow(ax, xs: np.ndarray, ys: np.ndarray, color: str) -> None:
    if len(xs):
        ax.plot(xs, ys, "o", ms=5.5, mfc="white", mec=color, mew=1.4, zorder=3)


# ----------------------------------------------------------------------------------------------
# error against horizon

def horizon_mae(predictor, data: PreparedData, split: str = "test", batch_size: int = 256) -> np.ndarray:
    """fairmotion's cumulative Euler MAE at every horizon 1..tgt_len: (T,) radians."""
    from motionpred.dataset import WindowDataset
    from motionpred.evaluate import default_joints, run_model, score

    dset = WindowDataset(data, split)
    if len(dset) == 0:
        raise MotionpredError(f"{data.root}: the {split} split has no evaluation windows")
    p = run_model(predictor, dset, batch_size)
    horizons = range(1, data.tgt_len + 1)
    mae = score(p, data, horizons, default_joints(data), mae_only=True)["mae"]
    return np.array([mae[str(h)] for h in horizons])


@dataclass
class HorizonCurve:
    label: str
    mae: np.ndarray  # (T,) cumulative MAE at horizons 1..T
    baseline: bool = False  # drawn as the reference (dashed, dark)


def plot_horizon(curves: Sequence[HorizonCurve], fps: float, out: str | os.PathLike,
                 title: str = "", marks: Sequence[int] = ()) -> Path:
    """MAE against horizon: frames below, milliseconds above; `marks` are the reported horizons.

    With a baseline curve, a second panel shows each model's change against it (%), where
    differences too small to see on the first are plain."""
    out = _check_out(out)
    if not curves:
        raise MotionpredError("plot horizon needs at least one curve")
    baseline = next((c for c in curves if c.baseline), None)
    models = [c for c in curves if not c.baseline]
    relative = baseline is not None and bool(models)
    longest = max(len(c.mae) for c in curves)
    with _figure((10.0 if relative else 6.4, 4.0), 1, 2 if relative else 1) as (fig, axes):
        ax = axes[0, 0]
        colors = {id(c): f"C{k % 10}" for k, c in enumerate(models)}
        for c in curves:
            frames = np.arange(1, len(c.mae) + 1)
            style = {"ls": "--", "color": BASELINE_COLOR, "lw": 1.6} if c.baseline else \
                {"ls": "-", "color": colors[id(c)], "lw": 1.8}
            ax.plot(frames, c.mae, label=c.label, **style)
            at = [h for h in marks if 1 <= h <= len(c.mae)]
            ax.plot(at, c.mae[np.array(at, dtype=int) - 1], "o", ms=3.5, color=style["color"])
        ax.set(ylabel="Euler MAE (rad, cumulative over frames)")
        ax.set_ylim(bottom=0)
        ax.legend(loc="upper left", frameon=False)
        if relative:
            rel = axes[0, 1]
            rel.axhline(0.0, ls="--", color=BASELINE_COLOR, lw=1.2, label=baseline.label)
            for c in models:
                n = min(len(c.mae), len(baseline.mae))
                change = 100.0 * (c.mae[:n] / baseline.mae[:n] - 1.0)
                rel.plot(np.arange(1, n + 1), change, color=colors[id(c)], lw=1.8, label=c.label)
                at = [h for h in marks if 1 <= h <= n]
                rel.plot(at, change[np.array(at, dtype=int) - 1], "o", ms=3.5, color=colors[id(c)])
            rel.set(ylabel=f"change against {baseline.label} (%)")
            rel.legend(loc="best", frameon=False)
        for a in axes[0]:
            a.set_xlabel("horizon (frames)")
            a.set_xlim(0.5, longest + 0.5)
            if marks:
                a.set_xticks(list(marks))
            top = a.secondary_xaxis("top", functions=(lambda f: f * 1000 / fps, lambda ms: ms * fps / 1000))
            top.set_xlabel("horizon (ms)")
            if marks:
                top.set_xticks([h * 1000 / fps for h in marks])
            a.spines["top"].set_visible(True)
        if title:
            fig.suptitle(title, fontsize=10)
        return _save(fig, out)


# ----------------------------------------------------------------------------------------------
# a joint's kinematics

def find_clip(data: PreparedData, clip: str | int | None) -> int:
    """A clip's index by index, exact name ("train/walking/walking_1") or unique name suffix
    ("walking_1" when only one clip ends so); None: the first training clip."""
    names = [c["name"] for c in data.clips]
    if clip is None:
        return next(i for i, c in enumerate(data.clips) if c["split"] == "train")
    text = str(clip)
    if text.isdigit():
        index = int(text)
        if not 0 <= index < len(names):
            raise MotionpredError(f"clip {index} out of range: {data.root} has {len(names)} clips")
        return index
    if text in names:
        return names.index(text)
    matches = [i for i, n in enumerate(names) if n.endswith("/" + text) or Path(n).name == text]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise MotionpredError(f"clip {text!r} is ambiguous in {data.root}: "
                              f"{', '.join(names[i] for i in matches)}")
    shown = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")
    raise MotionpredError(f"no clip {text!r} in {data.root}; clips are named like {shown}")


def parse_frames(text: str | None, num_frames: int) -> slice:
    """"A:B" (either side may be empty) -> a slice of a clip's frames."""
    if not text:
        return slice(0, num_frames)
    first, colon, last = text.partition(":")
    try:
        a = int(first) if first.strip() else 0
        b = int(last) if last.strip() else num_frames
    except ValueError:
        raise MotionpredError(f"frames must be A:B (integers), got {text!r}") from None
    if not colon or not 0 <= a < b or a >= num_frames:
        raise MotionpredError(f"frames {text!r} do not select any of the clip's {num_frames} frames")
    return slice(a, min(b, num_frames))


def joint_series(data: PreparedData, clip: int, joint: int, axis: int, kin: str = "aa") -> dict:
    """Angle, velocity and acceleration of one joint axis over a clip, each (F,) aligned on the
    clip's frames (NaN where undefined: the first frame of velocity, the first and last of
    acceleration), with the mask of values the aa kinematics keep (|value| <= max_delta)."""
    aa = torch.as_tensor(np.array(data.clip_array(clip)), dtype=torch.float64)  # (F, J, 3)
    frames = aa.shape[0]
    if frames < 3:
        raise MotionpredError(f"clip {data.clips[clip]['name']} has {frames} frames; at least 3 are needed")
    max_delta = float(data.meta["kinematics"]["max_delta"])
    vel, vmask, acc, amask = kinematics.velocity_and_acceleration(aa, kin, max_delta)
    out = {"angle": aa[:, joint, axis].numpy(), "mask": {"angle": np.ones(frames, dtype=bool)}}
    # velocity t -> t+1 belongs to frame t+1; the second difference over t..t+2 to frame t+1
    for name, values, mask, first in (("velocity", vel, vmask, 1), ("acceleration", acc, amask, 1)):
        series = np.full(frames, np.nan)
        keep = np.zeros(frames, dtype=bool)
        series[first:first + values.shape[0]] = values[:, joint, axis].numpy()
        keep[first:first + values.shape[0]] = mask[:, joint, axis].numpy()
        out[name] = series
        out["mask"][name] = keep
    return out


def plot_joint(data: PreparedData, joint: str, axis: str, out: str | os.PathLike, clip: str | int | None = None,
               frames: str | None = None, k: float = 1.5, lo: float = 1.0, hi: float = 99.0,
               kin: str = "aa") -> Path:
    """A joint axis of a clip over time: angle, velocity and acceleration (three rows) with the
    training split's mean +- k std (shaded) and lo/hi percentiles (dashed, velocity and
    acceleration: the outlier loss's bounds), the values outside the percentiles marked (the
    frames the outlier loss penalises) and the count beyond the band (what deviation:k penalises).

    axis is the axis-angle component for the angle; for the velocity and acceleration it is that
    component of the axis-angle differences (kin="aa") or of the angular velocity in the joint's
    moving frame (kin="rot"), as the losses compute them."""
    out = _check_out(out)
    if axis not in AXES:
        raise MotionpredError(f"axis must be one of {', '.join(AXES)}, got {axis!r}")
    if kin not in kinematics.KINEMATICS:
        raise MotionpredError(f"kin must be one of {', '.join(kinematics.KINEMATICS)}, got {kin!r}")
    if k < 0:
        raise MotionpredError(f"k must be >= 0, got {k}")
    j = data.skeleton.index(joint)  # raises, listing the joints, for an unknown name
    c = AXES.index(axis)
    index = find_clip(data, clip)
    info = data.clips[index]
    series = joint_series(data, index, j, c, kin)
    sel = parse_frames(frames, info["frames"])
    t = np.arange(info["frames"])[sel] / data.fps  # (F',) seconds from the clip's start
    term = losses.TermConfig(kin=kin, lo=lo, hi=hi)
    dim = j * 3 + c
    constant = dim in data.meta["normalization"]["constant_dims"]
    with _figure((8.0, 6.6), 3, 1, sharex=True) as (fig, axes):
        for row, quantity in enumerate(QUANTITIES):
            ax = axes[row, 0]
            values = series[quantity][sel]
            keep = series["mask"][quantity][sel]
            if quantity == "angle":
                mean = float(data.mean[dim])
                std = 0.0 if constant else float(data.std[dim])
                lo_b = hi_b = None
            else:
                stats = data.kinematic_stats(kin, quantity)
                mean, std = float(stats["mean"][j, c]), float(stats["std"][j, c])
                lo_t, hi_t = losses.term_bounds(data.meta["kinematics"], term, quantity)
                lo_b, hi_b = float(lo_t[j, c]), float(hi_t[j, c])
            ax.plot(t, values, color="#333333", lw=1.1, label="signal")
            ax.axhline(mean, color=BAND_COLOR, lw=1.0, label="training mean")
            ax.axhspan(mean - k * std, mean + k * std, color=BAND_COLOR, alpha=0.15, lw=0,
                       label=f"mean ± {k:g}·std")
            counted = keep & np.isfinite(values)
            beyond_band = counted & (np.abs(values - mean) > k * std) if std > 0 else np.zeros_like(counted)
            notes = [f"beyond ±{k:g}·std: {_frames(int(beyond_band.sum()))}"]
            if lo_b is not None:
                ax.axhline(lo_b, color=BOUND_COLOR, lw=1.0, ls="--", label=f"percentiles {lo:g} / {hi:g}")
                ax.axhline(hi_b, color=BOUND_COLOR, lw=1.0, ls="--")
                # the view follows the signal and the bounds, not a rare spike; markers beyond it
                # sit on its edge
                ylim = _fit_ylim(ax, values[counted], [lo_b, hi_b, mean - k * std, mean + k * std])
                outside = counted & ((values < lo_b) | (values > hi_b))
                ax.plot(t[outside], np.clip(values[outside], *ylim), "o", ms=3.2, color=PENALISED_COLOR,
                        mec="none", label="penalised by the outlier loss")
                notes.insert(0, f"outside the percentiles: {_frames(int(outside.sum()))}")
                excluded = ~keep & np.isfinite(values)
                if excluded.any():
                    ax.plot(t[excluded], np.clip(values[excluded], *ylim), "x", ms=4, color=EXCLUDED_COLOR,
                            label=f"|value| > {data.meta['kinematics']['max_delta']:g} (a wrap: left out)")
                    notes.append(f"left out as wraps: {_frames(int(excluded.sum()))}")
            if std == 0:
                notes = ["constant in the training split"]
                shown = values[counted]
                if not len(shown) or np.ptp(shown) == 0:
                    ax.set_ylim(mean - CONSTANT_HALF_RANGE, mean + CONSTANT_HALF_RANGE)
            ax.set_ylabel(f"{quantity} ({UNITS[quantity]})")
            ax.text(0.995, 0.97, "   ".join(notes), transform=ax.transAxes, ha="right", va="top",
                    fontsize=7.5, color="#444444", bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1.5})
        # one legend for the three rows, from the row that has every kind of mark
        labels: dict = {}
        for ax in axes[:, 0]:
            for h, label in zip(*ax.get_legend_handles_labels()):
                labels.setdefault(label, h)
        fig.legend(list(labels.values()), [_legend_label(name) for name in labels], loc="outside lower center",
                   ncol=min(len(labels), 4), frameon=False)
        axes[-1, 0].set_xlabel("time (s)")
        axes[-1, 0].set_xlim(t[0], t[-1])
        kin_name = "axis-angle differences" if kin == "aa" else "relative rotations"
        fig.suptitle(f"{joint} {axis} — {info['name']} ({info['split']}, {data.fps:g} fps; "
                     f"kinematics: {kin_name})", fontsize=10)
        return _save(fig, out)


def _frames(count: int) -> str:
    return f"{count} frame" if count == 1 else f"{count} frames"


def _legend_label(name: str) -> str:
    return "the clip's angle, velocity, acceleration" if name == "signal" else name


def _fit_ylim(ax, values: np.ndarray, levels: Sequence[float]) -> tuple[float, float]:
    """Set y limits covering the counted values' 0.5-99.5 % range and the reference levels."""
    finite = values[np.isfinite(values)]
    points = list(levels)
    if len(finite):
        points += list(np.percentile(finite, [0.5, 99.5]))
    low, high = min(points), max(points)
    pad = 0.12 * (high - low or 1.0)
    limits = (low - pad, high + 2.2 * pad)  # room at the top for the notes
    ax.set_ylim(*limits)
    return limits


# ----------------------------------------------------------------------------------------------
# sweeps

def plot_sweep(keys: Sequence[str], rows: Sequence[dict], out: str | os.PathLike, metric: str = "val_mae",
               horizon: str | None = None, baseline: float | None = None, title: str = "") -> Path:
    """The metric against each swept key: one panel per key, one dot per combination, a line
    through the best (lowest) combination at each value and a dashed zero-velocity level.

    rows: {"values": {key: value}, metric: {horizon: float}} per finished combination."""
    out = _check_out(out)
    rows = [r for r in rows if metric in r and r[metric]]
    if not keys or not rows:
        raise MotionpredError("plot sweep: no finished combination to plot")
    horizon = horizon or max(rows[0][metric], key=int)
    with _figure((max(3.2 * len(keys), 4.2), 3.5), 1, len(keys), sharey=True) as (fig, axes):
        for n, key in enumerate(keys):
            ax = axes[0, n]
            values = list(dict.fromkeys(_value_order([r["values"][key] for r in rows])))
            xs_all, ys_all = [], []
            best = []
            for i, v in enumerate(values):
                ys = [r[metric][horizon] for r in rows if r["values"][key] == v]
                rng = np.random.default_rng(i)  # a little spread so equal values do not hide each other
                xs_all += list(i + rng.uniform(-0.06, 0.06, len(ys)))
                ys_all += ys
                best.append(min(ys))
            ax.plot(xs_all, ys_all, "o", ms=4, color="#9ecae1", mec="#3182bd", mew=0.5,
                    label="each combination")
            ax.plot(range(len(values)), best, "-o", color="#08519c", lw=1.8, ms=5, label="best at this value")
            if baseline is not None:
                ax.axhline(baseline, color=BASELINE_COLOR, ls="--", lw=1.2, label="zero-velocity")
            ax.set_xticks(range(len(values)), [_fmt_value(v) for v in values])
            ax.set_xlim(-0.5, len(values) - 0.5)
            ax.set_xlabel(key)
            if n == 0:
                split = "validation" if metric.startswith("val") else "test"
                ax.set_ylabel(f"{split} MAE@{horizon} (rad)")
        handles, labels = axes[0, -1].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), frameon=False)
        fig.suptitle(title or f"sweep: {len(rows)} combinations", fontsize=10)
        return _save(fig, out)


def _value_order(values: list) -> list:
    """Numbers ascending, anything else in first-seen order."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return sorted(values)
    return values


def _fmt_value(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)

"""The `motionpred` command line: the only module that reads argv, prints and sets up logging.

User errors (bad files, bad arguments) print one line to stderr and exit 2, without a traceback.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path
from typing import Callable, Sequence

from motionpred.errors import MotionpredError
from motionpred.tables import format_table

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130
_SWEEP_HEARTBEAT_S = 10  # runner.HEARTBEAT_S, for the help text without importing torch


# ----------------------------------------------------------------------------------------------
# subcommands

def cmd_download(args: argparse.Namespace) -> int:
    from motionpred import download

    if args.verify_only:
        problems = download.verify(args.name, args.root)
        if problems:
            for p in problems:
                print(p, file=sys.stderr)
            raise MotionpredError(f"{len(problems)} file(s) missing or corrupt in "
                                  f"{download.dataset_dir(args.name, args.root)}")
        print(f"{download.dataset_dir(args.name, args.root)}: all files present and valid")
        return 0
    folder = download.download(args.name, root=args.root, base_url=args.url, progress=not args.quiet)
    print(folder)
    return 0


# prepare's flags that fill PrepareConfig fields of the same name (their defaults are the config's)
PREPARE_FIELDS = ("fps", "src_len", "tgt_len", "max_jump", "format", "split", "split_lists", "val_fraction",
                  "test_fraction", "eval_windowing", "eval_window", "eval_stride")
# what a named protocol leaves to the user
PROTOCOL_PREPARE_FIELDS = ("src_len", "tgt_len")


def _prepare_config(args: argparse.Namespace):
    from motionpred.dataset import PrepareConfig

    given = {name: getattr(args, name) for name in PREPARE_FIELDS if getattr(args, name) is not None}
    if args.keep_rest_frame:
        given["drop_rest_frame"] = False
    return PrepareConfig(**given, strict=args.strict)


def cmd_prepare(args: argparse.Namespace) -> int:
    from motionpred.dataset import prepare, prepare_protocol

    if args.protocol:
        fixed = [f"--{name.replace('_', '-')}" for name in PREPARE_FIELDS
                 if name not in PROTOCOL_PREPARE_FIELDS and getattr(args, name) is not None]
        if args.keep_rest_frame:  # the published protocols keep every frame as their reference codes do
            fixed.append("--keep-rest-frame")
        if fixed:
            raise MotionpredError(f"{', '.join(fixed)}: the {args.protocol} protocol fixes "
                                  f"{'it' if len(fixed) == 1 else 'them'}; only --src-len and --tgt-len may be given "
                                  "with --protocol")
        chosen = {"validation": args.validation} if args.validation else {}
        summary = prepare_protocol(args.sources, args.out, args.protocol, args.src_len, args.tgt_len,
                                   strict=args.strict, progress=not args.quiet, overwrite=args.overwrite, **chosen)
        _print_summary(summary.rows)
        _print_protocol_folder(summary.out)
    else:
        if args.validation:
            raise MotionpredError("--validation: only with --protocol (without one, --split chooses the "
                                  "validation files)")
        cfg = _prepare_config(args)
        summary = prepare(args.sources, args.out, cfg, progress=not args.quiet, overwrite=args.overwrite)
        _print_summary(summary.rows)
        print(f"\ntraining windows dropped by the {cfg.max_jump:g} rad jump filter: {summary.dropped_windows}")
    _print_skipped(summary.skipped)
    print(f"prepared: {summary.out}")
    return 0


def _print_protocol_folder(out) -> None:
    """What a protocol folder holds beyond the split table: test windows per rule, what is missing."""
    from motionpred.dataset import PreparedData

    meta = PreparedData(out).protocol
    rules = ", ".join(f"{rule} {len(w)}" for rule, w in meta["windows"].items())
    print(f"\n{meta['name']}: {meta['src_len']} -> {meta['tgt_len']} frames; test windows per rule: {rules}")
    print(f"validation: {meta['validation']}")
    for split, actions in meta.get("missing", {}).items():
        if actions:
            print(f"missing: no {split} file of {', '.join(actions)}")


def _print_summary(rows: list[dict]) -> None:
    """Rows per split and action, each split followed by its total."""
    out: list[dict] = []
    for split in dict.fromkeys(r["split"] for r in rows):
        group = [r for r in rows if r["split"] == split]
        out.extend(group)
        out.append({"split": split, "action": "(all)",
                    **{k: sum(r[k] for r in group) for k in ("clips", "frames", "windows")}})
    print(format_table(out, ["split", "action", "clips", "frames", "windows"]))


def _print_skipped(skipped: list[dict]) -> None:
    if skipped:
        print(f"\nskipped {len(skipped)} file(s):")
        for s in skipped:
            print(f"  {s['path']}: {s['reason']}")


def cmd_info(args: argparse.Namespace) -> int:
    from motionpred.dataset import PreparedData

    data = PreparedData(args.dir)
    meta = data.meta
    ev = meta["eval_windowing"]
    skel = data.skeleton
    print(f"prepared folder: {data.root}")
    print(f"fps: {data.fps:g}   src_len: {data.src_len}   tgt_len: {data.tgt_len}   "
          f"evaluation windows: {ev['window']} frames every {ev['stride']} ({ev['name']})")
    print(f"joints: {len(skel)} ({', '.join(skel.names[:6])}{', ...' if len(skel) > 6 else ''})   "
          f"units: {skel.units or 'unknown'}   root translation: {'yes' if meta['has_translation'] else 'no'}")
    tw = meta["train_windows"]
    if data.protocol:
        print(f"training windows (stride 1): {tw['stride1_kept']} (the {data.protocol['name']} protocol drops none)")
    else:
        print(f"training windows (stride 1): {tw['stride1_kept']} kept, {tw['dropped_jump']} dropped by the "
              f"{meta['max_jump']} rad jump filter")
    print()
    _print_summary(data.summary_rows())
    if data.protocol:
        _print_protocol_folder(data.root)
    _print_skipped(meta["provenance"]["skipped"])
    return 0


def _check_positive(flag: str, value: float | None) -> None:
    """A float option, when given, is finite and > 0 (argparse's float() takes nan and inf)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise MotionpredError(f"{flag}: expected a finite number > 0, got {value!r}")


def _check_at_least(flag: str, value: int | None, lowest: int) -> None:
    if value is not None and value < lowest:
        raise MotionpredError(f"{flag}: expected an integer >= {lowest}, got {value}")


def cmd_convert(args: argparse.Namespace) -> int:
    from motionpred import formats

    _check_positive("--fps", args.fps)
    motion = formats.load(args.input, format=args.format)
    if args.fps is not None:
        motion = motion.resample(args.fps)
    formats.save(motion, args.out)
    print(f"{args.out}: {motion.num_frames} frames, {motion.num_joints} joints, {motion.fps:g} fps")
    return 0


# The options of `train` and `sweep` that set a config value: (flag, argparse dest, config key).
TRAIN_FLAGS = (("--data", "data", "data.path"), ("--model", "model", "model.name"), ("--loss", "loss", "loss"),
               ("--epochs", "epochs", "train.epochs"), ("--max-minutes", "max_minutes", "train.max_minutes"),
               ("--batch-size", "batch_size", "train.batch_size"), ("--lr", "lr", "optim.lr"),
               ("--optimizer", "optimizer", "optim.name"), ("--seed", "seed", "train.seed"),
               ("--device", "device", "train.device"), ("--representation", "representation", "data.representation"),
               ("--bf16", "bf16", "train.bf16"))
# What a resumed run may change: its budget. Everything else is the checkpoint's.
RESUME_FLAGS = ("--epochs", "--max-minutes")


def _train_flags(args: argparse.Namespace) -> dict:
    """{config key: (flag, value)} for the config flags given on the command line."""
    from dataclasses import asdict

    from motionpred import losses

    flags = {}
    for flag, dest, key in TRAIN_FLAGS:
        value = getattr(args, dest)
        if value is None or value is False:  # not given (--bf16 is a switch)
            continue
        if dest == "loss":
            try:
                value = asdict(losses.parse_loss(value))
            except MotionpredError as err:
                raise MotionpredError(f"--loss: {err}") from None
        flags[key] = (flag, value)
    return flags


def _train_config(args: argparse.Namespace, validate: bool = True):
    from motionpred.config import load_config

    # explicit flags win over the config file; --set wins over both; checked once, when built
    # (a sweep's base is checked combined with each combination of its grid instead)
    return load_config(args.config, args.set or [], flags=_train_flags(args), validate=validate)


def cmd_train(args: argparse.Namespace) -> int:
    from motionpred.train import check_resumable, train

    if args.resume:
        from motionpred.checkpoint import load_checkpoint
        from motionpred.config import load_config

        given = [flag for flag, dest, _ in TRAIN_FLAGS if flag not in RESUME_FLAGS
                 and getattr(args, dest) is not None and getattr(args, dest) is not False]
        given += [flag for flag, value in (("--out", args.out), ("--config", args.config), ("--set", args.set))
                  if value]
        if given:
            raise MotionpredError(f"--resume: a resumed run keeps its configuration; only "
                                  f"{' and '.join(RESUME_FLAGS)} may be given with it, got {', '.join(given)}")
        flags = {key: value for key, value in _train_flags(args).items() if value[0] in RESUME_FLAGS}
        check_resumable(args.resume)  # in use, or stopped before a checkpoint: say so, not "not found"
        cfg = load_config(base=load_checkpoint(Path(args.resume) / "last.pt")["config"], flags=flags)
        result = train(cfg, args.resume, resume=True, progress=not args.quiet)
    else:
        if not args.out:
            raise MotionpredError("train needs --out RUN (or --resume RUN)")
        result = train(_train_config(args), args.out, progress=not args.quiet)
    from motionpred.distributed import world_from_env

    if not world_from_env().main:  # under torchrun rank 0 reports for the whole run
        return 1 if result.stopped == "nan" else 0
    best = result.best_mae
    print(f"run: {result.run}   epochs: {result.epochs}   stopped: {result.stopped}   "
          f"last epoch: {result.windows_per_s:.0f} windows/s")
    over = f" (mean over {len(result.actions)} actions)" if result.actions else ""
    title = f"best validation {result.metric}{over}:"
    if best:
        print(f"{title} " + "  ".join(f"@{h}: {v:.4f}" for h, v in best.items()))
    else:
        print("no validation windows: best.pt followed the training loss; score last.pt, the end of the schedule")
    if best and result.baseline_mae:
        print(f"{'zero-velocity:':<{len(title)}} " + "  ".join(f"@{h}: {v:.4f}" for h, v in result.baseline_mae.items()))
        key = result.score_key or max(best, key=int)
        if best[key] >= result.baseline_mae[key]:
            logging.getLogger("motionpred.train").warning(
                "the model is no better than repeating the last observed frame (validation %s@%s %.4f against "
                "zero-velocity's %.4f); try more epochs or a lower --lr, and for st_attention "
                "--set model.residual=true (offsets from the last observed frame)", result.metric, key, best[key],
                result.baseline_mae[key])
    return 1 if result.stopped == "nan" else 0


def _report_rows(reports: list[dict], key: str = "mae") -> list[dict]:
    rows = []
    for rep in reports:
        row = {"model": rep["model"]}
        row.update({f"{key}@{h}": v for h, v in rep[key].items()})
        rows.append(row)
    return rows


def print_report(reports: list[dict]) -> None:
    """The test table: MAE per horizon, then the other metrics and plausibility, then per action."""
    horizons = list(reports[0]["mae"])
    cols = ["model"] + [f"mae@{h}" for h in horizons]
    print(f"Euler-angle MAE (fairmotion's metric, radians, cumulative over frames), {reports[0]['split']} split, "
          f"{reports[0]['windows']} windows:")
    print(format_table(_report_rows(reports), cols))
    print("\nmean joint angle error at the frame (rad) and MPJPE at the frame "
          f"({reports[0].get('mpjpe_units', '')}):")
    rows = []
    for rep in reports:
        row = {"model": rep["model"]}
        row.update({f"geo@{h}": v for h, v in rep["geodesic"].items()})
        row.update({f"mpjpe@{h}": v for h, v in rep["mpjpe"].items()})
        rows.append(row)
    print(format_table(rows, ["model"] + [f"geo@{h}" for h in horizons] + [f"mpjpe@{h}" for h in horizons]))
    print("\nkinematic plausibility (share outside the training 1st-99th percentiles; jump into frame 1, rad):")
    rows = []
    for rep in reports:
        for who in ("prediction", "ground_truth"):
            pl = rep["plausibility"][who]
            rows.append({"model": rep["model"], "of": who, "velocity": pl["velocity"],
                         "acceleration": pl["acceleration"], "jump": pl["jump"]})
    print(format_table(rows, ["model", "of", "velocity", "acceleration", "jump"]))
    if "per_action" in reports[0]:
        print(f"\nper action, MAE@{horizons[-1]}:")
        actions = list(reports[0]["per_action"])
        rows = []
        for action in actions:
            row = {"action": action, "windows": reports[0]["per_action"][action]["windows"]}
            for rep in reports:
                row[rep["model"]] = rep["per_action"][action]["mae"][horizons[-1]]
            rows.append(row)
        print(format_table(rows, ["action", "windows"] + [r["model"] for r in reports]))


def _load_predictor(run: str | None, model: str | None, data, device: str, mirror_average: bool = False):
    from motionpred.config import check_device
    from motionpred.evaluate import zero_velocity_predictor
    from motionpred.predict import Predictor
    from motionpred.train import choose_device

    check_device(device, "--device")
    if run:
        return Predictor.from_checkpoint(run, device=choose_device(device), mirror_average=mirror_average)
    if model == "zero_velocity":
        return zero_velocity_predictor(data)
    raise MotionpredError("a RUN folder or --model zero_velocity is needed (other models must be trained)")


def cmd_evaluate(args: argparse.Namespace) -> int:
    from motionpred.dataset import PreparedData

    data = PreparedData(args.data)
    if args.protocol:
        return _evaluate_protocol(args, data)
    return _evaluate_split(args, data)


def _evaluate_split(args: argparse.Namespace, data, protocol: str | None = None) -> int:
    """fairmotion's report (MAE, geodesic, MPJPE, plausibility) on one split; the cmu60 protocol's."""
    import json

    from motionpred._io import atomic_write_text
    from motionpred.evaluate import evaluate, parse_horizons, parse_joints

    args.split = args.split or "test"
    if args.mirror_average:
        raise MotionpredError("--mirror-average: it averages a position (xyz) model's predictions, which only the "
                              "tables of `evaluate --protocol` on a folder of `prepare --protocol` score")
    if data.protocol:
        logging.getLogger("motionpred").info("%s is a %s folder: `evaluate --protocol %s` reports the benchmark's tables", data.root,
                 data.protocol["name"], data.protocol["name"])
    joints = parse_joints(args.joints, data.skeleton) if args.joints else "default"
    horizons = parse_horizons(args.horizons, data.tgt_len) if args.horizons else None
    reports = []
    runs = args.runs or [None]
    for run in runs:
        predictor = _load_predictor(run, args.model, data, args.device)
        if run:
            predictor.name = Path(run).name
        reports.append(evaluate(predictor, data, args.split, horizons, joints, progress=not args.quiet))
    if args.baseline and not (args.model == "zero_velocity" and not args.runs):
        reports.append(evaluate(_load_predictor(None, "zero_velocity", data, args.device), data, args.split,
                                horizons, joints))
    if protocol:
        for report in reports:
            report["protocol"] = protocol
    print_report(reports)
    if args.json:
        atomic_write_text(args.json, json.dumps(reports[0] if len(reports) == 1 else reports, indent=1) + "\n")
    return 0


def _evaluate_protocol(args: argparse.Namespace, data) -> int:
    import json

    from motionpred import protocols
    from motionpred._io import atomic_write_text
    from motionpred.evaluate import evaluate_protocol

    protocol = protocols.get(args.protocol)
    found = (data.protocol or {}).get("name")
    if protocol.name == "cmu60" and found is None:
        return _evaluate_split(args, data, protocol="cmu60")  # the default prepare's folder and report
    if found != protocol.name:
        raise MotionpredError(f"--data {data.root}: " + (f"prepared for the {found} protocol, not {protocol.name}"
                              if found else "not a protocol folder") + f"; prepare it with `motionpred prepare "
                              f"SRC --protocol {protocol.name} --out DIR`")
    fixed = [flag for flag, value in (("--split", args.split), ("--horizons", args.horizons),
                                      ("--joints", args.joints)) if value]
    if fixed:
        raise MotionpredError(f"{', '.join(fixed)}: the {protocol.name} protocol fixes the test windows, horizons "
                              "and joints; drop them with --protocol")
    if not args.runs and args.model != "zero_velocity":
        raise MotionpredError("evaluate --protocol needs RUN folders (or --model zero_velocity)")
    if args.mirror_average and not args.runs:
        raise MotionpredError("--mirror-average: averages a trained position model's predictions; give RUN folders")
    reports = []
    for run in args.runs or [None]:
        predictor = _load_predictor(run, args.model, data, args.device, args.mirror_average)
        if run:
            predictor.name = Path(run).name + (" (mirror-averaged)" if args.mirror_average else "")
        reports.append(evaluate_protocol(predictor, data, progress=not args.quiet, baseline=run is not None))
    print_protocol_report(reports)
    if args.json:
        atomic_write_text(args.json, json.dumps(reports[0] if len(reports) == 1 else reports, indent=1) + "\n")
    return 0


def print_protocol_report(reports: list[dict]) -> None:
    """Every table of the protocol side by side (the mean row of each), then each table per action."""
    first = reports[0]
    labels = first["label_ms"]
    observed = first.get("observed_frames", first["src_len"])
    print(f"protocol {first['protocol']}: {first['src_len']} -> {first['tgt_len']} frames"
          + (f" (the model reads the last {observed}: windows of rules that depend on the input length are those "
             f"of {observed} -> {first['tgt_len']})" if observed < first["src_len"] else "")
          + f"; {first['aggregation']}; {first['time_labels']}")
    rows = []
    for report in reports:
        for name, table in report["tables"].items():
            base = {"table": name, "metric": f"{table['metric']} ({table['unit']})", "windows": table["windows"],
                    "published by": table["used_by"] or "-"}
            if "skipped" in table:
                rows.append({**base, "model": report["model"], **{f"{lab} ms": "-" for lab in labels}})
                continue
            rows.append({**base, "model": report["model"], **{f"{lab} ms": _fmt_err(table["mean"][lab], table)
                                                               for lab in labels}})
            if "zero_velocity" in table and report is reports[-1]:
                rows.append({**base, "model": "zero_velocity",
                             **{f"{lab} ms": _fmt_err(table["zero_velocity"]["mean"][lab], table) for lab in labels}})
    columns = ["table", "metric", "windows", "model", *[f"{lab} ms" for lab in labels], "published by"]
    print(format_table(rows, columns))
    for report in reports:
        for name, table in report["tables"].items():
            if "skipped" in table:
                print(f"\n{name}: not scored ({table['skipped']})")
                continue
            print(f"\n{name} ({report['model']}, {table['metric']} in {table['unit']}, rule {table['window_rule']}):")
            per = [{"action": a, "windows": v["windows"], **{f"{lab} ms": _fmt_err(v["values"][lab], table)
                                                             for lab in labels}}
                   for a, v in table["per_action"].items()]
            per.append({"action": "mean", "windows": table["windows"],
                        **{f"{lab} ms": _fmt_err(table["mean"][lab], table) for lab in labels}})
            print(format_table(per, ["action", "windows", *[f"{lab} ms" for lab in labels]]))
            for pub in table.get("published", []):
                _print_published(report["model"], table, pub)
    missing = {split: actions for split, actions in first.get("missing", {}).items() if actions}
    for split, actions in missing.items():
        print(f"missing: no {split} file of {', '.join(actions)} " +
              ("(not scored, not in the means above)" if split == "test" else "(scored, but not trained on)"))


def _print_published(model: str, table: dict, pub: dict) -> None:
    """A published method's rows beside the model's, on the actions both report."""
    labels = [lab for lab in pub["labels_ms"] if lab in table["mean"]]
    if "common_mean" not in pub:
        if pub.get("mean"):
            print(f"{pub['method']} ({pub['source']}): " + "  ".join(f"{lab} ms {pub['mean'][lab]:g}"
                                                                    for lab in pub["labels_ms"]) +
                  f" (mean over {len(pub['mean_over'])} actions: not comparable with a mean over fewer)")
        return
    rows = []
    for action in pub["common_actions"]:
        rows.append({"action": action, "who": model, **{f"{lab} ms": _fmt_err(table["per_action"][action]["values"][lab],
                                                                               table) for lab in labels}})
        rows.append({"action": "", "who": pub["method"], **{f"{lab} ms": f"{pub['per_action'][action][lab]:.2f}"
                                                            for lab in labels}})
    n = len(pub["common_actions"])
    rows.append({"action": f"mean of {n}", "who": model, **{f"{lab} ms": _fmt_err(pub["ours_common_mean"][lab], table)
                                                             for lab in labels}})
    rows.append({"action": "", "who": pub["method"], **{f"{lab} ms": f"{pub['common_mean'][lab]:.2f}" for lab in labels}})
    print(f"\nbeside {pub['method']} ({pub['source']}), on the {n} actions both have:")
    print(format_table(rows, ["action", "who", *[f"{lab} ms" for lab in labels]]))
    if pub.get("checkpoint"):
        print(f"{pub['method']}'s checkpoint: {pub['checkpoint']}")


def _fmt_err(value: float, table: dict) -> str:
    return f"{value:.3f}" if table["metric"] == "euler_l2" else f"{value:.2f}"


def cmd_predict(args: argparse.Namespace) -> int:
    from motionpred.predict import Predictor, predict_file

    predictor = Predictor.from_checkpoint(args.run)
    out = predict_file(predictor, args.input, args.out, input_format=args.format,
                       include_input=not args.only_prediction)
    print(f"{args.out}: {out.num_frames} frames at {out.fps:g} fps "
          f"({predictor.tgt_len} predicted{'' if args.only_prediction else ' after the input'})")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from motionpred.checkpoint import load_checkpoint
    from motionpred.deploy import export
    from motionpred.predict import Predictor

    ckpt = load_checkpoint(args.run)
    predictor = Predictor.from_checkpoint(ckpt)
    meta = export.checkpoint_metadata(ckpt, predictor)
    out = export.export(predictor, args.out, args.format, meta)
    print(f"{out}: {predictor.name} as {args.format}; {meta['input']} -> {meta['output']}")
    return 0


def cmd_stream(args: argparse.Namespace) -> int:
    from motionpred.deploy import replay

    summary = replay.replay_file(args.run, args.input, args.out, input_format=args.format, realtime=args.realtime,
                                 horizon=args.horizon, progress=not args.quiet)
    print(f"{args.out}: {summary['frames']} frames streamed at {summary['source_fps']:g} fps through "
          f"{summary['backend']} ({summary['mapped_joints']} of the model's {summary['joints']} joints from the "
          f"file); push + predict {summary['latency_ms']['p50']:.2f} ms p50, {summary['latency_ms']['p99']:.2f} ms "
          f"p99" + (f"; {summary['late_frames']} frames came late" if args.realtime else ""))
    return 0


def _split_list(text: str | None, count: int, what: str) -> list[str] | None:
    if not text:
        return None
    items = [t.strip() for t in text.split(",")]
    if len(items) != count:
        raise MotionpredError(f"{len(items)} {what} for {count} runs")
    return items


def cmd_render(args: argparse.Namespace) -> int:
    from motionpred import render
    from motionpred.dataset import PreparedData

    if args.input and args.data:
        raise MotionpredError("render takes --data DIR (its windows) or --input FILE, not both")
    if not args.input and not args.data:
        raise MotionpredError("render needs --data DIR (with --window K) or --input FILE")
    if args.model and args.model != "zero_velocity":
        raise MotionpredError(f"--model {args.model}: only zero_velocity needs no run; pass a RUN folder")
    _check_positive("--size", args.size)
    for flag, value, lowest in (("--columns", args.columns, 1), ("--observed", args.observed, 1),
                                ("--start", args.start, 0)):
        _check_at_least(flag, value, lowest)
    try:
        windows = [int(w) for w in args.window.split(",")]
    except ValueError:
        windows = []
    if not windows or min(windows) < 0:
        raise MotionpredError(f"--window: expected window indices >= 0, comma-separated, got {args.window!r}")
    data = PreparedData(args.data) if args.data else None
    predictors = []
    for run in args.runs:
        predictor = _load_predictor(run, None, data, args.device)
        predictor.name = Path(run).name if Path(run).is_dir() else Path(run).parent.name
        predictors.append(predictor)
    if args.model:
        if data is None:
            raise MotionpredError("--model zero_velocity renders windows of --data DIR; for --input pass a RUN")
        predictors.append(_load_predictor(None, args.model, data, args.device))
    if not predictors:
        raise MotionpredError("render needs a RUN folder or --model zero_velocity")
    if args.input and args.window != "0":
        raise MotionpredError("--window selects windows of --data; with --input use --start")
    count = len(predictors) * (1 if args.input else len(windows))
    if count > 1 and not args.grid:
        raise MotionpredError(f"{count} panels ({len(predictors)} model(s) x {len(windows)} window(s)); "
                              "pass --grid to render them side by side")
    panels = []
    if args.input:
        panels = [render.file_panel(p, args.input, args.start, args.format, args.observed) for p in predictors]
    else:
        # one row per window, one column per model
        for w in windows:
            panels += [render.window_panel(p, data, args.split, w, args.observed) for p in predictors]
    columns = args.columns or (len(predictors) if len(predictors) > 1 and len(windows) > 1 else None)
    if not args.verbose:  # matplotlib logs the whole ffmpeg command line at INFO
        logging.getLogger("matplotlib").setLevel(logging.WARNING)
    result = render.render(panels, args.out, render.RenderConfig(panel_inches=args.size, columns=columns))
    print(f"{result.path}: {len(panels)} panel(s), {result.frames} frames shown of {result.source_frames} "
          f"at {panels[0].fps:g} fps (every {result.step}), rendered in {result.seconds:.1f} s")
    return 0


def cmd_plot_curves(args: argparse.Namespace) -> int:
    from motionpred import plots

    out = plots.plot_curves(args.runs, args.out, _split_list(args.labels, len(args.runs), "labels"), x=args.x)
    print(out)
    return 0


def cmd_plot_horizon(args: argparse.Namespace) -> int:
    from motionpred import plots
    from motionpred.dataset import PreparedData
    from motionpred.evaluate import default_horizons

    data = PreparedData(args.data)
    if not args.runs and args.no_baseline:
        raise MotionpredError("nothing to plot: no RUN and --no-baseline")
    labels = _split_list(args.labels, len(args.runs), "labels") or [Path(r).name for r in args.runs]
    curves = [plots.HorizonCurve(label, plots.horizon_mae(_load_predictor(run, None, data, args.device), data,
                                                          args.split))
              for run, label in zip(args.runs, labels)]
    if not args.no_baseline:
        curves.append(plots.HorizonCurve("zero-velocity", plots.horizon_mae(
            _load_predictor(None, "zero_velocity", data, args.device), data, args.split), baseline=True))
    windows = len(data.windows(args.split))
    out = plots.plot_horizon(curves, data.fps, args.out, marks=default_horizons(data.tgt_len),
                             title=f"{args.split} split of {data.root.name}, {windows} windows")
    for c in curves:
        print(f"{c.label}: " + "  ".join(f"@{h}: {c.mae[h - 1]:.4f}" for h in default_horizons(data.tgt_len)))
    print(out)
    return 0


def cmd_plot_joint(args: argparse.Namespace) -> int:
    from motionpred import plots
    from motionpred.dataset import PreparedData

    if not (math.isfinite(args.k) and args.k >= 0):
        raise MotionpredError(f"--k: expected a finite number >= 0, got {args.k!r}")
    for flag, value in (("--lo", args.lo), ("--hi", args.hi)):
        if not 0 <= value <= 100:  # nan fails too
            raise MotionpredError(f"{flag}: expected a percentile in [0, 100], got {value!r}")
    if args.hi <= args.lo:
        raise MotionpredError(f"--hi: expected a percentile > --lo ({args.lo:g}), got {args.hi!r}")
    out = plots.plot_joint(PreparedData(args.data), args.joint, args.axis, args.out, clip=args.clip,
                           frames=args.frames, k=args.k, lo=args.lo, hi=args.hi, kin=args.kin)
    print(out)
    return 0


def cmd_plot_sweep(args: argparse.Namespace) -> int:
    from motionpred import plots, sweep

    summary = sweep.load_summary(args.sweep_dir)
    rows = summary["rows"]
    horizon = sweep.last_horizon(rows)
    baseline = (summary.get("baseline") or {}).get(args.metric, {}).get(horizon)
    out = plots.plot_sweep(summary["keys"], rows, args.out or Path(args.sweep_dir) / sweep.PLOT_FILE,
                           metric=args.metric, horizon=horizon, baseline=baseline,
                           title=f"{Path(args.sweep_dir).name}: {len(rows)} combinations")
    print(out)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from motionpred import runner, sweep

    axes = [sweep.parse_grid(g) for g in args.grid]
    if args.heartbeat is not None:
        if not args.storage:
            raise MotionpredError("--heartbeat: only with --storage (a sweep shared by workers)")
        _check_at_least("--heartbeat", args.heartbeat, 1)
    if args.storage and not args.verbose:
        try:  # Optuna repeats each trial's end in its own words (and a failed cell's traceback)
            import optuna

            optuna.logging.set_verbosity(optuna.logging.ERROR)
        except ImportError:
            pass  # the sweep says what to install
    result = sweep.run_sweep(_train_config(args, validate=False), axes, args.out, progress=not args.quiet,
                             storage=args.storage, heartbeat_s=args.heartbeat or runner.HEARTBEAT_S)
    columns, flat = sweep.summary_table(result.keys, result.rows)
    shown = [c for c in columns if not c.startswith(("val_mae@", "test_mae@")) or
             c.endswith("@" + (sweep.last_horizon(result.rows) or ""))]
    print(format_table(flat, [c for c in shown if c != "parameters"]))
    if args.storage:
        done = (f"this worker trained {len(result.trained)}, finished by other workers or before "
                f"{len(result.skipped)}")
        if result.unfinished:
            done += f", unfinished {len(result.unfinished)}"
    else:
        done = f"trained {len(result.trained)}, already finished {len(result.skipped)}"
    print(f"\n{done}; summary: {result.out / (sweep.SUMMARY_STEM + '.md')}"
          + (f", plot: {result.plot}" if result.plot else ""))
    return 1 if result.unfinished else 0


# ----------------------------------------------------------------------------------------------

class _Parser(argparse.ArgumentParser):
    """argparse, with a bad option reported on one line like every other user error (no usage block)."""

    def error(self, message: str):
        self.exit(EXIT_USER_ERROR, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from motionpred import __version__
    from motionpred.dataset import EVAL_PRESETS, SPLIT_MODES, PrepareConfig

    pc = PrepareConfig()  # prepare's defaults, shown in its help (the flags default to None: "not given")
    parser = _Parser(prog="motionpred", description="Human motion prediction with "
                                     "kinematic constrained losses.")
    parser.add_argument("--version", action="version", version=f"motionpred {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("download", help="fetch a public dataset into the cache folder, verified by sha256")
    p.add_argument("name", nargs="?", default="cmu", help="dataset name (default: cmu)")
    p.add_argument("--root", help="cache folder (default: $MOTIONPRED_DATA or ~/.cache/motionpred)")
    p.add_argument("--url", help="base URL to download from instead of the public source")
    p.add_argument("--verify-only", action="store_true", help="only check the files already present")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_download)

    p = sub.add_parser("prepare", help="mocap files -> a prepared training folder")
    p.add_argument("sources", nargs="+", metavar="SRC", help="files or folders (walked)")
    p.add_argument("--out", required=True, help="the prepared folder to write")
    p.add_argument("--protocol", help="a benchmark protocol (see `motionpred protocols`): it fixes the files, "
                   "splits, frame rate, lengths and test windows; only --src-len/--tgt-len may be changed")
    p.add_argument("--validation", metavar="RULE", help="with a --protocol that has no validation files (cmu-li): tail (the end "
                   "of each action's longest training file; the default), file (one whole training file of "
                   "each action with at least 3, a recording never trained on, as the test files are) or none "
                   "(train on every training frame, as the reference codes do; score the last checkpoint)")
    p.add_argument("--format", help="force a reader (expmap, bvh, asfamc, amass, dip, npz)")
    p.add_argument("--fps", type=float, help=f"target frame rate (default {pc.fps:g})")
    p.add_argument("--src-len", type=int, help=f"observed frames (default {pc.src_len}, or the protocol's)")
    p.add_argument("--tgt-len", type=int, help=f"predicted frames (default {pc.tgt_len}, or the protocol's)")
    p.add_argument("--max-jump", type=float, help="drop training windows with an inter-frame axis-angle jump "
                   f"over this (rad, default {pc.max_jump:g})")
    p.add_argument("--split", choices=SPLIT_MODES,
                   help=f"auto: train/ test/ folders if present, else a hash of the file path (default {pc.split})")
    p.add_argument("--split-lists", help="folder with fairmotion's training/validation/test_fnames.txt")
    p.add_argument("--val-fraction", type=float, help=f"for --split hash (default {pc.val_fraction:g})")
    p.add_argument("--test-fraction", type=float, help=f"for --split hash (default {pc.test_fraction:g})")
    p.add_argument("--eval-windowing", choices=list(EVAL_PRESETS),
                   help="protocol: src+tgt frames every 30; fairmotion: 180 frames every 120 "
                   f"(default {pc.eval_windowing})")
    p.add_argument("--eval-window", type=int, help="evaluation window length (overrides the preset)")
    p.add_argument("--eval-stride", type=int, help="evaluation window stride (overrides the preset)")
    p.add_argument("--strict", action="store_true", help="fail on the first unreadable file")
    p.add_argument("--keep-rest-frame", action="store_true", help="keep a file's first frame when it is a rest "
                   "pose (by default it is dropped: every CMU exp-map file starts with one)")
    p.add_argument("--overwrite", action="store_true", help="write into an --out folder that is not a "
                   "prepared folder (only prepare's own files there are replaced; a prepared folder is "
                   "replaced without it)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_prepare)

    p = sub.add_parser("info", help="summarise a prepared folder")
    p.add_argument("dir")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("convert", help="convert a mocap file (.npz or .bvh out)")
    p.add_argument("input")
    p.add_argument("--out", required=True, help="output file; the format follows the extension")
    _add_overwrite(p)
    p.add_argument("--format", help="force the input reader")
    p.add_argument("--fps", type=float, help="resample to this frame rate")
    p.set_defaults(func=cmd_convert, outputs=('out',))

    p = sub.add_parser("train", help="train a model on a prepared folder")
    p.add_argument("--out", help="run folder to create")
    p.add_argument("--resume", metavar="RUN", help="continue a run from its last.pt")
    _add_train_options(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="metrics of trained runs (or zero_velocity) on a split")
    p.add_argument("runs", nargs="*", metavar="RUN", help="run folders (best.pt) or checkpoint files")
    p.add_argument("--model", help="zero_velocity: the baseline, without a run")
    p.add_argument("--data", required=True, help="prepared folder")
    p.add_argument("--protocol", help="report every table of this benchmark protocol (a folder made by "
                   "`prepare --protocol`): angles and 3D, each window rule, per action, beside zero-velocity")
    p.add_argument("--split", choices=["train", "validation", "test"], help="default: test")
    p.add_argument("--joints", help="joint names or indices to score, comma-separated, or 'all' "
                   "(default: fairmotion's 15 on SMPL data, all otherwise)")
    p.add_argument("--horizons", help="frames, comma-separated (default: the quarters of the prediction)")
    p.add_argument("--baseline", action="store_true", help="add zero_velocity to the table")
    p.add_argument("--mirror-average", action="store_true",
                   help="with --protocol, a position model: predict each window as it is and mirrored left-right, "
                   "score the mean of the two (the second mirrored back)")
    p.add_argument("--device", default="auto")
    p.add_argument("--json", help="write the report as JSON")
    _add_overwrite(p, "--json")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_evaluate, outputs=('json',))

    p = sub.add_parser("predict", help="continue a mocap file with a trained model")
    p.add_argument("run", metavar="RUN")
    p.add_argument("input", metavar="INPUT")
    p.add_argument("--out", required=True, help="OUT.bvh or OUT.npz")
    _add_overwrite(p)
    p.add_argument("--format", help="force the input reader")
    p.add_argument("--only-prediction", action="store_true", help="write only the predicted frames")
    p.set_defaults(func=cmd_predict, outputs=('out',))

    p = sub.add_parser("export", help="write a trained model as one ONNX or TorchScript graph (normalisation "
                       "and representation inside: raw frames in, predicted frames out)")
    p.add_argument("run", metavar="RUN", help="a run folder (best.pt) or a checkpoint file")
    p.add_argument("--format", required=True, help="onnx or torchscript")
    p.add_argument("--out", required=True, help="the file to write (FILE.onnx or FILE.pt)")
    _add_overwrite(p)
    p.set_defaults(func=cmd_export, outputs=('out',))

    p = sub.add_parser("stream", help="replay a mocap file through the streaming predictor, as a live source")
    p.add_argument("run", metavar="RUN", help="a run folder or checkpoint, or a file made by `motionpred export`")
    p.add_argument("--input", required=True, help="the mocap file to replay (.bvh, .amc, .npz, ...)")
    p.add_argument("--format", help="force the input reader")
    p.add_argument("--out", required=True, help="OUT.npz (every frame's predicted continuation) or OUT.bvh "
                   "(the prediction --horizon frames ahead, as a motion to set beside the input)")
    p.add_argument("--horizon", type=int, help="for a .bvh: which predicted frame (1..T, default T)")
    p.add_argument("--realtime", action="store_true", help="push the frames at the file's frame rate, in real time")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _add_overwrite(p)
    p.set_defaults(func=cmd_stream, outputs=('out',))

    p = sub.add_parser("models", help="list the registered models and their hyper-parameters")
    p.set_defaults(func=cmd_models)

    p = sub.add_parser("protocols", help="list the field's benchmark protocols, or describe one in full")
    p.add_argument("name", nargs="?", metavar="NAME", help="a protocol to describe (default: list them all)")
    p.set_defaults(func=cmd_protocols)

    p = sub.add_parser("render", help="animate a model's prediction beside the ground truth (.gif, .mp4)",
                       description="Animate observed frames, the prediction and the ground truth (a grey "
                       "ghost) by forward kinematics, in real time. Either windows of a prepared folder "
                       "(--data) or the continuation of a mocap file (--input).")
    p.add_argument("runs", nargs="*", metavar="RUN", help="run folders (best.pt) or checkpoint files")
    p.add_argument("--model", help="zero_velocity: the baseline, without a run (with --data)")
    p.add_argument("--data", help="prepared folder whose windows to render")
    p.add_argument("--split", default="test", choices=["train", "validation", "test"])
    p.add_argument("--window", default="0", help="window index in the split, or several comma-separated "
                   "with --grid (default 0)")
    p.add_argument("--input", help="a mocap file to continue instead of --data")
    p.add_argument("--format", help="force the --input reader")
    p.add_argument("--start", type=int, help="with --input: the first observed frame (at the model's fps); "
                   "the frames after the observed ones are the ground truth (default: continue the "
                   "file's last frames)")
    p.add_argument("--observed", type=int, help="observed frames to show before the prediction "
                   "(default: all the model sees)")
    p.add_argument("--grid", action="store_true", help="several runs and/or windows side by side")
    p.add_argument("--columns", type=int, help="panels per row with --grid")
    p.add_argument("--size", type=float, default=4.0, help="inches per panel (at 100 dpi; default 4)")
    p.add_argument("--device", default="auto")
    p.add_argument("--out", required=True, help="F.gif (or F.mp4 when ffmpeg is installed)")
    _add_overwrite(p)
    p.set_defaults(func=cmd_render, outputs=('out',))

    p = sub.add_parser("plot", help="figures: training curves, error per horizon, a joint's kinematics, sweeps")
    plot = p.add_subparsers(dest="figure", required=True, metavar="FIGURE")
    q = plot.add_parser("curves", help="training and validation loss per epoch of several runs")
    q.add_argument("runs", nargs="+", metavar="RUN")
    q.add_argument("--labels", help="comma-separated legend labels (default: the folder names)")
    q.add_argument("--x", default="epoch", choices=["epoch", "minutes"], help="horizontal axis")
    q.add_argument("--out", required=True, help="F.png or F.svg")
    _add_overwrite(q)
    q.set_defaults(func=cmd_plot_curves, outputs=('out',))
    q = plot.add_parser("horizon", help="MAE against prediction horizon, with the zero-velocity baseline")
    q.add_argument("runs", nargs="*", metavar="RUN")
    q.add_argument("--data", required=True, help="prepared folder")
    q.add_argument("--split", default="test", choices=["train", "validation", "test"])
    q.add_argument("--labels", help="comma-separated legend labels (default: the folder names)")
    q.add_argument("--no-baseline", action="store_true", help="leave zero-velocity out")
    q.add_argument("--device", default="auto")
    q.add_argument("--out", required=True, help="F.png or F.svg")
    _add_overwrite(q)
    q.set_defaults(func=cmd_plot_horizon, outputs=('out',))
    q = plot.add_parser("joint", help="a joint's angle, velocity and acceleration against the training "
                        "statistics the kinematic losses use")
    q.add_argument("--data", required=True, help="prepared folder")
    q.add_argument("--joint", required=True, help="joint name (see `motionpred info`)")
    q.add_argument("--axis", required=True, help="x, y or z: the axis-angle component")
    q.add_argument("--clip", help="clip name (train/walking/walking_1), a unique end of one (walking_1), "
                   "or an index (default: the first training clip)")
    q.add_argument("--frames", help="A:B, the frames to show (default: all)")
    q.add_argument("--k", type=float, default=1.5, help="band half-width in std units (default 1.5)")
    q.add_argument("--lo", type=float, default=1.0, help="lower percentile bound (default 1)")
    q.add_argument("--hi", type=float, default=99.0, help="upper percentile bound (default 99)")
    q.add_argument("--kin", default="aa", help="aa (axis-angle differences) or rot (relative rotations)")
    q.add_argument("--out", required=True, help="F.png or F.svg")
    _add_overwrite(q)
    q.set_defaults(func=cmd_plot_joint, outputs=('out',))
    q = plot.add_parser("sweep", help="the metric against each swept value")
    q.add_argument("sweep_dir", metavar="SWEEP_DIR")
    q.add_argument("--metric", default="val_mae", choices=["val_mae", "test_mae"])
    q.add_argument("--out", help="F.png or F.svg (default: SWEEP_DIR/sweep.png)")
    _add_overwrite(q)
    q.set_defaults(func=cmd_plot_sweep, outputs=('out',))

    p = sub.add_parser("sweep", help="train and evaluate every combination of a hyper-parameter grid",
                       description="Train every combination of the --grid values (resumable), evaluate "
                       "each on the validation and test splits, and write SWEEP_DIR/summary.{csv,md,json} "
                       "sorted by validation MAE at the last horizon, and SWEEP_DIR/sweep.png.")
    p.add_argument("--grid", action="append", required=True, metavar="KEY=V1,V2,...",
                   help="a config key (as --set takes it) and its values, e.g. model.hidden=64,128,256 "
                   "or loss.outlier.vel=0,0.05,0.1; repeat for more keys")
    p.add_argument("--out", required=True, metavar="SWEEP_DIR", help="the sweep folder (resumed if it exists)")
    p.add_argument("--storage", metavar="URL", help="share the grid between workers: start this same command "
                   "several times, on one machine (sqlite:///grid.db) or on several that see SWEEP_DIR at the "
                   "same path (postgresql://user:password@host/db); needs pip install 'motionpred[sweep]'")
    p.add_argument("--heartbeat", type=int, metavar="SECONDS", help="with --storage: how often a worker "
                   f"tells the storage it is alive (default {_SWEEP_HEARTBEAT_S}); a worker silent for 3 "
                   "heartbeats is taken as dead and its combination taken up by another")
    _add_train_options(p)
    p.set_defaults(func=cmd_sweep)
    return parser


def _add_overwrite(p: argparse.ArgumentParser, option: str = "--out") -> None:
    p.add_argument("--overwrite", action="store_true", help=f"replace the file {option} names if it exists")


def _check_outputs(args: argparse.Namespace) -> None:
    """Before any work: the files a command will write must not cost the user anything (a folder is
    never replaced by a file, an existing file only with --overwrite)."""
    from motionpred._io import check_output_file

    for name in getattr(args, "outputs", ()):
        path = getattr(args, name, None)
        if path:
            check_output_file(path, overwrite=args.overwrite, option=f"--{name}")


def _add_train_options(p: argparse.ArgumentParser) -> None:
    """The options `train` and `sweep` share (read by _train_config)."""
    p.add_argument("--data", help="prepared folder")
    p.add_argument("--model", help="model name (see `motionpred models`)")
    p.add_argument("--loss", help="e.g. mse, mse+outlier:vel=0.1,acc=0.1, l1+deviation:vel=0.1,k=1.5")
    p.add_argument("--epochs", type=int)
    p.add_argument("--max-minutes", type=float, help="wall-clock budget (per combination in a sweep)")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--optimizer", choices=["adam", "adamw", "sgd", "noam"])
    p.add_argument("--seed", type=int)
    p.add_argument("--device", help="auto | cpu | cuda")
    p.add_argument("--representation", choices=["aa", "rotmat", "quat", "6d", "xyz"],
                   help="what the model sees (xyz: joint positions, on a folder made by prepare --protocol)")
    p.add_argument("--bf16", action="store_true",
                   help="bfloat16 autocast where the hardware has bf16 matrix products (else float32, with a warning)")
    p.add_argument("--config", help="JSON or TOML config file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config value, e.g. model.hidden=128")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def cmd_models(args: argparse.Namespace) -> int:
    from dataclasses import fields

    from motionpred import models

    rows = []
    for name in models.names():
        cls = models.config_class(name)
        rows.append({"model": name, "hyper-parameters (defaults)":
                     ", ".join(f"{f.name}={f.default!r}" for f in fields(cls)) or "-"})
    print(format_table(rows, ["model", "hyper-parameters (defaults)"]))
    return 0


def _ms(values) -> str:
    return ", ".join(f"{v:.0f}" for v in values)


def _protocol_row(protocol) -> dict:
    fps = f"{protocol.fps:g}"
    labelled = 1000.0 / protocol.label_ms_per_frame
    if protocol.real_ms_per_frame is None:
        fps += " nominal"
    elif not math.isclose(labelled, protocol.fps):  # the tables' ms labels assume another rate
        fps += f" (tables: {labelled:g})"
    return {"protocol": protocol.name, "data": f"{protocol.data.split(':')[0]} ({protocol.file_format})",
            "fps": fps, "observed -> predicted": f"{protocol.src_len} -> {protocol.tgt_len}",
            "test windows": ", ".join(rule.name for rule in protocol.window_rules),
            "metrics": ", ".join(f"{m.name} ({m.unit})" for m in protocol.metrics),
            "horizons (ms)": _ms(protocol.horizon_labels_ms()) + (" cumulative" if protocol.cumulative else "")}


def _describe_protocol(protocol) -> str:
    lines = [f"{protocol.name}: {protocol.description}", "",
             f"data:        {protocol.data}", f"format:      {protocol.file_format}",
             f"frame rate:  {protocol.decimation}",
             f"lengths:     {protocol.src_len} observed -> {protocol.tgt_len} predicted"]
    lines += [f"             {v.src_len} -> {v.tgt_len}: {v.used_by}" for v in protocol.length_variants]
    lines.append("splits:")
    for s in protocol.splits:
        lines.append(f"  {s.used_by}: train {', '.join(s.train)}; validation {', '.join(s.validation) or '-'}; "
                     f"test {', '.join(s.test)}")
    lines.append("test windows:")
    lines += [f"  {r.name} (windows.{r.function}; {r.used_by}): {r.description}" for r in protocol.window_rules]
    if protocol.actions:
        lines.append(f"actions:     {', '.join(protocol.actions)}")
    if protocol.joint_sets:
        lines.append("joints:")
        for j in protocol.joint_sets:
            named = f" ({', '.join(j.names)})" if j.names and j.name != "fk" and j.name != "scored_3d" else ""
            lines.append(f"  {j.name} [{len(j.indices)}]: {' '.join(map(str, j.indices))}{named}"
                         + (f"; {j.note}" if j.note else ""))
    lines.append("metrics:")
    lines += [f"  {m.name} ({m.unit}): {m.description}" for m in protocol.metrics]
    kind = "cumulative up to" if protocol.cumulative else "at"
    lines.append(f"horizons:    {kind} output frames {', '.join(map(str, protocol.horizons))} (0-based)")
    lines.append(f"             labelled {_ms(protocol.horizon_labels_ms())} ms")
    real = protocol.horizon_real_ms()
    if real is None:
        lines.append("             real time: varies per file")
    elif real != protocol.horizon_labels_ms():
        lines.append(f"             really {_ms(real)} ms apart from the last observed frame")
    lines += [f"note:        {n}" for n in protocol.notes]
    return "\n".join(lines)


def cmd_protocols(args: argparse.Namespace) -> int:
    from motionpred import protocols

    if args.name:
        print(_describe_protocol(protocols.get(args.name)))
        return 0
    rows = [_protocol_row(protocols.get(name)) for name in protocols.names()]
    print(format_table(rows, list(rows[0])))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    for stream in (sys.stdout, sys.stderr):  # a file name that is not UTF-8 prints escaped
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        _check_outputs(args)
        return func(args)
    except MotionpredError as err:
        print(f"motionpred {args.command}: error: {err}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())

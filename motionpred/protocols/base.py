"""The description of a benchmark protocol: plain, frozen data (no file access, no torch).

A protocol fixes everything that decides a published number: which files, the frame rate after
decimation, observed and predicted lengths, the splits, the test windows (rules in
``protocols/windows.py``), the joints, the metric and the reported horizons. Each benchmark's
module (``cmu60.py``, ``cmu_li.py``, ``h36m.py``, ``amass.py``) builds one ``Protocol``; the
details come from ``../shared/protocols.md`` (sections cited as §n).

Index convention (as protocols.md's): every index is 0-based; "output frame k" is the k-th
predicted frame counted from 0, and at ``label_ms_per_frame`` milliseconds per frame it is
labelled ``(k + 1) * label_ms_per_frame`` ms.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Splits:
    """Which subjects / folders / files go to which split, as one reference code chooses them."""

    train: tuple[str, ...]  # the subjects (H3.6M "S1"), folders or file groups that train
    validation: tuple[str, ...]  # held out of training for model selection; () when the code has none
    test: tuple[str, ...]  # scored in the published tables
    used_by: str  # the reference codes that use this split, e.g. "LTD, HisRep, PGBIG"


@dataclass(frozen=True)
class WindowRule:
    """One rule choosing the test windows; the function of that name in protocols/windows.py
    computes its start frames from the downsampled frame counts alone."""

    name: str  # short name, as a table or a flag names it ("srnn8", "256", "all")
    function: str  # the function in motionpred.protocols.windows that implements it
    description: str  # the rule in one or two sentences (seed, draw range, stride, window)
    used_by: str  # the reference codes (and tables) that use it


@dataclass(frozen=True)
class JointSet:
    """A subset of the protocol's skeleton, by index (and by name where protocols.md gives them)."""

    name: str  # what the subset is for: "fk", "predicted", "ignored", "scored", ...
    indices: tuple[int, ...]  # joint indices of the protocol's skeleton (0-based)
    names: tuple[str, ...] = ()  # the joints' names, in the order of `indices`; () where not given
    note: str = ""  # why these joints (e.g. "constant once the root rotation is zeroed")


@dataclass(frozen=True)
class Metric:
    """A reported error; the metric functions themselves live in motionpred/metrics.py."""

    name: str  # short name ("euler_l2", "mpjpe", "fairmotion_mae")
    unit: str  # "rad", "mm", or the skeleton's units when it has none
    description: str  # what is compared, how it is reduced over joints, frames and windows


@dataclass(frozen=True)
class LengthVariant:
    """An observed/predicted length that a reference code uses instead of the protocol's default."""

    src_len: int  # observed frames
    tgt_len: int  # predicted frames
    used_by: str  # who uses it ("LTD, PGBIG 3D (I = 10)")


@dataclass(frozen=True)
class FileRole:
    """What a protocol makes of one file of its layout (a protocol module's `assign`)."""

    split: str  # "train", "validation" or "test"
    action: str  # the action (H3.6M, CMU) or the AMASS dataset the file belongs to
    subaction: int | None = None  # H3.6M: 1 or 2 (the S5 window rules draw from both)


@dataclass(frozen=True)
class Table:
    """One published table: a metric on the windows of one rule, scored as one reference code does.

    `motionpred evaluate --protocol NAME` reports every table of the protocol side by side, so a
    user sees which published variant a number matches."""

    name: str  # "3d-all", "angles-srnn8", ...
    metric: str  # "euler_l2" (needs a rotation model) or "mpjpe"
    window_rule: str  # a WindowRule's name
    used_by: str  # the papers (and code) whose tables this reproduces; "" when none publishes it
    channels: str = "all"  # euler_l2: "all" (LTD, HisRep) or "gt_std" (Martinez); see metrics.EULER_L2_CHANNELS
    fill: str = "ground_truth"  # euler_l2: unpredicted channels from the "ground_truth" or the "train_mean"


@dataclass(frozen=True)
class Published:
    """Published numbers of one table, to print beside a model's: per action (and their mean) at
    the horizons given (labels in the tables' ms)."""

    table: str  # the Table's name
    method: str  # "PGBIG (CVPR 2022)"
    source: str  # where the numbers are from (a paper's table, a released file)
    labels_ms: tuple[str, ...]  # the horizons reported, as the table labels them ("80", ...)
    per_action: tuple[tuple[str, tuple[float, ...]], ...]  # (action, values at labels_ms)
    mean: tuple[float, ...] = ()  # the method's own mean row over its actions; () when not given
    mean_over: tuple[str, ...] = ()  # the actions its mean row covers
    # how the reference code chose the checkpoint these numbers come from, where its code shows
    # it ("" when not checked): a row chosen on test windows is not a held-out number
    checkpoint: str = ""


@dataclass(frozen=True)
class Protocol:
    """A named benchmark protocol (see the module docstring for the conventions)."""

    name: str  # the registry name ("h36m")
    description: str  # one line: the benchmark, its data and the tables it reproduces
    data: str  # the dataset and the file layout it reads
    file_format: str  # the motionpred.formats reader of its files ("expmap", "amass")
    source_fps: float | None  # the files' own frame rate; None when each file states its own (AMASS)
    frame_step: int | None  # keep rows 0, step, 2*step, ...; None: derived per file (see step_divisor)
    step_divisor: int | None  # when frame_step is None: step = int(file fps // step_divisor) (AMASS: 25)
    fps: float  # the frame rate after decimation (nominal where it depends on each file's rate)
    decimation: str  # the frame-rate handling in words, with its caveats
    src_len: int  # observed frames of the default setting
    tgt_len: int  # predicted frames of the default setting (the long-term tables')
    length_variants: tuple[LengthVariant, ...]  # other (observed, predicted) lengths in use
    splits: tuple[Splits, ...]  # the first is the default; the others are reference-code variants
    window_rules: tuple[WindowRule, ...]  # the test-window rules; the first is the default
    actions: tuple[str, ...]  # the actions in the order the tables list them; () when none
    joint_sets: tuple[JointSet, ...]  # the skeleton's subsets the metrics use
    metrics: tuple[Metric, ...]  # the reported errors; the first is the main one
    horizons: tuple[int, ...]  # reported output frames (0-based) of a tgt_len-frame prediction
    cumulative: bool  # True: the error at a horizon is the sum over frames 0..k (fairmotion); False: at frame k
    label_ms_per_frame: float  # the tables' milliseconds per kept frame (the ms labels)
    real_ms_per_frame: float | None  # the files' real spacing after decimation; None when it varies per file
    notes: tuple[str, ...] = ()  # caveats a user comparing numbers must know
    tables: tuple[Table, ...] = ()  # the published tables `evaluate --protocol` reports; () : fairmotion's report
    # When the splits name no validation files: the share of each training file's frames, at its
    # end, held out as validation windows (checkpoints are chosen on them, never on test windows).
    validation_tail: float = 0.0
    # Exp-map protocols: the row channels angle models predict when the reference fixes them
    # (H3.6M's 48); () when they are computed from the training files (CMU: std >= 1e-4, less 0-5).
    angle_channels: tuple[int, ...] = ()
    published: tuple[Published, ...] = ()  # published rows `evaluate --protocol` prints beside a model's

    def window_rule(self, name: str) -> WindowRule:
        """The window rule called `name`; KeyError listing the known ones otherwise."""
        for rule in self.window_rules:
            if rule.name == name:
                return rule
        raise KeyError(f"protocol {self.name!r} has no window rule {name!r}; known: "
                       f"{', '.join(r.name for r in self.window_rules)}")

    @property
    def pooled(self) -> bool:
        """True when windows are pooled (AMASS); False when the tables average per action first."""
        return not self.actions

    def horizon_labels_ms(self, tgt_len: int | None = None) -> tuple[float, ...]:
        """The tables' time labels of the horizons that a `tgt_len`-frame output reaches."""
        return tuple((k + 1) * self.label_ms_per_frame for k in self.reachable_horizons(tgt_len))

    def horizon_real_ms(self, tgt_len: int | None = None) -> tuple[float, ...] | None:
        """The time the horizons really span in the files (None when it varies per file)."""
        if self.real_ms_per_frame is None:
            return None
        return tuple((k + 1) * self.real_ms_per_frame for k in self.reachable_horizons(tgt_len))

    def reachable_horizons(self, tgt_len: int | None = None) -> tuple[int, ...]:
        """The reported output frames (0-based) inside a `tgt_len`-frame output (default: tgt_len)."""
        length = self.tgt_len if tgt_len is None else tgt_len
        return tuple(k for k in self.horizons if k < length)

    def frame_step_for(self, file_fps: float | None = None) -> int:
        """How many rows one kept frame spans, for a file recorded at `file_fps`."""
        if self.frame_step is not None:
            return self.frame_step
        if file_fps is None or self.step_divisor is None:
            raise ValueError(f"protocol {self.name!r} derives its frame step from each file's fps; pass file_fps")
        return max(1, int(file_fps // self.step_divisor))


# Exp-map rows: columns 0-2 root translation, 3-5 root rotation; never predicted, zeroed by the metric.
EXPMAP_GLOBAL_CHANNELS = 6

# The published tables' horizons at 25 fps (protocols.md §0.5): output frames 1, 3, 7, 9 (80-400 ms,
# short term), 13, 17, 21, 24 (560, 720, 880, 1000 ms); 17 and 21 are HisRep's, siMLPe's and AMASS's.
HORIZONS_25FPS = (1, 3, 7, 9, 13, 17, 21, 24)
MS_PER_FRAME_25FPS = 1000.0 / 25

"""cmu-li: the CMU benchmark of Li et al. (CVPR 2018) as LTD and PGBIG score it (protocols.md §3).

Time labels: the tables label every kept frame 40 ms (as if 25 fps), but the files are 120 fps
(../shared/data/README.md), so after keeping every 2nd frame they are 1/60 s = 16.7 ms apart: the
"1000 ms" column spans 417 ms of motion. Both are recorded (label_ms_per_frame, real_ms_per_frame).
"""

from __future__ import annotations

from pathlib import PurePosixPath

from motionpred.protocols.base import (HORIZONS_25FPS, MS_PER_FRAME_25FPS, FileRole, JointSet, LengthVariant,
                                       Metric, Protocol, Published, Splits, Table, WindowRule)
from motionpred.protocols.windows import CMU_DRAWS, SEED

SOURCE_FPS = 120.0  # ../shared/data/README.md; the reference code never states it
FRAME_STEP = 2
ACTIONS = ("basketball", "basketball_signal", "directing_traffic", "jumping", "running", "soccer", "walking",
           "washwindow")
NUM_JOINTS = 38
# §3b: joints the 3D models predict, the duplicates filled from them, and the GT-copied static ones.
PREDICTED_JOINTS = (3, 4, 5, 6, 9, 10, 11, 12, 14, 15, 17, 18, 19, 21, 22, 23, 25, 26, 28, 30, 31, 32, 34, 35, 37)
IGNORED_JOINTS = (0, 1, 2, 7, 8, 13, 16, 20, 24, 27, 29, 33, 36)
DUPLICATE_JOINTS = (16, 20, 29, 24, 27, 33, 36)  # set to the predicted joint at the same place in DUPLICATE_SOURCES
DUPLICATE_SOURCES = (15, 15, 15, 23, 23, 32, 32)
STATIC_JOINTS = (0, 1, 2, 7, 8, 13)  # copied from the ground truth
ANGLE_CHANNELS = 64  # §3a: training std >= 1e-4, first 6 dropped
SKELETON_SCALE = 70  # §3: the FK offsets are 70x the table's values
SPLIT_FOLDERS = ("train", "test")
# The reference codes have no validation set (PGBIG chooses its checkpoint on the test windows,
# LTD on the training error: `Published.checkpoint` below); motionpred holds out a tenth of each
# action's training frames instead: the end of its longest training file (dataset.prepare_protocol).
VALIDATION_TAIL = 0.1


def assign(rel: PurePosixPath) -> FileRole | None:
    """The role of a file at `rel` (relative to the folder given to prepare): .../{train,test}/<action>/<file>.txt
    for the 8 actions; None for anything else (walking_extra, other folders)."""
    parts = rel.parts
    if len(parts) < 3 or rel.suffix.lower() != ".txt":
        return None
    split, action = parts[-3].lower(), parts[-2]
    if split not in SPLIT_FOLDERS or action not in ACTIONS:
        return None
    return FileRole(split=split, action=action)

# PGBIG's released per-action 3D results (I = 10, O = 25, all windows; mm) as issue 11 quotes them;
# their mean is over these six actions (basketball_signal and directing_traffic are left out here
# because the public copy lacks their test files).
PGBIG_3D_ALL = Published(
    table="3d-all", method="PGBIG (CVPR 2022)", source="PGBIG's released main_cmu_3d_all results, per action",
    labels_ms=("80", "160", "320", "400", "560", "1000"),
    per_action=(("basketball", (9.53, 17.53, 35.32, 44.23, 59.41, 84.14)),
                ("jumping", (13.93, 27.78, 55.80, 69.01, 91.65, 125.60)),
                ("running", (12.69, 23.18, 38.31, 42.24, 44.98, 51.71)),
                ("soccer", (11.09, 20.63, 39.48, 48.72, 65.41, 99.98)),
                ("walking", (6.23, 10.34, 16.84, 19.76, 25.06, 33.93)),
                ("washwindow", (4.63, 9.16, 20.87, 27.35, 39.70, 65.69))),
    mean=(9.68, 18.10, 34.44, 41.89, 54.37, 76.84),
    mean_over=("basketball", "jumping", "running", "soccer", "walking", "washwindow"),
    checkpoint="chosen on the test windows: PGBIG's main_cmu_3d.py (commit 9380daa) keeps as best the epoch with the "
               "lowest test error (all 8 actions' windows, 25 frames), and its validation loader reads the test "
               "split too",
)
# LTD's 8-action angle mean (its README); not comparable with a mean over fewer actions.
LTD_ANGLES = Published(
    table="angles-ltd8", method="LTD (ICCV 2019)", source="LTD's README, CMU angles, mean over 8 actions",
    labels_ms=("80", "160", "320", "400"), per_action=(), mean=(0.25, 0.39, 0.68, 0.79), mean_over=ACTIONS,
    checkpoint="LTD's main_cmu.py (commit eebaf34) has no validation set and keeps as best the epoch with the "
               "lowest training Euler error; the README does not say which checkpoint its numbers come from",
)

PROTOCOL = Protocol(
    name="cmu-li",
    description="the CMU benchmark of Li et al. (CVPR 2018) as LTD (8 windows per file) and PGBIG (all windows) "
                "score it: Euler L2 and 3D mean joint error at the horizon",
    data="cmu-expmap: {train,test}/<action>/<action>_<k>.txt, 117 columns (3 root translation + 38 exp-map "
         "triplets); test/ holds one file per action; walking_extra is not used",
    file_format="expmap",
    source_fps=SOURCE_FPS,
    frame_step=FRAME_STEP,
    step_divisor=None,
    fps=SOURCE_FPS / FRAME_STEP,
    decimation="keep every 2nd row starting at row 0 (T = ceil(rows / 2)): 60 fps in fact, but the tables "
               "label every kept frame 40 ms as if it were 25 fps",
    src_len=50,
    tgt_len=25,
    length_variants=(LengthVariant(10, 25, "LTD, PGBIG, MSR-GCN (angles and 3D)"),),
    splits=(Splits(train=tuple(f"train/{a}" for a in ACTIONS), validation=(),
                   test=tuple(f"test/{a}/{a}_1" for a in ACTIONS), used_by="LTD, PGBIG, MSR-GCN"),),
    window_rules=(
        WindowRule("ltd8", "cmu_ltd_windows",
                   f"per test file a fresh RandomState({SEED}), {CMU_DRAWS} draws idx = randint(0, T - 75); "
                   "window [idx + 50 - I, idx + 50 + O)", "LTD (angles, 3D)"),
        WindowRule("all", "cmu_all_windows",
                   "every start 0..T - (I + O) with stride 1 (T - 34 windows for I = 10, O = 25)",
                   "PGBIG (released results), MSR-GCN"),
    ),
    actions=ACTIONS,
    joint_sets=(
        JointSet("fk", tuple(range(NUM_JOINTS)), note=f"the protocol's CMU skeleton (offsets x{SKELETON_SCALE}); "
                 "joints whose parent is 0 get neither the root rotation nor the root translation"),
        JointSet("predicted_3d", PREDICTED_JOINTS, note="the 25 joints (75 dims) the 3D models predict"),
        JointSet("ignored_3d", IGNORED_JOINTS, note="duplicates (filled from predicted joints) and static joints"),
        JointSet("duplicates_3d", DUPLICATE_JOINTS, note=f"set to the predicted joints {DUPLICATE_SOURCES}"),
        JointSet("static_3d", STATIC_JOINTS, note="copied from the ground truth"),
        JointSet("scored_3d", tuple(range(NUM_JOINTS)), note="the 3D error is the mean over all 38 joints"),
    ),
    metrics=(
        Metric("euler_l2", "rad",
               "per-frame L2 norm over all 117 Euler channels (all 39 triplets, §0.3 convention), global "
               f"channels 0-5 zeroed, channels other than the {ANGLE_CHANNELS} predicted ones from the ground "
               "truth; averaged over windows, per action, then the mean over actions"),
        Metric("mpjpe", f"mm (x{SKELETON_SCALE} units)",
               "per-frame Euclidean distance per joint, mean over all 38 joints (duplicates and static "
               "joints filled), averaged over windows, per action, then the mean over actions"),
    ),
    horizons=HORIZONS_25FPS,
    cumulative=False,
    label_ms_per_frame=MS_PER_FRAME_25FPS,
    real_ms_per_frame=1000.0 * FRAME_STEP / SOURCE_FPS,
    tables=(
        Table("angles-ltd8", "euler_l2", "ltd8", "LTD (main_cmu.py)"),
        Table("angles-all", "euler_l2", "all", ""),
        Table("3d-ltd8", "mpjpe", "ltd8", "LTD (main_cmu_3d.py)"),
        Table("3d-all", "mpjpe", "all", "PGBIG, MSR-GCN (released results)"),
    ),
    validation_tail=VALIDATION_TAIL,
    published=(PGBIG_3D_ALL, LTD_ANGLES),
    notes=("the tables' ms labels assume 40 ms per kept frame; the files' real spacing is 16.7 ms, so "
           "'1000 ms' is 417 ms of motion",
           "LTD's README reports 80, 160, 320, 400, 1000 ms; PGBIG adds 560 ms",
           "the reference codes have no validation split; motionpred validates on the end of each action's "
           "longest training file (a tenth of the action's training frames)"),
)

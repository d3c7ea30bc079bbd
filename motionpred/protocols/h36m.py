"""h36m: Human3.6M exp-map files (the SRNN release) as Martinez, LTD, HisRep, siMLPe, PGBIG and
MSR-GCN score them (protocols.md §0-§2): angles on the 8 SRNN windows, 3D MPJPE on 256 or all.
"""

from __future__ import annotations

import re
from pathlib import PurePosixPath

from motionpred.protocols.base import (HORIZONS_25FPS, MS_PER_FRAME_25FPS, FileRole, JointSet, LengthVariant,
                                       Metric, Protocol, Splits, Table, WindowRule)
from motionpred.protocols.windows import SEED

SOURCE_FPS = 50.0
FRAME_STEP = 2
# The order LTD, HisRep, siMLPe and PGBIG list (and average) the actions in (§0.1).
ACTIONS = ("walking", "eating", "smoking", "discussion", "directions", "greeting", "phoning", "posing",
           "purchases", "sitting", "sittingdown", "takingphoto", "waiting", "walkingdog", "walkingtogether")
SUBACTIONS = (1, 2)
# The FK skeleton's 32 joints (§0.4, names as HisRep:utils/h36motion3d.py gives them).
JOINT_NAMES = ("Hips", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "Site", "LeftUpLeg", "LeftLeg",
               "LeftFoot", "LeftToeBase", "Site", "Spine", "Spine1", "Neck", "Head", "Site", "LeftShoulder",
               "LeftArm", "LeftForeArm", "LeftHand", "LeftHandThumb", "Site", "L_Wrist_End", "Site",
               "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightHandThumb", "Site", "R_Wrist_End",
               "Site")
PREDICTED_JOINTS = (2, 3, 4, 5, 7, 8, 9, 10, 12, 13, 14, 15, 17, 18, 19, 21, 22, 25, 26, 27, 29, 30)
IGNORED_JOINTS = (0, 1, 6, 11, 16, 20, 23, 24, 28, 31)
DUPLICATE_JOINTS = (16, 20, 23, 24, 28, 31)  # "joint_equal": set to the joint at the same place below
DUPLICATE_SOURCES = (13, 19, 22, 13, 27, 30)
STATIC_JOINTS = (0, 1, 6, 11)  # constant (their parent is the root): copied from the ground truth
# §1: the 48 exp-map channels LTD and HisRep predict (HisRep's dimensions_to_use).
ANGLE_CHANNELS = (6, 7, 8, 9, 12, 13, 14, 15, 21, 22, 23, 24, 27, 28, 29, 30, *range(36, 48), *range(51, 58),
                  60, 61, 62, *range(75, 82), 84, 85, 86)

TRAIN = tuple(f"S{n}" for n in (1, 6, 7, 8, 9))
VALIDATION = ("S11",)
TEST = ("S5",)
_SUBJECT = re.compile(r"^S\d+$")
_FILE = re.compile(r"^(?P<action>[a-z]+)_(?P<subaction>[12])\.txt$")


def assign(rel: PurePosixPath) -> FileRole | None:
    """The role of a file at `rel`: .../S<n>/<action>_<1|2>.txt of the 15 actions and the subjects of
    the LTD/HisRep/PGBIG split (S1, S6-S9 train, S11 validation, S5 test); None for anything else."""
    parts = rel.parts
    match = _FILE.match(rel.name.lower())
    if len(parts) < 2 or not _SUBJECT.match(parts[-2]) or match is None or match["action"] not in ACTIONS:
        return None
    subject = parts[-2]
    split = "train" if subject in TRAIN else "validation" if subject in VALIDATION else \
        "test" if subject in TEST else None
    if split is None:
        return None
    return FileRole(split=split, action=match["action"], subaction=int(match["subaction"]))


def _names(indices: tuple[int, ...]) -> tuple[str, ...]:
    return tuple(JOINT_NAMES[j] for j in indices)


PROTOCOL = Protocol(
    name="h36m",
    description="Human3.6M exp-map (SRNN release), S5 test: Euler L2 on the 8 SRNN windows (Martinez, LTD, "
                "HisRep), 3D MPJPE on 8, 256 (HisRep, siMLPe) or all windows (PGBIG; MSR-GCN)",
    data="h3.6m: <root>/S<subject>/<action>_<subaction>.txt, subaction 1 or 2, 99 columns (3 root "
         "translation + 32 exp-map triplets), 50 Hz",
    file_format="expmap",
    source_fps=SOURCE_FPS,
    frame_step=FRAME_STEP,
    step_divisor=None,
    fps=SOURCE_FPS / FRAME_STEP,
    decimation="keep every 2nd row starting at row 0: 50 -> 25 fps, T = ceil(rows / 2)",
    src_len=50,
    tgt_len=25,
    length_variants=(
        LengthVariant(50, 10, "Martinez, HisRep angles and 3D (short term)"),
        LengthVariant(10, 10, "LTD angles and 3D (short term)"),
        LengthVariant(10, 25, "LTD (long term), PGBIG, MSR-GCN 3D"),
    ),
    splits=(
        Splits(train=TRAIN, validation=VALIDATION, test=TEST, used_by="LTD, HisRep, PGBIG, siMLPe"),
        Splits(train=TRAIN + ("S11",), validation=(), test=("S5",), used_by="Martinez"),
    ),
    window_rules=(
        WindowRule("srnn8", "h36m_srnn_windows",
                   f"per action a fresh RandomState({SEED}); 8 alternating draws s = randint(16, T1 - 150), "
                   "randint(16, T2 - 150); first predicted frame s + 50; 4 subaction-1 windows then 4 of "
                   "subaction 2", "LTD, HisRep, PGBIG (angles; LTD 3D)"),
        WindowRule("srnn8-martinez", "h36m_srnn_windows",
                   "the srnn8 windows interleaved (sequence i is subaction (i mod 2) + 1); same mean",
                   "Martinez (order='interleaved')"),
        WindowRule("256", "h36m_256_windows",
                   "the srnn8 draws continued to 128 iterations: 128 windows per subaction, 256 per action",
                   "HisRep, siMLPe 3D (published numbers)"),
        WindowRule("all", "h36m_all_windows",
                   "every start 0..T - (I + O), stride 1, of both subactions; per-action mean, then the mean "
                   "over actions", "PGBIG (test_sample_num -1)"),
        WindowRule("all-msrgcn", "h36m_all_windows",
                   "starts range(T - 100), stride 1, whatever I and O (variant='msrgcn')", "MSR-GCN"),
    ),
    actions=ACTIONS,
    joint_sets=(
        JointSet("fk", tuple(range(len(JOINT_NAMES))), JOINT_NAMES,
                 "the 32-joint FK skeleton (mm); joints whose parent is 0 get no root rotation or translation"),
        JointSet("predicted_3d", PREDICTED_JOINTS, _names(PREDICTED_JOINTS), "the 22 joints (66 dims) models predict"),
        JointSet("ignored_3d", IGNORED_JOINTS, _names(IGNORED_JOINTS), "static joints and duplicates"),
        JointSet("duplicates_3d", DUPLICATE_JOINTS, _names(DUPLICATE_JOINTS),
                 f"set to the predicted joints {DUPLICATE_SOURCES}"),
        JointSet("static_3d", STATIC_JOINTS, _names(STATIC_JOINTS), "constant; copied from the ground truth"),
        JointSet("scored_3d", tuple(range(len(JOINT_NAMES))), JOINT_NAMES, "MPJPE is the mean over all 32 joints"),
    ),
    metrics=(
        Metric("euler_l2", "rad",
               "per-frame L2 norm over the Euler channels (§0.3 convention), global channels 0-5 zeroed, no "
               "per-joint averaging; LTD/HisRep: all 99 channels, unpredicted ones from the ground truth; "
               "Martinez: channels whose GT std over the window > 1e-4, unpredicted ones from the training "
               "mean; averaged over the 8 windows per action, then the mean over actions"),
        Metric("mpjpe", "mm",
               "per-frame Euclidean distance per joint, mean over all 32 joints (22 predicted, duplicates and "
               "static joints filled), averaged over windows per action, then the mean over actions"),
    ),
    horizons=HORIZONS_25FPS,
    cumulative=False,
    label_ms_per_frame=MS_PER_FRAME_25FPS,
    real_ms_per_frame=MS_PER_FRAME_25FPS,
    angle_channels=ANGLE_CHANNELS,
    tables=(
        Table("angles-srnn8", "euler_l2", "srnn8", "LTD, HisRep (angles)"),
        Table("angles-srnn8-martinez", "euler_l2", "srnn8-martinez", "Martinez et al. (translate.py)",
              channels="gt_std", fill="train_mean"),
        Table("3d-srnn8", "mpjpe", "srnn8", "LTD (3D)"),
        Table("3d-256", "mpjpe", "256", "HisRep, siMLPe (3D)"),
        Table("3d-all", "mpjpe", "all", "PGBIG"),
        Table("3d-all-msrgcn", "mpjpe", "all-msrgcn", "MSR-GCN"),
    ),
    notes=("published angle numbers use srnn8; published HisRep/siMLPe 3D numbers use 256, PGBIG's use all",
           "the data is licence-restricted: the window rules are checked against the draws of protocols.md §5"),
)

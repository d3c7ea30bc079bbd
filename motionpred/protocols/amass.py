"""amass: AMASS 3D as HisRep and siMLPe score it (protocols.md §4): BMLrub test, 50 -> 25 frames,
every 5th start, 18 joints of a mean-shape SMPL-H skeleton, MPJPE in mm with windows pooled.
"""

from __future__ import annotations

from pathlib import PurePosixPath

from motionpred.protocols.base import (HORIZONS_25FPS, MS_PER_FRAME_25FPS, FileRole, JointSet, Metric, Protocol,
                                       Splits, Table, WindowRule)
from motionpred.protocols.windows import AMASS_STRIDE

STEP_DIVISOR = 25  # step = int(mocap_framerate // 25)
WINDOW_STRIDE = AMASS_STRIDE  # HisRep --skip_rate 5, siMLPe shift_step 5 (protocols.windows)
TRAIN = ("CMU", "MPI_Limits", "TotalCapture", "Eyes_Japan_Dataset", "KIT", "EKUT", "TCD_handMocap", "ACCAD")
VALIDATION = ("HumanEva", "MPI_HDM05", "SFU", "MPI_mosh")
TEST = ("BioMotionLab_NTroje",)
NUM_BODY_JOINTS = 22  # SMPL-H's first 22 joints; the 30 hand joints are dropped
# siMLPe skips files with fewer raw frames (they give no window after decimation anyway).
MIN_RAW_FRAMES = 75


def assign(rel: PurePosixPath) -> FileRole | None:
    """The role of a file at `rel`: <dataset>/<subject>/<file>.npz (any depth below the dataset
    folder) of a dataset in the train, validation or test lists; None for anything else."""
    if rel.suffix.lower() != ".npz":
        return None
    for part in rel.parts[:-1]:
        for split, names in (("train", TRAIN), ("validation", VALIDATION), ("test", TEST)):
            if part in names:
                return FileRole(split=split, action=part)
    return None


SCORED_JOINTS = tuple(range(4, NUM_BODY_JOINTS))  # joints 0-3 are constant once the root rotation is zeroed
SCORED_NAMES = ("L_knee", "R_knee", "spine2", "L_ankle", "R_ankle", "spine3", "L_foot", "R_foot", "neck",
                "L_collar", "R_collar", "head", "L_shoulder", "R_shoulder", "L_elbow", "R_elbow", "L_wrist",
                "R_wrist")

PROTOCOL = Protocol(
    name="amass",
    description="AMASS 3D (HisRep, siMLPe): BMLrub test, 50 -> 25 frames, every 5th window pooled, MPJPE (mm) "
                "over 18 joints",
    data="AMASS: <dataset>/<subject>/*.npz with a 'poses' key (SMPL-H, 52 joints x axis-angle); the "
         "older release's dataset folder names",
    file_format="amass",
    source_fps=None,
    frame_step=None,
    step_divisor=STEP_DIVISOR,
    fps=25.0,
    decimation="keep every step-th frame from 0, step = int(mocap_framerate // 25): 100 and 250 Hz give 25 fps, "
               "but 60 and 120 Hz give 30 fps; the tables still label 40 ms per frame",
    src_len=50,
    tgt_len=25,
    length_variants=(),
    splits=(Splits(train=TRAIN, validation=VALIDATION, test=TEST, used_by="HisRep (siMLPe: no validation)"),),
    window_rules=(
        WindowRule("stride5", "strided_starts",
                   f"every start 0, {WINDOW_STRIDE}, {2 * WINDOW_STRIDE}, ... <= T - 75 of every test sequence; "
                   "all windows pooled (no per-sequence averaging)", "HisRep, siMLPe"),
    ),
    actions=(),
    joint_sets=(
        JointSet("fk", tuple(range(NUM_BODY_JOINTS)),
                 note="SMPL-H body joints, mean-shape skeleton (§4), root rotation zeroed, translation ignored"),
        JointSet("scored_3d", SCORED_JOINTS, SCORED_NAMES, "SMPL indices 4..21 (54 dims)"),
    ),
    metrics=(Metric("mpjpe", "mm",
                    "per-frame Euclidean distance per joint, mean over the 18 scored joints, summed over all "
                    "windows and divided by their number"),),
    horizons=HORIZONS_25FPS,
    cumulative=False,
    label_ms_per_frame=MS_PER_FRAME_25FPS,
    real_ms_per_frame=None,  # 40 ms at 100/250 Hz, 33.3 ms at 60/120 Hz
    tables=(Table("3d-stride5", "mpjpe", "stride5", "HisRep, siMLPe (AMASS-BMLrub)"),),
    notes=("files with fewer than 75 raw frames give no window (siMLPe skips them)",),
)

"""cmu60: the project's own protocol on the CMU set of Li et al., described unchanged.

It is what `motionpred prepare` and `evaluate` do by default (dataset.py's PrepareConfig defaults,
../shared/data/README.md "cmu60"): the paper's AMASS setting carried over to this small set.
"""

from __future__ import annotations

from motionpred.protocols.base import Metric, Protocol, Splits, WindowRule

# dataset.PrepareConfig's defaults; written out here because protocols sit below dataset.py in the chain.
FPS = 60.0
SOURCE_FPS = 120.0
SRC_LEN = 120  # 2 s observed
TGT_LEN = 24  # 400 ms predicted
EVAL_STRIDE = 30  # dataset.PROTOCOL_EVAL_STRIDE
# fairmotion's evaluation window (dataset.EVAL_PRESETS["fairmotion"]): 180 frames every 120.
FAIRMOTION_WINDOW, FAIRMOTION_STRIDE = 180, 120

PROTOCOL = Protocol(
    name="cmu60",
    description="the project's protocol (the paper's AMASS setting) on the CMU set of Li et al.; "
                "fairmotion's cumulative Euler MAE",
    data="cmu-expmap: {train,test}/<action>/<action>_<n>.txt (ConvS2S release), every action folder",
    file_format="expmap",
    source_fps=SOURCE_FPS,
    frame_step=2,
    step_divisor=None,
    fps=FPS,
    decimation="120 -> 60 fps: keep every 2nd frame, starting with the first",
    src_len=SRC_LEN,
    tgt_len=TGT_LEN,
    length_variants=(),
    splits=(Splits(train=("train/ less each action's highest-numbered file",),
                   validation=("the highest-numbered train/ file of each action",),
                   test=("test/",), used_by="motionpred prepare (layout splitting)"),),
    window_rules=(
        WindowRule("every30", "strided_starts",
                   f"windows of src_len + tgt_len = {SRC_LEN + TGT_LEN} frames every {EVAL_STRIDE} frames from "
                   "the start of each validation and test file", "motionpred (default)"),
        WindowRule("fairmotion", "strided_starts",
                   f"{FAIRMOTION_WINDOW}-frame windows every {FAIRMOTION_STRIDE} frames, of which the first "
                   f"{SRC_LEN + TGT_LEN} are used (prepare --eval-windowing fairmotion)", "fairmotion"),
    ),
    actions=(),
    joint_sets=(),  # the metric picks its joints per window: those whose target angles vary
    metrics=(Metric("fairmotion_mae", "rad",
                    "fairmotion's Euler MAE: per-frame L2 norm over the Euler angles of the joints whose target "
                    "angle varies, averaged over windows, summed cumulatively up to the horizon"),),
    horizons=(5, 11, 17, 23),  # cumulative up to frames 6, 12, 18, 24 (1-based)
    cumulative=True,
    label_ms_per_frame=1000.0 / FPS,
    real_ms_per_frame=1000.0 / FPS,
    notes=("overall and per action; the error at a horizon is cumulative, not the per-frame error of the "
           "published tables",),
)

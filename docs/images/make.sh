#!/bin/sh
# Regenerates the README's example images in docs/images/ with the real commands, on the CMU
# benchmark. The runs are small and quick (2 minutes of training each, 30 s per sweep combination,
# on a 2-core CPU): the pictures show the tools, not well-trained models. Runs and the sweep that
# already exist under $WORK are reused, not trained again.
#
#   MOTIONPRED_DATA=../shared/data sh docs/images/make.sh
set -e
PY=${PY:-.venv/bin/python}
MP="$PY -m motionpred"
DATA=${DATA:-/tmp/cmu60h}
WORK=${WORK:-/tmp/motionpred-images}
OUT=docs/images

[ -f "$DATA/meta.json" ] || $MP prepare "${MOTIONPRED_DATA:?set MOTIONPRED_DATA}/cmu-expmap" --out "$DATA" -q

# two optimizers, the paper's Fig. 4
for opt in "adam 0.001" "sgd 0.01"; do
    set -- $opt
    [ -f "$WORK/runs/st_attention_$1/best.pt" ] ||
        $MP train --data "$DATA" --model st_attention --set model.residual=true --set model.hidden=64 \
            --set model.ff_hidden=256 --set data.train_stride=30 --loss mse+outlier:vel=0.01,acc=0.01 \
            --optimizer "$1" --lr "$2" --max-minutes 2 --epochs 40 --out "$WORK/runs/st_attention_$1" -q
done
ADAM="$WORK/runs/st_attention_adam"
SGD="$WORK/runs/st_attention_sgd"

$MP plot curves "$ADAM" "$SGD" --labels "Adam (lr 1e-3),SGD (lr 1e-2)" --out $OUT/curves.png --overwrite
$MP plot horizon "$ADAM" "$SGD" --labels "Adam,SGD" --data "$DATA" --out $OUT/horizon.png --overwrite
# the paper's Fig. 2
$MP plot joint --data "$DATA" --joint ltibia --axis x --clip train/jumping/jumping_2 --out $OUT/joint.png --overwrite
# the paper's Fig. 5, in miniature (resumable: a second call trains nothing)
$MP sweep --data "$DATA" --model st_attention --grid model.hidden=32,64 --grid loss.outlier.vel=0,0.01 \
    --set model.residual=true --set model.ff_hidden=256 --set data.train_stride=30 \
    --loss mse+outlier:acc=0.01 --max-minutes 0.5 --epochs 20 --out "$WORK/sweep_cmu" -q
$MP plot sweep "$WORK/sweep_cmu" --out $OUT/sweep.png --overwrite
# a trained model beside zero-velocity on the same test window (walking), in real time
$MP render "$ADAM" --model zero_velocity --data "$DATA" --split test --window 42 --grid --out $OUT/render.gif --overwrite

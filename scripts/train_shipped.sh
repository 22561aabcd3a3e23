#!/usr/bin/env bash
# The exact recipe of the supernet shipped in easnet_search/assets/ (CPU only, synthetic data only).
# Seven runs, each resumable: run the script again after an interruption and it continues where it stopped.
#   1. 2026-12-14 (61 min): 600 full-network steps and 4 x 40 shrinking steps on 144x288 scenes
#      rendered at the crop size, disparities up to 96 px;
#   2. 2026-12-15 (~90 min): 2200 more full-network steps from run 1's result, on random 144x288 crops
#      of 288x576 scenes with 10-28 layers (scene scale and disparity range of Scene Flow at half resolution);
#   3. 2026-12-15 (19 min): the four shrinking stages again, gently (50 steps each at 2e-4), from run 2's result
#      (shipped until 2026-12-16);
#   4. 2026-12-16 (72 min): 1600 full-network steps in a Scene Flow-like world (thin structures, textureless layers);
#   7-10. 2026-12-16 (2 h 28 min): that world at two scales; 900 full-network steps, the four shrinking stages with
#      the sandwich rule, then 280 full-space steps with the full sandwich rule (shipped since 2026-12-16;
#      BENCHMARKS.md, "The shipped supernet").
# (Runs 5 and 6, shrinking run 4 at 2e-4, measured worse and are in scripts/train_experiment_thin.sh.)
# Usage: scripts/train_shipped.sh [OUT_DIR]   (it writes the final supernet to easnet_search/assets/)
set -euo pipefail
out=${1:-runs/shipped}
. "$(dirname "$0")/train_common.sh"

ship() {  # ship SRC DST THIN PLAIN: SRC with EASNet-L's BN statistics stored, as fp16 at DST
  python - "$@" <<'PY'
import sys

import torch

from easnet_search import EASNet, deploy
from easnet_search.modules.bn_recalibration import recalibrate_bn

src, dst, thin, plain = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
# the 8 deployment calibration batches, rendered in the world SRC was trained in
deploy.RECALIBRATION_THIN, deploy.RECALIBRATION_PLAIN = thin, plain
net = EASNet.load(src)
recalibrate_bn(net, deploy.recalibration_batches(8), net.trace)  # trace with no arch runs the largest, EASNet-L
net.save(dst, dtype=torch.float16)
PY
}

run "$out/1-first" --synthetic-max-disp 96 --large-steps 600 --stage-steps 40 --lr-large 1e-3 --lr-stage 5e-4 \
  --seed 0
run "$out/2-large" --synthetic-size 288x576 --synthetic-max-disp 96 --synthetic-layers 10-28 --stages large \
  --large-steps 2200 --lr-large 1e-3 --seed 1 --init "$out/1-first/supernet.safetensors"
run "$out/3-shrink" --synthetic-size 288x576 --synthetic-max-disp 96 --synthetic-layers 10-28 \
  --stages kernel,depth,width,scale --stage-steps 50 --lr-stage 2e-4 --seed 2 \
  --init "$out/2-large/supernet.safetensors"
# run 3 as it was shipped (fp16, EASNet-L's statistics in its own world): what run 4 continued from
[ -f "$out/3-shrink/shipped_fp16.safetensors" ] ||
  ship "$out/3-shrink/supernet.safetensors" "$out/3-shrink/shipped_fp16.safetensors" 0 0

# 4. 2026-12-16: a Scene Flow-like world (thin structures: poles, wires, fences, 30 % of the layers,
#    nearer than the rest; textureless surfaces, 10 %), 1600 more full-network steps at 5e-4 (halved at 640, 1280).
thin=(--synthetic-size 288x576 --synthetic-max-disp 96 --synthetic-layers 10-28 --synthetic-thin 0.3
  --synthetic-plain 0.1)
run "$out/4-large" "${thin[@]}" --stages large --large-steps 1600 --lr-large 5e-4 --seed 3 \
  --init "$out/3-shrink/shipped_fp16.safetensors"

# 7-10. 2026-12-16: run 4's world seen at two scales. Every other scene is the same world zoomed 1.875x
#    (540x1080, disparities to 180 px), because at 540x960 the real pair's disparities (to 153 px) and thin bars are
#    twice the size of anything a 288x576 scene with disparities to 96 px holds.
zoom=("${thin[@]}" --synthetic-scales 1,1.875)
# 7. 900 full-network steps at 2.5e-4 (halved at 360 and 720).
run "$out/7-zoom" "${zoom[@]}" --stages large --large-steps 900 --lr-large 2.5e-4 --seed 7 \
  --init "$out/4-large/supernet.safetensors"
# 8. the four shrinking stages with the sandwich rule, 30 steps each at 1e-4 (halved every 12): below the rate the
#    large stage ended at, so that shrinking does not undo it (runs 5 and 6 shrank at 2e-4 and lost EASNet-L).
run "$out/8-shrink" "${zoom[@]}" --stages kernel,depth,width,scale --stage-steps 30 --lr-stage 1e-4 --seed 8 \
  --sandwich --init "$out/7-zoom/supernet.safetensors"
# 9. the full-space stage, 40 steps at 1e-4 (halved every 16) with the full sandwich rule: every step trains
#    EASNet-L, EASNet-S (the space's smallest) and 4 sampled sub-networks, because run 8 left S behind.
run "$out/9-sandwich" "${zoom[@]}" --stages scale --stage-steps 40 --lr-stage 1e-4 --seed 9 \
  --sandwich --sandwich-smallest --init "$out/8-shrink/supernet.safetensors"
# 10. 240 more of run 9's steps (1e-4, halved every 96): they turned the sampled sub-networks around.
run "$out/10-sandwich" "${zoom[@]}" --stages scale --stage-steps 240 --lr-stage 1e-4 --seed 10 \
  --sandwich --sandwich-smallest --init "$out/9-sandwich/supernet.safetensors"

# Store EASNet-L's BN statistics (the 8 deployment calibration batches of easnet_search/deploy.py, in the training
# world) in the shipped file, so that the supernet run directly as EASNet-L is right; extract() recalibrates every
# sub-network from reset by default, so this changes no figure.
ship "$out/10-sandwich/supernet.safetensors" easnet_search/assets/supernet.safetensors 0.3 0.1

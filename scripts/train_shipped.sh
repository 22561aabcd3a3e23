#!/usr/bin/env bash
# The exact recipe of the supernet shipped in easnet_search/assets/ (CPU only, synthetic data only).
# Three runs, each resumable: run the script again after an interruption and it continues where it stopped.
#   1. session 1 (61 min): 600 full-network steps and 4 x 40 shrinking steps on 144x288 scenes
#      rendered at the crop size, disparities up to 96 px;
#   2. session 3 (2026-12-15, ~90 min): 2200 more full-network steps from run 1's result, on random 144x288 crops
#      of 288x576 scenes with 10-28 layers (scene scale and disparity range of Scene Flow at half resolution);
#   3. session 3 (19 min): the four shrinking stages again, gently (50 steps each at 2e-4), from run 2's result.
# (Session 6 continued this supernet in a Scene Flow-like world, scripts/train_experiment_thin.sh; the result was
#  worse on the real pair for EASNet-L and -M and was not shipped: BENCHMARKS.md, "Session 6 training experiment".)
# (The shipped run 2 started from the fp16 copy of run 1 that session 1 committed to easnet_search/assets/.)
# Usage: scripts/train_shipped.sh [OUT_DIR]   (it writes the final supernet to easnet_search/assets/)
set -euo pipefail
out=${1:-runs/shipped}
. "$(dirname "$0")/train_common.sh"

run "$out/1-first" --synthetic-max-disp 96 --large-steps 600 --stage-steps 40 --lr-large 1e-3 --lr-stage 5e-4 \
  --seed 0
run "$out/2-large" --synthetic-size 288x576 --synthetic-max-disp 96 --synthetic-layers 10-28 --stages large \
  --large-steps 2200 --lr-large 1e-3 --seed 1 --init "$out/1-first/supernet.safetensors"
run "$out/3-shrink" --synthetic-size 288x576 --synthetic-max-disp 96 --synthetic-layers 10-28 \
  --stages kernel,depth,width,scale --stage-steps 50 --lr-stage 2e-4 --seed 2 \
  --init "$out/2-large/supernet.safetensors"
# 4. Store EASNet-L's BN statistics (the 8 deployment calibration batches, easnet_search/deploy.py) in the shipped
#    file, so that the supernet run directly as EASNet-L is right; extract() recalibrates every sub-network from
#    reset by default, so this changes no figure.
python - "$out/3-shrink/supernet.safetensors" <<'PY'
import sys

import torch

from easnet_search import EASNet
from easnet_search.deploy import calibration_batches
from easnet_search.modules.calibration import recalibrate_bn

net = EASNet.load(sys.argv[1])
recalibrate_bn(net, calibration_batches(8), net.trace)  # trace with no arch runs the largest, EASNet-L
net.save("easnet_search/assets/supernet.safetensors", dtype=torch.float16)
PY

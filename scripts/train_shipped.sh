#!/usr/bin/env bash
# The exact recipe of the supernet shipped in easnet_search/assets/ (CPU, about 70 minutes on an idle 2-core machine).
# Resumable: run it again after an interruption and it continues from runs/shipped/checkpoint.pt.
set -euo pipefail
out=${1:-runs/shipped}
resume=()
[ -f "$out/checkpoint.pt" ] && resume=(--resume)
easnet train --out "$out" --data synthetic --crop 144x288 --batch-size 4 --synthetic-max-disp 96 \
  --recipe scaled --large-steps 600 --stage-steps 40 --lr-large 1e-3 --lr-stage 5e-4 \
  --workers 1 --seed 0 --checkpoint-every 25 --log-every 10 "${resume[@]}"

#!/usr/bin/env bash
# Issue 29's experiment: does in-place distillation help the small sub-networks? Two arms from the shipped
# supernet, on the same step budget, the same seed (so the same scenes and the same sampled sub-networks) and the
# shipped recipe's world (scripts/train_shipped.sh, runs 7-10): the full-space stage with the full sandwich rule
# (EASNet-L, EASNet-S and sampled sub-networks every step), one arm plain, the other with `easnet train --distill`
# (every sub-network but L also learns L's detached outputs of the same step). Resumable: run it again after an
# interruption. Then bench/evaluate.py (--supernet NAME=PATH each) compares them with the shipped supernet (BENCHMARKS.md,
# "In-place distillation").
# Usage: scripts/train_experiment_distill.sh [OUT_DIR]
#   env: STEPS, LR, SUBNETS, WEIGHT, PRECISION (--fp32, the faster here, or ""), ARMS ("plain distill", or one)
set -euo pipefail
out=${1:-runs/distill}
. "$(dirname "$0")/train_common.sh"
steps=${STEPS:-100}
lr=${LR:-5e-5}
subnets=${SUBNETS:-4}
weight=${WEIGHT:-1}
precision=${PRECISION---fp32}
zoom=(--synthetic-size 288x576 --synthetic-max-disp 96 --synthetic-layers 10-28 --synthetic-thin 0.3
  --synthetic-plain 0.1 --synthetic-scales 1,1.875)
# the rate starts at twice the 2.5e-5 that run 10 ended at and halves after 40 % and 80 % of the steps
arm=("${zoom[@]}" --stages scale --stage-steps "$steps" --lr-stage "$lr" --subnets-per-step "$subnets" --seed 29
  --sandwich --sandwich-smallest --no-progress --init easnet_search/assets/supernet.safetensors $precision)
for name in ${ARMS:-plain distill}; do
  case $name in
    plain) run "$out/plain" "${arm[@]}" ;;
    distill) run "$out/distill" "${arm[@]}" --distill "$weight" ;;
    *) echo "unknown arm $name (plain, distill)" >&2; exit 2 ;;
  esac
done

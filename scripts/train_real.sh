#!/usr/bin/env bash
# Issue 42's long job: the shipped supernet adapted to real scenes, one resumable background run that any session
# continues. Every step trains EASNet-L, the space's smallest (EASNet-S) and one sampled sub-network (the sandwich
# rule) on
#   - synthetic scenes, half of them the object world (slanted, curved and folded objects, thin, textureless and
#     repetitive surfaces, two cameras' differences), half the shipped recipe's layered world, rendered at 270x480
#     (disparities to 96 px) and 540x960 (to 192 px) and cropped to 144x288, supervised; and
#   - a real unlabeled Middlebury pair (../shared/data/real-unlabeled), rescaled 0.6-1.4x (at most to 192 px of
#     disparity) and cropped alike,
#     self-supervised: photometric, left-right consistency, smoothness, SGBM pseudo-labels (cached in the run).
# Every 100 steps (and before the first) it scores EASNet-L (r=2) and M (r=1) at 540x960 and S (r=0) at 270x480 on
# the 12 real pairs of ../shared/data/real-pairs (measuring only, never trained on) and on the synthetic held-out
# set, logs it to metrics.jsonl and keeps best.safetensors (+ best-metrics.json) when the mean real EPE improves and
# the synthetic EPE is within 0.05 px of the start's. Checkpoints (checkpoint.pt: weights, Adam, schedule, RNG,
# step, elapsed time) are written atomically every 20 steps; the log is train.log.
# fp32: this machine (AMD EPYC, no AVX-512/AMX) emulates bf16 about 10x slower. Two threads that sleep rather than
# spin while waiting (OMP_WAIT_POLICY=PASSIVE), because other work shares the two cores; `kill -STOP` / `-CONT` of
# the process is harmless (no wall-clock timeouts inside training).
# Usage: scripts/train_real.sh [OUT_DIR]   starts the job in the background, resuming from OUT_DIR's checkpoint;
#        it does nothing when the job already runs. Stop it with kill <pid in OUT_DIR/train.pid>.
# Then: python scripts/runs_summary.py OUT_DIR -o bench/results/real-adapt/runs-summary
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/real-adapt}
mkdir -p "$out"
if [ -f "$out/train.pid" ] && kill -0 "$(cat "$out/train.pid")" 2>/dev/null; then
  echo "already running: pid $(cat "$out/train.pid") ($out/train.log)"
  exit 0
fi
# a new machine: continue from the committed state (train_state/README.md), not from the shipped weights
if [ ! -f "$out/checkpoint.pt" ] && [ -f train_state/real-adapt/checkpoint.pt ]; then
  cp train_state/real-adapt/checkpoint.pt train_state/real-adapt/eval_state.json "$out/"
  echo "resuming from the committed train_state/real-adapt (step $(python3 -c 'import json; print(json.load(open("train_state/real-adapt/eval_state.json"))["last_step"])'))"
fi
args=(--out "$out" --data synthetic --crop 144x288 --batch-size 2 --workers 1
  --recipe scaled --stages scale --stage-steps 100000 --lr-stage 5e-5
  --subnets-per-step 3 --sandwich --sandwich-smallest
  --synthetic-size 270x480 --synthetic-max-disp 96 --synthetic-scales 1,2 --synthetic-layers 10-28
  --synthetic-thin 0.3 --synthetic-plain 0.1 --synthetic-objects 0.5
  --real-unlabeled --real-batch-size 1 --real-scales 0.6-1.4
  --loss-supervised 1 --loss-photometric 5 --loss-lr 0.05 --loss-smooth 0.1 --loss-pseudo 0.5
  --eval-every 100 --eval-synthetic 16
  --init easnet_search/assets/supernet.safetensors --fp32
  --checkpoint-every 20 --log-every 5 --seed 42 --no-progress --log-file "$out/train.log" --resume)
easnet=easnet
[ -x .venv/bin/easnet ] && easnet=.venv/bin/easnet
OMP_NUM_THREADS=${OMP_NUM_THREADS:-2} OMP_WAIT_POLICY=PASSIVE \
  nohup "$easnet" train "${args[@]}" >>"$out/console.log" 2>&1 &
echo $! >"$out/train.pid"
echo "started pid $! (log $out/train.log, console $out/console.log)"

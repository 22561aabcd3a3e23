#!/usr/bin/env bash
# The one prepared GPU training call (issue 14): continue the shipped supernet on a lent CUDA machine within the
# device tool's 10-minute command limit, and bring the result back small enough to return (fp16, 10 MB).
# The world is runs 7-10's (BENCHMARKS.md, "The shipped supernet"): thin structures and
# textureless layers, at Scene Flow's half and full scales. Two time-boxed phases, each checkpointed every 50
# steps, so whatever the time allows comes back:
#   1. the full network (`large`) for LARGE_SECONDS;
#   2. the full-space stage (`scale`) with the full sandwich rule (largest + smallest + 4 sampled) and in-place
#      distillation to the largest (`--distill DISTILL`, 0 turns it off) for SHRINK_SECONDS, from phase 1's weights.
# Device call:   run(command="bash scripts/train_gpu.sh", timeout_s=600)   (needs nothing installed: torch,
#                numpy, safetensors and tqdm are in the machine's image; the package runs from the checkout)
# Tested on the CPU at a tiny size (tests/train/test_train_gpu_script.py): DEVICE=cpu LARGE_STEPS=1 SHRINK_STEPS=1
#                CROP=48x96 SCENE=96x192 DISP=24 BATCH=1 WORKERS=0 OUT=/tmp/gpu bash scripts/train_gpu.sh
# Back here:     python bench/evaluate.py --supernet shipped=easnet_search/assets/supernet.safetensors \
#                  --supernet gpu=$files_at/supernet_fp16.safetensors --thin 0.3 --plain 0.1 --sampled 16
#                  --resolutions 270x480,360x640,540x960 (the presets and 16 sampled sub-networks, both supernets).
set -uo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
out=${OUT:-runs/gpu}
device=${DEVICE:-cuda}
large_s=${LARGE_SECONDS:-300}
shrink_s=${SHRINK_SECONDS:-170}
large_steps=${LARGE_STEPS:-100000}
shrink_steps=${SHRINK_STEPS:-100000}
distill=${DISTILL:-1}
crop=${CROP:-144x288}
scene=${SCENE:-288x576}
disp=${DISP:-96}
batch=${BATCH:-16}
workers=${WORKERS:-14}
work=${WORK:-/tmp/easnet-gpu}
mkdir -p "$out" "$work"
py=${PYTHON:-python3}
world=(--data synthetic --crop "$crop" --synthetic-size "$scene" --synthetic-max-disp "$disp" --synthetic-layers 10-28
  --synthetic-thin 0.3 --synthetic-plain 0.1 --synthetic-scales 1,1.875 --batch-size "$batch" --workers "$workers"
  --device "$device" --checkpoint-every 50 --log-every 10 --no-progress)

export_weights() {  # export_weights RUN_DIR DEST: the run's newest weights (final file, else its checkpoint)
  "$py" - "$1" "$2" <<'PY'
import sys
from pathlib import Path

import torch

from easnet_search import EASNet
from easnet_search.train.checkpoint import load_checkpoint

run, dest = Path(sys.argv[1]), sys.argv[2]
if (run / "supernet.safetensors").is_file():
    net = EASNet.load(run / "supernet.safetensors")
else:
    ckpt = load_checkpoint(run / "checkpoint.pt")
    net = EASNet()
    net.load_state_dict(ckpt["model"])
    print(f"{run}: checkpoint at stage {ckpt['stage_index']} step {ckpt['step']}")
net.save(dest, dtype=torch.float16)
print(f"wrote {dest}")
PY
}

nvidia-smi -L 2>/dev/null || true
# Step counts (by default) far beyond what the time allows: the timeout ends each phase, and the rate halves only late
# (after 40 % of the steps), so each phase runs at its starting rate.
timeout --signal=INT "$large_s" "$py" -m easnet_search train --out "$work/large" "${world[@]}" --stages large \
  --large-steps "$large_steps" --lr-large 2.5e-4 --seed 11 --init easnet_search/assets/supernet.safetensors
export_weights "$work/large" "$work/large.safetensors" || exit 1
timeout --signal=INT "$shrink_s" "$py" -m easnet_search train --out "$work/shrink" "${world[@]}" --stages scale \
  --stage-steps "$shrink_steps" --lr-stage 1e-4 --sandwich --sandwich-smallest --distill "$distill" --seed 12 \
  --init "$work/large.safetensors"
export_weights "$work/shrink" "$out/supernet_fp16.safetensors" || export_weights "$work/large" \
  "$out/supernet_fp16.safetensors"
cp "$work/large/metrics.jsonl" "$out/large_metrics.jsonl" 2>/dev/null
cp "$work/shrink/metrics.jsonl" "$out/shrink_metrics.jsonl" 2>/dev/null
ls -la "$out"

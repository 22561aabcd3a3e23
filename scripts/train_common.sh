# Sourced by scripts/train_*.sh: the shared training options and a resumable run step.
common=(--data synthetic --crop 144x288 --batch-size 4 --recipe scaled --workers 1 --checkpoint-every 25
  --log-every 10)

run() {  # run DIR ARGS...: a training run that resumes when its checkpoint exists and is skipped when done
  local dir=$1
  shift
  [ -f "$dir/supernet.safetensors" ] && return 0
  local resume=()
  [ -f "$dir/checkpoint.pt" ] && resume=(--resume)
  easnet train --out "$dir" "${common[@]}" "$@" "${resume[@]}"
}

#!/usr/bin/env bash
# GPU cost of the paper presets, random weights (no downloads). On a CUDA machine:
#     bash scripts/gpu_bench.sh [OUT_DIR]          (default outputs/gpu_bench)
# 1. inference latency of each paper preset (bf16): futureduet bench latency
# 2. one timed training step of each paper preset with every memory switch that fits one GPU:
#      a. bf16 + gradient checkpointing + AdamW            (the reference; may run out of memory)
#      b. bf16 + gradient checkpointing + 8-bit AdamW       (needs bitsandbytes)
#      c. ZeRO-2 with CPU-offloaded optimizer, 1 GPU        (needs deepspeed)
#      d. FSDP with CPU offload, 1 GPU
#    each reporting step time, peak memory and MFU (bench/train_bench.py), an OOM as "oom": true.
# 3. OUT_DIR/summary.md: one table of all of it.
# Env: PY (python, default .venv/bin/python), BATCH (per-GPU batch, default 1; Fast-WAM used 16),
#      STEPS (timed steps, default 3), PRESETS (default "paper-robotwin paper-libero"),
#      MINIATURE=1 runs everything on CPU with miniature configs (how the script is tested).
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-outputs/gpu_bench}
PY=${PY:-.venv/bin/python}
BATCH=${BATCH:-1}
STEPS=${STEPS:-3}
PRESETS=${PRESETS:-"paper-robotwin paper-libero"}
mkdir -p "$OUT"

EXTRA=()
LAT_DEVICE=()
if [[ "${MINIATURE:-0}" == 1 ]]; then
  EXTRA=(--miniature --device cpu --mixed-precision no)
  LAT_DEVICE=(--device cpu --runs 2 --warmup 1)
else
  "$PY" -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)" \
    || { echo "gpu_bench: no CUDA device (set MINIATURE=1 to exercise the script on CPU)" >&2; exit 2; }
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.csv" || true
fi
has() { "$PY" -c "import $1" 2>/dev/null; }
ACC=("$PY" -m accelerate.commands.launch --num_machines 1 --dynamo_backend no)

status=0
for P in $PRESETS; do
  echo "== $P: latency"
  if [[ "${MINIATURE:-0}" == 1 ]]; then
    echo '{"skipped": "latency bench has no miniature mode"}' > "$OUT/latency_$P.json"
  else
    "$PY" -m futureduet bench latency --config "$P" --dtype bfloat16 --out "$OUT/latency_$P.json" "${LAT_DEVICE[@]}" || status=1
  fi
  common=(--config "$P" --batch-size "$BATCH" --steps "$STEPS" --warmup 1 "${EXTRA[@]}")
  echo "== $P: train a (bf16 + checkpointing + AdamW)"
  "$PY" -m futureduet bench train "${common[@]}" --gradient-checkpointing --out "$OUT/train_${P}_a_adamw.json"
  echo "== $P: train b (bf16 + checkpointing + 8-bit AdamW)"
  if has bitsandbytes; then
    "$PY" -m futureduet bench train "${common[@]}" --gradient-checkpointing --optimizer adamw8bit \
      --out "$OUT/train_${P}_b_adamw8bit.json"
  else
    echo '{"skipped": "bitsandbytes not installed"}' > "$OUT/train_${P}_b_adamw8bit.json"
  fi
  echo "== $P: train c (DeepSpeed ZeRO-2, optimizer offloaded to CPU, 1 GPU)"
  if has deepspeed && [[ "${MINIATURE:-0}" != 1 ]]; then
    "${ACC[@]}" --config_file configs/accelerate/deepspeed_zero2_offload_1gpu.yaml -m futureduet bench train \
      "${common[@]}" --gradient-checkpointing --out "$OUT/train_${P}_c_zero2_offload.json"
  else
    echo '{"skipped": "deepspeed not installed (or CPU miniature run)"}' > "$OUT/train_${P}_c_zero2_offload.json"
  fi
  echo "== $P: train d (FSDP + CPU offload, 1 GPU)"
  if [[ "${MINIATURE:-0}" != 1 ]]; then
    "${ACC[@]}" --config_file configs/accelerate/fsdp_offload_1gpu.yaml -m futureduet bench train \
      "${common[@]}" --gradient-checkpointing --out "$OUT/train_${P}_d_fsdp_offload.json"
  else
    echo '{"skipped": "FSDP needs CUDA"}' > "$OUT/train_${P}_d_fsdp_offload.json"
  fi
done
"$PY" -m futureduet bench train summarize "$OUT" > "$OUT/summary.md" || status=1
cat "$OUT/summary.md"
exit $status

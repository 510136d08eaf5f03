#!/usr/bin/env bash
# bf16 vs fp32 on the CPU: does tiny train the same? (docs/performance.md, "bf16 equivalence")
#     bash scripts/precision_equivalence.sh DATA CACHE TEACHER [OUT_DIR]
# DATA/CACHE/TEACHER: an mw-quick dataset, its target cache and wrist teacher (`make demo` leaves
# them in demo_out/). For each seed and precision: `futureduet train` (same recipe, same data
# order), then `futureduet eval sim` of the deployed model on mw-quick; finally
# `futureduet bench precision OUT_DIR` compares the loss curves (bf16 inside fp32's seed spread?)
# and lists success. Re-running skips finished trainings and evaluations.
# Env: PY (default .venv/bin/python), SEEDS (default "0 1 2"), STEPS (default 1000),
#      EPISODES (eval episodes per task, default 10), PRECISIONS (default "no bf16").
# The issue's full check (3 seeds x 1,000 steps x 2 precisions) costs about 6 trainings of
# ~10 min each on one core; run it on a quiet machine.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:?usage: precision_equivalence.sh DATA CACHE TEACHER [OUT_DIR]}
CACHE=${2:?cache}
TEACHER=${3:?teacher}
OUT=${4:-outputs/precision}
PY=${PY:-.venv/bin/python}
SEEDS=${SEEDS:-"0 1 2"}
STEPS=${STEPS:-1000}
EPISODES=${EPISODES:-10}
PRECISIONS=${PRECISIONS:-"no bf16"}
for P in $PRECISIONS; do
  for S in $SEEDS; do
    R="$OUT/$P/seed_$S"
    if [[ ! -f "$R/run/summary.json" ]]; then
      rm -rf "$R/run"
      "$PY" -m futureduet train --config tiny --data "$DATA" --cache "$CACHE" --teacher "$TEACHER" \
        --out "$R/run" --steps "$STEPS" --mixed-precision "$P" --seed "$S" --threads 1 --num-workers 1 \
        --no-progress --save-every "$STEPS"
    fi
    if [[ ! -f "$R/eval/results.json" && "$EPISODES" -gt 0 ]]; then
      "$PY" -m futureduet eval sim --policy "$R/run/deployed" --suite mw-quick --episodes "$EPISODES" \
        --out "$R/eval" --no-progress
    fi
  done
done
"$PY" -m futureduet bench precision "$OUT"

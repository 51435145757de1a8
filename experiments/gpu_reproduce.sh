#!/usr/bin/env bash
# The synthetic reproduction in mode S at ten times its CPU budget, on one GPU: both models of
# `make reproduce-synthetic`'s mode-S pair with the preset's settings (ConvNeXt-atto, MD2, 64x320, batch 4, seed 42)
# except 3200 training samples instead of 320, i.e. 4000 steps instead of 400, then the same evaluation, tables,
# figures and checks as the CPU command (results.md under OUT_DIR/reproduce_S_x10). No ablation or warm rows: the
# device's 15 minutes hold the pair only. The driver writes summary.json after each run, so a run cut off by
# LIMIT_S (default 540 s, under the device's 600 s per command) still leaves the finished model's metrics.
# Usage: experiments/gpu_reproduce.sh [OUT_DIR] [extra Hydra overrides...]   (default OUT_DIR: bench_results)
#        QUICK=1 experiments/gpu_reproduce.sh /tmp/x   checks the pipeline on CPU in a few dozen steps
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-bench_results}"
shift $(( $# > 0 ? 1 : 0 ))
PY="${PY:-.venv/bin/python}"
test -x "$PY" || PY=python
RUN="$OUT/reproduce_S_x10"
if [ -e "$RUN" ]; then echo "$RUN already exists; not overwriting (choose another OUT_DIR)" >&2; exit 1; fi
mkdir -p "$OUT"
if [ "${QUICK:-0}" = 1 ]; then
  flags=(--quick); budget=(trainer=cpu)
else
  flags=(); budget=(trainer=gpu data.train_samples=3200 data.num_workers=4)
fi
{
  date -u
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || echo "nvidia-smi unavailable"
  timeout "${LIMIT_S:-540}" "$PY" -m mixdepth.cli.reproduce --output "$RUN" --modes S --ablation-mode none \
    --warm-modes none "${flags[@]}" -- "${budget[@]}" "$@" || echo "FAILED or cut off ($?): see $RUN/summary.json"
  date -u
} 2>&1 | tee "$OUT/gpu_reproduce.log"

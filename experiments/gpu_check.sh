#!/usr/bin/env bash
# One prepared GPU measurement (issue 13), under 8 minutes on an H100-class card:
#   1. the loss, eager and compiled: mixture / baseline time and peak memory (batch 8, 192x640, 2 sources, 4 scales);
#   2. the full training step at the paper's settings (ConvNeXt-Base, MD2, 192x640, batch 8, mode MS, bf16 autocast):
#      images per second, peak memory and the projected wall time of 30 epochs x 39,810 images, both models.
# Usage: experiments/gpu_check.sh [OUT_DIR]   (writes OUT_DIR/*.json and OUT_DIR/gpu_check.log; default bench_results)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-bench_results}"
mkdir -p "$OUT"
PY="${PY:-.venv/bin/python}"
test -x "$PY" || PY=python
LOG="$OUT/gpu_check.log"
{
  date -u
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || echo "nvidia-smi unavailable"
  "$PY" -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda, torch.cuda.get_device_name(0))"
  run() { timeout "$1" "$PY" -m mixdepth.cli.bench --device cuda --repeats 5 "${@:2}" || echo "FAILED ($?): ${*:2}"; }
  run 120 --skip stages step eval pointcloud data --output "$OUT/gpu_loss_eager.json"
  run 200 --skip stages step eval pointcloud data --compile loss --output "$OUT/gpu_loss_compiled.json"
  run 150 --skip loss stages eval pointcloud data --mode MS --precision bf16-mixed --output "$OUT/gpu_step_bf16.json"
  run 150 --skip loss stages eval pointcloud data --mode MS --precision 32 --output "$OUT/gpu_step_fp32.json"
  date -u
} 2>&1 | tee "$LOG"

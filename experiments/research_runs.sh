#!/usr/bin/env bash
# Research rows of docs/results/synthetic.md ("Making the mixture work"): each row is one run of the synthetic
# reproduction preset (experiment=synthetic_repro: ConvNeXt-atto, MD2, 64x320, batch 4, 400 steps, seed 42) with
# the overrides written next to its name. Usage:
#   bash experiments/research_runs.sh NAME [overrides...]     # trains + tests into logs/research/NAME
#   python experiments/research_table.py logs/research/*      # one Markdown row per run
set -euo pipefail
cd "$(dirname "$0")/.."
name="$1"; shift
out="logs/research/${name}"
if [ -e "${out}/metrics.json" ]; then echo "${out} already has metrics.json; not overwriting" >&2; exit 1; fi
mkdir -p "${out}"
printf '%s\n' "experiment=${EXPERIMENT:-synthetic_repro} $*" > "${out}/overrides.txt"
start=$(date +%s)
# EXPERIMENT=none runs without the preset (e.g. for folder data, which the synthetic preset's keys do not fit).
preset=(); [ "${EXPERIMENT:-synthetic_repro}" != none ] && preset=("experiment=${EXPERIMENT:-synthetic_repro}")
"${PY:-.venv/bin/python}" -m mixdepth.cli.train "${preset[@]}" "$@" hydra.run.dir="${out}" > "${out}/train.log" 2>&1
echo $(( $(date +%s) - start )) > "${out}/wall_seconds.txt"
tail -25 "${out}/train.log"

#!/usr/bin/env bash
# Equal-budget comparison of the PPO family on the keep task (the issue-3 table).
# usage: tools/compare.sh STEPS OUTDIR ALGO... -- SEED...
# Every run uses the same recipe (--preset default-policy, only --algo and --seed change),
# then is evaluated on 1000 held-out episodes (eval seed 20000, never used in training).
set -euo pipefail
cd "$(dirname "$0")/.."
steps=$1; out=$2; shift 2
algos=(); while [ "$1" != "--" ]; do algos+=("$1"); shift; done; shift
mkdir -p "$out"
for algo in "${algos[@]}"; do
  for seed in "$@"; do
    run="$out/$algo-s$seed"
    .venv/bin/swarm train --preset default-policy --algo "$algo" --seed "$seed" \
      --steps "$steps" --out "$run" --force --no-progress > "$run.log" 2>&1
    .venv/bin/swarm eval --policy "$run" --episodes 1000 --json > "$run.eval.json"
    echo "$algo seed $seed: $(cut -c1-120 "$run.eval.json")"
  done
done
.venv/bin/python tools/summarize_compare.py "$out"

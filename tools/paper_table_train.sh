#!/usr/bin/env bash
# Trains every learned row of the paper's Table 3 at one budget and recipe, one run at a time
# (nice, torch on one thread), logging each run's wall time and the load; a run folder that
# already holds its final policy is kept. Usage:
#   tools/paper_table_train.sh OUT_DIR STEPS "SEEDS" ["ROWS"]
# TRAIN_ARGS is added to every run's arguments (e.g. TRAIN_ARGS="--residual slot": the
# centralized rows then correct the leader's slot controller, the decentralized ones each
# UAV's own slot command).
set -euo pipefail
out=${1:-runs/table}; steps=${2:-49152}; seeds=${3:-"1 2 3"}
rows=${4:-"ppo-exp ppo-exp-dec ippo ppo-clip ppo-exp-pro"}
read -r -a extra <<< "${TRAIN_ARGS:-}"
read -r -a swarm <<< "${SWARM:-swarm}"
export OMP_NUM_THREADS=1
mkdir -p "$out"
for seed in $seeds; do
  for row in $rows; do
    if [ -f "$out/$row-s$seed/policy_last/policy.json" ]; then continue; fi
    case $row in
      ppo-exp-pro) args=(--algo ppo-exp --set comm.variant=direct) ;;
      *) args=(--algo "$row") ;;
    esac
    start=$(date +%s.%N)
    nice -n 10 "${swarm[@]}" train "${args[@]}" ${extra[@]+"${extra[@]}"} --steps "$steps" --seed "$seed" \
      --out "$out/$row-s$seed" --force --val-every 8 --val-episodes 100 --no-progress
    end=$(date +%s.%N)
    echo "$row $seed $(echo "$end - $start" | bc) $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/times.txt"
  done
done

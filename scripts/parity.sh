#!/usr/bin/env bash
# Re-measures docs/results.md, "Parity per episode with the authors' code": Pendulum-v1 (or ENV) with its preset at
# `--episodes 109480` (the 109 480 training episodes of the authors' code's side-by-side runs in scripts/peer/: 245
# generations of its classic-control schedule), no validation, by the paper's protocol: the run's own pick, its
# 1000-episode test. One TSV row per run, then one summary row (mean and population standard deviation of the tests).
# Usage:
#   scripts/parity.sh LABEL "SETTINGS" SEEDS...
# SETTINGS: `--set` values separated by spaces (quoted for the shell), e.g.
#   scripts/parity.sh code-mutation "tree.p_const_mutation=0.2 tree.p_point_mutation=0.32 tree.const_sigma=0.1 tree.const_noise=\"relative_all\"" 41 42 43
# ENV (default Pendulum-v1), EPISODES (default 109480) and BASE (the settings under SETTINGS, default
# `validation.episodes=0`; BASE= keeps the environment's preset for the budget whole) come from the environment.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --bin gprl -q
GPRL=$PWD/target/release/gprl
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
label=$1
settings=$2
shift 2
env=${ENV:-Pendulum-v1}
episodes=${EPISODES:-109480}
sets=()
for s in ${BASE-validation.episodes=0}; do sets+=(--set "$s"); done
for s in $settings; do sets+=(--set "$s"); done
for seed in "$@"; do
  dir="$OUT/$seed"
  "$GPRL" train --env "$env" --seed "$seed" --episodes "$episodes" "${sets[@]}" --out "$dir" --quiet \
    --no-tensorboard > /dev/null
  python3 - "$dir" "$label" "$seed" <<'PY'
import json, sys
d, label, seed = sys.argv[1:]
run = json.load(open(f"{d}/run.json")); pol = json.load(open(f"{d}/policy.json"))
print("\t".join(map(str, [label, seed, run["generations"], run["train_episodes"], round(pol["train_mean"], 2), round(pol["test_mean"], 2),
                          pol["complexity"], pol["formula"] if isinstance(pol.get("formula"), str) else ""])))
PY
done | tee "$OUT/rows.tsv"
python3 - "$OUT/rows.tsv" "$label" <<'PY'
import statistics, sys
tests = [float(l.split("\t")[5]) for l in open(sys.argv[1]) if l.strip()]
print(f"{sys.argv[2]}\tmean {statistics.mean(tests):.2f}\tsd {statistics.pstdev(tests):.2f}\tn {len(tests)}")
PY

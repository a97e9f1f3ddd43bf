#!/usr/bin/env bash
# Measures [evaluation] cull_duplicates against the default at equal budget (--episodes at a tenth of the paper's
# episodes, docs/results.md): for each environment, genome and seed, the test mean of the chosen policy, the
# offspring culled and the training episodes spent, with the option off and on. Usage:
#   scripts/cull.sh [SEEDS...]   (default 1 2 3); prints one TSV row per run.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --bin gprl -q
GPRL=target/release/gprl
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
seeds=("${@:-1 2 3}")
[ $# -gt 0 ] || seeds=(1 2 3)
printf 'env\tgenome\tseed\tcull\tgenerations\ttrain_episodes\tculled\ttest_mean\n'
for spec in CartPole-v1:10000 Acrobot-v1:20000 MountainCarContinuous-v0:90000 Pendulum-v1:110000; do
  env=${spec%%:*}; budget=${spec##*:}
  for genome in tree linear; do
    for seed in "${seeds[@]}"; do
      for cull in false true; do
        dir="$OUT/$env-$genome-$seed-$cull"
        cfg="$OUT/cull-$cull.toml"
        printf '[evaluation]\ncull_duplicates = %s\n' "$cull" > "$cfg"
        "$GPRL" train --env "$env" --genome "$genome" --seed "$seed" --episodes "$budget" --config "$cfg" \
          --out "$dir" --no-tensorboard > /dev/null
        python3 - "$dir" "$env" "$genome" "$seed" "$cull" <<'PY'
import json, sys
d, env, genome, seed, cull = sys.argv[1:]
run = json.load(open(f"{d}/run.json")); pol = json.load(open(f"{d}/policy.json"))
print("\t".join(map(str, [env, genome, seed, cull, run["generations"], run["train_episodes"],
                          run.get("culled_offspring", 0), round(pol["test_mean"], 2)])))
PY
      done
    done
  done
done

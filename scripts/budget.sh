#!/usr/bin/env bash
# Re-measures docs/results.md, "Presets per budget": each classic-control environment at a fraction of the paper's
# episodes per run (CartPole-v1 1e5, Acrobot-v1 2e5, MountainCarContinuous-v0 9e5, Pendulum-v1 1.1e6), with
# `--episodes`, under two schemes: "old", the environment's preset as it is without a budget (restated in a file,
# so the budget only cuts its generations), and "new", the preset for the budget (what `--episodes` gives alone).
# For each (env, scheme) the paper's protocol: of the seeds' runs, the one with the best validation mean (the
# training mean where the run has no validation), its 1000-episode test; and the mean of the seeds' tests.
# Usage:
#   scripts/budget.sh [FRACTION [SEEDS...]]   (default 0.1 and seeds 31 32 33)
# prints one TSV row per run, then the summary rows.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --bin gprl -q
GPRL=$PWD/target/release/gprl
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
fraction=${1:-0.1}
shift || true
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(31 32 33)
printf 'env\tbudget\tscheme\tseed\tgenerations\tbudget_spent\tselection_mean\ttest_mean\tcomplexity\n' | tee "$OUT/rows.tsv"
for spec in CartPole-v1:100000 Acrobot-v1:200000 MountainCarContinuous-v0:900000 Pendulum-v1:1100000; do
  env=${spec%%:*}
  budget=$(python3 -c "print(round(${spec##*:} * $fraction))")
  # The old scheme: the preset without a budget, every section it leaves out said to be off, its generations
  # left to the budget.
  old="$OUT/$env-old.toml"
  "$GPRL" train --env "$env" --print-config | grep -v '^generations = ' > "$old"
  grep -q '^\[validation\]' "$old" || printf '\n[validation]\nepisodes = 0\n' >> "$old"
  sed -i '/^\[validation\]/a population = false' "$old"
  grep -q '^\[tuning\]' "$old" || printf '\n[tuning]\nmembers = 0\n' >> "$old"
  for scheme in old new; do
    for seed in "${seeds[@]}"; do
      dir="$OUT/$env-$scheme-$seed"
      config=()
      [ "$scheme" = old ] && config=(--config "$old")
      if ! "$GPRL" train --env "$env" --seed "$seed" --episodes "$budget" "${config[@]}" --out "$dir" --quiet \
        --no-tensorboard > /dev/null 2> "$dir.err"; then
        # A budget too small for the scheme is refused with what it needs: said, and the next run goes on.
        printf '%s\t%s\t%s\t%s\trefused: %s\n' "$env" "$budget" "$scheme" "$seed" "$(tail -1 "$dir.err")" >&2
        continue
      fi
      python3 - "$dir" "$env" "$budget" "$scheme" "$seed" <<'PY' | tee -a "$OUT/rows.tsv"
import json, sys
d, env, budget, scheme, seed = sys.argv[1:]
run = json.load(open(f"{d}/run.json")); pol = json.load(open(f"{d}/policy.json"))
selection = pol.get("validation_mean", pol["train_mean"])
print("\t".join(map(str, [env, budget, scheme, seed, run["generations"], run["budget_spent"], round(selection, 2),
                          round(pol["test_mean"], 2), pol["complexity"]])))
PY
    done
  done
done
python3 - "$OUT/rows.tsv" <<'PY'
import csv, sys, statistics
rows = list(csv.DictReader(open(sys.argv[1]), delimiter="\t"))
print("env\tbudget\tscheme\tbest_of_seeds_test (by selection mean)\tmean_of_seeds_test\ttests")
groups = {}
for r in rows:
    groups.setdefault((r["env"], r["budget"], r["scheme"]), []).append(r)
for (env, budget, scheme), rs in groups.items():
    best = max(rs, key=lambda r: float(r["selection_mean"]))
    tests = [float(r["test_mean"]) for r in rs]
    print(f"{env}\t{budget}\t{scheme}\t{float(best['test_mean']):.2f}\t{statistics.mean(tests):.2f}\t"
          + " / ".join(f"{t:.2f}" for t in tests))
PY

#!/usr/bin/env bash
# Measures tuning during evolution ([offspring_tuning], docs/runs.md) against the preset at equal total
# episodes (docs/results.md, "Validation pick and constant tuning"), tree GP, seeds 0-4:
#
#   ot3   the preset with [offspring_tuning] members = 3 (4 comparisons × 2 candidates × 8 episodes: at most 192
#         episodes in each generation from 1 on);
#   eq    the preset with as many more generations as ot3's tuning costs: 96 000 episodes over 500 generations
#         = 107 last-schedule generations of 900 episodes for Acrobot-v1 and Pendulum-v1 (607 generations),
#         57 600 over 300 = 13 of 4 500 for MountainCarContinuous-v0 (313).
#
#   scripts/offspring_tuning.sh [OUT]      (THREADS=2, GPRL=target/release/gprl; prints one line per run and
#                                           the means; a run already in OUT is reported again)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-runs/offspring-tuning}"
gprl="${GPRL:-target/release/gprl}"
[ -n "${GPRL:-}" ] || cargo build --release --quiet --bin gprl
mkdir -p "$out"
printf '[offspring_tuning]\nmembers = 3\n' >"$out/ot3.toml"
one() { # env seed variant args...
  local env=$1 seed=$2 variant=$3
  shift 3
  local dir="$out/$env~$seed~$variant"
  [ -f "$dir/policy.json" ] ||
    "$gprl" train --env "$env" --seed "$seed" --out "$dir" --threads "${THREADS:-2}" --no-tensorboard "$@" >"$dir.log" 2>&1
}
for seed in 0 1 2 3 4; do
  for env in Acrobot-v1 Pendulum-v1; do
    one $env $seed ot3 --config "$out/ot3.toml"
    one $env $seed eq --generations 607
  done
  one MountainCarContinuous-v0 $seed ot3 --config "$out/ot3.toml"
  one MountainCarContinuous-v0 $seed eq --generations 313
done
python3 - "$out" <<'PY'
import json, os, sys
out = sys.argv[1]
rows = {}
for name in sorted(os.listdir(out)):
    d = os.path.join(out, name)
    if not os.path.isdir(d) or name.count("~") != 2:
        continue
    env, seed, variant = name.split("~")
    p, r = (json.load(open(os.path.join(d, f))) for f in ("policy.json", "run.json"))
    rows.setdefault(env, {}).setdefault(variant, []).append((int(seed), p["test_mean"], p["complexity"], r["episodes"]))
for env, v in rows.items():
    print(f"\n{env}\n| variant | test per seed (complexity) | mean | episodes per run |\n|---|---|---|---|")
    for variant in ("eq", "ot3"):
        runs = sorted(v.get(variant, []))
        if not runs:
            continue
        cells = " / ".join(f"{t:.2f} ({c})" for _, t, c, _ in runs)
        mean = sum(t for _, t, _, _ in runs) / len(runs)
        eps = f"{min(e for *_, e in runs)}–{max(e for *_, e in runs)}"
        print(f"| {variant} | {cells} | {mean:.2f} | {eps} |")
PY

#!/usr/bin/env bash
# Quality at lag: the classic-control presets with seeds 0-4, at the paper's sequential rounds (lag 0) and at the
# lag the sizing guide (docs/scaling.md) recommends for 256 workers with equal-length episodes (31), printing the
# chosen policy's 1000-episode test mean side by side. Usage: scripts/lag-quality.sh [LAG] (default 31).
set -euo pipefail
cd "$(dirname "$0")/.."
lag=${1:-31}
cargo build --release --quiet --bin gprl
out=$(mktemp -d)
printf 'env seed lag0 lag%s\n' "$lag"
for env in CartPole-v1 Acrobot-v1 Pendulum-v1; do
  for seed in 0 1 2 3 4; do
    printf '[ucb]\nlag = %s\n' "$lag" > "$out/lag.toml"
    target/release/gprl train --env "$env" --seed "$seed" --out "$out/$env-$seed-0" > /dev/null
    target/release/gprl train --env "$env" --seed "$seed" --config "$out/lag.toml" --out "$out/$env-$seed-$lag" > /dev/null
    a=$(python3 -c 'import json,sys; print("%.2f" % json.load(open(sys.argv[1]))["test_mean"])' "$out/$env-$seed-0/policy.json")
    b=$(python3 -c 'import json,sys; print("%.2f" % json.load(open(sys.argv[1]))["test_mean"])' "$out/$env-$seed-$lag/policy.json")
    printf '%s %s %s %s\n' "$env" "$seed" "$a" "$b"
  done
done
rm -rf "$out"

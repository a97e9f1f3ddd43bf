#!/usr/bin/env bash
# Reruns one row of the paper's Table 2 (Videau et al., EuroGP 2022) with gprl and prints it as markdown rows of
# docs/results.md: one per seed, the paper's protocol (the best training mean of the seeds, then its test), and the
# mean over the seeds.
#
#   scripts/table2.sh ENV METHOD [SEEDS] [CONFIG]
#
#   ENV     a gymnasium id, e.g. Pendulum-v1 or Hopper-v5
#   METHOD  tree | linear | map-elites (the preset of that genome or search; map-elites needs a preset with
#           behaviour features, see docs/map-elites.md)
#   SEEDS   space-separated run seeds (default "0 1 2": the paper's three runs)
#   CONFIG  optional TOML merged over the preset (e.g. a smaller budget); say so beside the figures
#
# Environments without a native copy (MuJoCo, Box2D) run through Python workers started here on loopback:
# PY_PROCS (default: the number of cores) processes of .venv/bin/gprl-py-worker (scripts/setup-python.sh makes
# .venv). Runs go to runs/table2/ENV-METHOD-SEED; a run directory that already holds a finished run is reported
# again without rerunning (delete it to rerun).
set -euo pipefail
cd "$(dirname "$0")/.."
env_id="${1:?usage: scripts/table2.sh ENV tree|linear|map-elites [SEEDS] [CONFIG]}"
method="${2:?usage: scripts/table2.sh ENV tree|linear|map-elites [SEEDS] [CONFIG]}"
seeds="${3:-0 1 2}"
config="${4:-}"
case "$method" in
  tree | linear) genome_args=(--genome "$method") ;;
  # MAP-Elites is a config file's choice ([evolution] selection = "map_elites" layers its preset); a CONFIG of
  # your own for it must say so too.
  map-elites) genome_args=(--genome tree); config="${config:-scripts/table2/map-elites.toml}" ;;
  *) echo "scripts/table2.sh: METHOD must be tree, linear or map-elites, not '$method'" >&2; exit 2 ;;
esac
[ -n "$config" ] && [ ! -f "$config" ] && { echo "scripts/table2.sh: no config file '$config'" >&2; exit 2; }
cargo build --release --quiet --bin gprl
gprl=target/release/gprl
cargo build --release --quiet --bin gprl-worker
# The environments gprl simulates natively (`gprl-worker envs` lists them); the rest need Python workers.
native=$(target/release/gprl-worker envs | grep -v '^ ' | awk '{print $1}')
procs="${PY_PROCS:-$(nproc)}"

run_one() { # seed dir
  local seed="$1" dir="$2" args=(train --env "$env_id" --seed "$seed" --out "$dir" "${genome_args[@]}")
  [ -n "$config" ] && args+=(--config "$config")
  if [ -f "$dir/run.json" ] && [ -f "$dir/policy.json" ]; then return 0; fi
  if [ -f "$dir/checkpoint.json" ]; then args=(train --resume "$dir"); fi
  if grep -qx -- "$env_id" <<<"$native"; then
    "$gprl" "${args[@]}" >"$dir.log" 2>&1
  else
    [ -x .venv/bin/gprl-py-worker ] || scripts/setup-python.sh
    local port_file="$dir.port"
    rm -f "$port_file"
    "$gprl" "${args[@]}" --listen 127.0.0.1:0 --port-file "$port_file" --local-workers 0 >"$dir.log" 2>&1 &
    local coordinator=$!
    for _ in $(seq 1 600); do [ -s "$port_file" ] && break; sleep 0.1; done
    [ -s "$port_file" ] || { echo "the coordinator of $dir did not start: see $dir.log" >&2; kill $coordinator; return 1; }
    .venv/bin/gprl-py-worker --coordinator "http://127.0.0.1:$(cat "$port_file")" --procs "$procs" \
      >"$dir.worker.log" 2>&1 &
    local worker=$!
    local rc=0
    wait $coordinator || rc=$?
    # A finished run sends its workers away; a stopped or failed one leaves them retrying (they would wait for
    # a resumed coordinator), so they are stopped here.
    kill $worker 2>/dev/null || true
    wait $worker 2>/dev/null || true
    [ $rc -eq 0 ] || { echo "the coordinator of $dir exited with $rc: see $dir.log" >&2; return $rc; }
  fi
}

mkdir -p runs/table2
dirs=()
for seed in $seeds; do
  dir="runs/table2/$env_id-$method-$seed"
  mkdir -p "$(dirname "$dir")"
  run_one "$seed" "$dir"
  dirs+=("$dir")
done
machine="$(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
python3 - "$env_id" "$method" "$machine" "${dirs[@]}" <<'EOF'
import json, sys
env, method, machine, dirs = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
rows = []
for d in dirs:
    p = json.load(open(f"{d}/policy.json"))
    r = json.load(open(f"{d}/run.json"))
    rows.append((d, p, r))
def row(label, p, r):
    feats = ", ".join(p["features"]) or "none"
    return (f"| {env} | {method} | {label} | {p['test_mean']:.2f} ± {p['test_std']:.2f} | {p['complexity']} | {feats} "
            f"| {r['episodes']} | {r['wall_seconds']:.0f} s | {p['train_mean']:.2f} |")
print(f"machine: {machine}")
print("| environment | method | seed | test mean ± std | complexity | features | episodes | wall | training mean |")
print("|---|---|---|---|---|---|---|---|---|")
for d, p, r in rows:
    print(row(str(r["seed"]), p, r))
best = max(rows, key=lambda x: x[1]["train_mean"])
print(row(f"best of {len(rows)} (seed {best[2]['seed']})", best[1], best[2]))
n = len(rows)
mean_test = sum(p["test_mean"] for _, p, _ in rows) / n
mean_cx = sum(p["complexity"] for _, p, _ in rows) / n
mean_wall = sum(r["wall_seconds"] for _, _, r in rows) / n
print(f"| {env} | {method} | mean of {n} | {mean_test:.2f} | {mean_cx:.1f} | | | {mean_wall:.0f} s | |")
EOF

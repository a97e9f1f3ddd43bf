#!/usr/bin/env bash
# Re-measures the figures in docs/results.md, one section at a time or all (the default), printing what each
# command reported. Run it on an otherwise idle machine: every figure here is a speed or a ratio measured in
# this one run.
#
#   scripts/results.sh [acceptance] [speed] [vm] [envs] [distributed] [python]
#
# `speed` compares `gprl bench` with the paper's own stack (DEAP + gymnasium): the script `$PEER` (default
# `scripts/baseline/deap_cartpole.py`), run in `.peer/`, a venv with the packages pinned in
# `scripts/baseline/requirements.txt` that the first run creates. `python` needs `.venv`
# (scripts/setup-python.sh).
set -euo pipefail
cd "$(dirname "$0")/.."

sections=("$@")
[ ${#sections[@]} -eq 0 ] && sections=(acceptance speed vm envs distributed python)
wants() { local s; for s in "${sections[@]}"; do [ "$s" = "$1" ] && return 0; done; return 1; }

cargo build --release --quiet --bin gprl --bin gprl-worker
gprl=target/release/gprl
out=$(mktemp -d -t gprl-results-XXXXXX)
echo "# runs under $out; $(nproc) cores; $(date -u +%Y-%m-%dT%H:%MZ)"

if wants acceptance; then
  echo "## acceptance: gprl train --env ENV --seed S (built-in presets, 1000 test episodes)"
  for env in CartPole-v1 Acrobot-v1 Pendulum-v1 MountainCarContinuous-v0; do
    for seed in 0 1 2; do
      dir=$out/$env-$seed
      $gprl train --env "$env" --seed "$seed" --out "$dir" > "$dir.log" 2>&1
      python3 - "$dir" "$env" "$seed" <<'EOF'
import json, sys
d, env, seed = sys.argv[1:]
p = json.load(open(f"{d}/policy.json"))
r = json.load(open(f"{d}/run.json"))
print(f"{env} seed {seed}: test {p['test_mean']:.2f} ± {p['test_std']:.2f} over {p['test_episodes']}, "
      f"complexity {p['complexity']}, {r['episodes']} episodes, {r['steps']} steps, {r['wall_seconds']:.1f} s: "
      f"{p['formula']}")
EOF
    done
  done
fi

if wants speed; then
  echo "## speed: the whole loop on the CartPole preset vs the paper's stack (same machine, back to back)"
  peer=${PEER:-scripts/baseline/deap_cartpole.py}
  [ -f "$peer" ] || { echo "speed: no peer script at $peer (set PEER=path/to/deap_cartpole.py)" >&2; exit 1; }
  if [ ! -x .peer/bin/python ]; then
    python3 -m venv .peer
    .peer/bin/pip install --quiet -r scripts/baseline/requirements.txt
  fi
  for threads in 1 2; do
    $gprl bench --threads "$threads" 2>&1 | tail -n 4
  done
  .peer/bin/python "$peer" --gens 500 --seed 0 2>&1 | grep SUMMARY   # ~90 s
fi

if wants vm; then
  echo "## vm: ns per instruction (criterion; time is per call, thrpt in instructions)"
  cargo bench --quiet -p gprl-core --bench vm 2>&1 | grep -E "^vm/|time:|thrpt:"
fi

if wants envs; then
  echo "## envs: bare step vs policy step (criterion; thrpt in steps)"
  cargo bench --quiet -p gprl-core --bench envs 2>&1 | grep -E "^envs/|time:"
fi

if wants distributed; then
  echo "## distributed: (a) cartpole, (b) dispatch, (c) scale, latency floor"
  cargo bench --quiet -p gprl-tests --bench distributed 2>&1 | grep -E "^(cartpole|dispatch|scale|latency|pipeline):"
fi

if wants python; then
  echo "## python: gprl-py-worker episode loop vs a plain gymnasium loop"
  .venv/bin/python py-worker/bench/bench_worker.py 2>&1 | tail -n 12
fi

#!/usr/bin/env bash
# Measures the validation pick and the constant tuning (docs/results.md, "Validation pick and constant tuning"):
# for each environment and seed, four runs of the preset that differ only after evolution or in its length:
#
#   off    the preset as it is (pick on training means);
#   val    the preset with [validation] (pick on 500 fresh episodes per front policy, common seeds);
#   tuned  [validation] and [tuning] (3 members × 40 comparisons × 2 × 32 episodes), with `cut` fewer generations
#          so that its total episodes are at most those of `val` (equal total episodes, tuning paid for by
#          evolution);
#   valcut the `tuned` run's evolution with [validation] only: tuning's own effect is `tuned` against `valcut`
#          (the same final population), while `tuned` against `val` is the comparison at equal total episodes.
#
# A run is a pure function of its configuration and seed, and generations 0..G' of a run with G generations are
# those of a run with G' generations, so the four share one evolution: `tuned` trains G' generations; `val`
# resumes its checkpoint with the preset's G generations and no [tuning]; `off` resumes `val`'s checkpoint
# without [validation]; `valcut` resumes `tuned`'s checkpoint without [tuning] (so only their final phases are
# simulated again). `CHECK=1` also runs `off` from scratch for the first seed and compares its policy.json and
# front.json byte for byte.
#
#   scripts/tuning.sh [OUT] [ENV...]       (SEEDS="0 1 2 3 4", THREADS=2, GPRL=target/release/gprl)
#   scripts/tuning.sh --table OUT          (the tables of docs/results.md from the runs in OUT)
#   scripts/tuning.sh --valcut OUT [ENV...] (adds the `valcut` runs to the finished runs in OUT that lack them)
set -euo pipefail
cd "$(dirname "$0")/.."

table() {
  python3 - "$1" <<'EOF'
import json, os, sys, statistics as st
out = sys.argv[1]
def load(d, f):
    p = os.path.join(d, f)
    return json.load(open(p)) if os.path.exists(p) else None
rows = {}
for name in sorted(os.listdir(out)):
    d = os.path.join(out, name)
    if not os.path.isdir(d) or name.count("~") != 2: continue
    env, seed, variant = name.split("~")
    p, r = load(d, "policy.json"), load(d, "run.json")
    if p is None or r is None: continue
    rows.setdefault(env, {}).setdefault(int(seed), {})[variant] = (p, r)
def f(x): return f"{x:.2f}"
for env, seeds in rows.items():
    print(f"\n### {env}\n")
    print("| seed | off: test (train; gap) | val: test (train; val; gap to train, to val) | tuned: test (val) | "
          "valcut: test (val) | complexity off/val/tuned/valcut | episodes off/val/tuned |")
    print("|---|---|---|---|---|---|---|")
    acc = {k: [] for k in ["off", "val", "tuned", "valcut", "gap_off", "gap_val_train", "gap_val_val"]}
    for seed in sorted(seeds):
        v = seeds[seed]
        if not all(k in v for k in ["off", "val", "tuned"]): continue
        po, ro = v["off"]; pv, rv = v["val"]; pt, rt = v["tuned"]
        pc = v["valcut"][0] if "valcut" in v else None
        g_off = po["test_mean"] - po["train_mean"]
        g_vt = pv["test_mean"] - pv["train_mean"]
        g_vv = pv["test_mean"] - pv["validation_mean"]
        for k, x in [("off", po["test_mean"]), ("val", pv["test_mean"]), ("tuned", pt["test_mean"]),
                     ("gap_off", g_off), ("gap_val_train", g_vt), ("gap_val_val", g_vv)]:
            acc[k].append(x)
        if pc: acc["valcut"].append(pc["test_mean"])
        cut = f"{f(pc['test_mean'])} ({f(pc['validation_mean'])})" if pc else "–"
        cutc = pc["complexity"] if pc else "–"
        tuned = " †" if pt.get("tuned_from") is not None else ""
        print(f"| {seed} | {f(po['test_mean'])} ({f(po['train_mean'])}; {g_off:+.2f}) | "
              f"{f(pv['test_mean'])} ({f(pv['train_mean'])}; {f(pv['validation_mean'])}; {g_vt:+.2f}, {g_vv:+.2f}) | "
              f"{f(pt['test_mean'])}{tuned} ({f(pt['validation_mean'])}) | {cut} | "
              f"{po['complexity']}/{pv['complexity']}/{pt['complexity']}/{cutc} | "
              f"{ro['episodes']}/{rv['episodes']}/{rt['episodes']} |")
    if acc["off"]:
        m = {k: st.mean(x) for k, x in acc.items() if x}
        mc = f(st.mean(acc["valcut"])) if len(acc["valcut"]) == len(acc["off"]) else "–"
        print(f"| mean | {f(m['off'])} ({m['gap_off']:+.2f}) | {f(m['val'])} ({m['gap_val_train']:+.2f}, "
              f"{m['gap_val_val']:+.2f}) | {f(m['tuned'])} | {mc} | | |")
EOF
}

if [ "${1:-}" = "--table" ]; then
  table "$2"
  exit 0
fi
valcut_mode=0
if [ "${1:-}" = "--valcut" ]; then
  valcut_mode=1
  shift
fi

out=${1:-$(mktemp -d -t gprl-tuning-XXXXXX)}
shift || true
envs=("$@")
[ ${#envs[@]} -eq 0 ] && envs=(CartPole-v1 Acrobot-v1 MountainCarContinuous-v0 Pendulum-v1)
seeds=${SEEDS:-0 1 2 3 4}
threads=${THREADS:-2}
gprl=${GPRL:-target/release/gprl}
[ -x "$gprl" ] || cargo build --release --quiet --bin gprl
mkdir -p "$out"
echo "# runs under $out; $(nproc) cores; $(date -u +%Y-%m-%dT%H:%MZ)"

# Rewrites the checkpoint of run directory $1 by the Python statement $2 (on `c`, its configuration) and removes
# the final outputs, so `--resume` runs the final phase (and any generations added) again.
edit() {
  python3 - "$1" "$2" <<'EOF'
import json, os, sys
d, stmt = sys.argv[1:]
p = os.path.join(d, "checkpoint.json")
ck = json.load(open(p))
c = ck["config"]
exec(stmt)
json.dump(ck, open(p, "w"))
for f in ["front.json", "front.csv", "policy.json", "run.json", "pareto.svg"]:
    if os.path.exists(os.path.join(d, f)): os.remove(os.path.join(d, f))
EOF
}

# The `valcut` run of $1 (a run's path without its variant): `tuned`'s evolution, [validation] only.
valcut() {
  rm -rf "$1~valcut" && cp -a "$1~tuned" "$1~valcut"
  edit "$1~valcut" "c.pop('tuning', None)"
  $gprl train --resume "$1~valcut" --threads "$threads" > "$1~valcut.log" 2>&1
}

if [ $valcut_mode = 1 ]; then
  for d in "$out"/*~tuned; do
    base=${d%~tuned}
    name=${base##*/}
    [ ${#envs[@]} -eq 0 ] || [[ " ${envs[*]} " == *" ${name%~*} "* ]] || continue
    [ -f "$base~valcut/policy.json" ] || { valcut "$base"; echo "${base##*/}: valcut done"; }
  done
  table "$out"
  exit 0
fi

for env in "${envs[@]}"; do
  G=$($gprl train --env "$env" --print-config | python3 -c 'import sys, tomllib; print(tomllib.loads(sys.stdin.read())["evolution"]["generations"])')
  case $env in
    MountainCarContinuous-v0) cut=3 ;;  # a last-phase generation costs 500 + 250·16 = 4500 episodes ≥ 9180 / 3
    *) cut=11 ;;                        # 100 + 50·16 = 900 per generation: 11 · 900 = 9900 ≥ 9180
  esac
  for seed in $seeds; do
    base=$out/$env~$seed
    printf '[evolution]\ngenerations = %d\n[validation]\nepisodes = 500\n[tuning]\nmembers = 3\n' $((G - cut)) > "$base.toml"
    $gprl train --env "$env" --seed "$seed" --threads "$threads" --config "$base.toml" --out "$base~tuned" \
      > "$base~tuned.log" 2>&1
    rm -rf "$base~val" && cp -a "$base~tuned" "$base~val"
    edit "$base~val" "c['evolution']['generations'] = $G; c.pop('tuning', None)"
    $gprl train --resume "$base~val" --threads "$threads" > "$base~val.log" 2>&1
    rm -rf "$base~off" && cp -a "$base~val" "$base~off"
    edit "$base~off" "c.pop('validation', None)"
    $gprl train --resume "$base~off" --threads "$threads" > "$base~off.log" 2>&1
    valcut "$base"
    if [ "${CHECK:-0}" = 1 ] && [ "$seed" = "${seeds%% *}" ]; then
      $gprl train --env "$env" --seed "$seed" --threads "$threads" --out "$base~direct" > "$base~direct.log" 2>&1
      cmp "$base~direct/policy.json" "$base~off/policy.json" && cmp "$base~direct/front.json" "$base~off/front.json" \
        && echo "$env seed $seed: the derived off run is the direct preset run, byte for byte"
    fi
    echo "$env seed $seed done"
  done
done
table "$out"

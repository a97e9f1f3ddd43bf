#!/usr/bin/env bash
# Runs another final phase (validation, tuning, pick, test) on a finished run, its evolution left as it was
# (docs/results.md, "What bounds LunarLanderContinuous-v3 at 1e5"): copies RUN to OUT, edits the configuration in
# OUT's checkpoint by a Python statement on `c` (the configuration as a dict), removes the final outputs, and
# resumes OUT, which then runs only the final phase. A run with a [budget] needs the budget raised by what the new
# final phase may spend (`c['budget']['episodes'] += ...`), or the resume is refused with the reason.
#
#   scripts/final_phase.sh RUN OUT 'STATEMENT' [gprl train options...]
#
# e.g. validation of the population's first 20 on 100 episodes each, the pick's tolerance 0:
#
#   scripts/final_phase.sh runs/ll-101 runs/ll-101~vp20 \
#     "c['budget']['episodes'] += 2000; c['budget']['finalists'] = 20; \
#      c['validation'] = {'episodes': 100, 'population': True}; c['pick']['tolerance'] = 0.0" \
#     --python-workers 2 --python .venv/bin/python
#
# and the same with CMA-ES tuning of the pick's first 2 (2 × (20 × 8 + 1) × 16 episodes, 2 more finalists):
#
#   ... "c['budget']['episodes'] += 2200 + 2 * 161 * 16; c['budget']['finalists'] = 20; \
#        c['validation'] = {'episodes': 100, 'population': True}; c['pick']['tolerance'] = 0.0; \
#        c['tuning'] = {'members': 2, 'iterations': 20, 'episodes': 16, 'strategy': 'cmaes', 'population': 8}"
#
# GPRL (default target/release/gprl) is the binary.
set -euo pipefail
[ $# -ge 3 ] || { sed -n '2,/^set -euo/p' "$0" | sed '$d'; exit 2; }
run=$1 out=$2 stmt=$3
shift 3
gprl=${GPRL:-$(dirname "$0")/../target/release/gprl}
[ -f "$run/checkpoint.json" ] || { echo "final_phase.sh: $run has no checkpoint.json" >&2; exit 1; }
[ ! -e "$out" ] || { echo "final_phase.sh: $out exists; remove it first" >&2; exit 1; }
cp -a "$run" "$out"
python3 - "$out" "$stmt" <<'EOF'
import json, os, sys
d, stmt = sys.argv[1:]
p = os.path.join(d, "checkpoint.json")
ck = json.load(open(p))
c = ck["config"]
exec(stmt)
json.dump(ck, open(p, "w"))
for f in ["front.json", "front.csv", "policy.json", "run.json", "pareto.svg"]:
    if os.path.exists(os.path.join(d, f)):
        os.remove(os.path.join(d, f))
EOF
exec "$gprl" train --resume "$out" "$@"

#!/usr/bin/env python3
"""docs/results.md, "Presets per budget", the Python environments: ENV at BUDGET episodes (`[budget] episodes`,
what `gprl train --episodes` sets) for each seed, through `gprl.train(env, workers=W)`, by the paper's protocol:
of the seeds' runs, the one with the best validation mean (the training mean where a run has none), its
1000-episode test, and the mean of the seeds' tests.

    .venv/bin/python scripts/budget_python.py ENV BUDGET [--workers 2] [--out DIR] [--set SECTION.KEY=TOML ...]
        SEED [SEED ...]

``--set`` layers a setting over the preset for the budget, as ``gprl train --set`` does (for trying settings).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
import tomllib
from pathlib import Path

import gprl


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("env")
    ap.add_argument("budget", type=int)
    ap.add_argument("seeds", type=int, nargs="+")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="keep the run directories here")
    ap.add_argument("--set", dest="settings", action="append", default=[], metavar="SECTION.KEY=TOML")
    a = ap.parse_args()
    keywords = {}
    for text in a.settings:
        key, sep, value = text.partition("=")
        if not sep or "." not in key:
            ap.error(f"--set takes SECTION.KEY=VALUE, got {text!r}")
        keywords[key.replace(".", "__")] = tomllib.loads(f"v = {value}")["v"]
    out = a.out or Path(tempfile.mkdtemp(prefix="gprl-budget-"))
    print("env\tbudget\tseed\tgenerations\tbudget_spent\tselection_mean\ttest_mean\tcomplexity\tseconds", flush=True)
    rows = []
    for seed in a.seeds:
        d = out / f"{a.env}-{seed}"
        t0 = time.monotonic()
        try:
            gprl.train(a.env, workers=a.workers, episodes=a.budget, seed=seed, out=d, quiet=True, progress=False,
                       tensorboard=False, **keywords)
        except gprl.GprlError as err:
            # A budget too small for the scheme is refused with what it needs: said, and the next seed goes on.
            print(f"{a.env}\t{a.budget}\t{seed}\trefused: {err}", flush=True)
            continue
        run = json.loads((d / "run.json").read_text())
        pol = json.loads((d / "policy.json").read_text())
        selection = pol.get("validation_mean", pol["train_mean"])
        rows.append((selection, pol["test_mean"]))
        print("\t".join(map(str, [a.env, a.budget, seed, run["generations"], run["budget_spent"], round(selection, 2),
                                  round(pol["test_mean"], 2), pol["complexity"], round(time.monotonic() - t0)])),
              flush=True)
    if not rows:
        return
    best = max(rows)
    tests = [t for _, t in rows]
    print(f"{a.env}\t{a.budget}\tbest of {len(rows)} by selection mean: {best[1]:.2f}\tmean of tests: "
          f"{statistics.mean(tests):.2f}\t" + " / ".join(f"{t:.2f}" for t in tests))


if __name__ == "__main__":
    main()

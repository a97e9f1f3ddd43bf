"""Peer measurement: the paper authors' own tree-GP code on gymnasium Pendulum-v1.

What it runs
------------
The tree-GP path of the authors' public Python code, taken from the public
GitHub repository MadhuriMapari/AIML-589-Project (a fork of the authors' code;
get it with ``git clone`` of that repository, or download its archive, and pass
the path of the checked-out tree as ``--code``).  Nothing of the fork is
re-implemented except the episode loop (see "Patches" below):

* ``experiments/gp.py``: ``Factory.make_toolbox`` (function set "small" =
  add, sub, mul, protected div, if_then_else/gt/and/or + the True terminal;
  ephemeral constants U[-20, 20]; halfandhalf init depth 1-4; mutation
  ``gp_utils.mutate`` with genFull 0-2 subtrees; height limit 17);
* ``GPRL/algorithms.py``: ``eaMuPlusLambdaUCB`` (varOr, NSGA-II selection,
  UCB re-evaluation of the arms with ``parallel_update`` pulls per round);
* ``GPRL/UCB.py``: ``UCBFitness`` and ``UpdateFitnessHof`` (as evolve.py uses);
* ``GPRL/utils/utils.py``: ``basic_budget_scheduler``;
* configuration of ``conf/conf_gp_124.yml`` (mu = lambda = 100, init 100,
  simulation_budget 5 -> 10 after gen 50, 20 after gen 100, 50 after gen 190,
  parallel_update 16, cxpb 0.1, mutpb 0.9, n_episodes 1, gamma 1), except
  c = sqrt(2) instead of the file's 0.0 and env = Pendulum-v1.
* the final pick is evolve.py's own rule (evolve.py, after the run): among the
  final population's individuals with at least 0.8 x the largest number of
  rewards, the one with the lowest complexity (``fitness.values[1]``).

What it measures
----------------
The number of training episodes actually simulated (counted here), the chosen
policy's formula, complexity (``team.team_complexity`` with
``gp_utils.complexity``), training mean return and number of evaluations, its
mean/std return on 1000 fresh test episodes (episode i reset with seed
10_000_000 + i), and wall-clock times.  One JSON line is appended to --out.

Seeding per run seed S: random.seed(S), np.random.seed(S), ENV.reset(seed=S)
once before evolution, plain ENV.reset() for every training episode.  Single
process: toolbox.map is the builtin ``map`` (no multiprocessing pool).

Venv packages (tested): deap==1.3.3, numpy==1.26.4, pandas==1.5.3 ("pandas<2";
pandas 1.5 does not load with numpy 2), gymnasium==1.4.0, pyyaml.

Patches (all applied at import time from this file; the fork's files are not
edited):
1. ``import gym`` in experiments/gp.py is served by gymnasium (sys.modules alias).
2. ``experiments.gp.MC_fitness`` is replaced by the same loop written for
   gymnasium's API: ``reset()`` returns (obs, info) and ``step()`` returns a
   5-tuple; the episode ends on terminated or truncated (Pendulum-v1's own
   200-step TimeLimit).  It also counts episodes.
3. ``sklearn`` (imported at the top of GPRL/genetic_programming/team.py, used
   only by the MGGP class) and ``matplotlib`` (imported at the top of
   GPRL/utils/utils.py, used only for plots) are stubbed as empty modules.
"""

import argparse
import json
import os
import random
import sys
import time
import types
import warnings

import numpy as np


def install_stubs():
    import gymnasium
    sys.modules["gym"] = gymnasium  # patch 1
    # patch 3: stub imports not used on the tree-GP path
    sk = types.ModuleType("sklearn")
    sklm = types.ModuleType("sklearn.linear_model")

    class LinearRegression:  # only used by team.MGGP, never on this path
        def __init__(self, *a, **k):
            raise RuntimeError("sklearn stubbed out by the peer harness")

    sklm.LinearRegression = LinearRegression
    sk.linear_model = sklm
    sys.modules.setdefault("sklearn", sk)
    sys.modules.setdefault("sklearn.linear_model", sklm)
    mpl = types.ModuleType("matplotlib")
    plt = types.ModuleType("matplotlib.pyplot")
    mpl.pyplot = plt
    sys.modules.setdefault("matplotlib", mpl)
    sys.modules.setdefault("matplotlib.pyplot", plt)


EPISODES = {"train": 0}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--code", required=True, help="path of an extracted copy of the fork")
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--ngen", type=int, default=245)
    ap.add_argument("--test-episodes", type=int, default=1000)
    ap.add_argument("--out", default=None, help="append one JSON line here")
    ap.add_argument("--c", type=float, default=float(np.sqrt(2)))
    args = ap.parse_args()

    install_stubs()
    sys.path.insert(0, os.path.abspath(args.code))
    warnings.filterwarnings("ignore", message="PyBullet environment not found")

    from deap import gp
    import experiments.gp as evoTool
    from experiments.gp import team, gp_utils
    from GPRL import algorithms as algo
    from GPRL.UCB import UpdateFitnessHof
    from GPRL.utils.utils import basic_budget_scheduler

    # patch 2: the authors' MC_fitness, with gymnasium's reset/step API
    def MC_fitness(individual, n_steps, num_episodes, gamma):
        ENV, toolbox = evoTool.ENV, evoTool.toolbox
        if ENV.action_space.shape:
            agent = toolbox.compile(individual)
        else:
            func = toolbox.compile(individual)
            agent = lambda *s: int(func(*s)[0])
        s = 0
        steps = 0
        for _ in range(num_episodes):
            state, _ = ENV.reset()
            EPISODES["train"] += 1
            for k in range(n_steps):
                state, reward, terminated, truncated, _ = ENV.step(agent(*state))
                s += gamma * reward
                steps += 1
                if terminated or truncated:
                    break
        return s, team.team_complexity(individual, gp_utils.complexity)

    evoTool.MC_fitness = MC_fitness

    S = args.seed
    random.seed(S)
    np.random.seed(S)

    # conf/conf_gp_124.yml (classic control), env and c changed
    params = {"env": "Pendulum-v1", "function_set": "small", "c": args.c,
              "n_episodes": 1, "n_steps": 500, "gamma": 1.0, "n_thread": 16,
              "selection": {"name": "tools.selNSGA2", "args": None}}
    factory = evoTool.Factory(params)
    factory.init_global_var()
    toolbox = evoTool.toolbox
    toolbox.register("evaluate", MC_fitness, n_steps=params["n_steps"],
                     num_episodes=params["n_episodes"], gamma=params["gamma"])
    toolbox.register("map", map)  # builtin map, single process
    ENV = evoTool.ENV
    ENV.reset(seed=S)
    mstats = factory.get_stats()

    t0 = time.time()
    pop = toolbox.population(n=100)
    hof = UpdateFitnessHof(10, maxsize_arm=10)
    pop, log = algo.eaMuPlusLambdaUCB(
        pop, toolbox, halloffame=hof, stats=mstats,
        mu=100, lambda_=100, simulation_budget=5, parallel_update=16,
        ngen=args.ngen, cxpb=0.1, mutpb=0.9,
        budget_scheduler=basic_budget_scheduler([[50, 10], [100, 20], [190, 50]]),
        iteration_callback=None, verbose=True)
    train_wall = time.time() - t0
    episodes_spent = EPISODES["train"]

    # evolve.py's own final pick
    max_eval = len(max(pop, key=lambda ind: len(ind.fitness.rewards)).fitness.rewards)
    best = min([ind for ind in pop if len(ind.fitness.rewards) >= 0.8 * max_eval],
               key=lambda ind: ind.fitness.values[1])

    # test on fresh seeded episodes
    t1 = time.time()
    agent = toolbox.compile(best)
    rets = []
    for i in range(args.test_episodes):
        state, _ = ENV.reset(seed=10_000_000 + i)
        R = 0.0
        for _ in range(params["n_steps"]):
            state, reward, terminated, truncated, _ = ENV.step(agent(*state))
            R += reward
            if terminated or truncated:
                break
        rets.append(float(R))
    test_wall = time.time() - t1
    rets = np.array(rets)

    rec = {
        "seed": S,
        "episodes_spent": episodes_spent,
        "generations": args.ngen,
        "pick_rule": "evolve.py: min complexity among final pop with >= 0.8*max n_rewards",
        "formula": " | ".join(str(t) for t in best),
        "complexity": float(team.team_complexity(best, gp_utils.complexity)),
        "train_mean": float(np.mean(best.fitness.rewards)),
        "n_evals": len(best.fitness.rewards),
        "max_evals_in_pop": max_eval,
        "test_mean": float(rets.mean()),
        "test_std": float(rets.std()),
        "test_episodes": int(len(rets)),
        "train_wall_s": round(train_wall, 1),
        "test_wall_s": round(test_wall, 1),
        "wall_s": round(train_wall + test_wall, 1),
        "c": args.c,
    }
    print("EPISODES_SPENT", episodes_spent)
    print(json.dumps(rec))
    if args.out:
        with open(args.out, "a") as f:
            f.write(json.dumps(rec) + "\n")
    factory.close()


if __name__ == "__main__":
    main()

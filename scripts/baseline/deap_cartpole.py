#!/usr/bin/env python3
"""Speed baseline for gprl: tree GP on CartPole-v1 with the paper's own Python stack.

This is the peer that `scripts/results.sh speed` measures `gprl bench` against. It evolves CartPole-v1
policies by tree genetic programming with DEAP 1.4.4 and simulates them with gymnasium 1.4.0, all in one
Python process (no multiprocessing), i.e. the stack the paper's experiments used. Versions are pinned in
`requirements.txt` next to this file:

    python3 -m venv .peer && .peer/bin/pip install -r scripts/baseline/requirements.txt
    .peer/bin/python scripts/baseline/deap_cartpole.py --gens 10 --seed 0

Setup (the CartPole preset of the paper, Table 3):

- Trees over the four observations (x, x_dot, theta, theta_dot) with the primitives +, -, *, protected
  division (1.0 when |divisor| <= 1e-6) and if(a > 0, b, c), plus ephemeral constants in [-1, 1] rounded to
  three decimals. Initial trees: ramped half-and-half, depth 1 to 3; tree height capped at 10.
- Action = 1 if tree(obs) > 0 else 0.
- Fitness = (mean return over 3 episodes, maximised; tree size in nodes, minimised). The episodes use the
  fixed reset seeds 1000, 1001, 1002 for every individual.
- NSGA-II survivor selection, (mu + lambda) with mu = lambda = 100. Each offspring comes from crossover
  (probability 0.1, one-point subtree crossover) or mutation (0.9): half the mutations replace a random
  subtree with a new full tree of depth 0 to 2, the other half add N(0, 0.1) noise to every ephemeral
  constant (a subtree replacement when the tree has none).

The figure of interest is the cost of one simulated step, policy call included: the wall time of all
generations after the initial one divided by the environment steps they simulated. The script prints one
line per generation and ends with a line

    SUMMARY {json}

whose `us_per_env_step_incl_policy` field is that cost in microseconds. The other fields: `gens`, `mu`,
`lam`, `episodes`, `obs_mode`; wall and CPU seconds of the whole run (`total_wall_s`, `total_cpu_s`) and of
the initial population (`init_wall_s`); `mean_gen_wall_s` and `last3_gen_wall_s` (mean over all / the last
three generations); `env_steps_per_gen_mean`; `compile_total_s` (time spent in `gp.compile`);
`extrap_gens` with two extrapolations of the run time to that many generations (`extrap_wall_s_at_last3_rate`
at the last three generations' pace, `extrap_wall_s_upper_all_500` if every episode lasted 500 steps,
`max_env_steps_per_gen` being that per-generation step count); `best` (return, size and expression of the best
individual) and, when one exists, `smallest_500` (the smallest individual with mean return 500).

References: DEAP, https://deap.readthedocs.io/ (gp, tools.selNSGA2, algorithms.varOr); gymnasium,
https://gymnasium.farama.org/environments/classic_control/cart_pole/.
"""
import argparse
import json
import operator
import random
import time
import warnings

import gymnasium as gym
import numpy as np
from deap import algorithms, base, creator, gp, tools

warnings.filterwarnings("ignore")

OBS_NAMES = ("x", "x_dot", "theta", "theta_dot")
EPISODE_SEED0 = 1000
MAX_HEIGHT = 10
MAX_EPISODE_STEPS = 500  # CartPole-v1's time limit


# --- primitives -------------------------------------------------------------------------------------------

def protected_div(a, b):
    if abs(b) > 1e-6:
        return a / b
    return 1.0


def if_positive(cond, then, otherwise):
    return then if cond > 0 else otherwise


def random_constant():
    return round(random.uniform(-1.0, 1.0), 3)


def build_primitive_set():
    pset = gp.PrimitiveSet("MAIN", len(OBS_NAMES))
    pset.renameArguments(**{f"ARG{i}": name for i, name in enumerate(OBS_NAMES)})
    for fn, arity in ((operator.add, 2), (operator.sub, 2), (operator.mul, 2),
                      (protected_div, 2), (if_positive, 3)):
        pset.addPrimitive(fn, arity)
    pset.addEphemeralConstant("erc", random_constant)
    return pset


# --- fitness evaluation -----------------------------------------------------------------------------------

class CartPoleFitness:
    """Mean return over fixed-seed episodes, and tree size; counts simulated steps and compile time."""

    def __init__(self, pset, episodes, obs_mode):
        self.pset = pset
        self.env = gym.make("CartPole-v1")
        self.reset_seeds = list(range(EPISODE_SEED0, EPISODE_SEED0 + episodes))
        self.obs_as_list = obs_mode == "list"
        self.env_steps = 0
        self.compile_seconds = 0.0

    def __call__(self, tree):
        t0 = time.perf_counter()
        policy = gp.compile(tree, self.pset)
        self.compile_seconds += time.perf_counter() - t0

        total = 0.0
        for seed in self.reset_seeds:
            obs, _ = self.env.reset(seed=seed)
            while True:
                args = obs.tolist() if self.obs_as_list else obs
                action = 1 if policy(*args) > 0 else 0
                obs, reward, terminated, truncated, _ = self.env.step(action)
                total += reward
                self.env_steps += 1
                if terminated or truncated:
                    break
        return total / len(self.reset_seeds), len(tree)


# --- the GP toolbox ---------------------------------------------------------------------------------------

def build_toolbox(pset):
    if not hasattr(creator, "ReturnSize"):
        creator.create("ReturnSize", base.Fitness, weights=(1.0, -1.0))
        creator.create("Tree", gp.PrimitiveTree, fitness=creator.ReturnSize)

    tb = base.Toolbox()
    tb.register("expr", gp.genHalfAndHalf, pset=pset, min_=1, max_=3)
    tb.register("individual", tools.initIterate, creator.Tree, tb.expr)
    tb.register("population", tools.initRepeat, list, tb.individual)
    tb.register("subtree", gp.genFull, min_=0, max_=2)

    def replace_subtree(tree):
        return gp.mutUniform(tree, expr=tb.subtree, pset=pset)

    def jitter_constants(tree, sigma=0.1):
        positions = [i for i, node in enumerate(tree) if isinstance(type(node), gp.MetaEphemeral)]
        if not positions:
            return replace_subtree(tree)
        for i in positions:
            node = type(tree[i])()
            node.value = round(tree[i].value + random.gauss(0.0, sigma), 3)
            tree[i] = node
        return (tree,)

    def mutate(tree):
        return replace_subtree(tree) if random.random() < 0.5 else jitter_constants(tree)

    tb.register("mate", gp.cxOnePoint)
    tb.register("mutate", mutate)
    tb.register("select", tools.selNSGA2)
    height_cap = gp.staticLimit(key=operator.attrgetter("height"), max_value=MAX_HEIGHT)
    tb.decorate("mate", height_cap)
    tb.decorate("mutate", height_cap)
    return tb


def evaluate_new(population, fitness):
    fresh = [ind for ind in population if not ind.fitness.valid]
    for ind in fresh:
        ind.fitness.values = fitness(ind)
    return len(fresh)


# --- main -------------------------------------------------------------------------------------------------

def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gens", type=int, default=10, help="generations after the initial one (default 10)")
    ap.add_argument("--seed", type=int, default=0, help="seed of Python's and numpy's RNGs (default 0)")
    ap.add_argument("--mu", type=int, default=100, help="parents kept per generation (default 100)")
    ap.add_argument("--lam", type=int, default=None, help="offspring per generation (default: mu)")
    ap.add_argument("--episodes", type=int, default=3, help="episodes per individual (default 3)")
    ap.add_argument("--cxpb", type=float, default=0.1, help="crossover probability (default 0.1)")
    ap.add_argument("--mutpb", type=float, default=0.9, help="mutation probability (default 0.9)")
    ap.add_argument("--obs", choices=["list", "numpy"], default="list",
                    help="pass observations to the policy as Python floats (list) or numpy scalars")
    ap.add_argument("--extrapolate", type=int, default=500,
                    help="generations to extrapolate the run time to (default 500)")
    args = ap.parse_args()
    if args.gens < 1:
        ap.error("--gens must be at least 1")
    return args


def main():
    args = parse_args()
    lam = args.lam or args.mu
    random.seed(args.seed)
    np.random.seed(args.seed)

    pset = build_primitive_set()
    tb = build_toolbox(pset)
    fitness = CartPoleFitness(pset, args.episodes, args.obs)

    wall0, cpu0 = time.perf_counter(), time.process_time()
    pop = tb.population(n=args.mu)
    evals = evaluate_new(pop, fitness)
    pop = tb.select(pop, args.mu)  # also assigns the crowding distances varOr's parents need
    init_wall = time.perf_counter() - wall0
    print(f"gen 0 (init): evals={evals} env_steps={fitness.env_steps} wall={init_wall:.3f}s", flush=True)

    per_gen = []  # (wall seconds, env steps) of each generation after the initial one
    for gen in range(1, args.gens + 1):
        w0, c0, s0 = time.perf_counter(), time.process_time(), fitness.env_steps
        offspring = algorithms.varOr(pop, tb, lam, args.cxpb, args.mutpb)
        evals = evaluate_new(offspring, fitness)
        pop = tb.select(pop + offspring, args.mu)
        wall, cpu, steps = time.perf_counter() - w0, time.process_time() - c0, fitness.env_steps - s0
        per_gen.append((wall, steps))

        returns = [ind.fitness.values[0] for ind in pop]
        sizes = [ind.fitness.values[1] for ind in pop]
        front = tools.sortNondominated(pop, len(pop), first_front_only=True)[0]
        print(f"gen {gen}: evals={evals} env_steps={steps} wall={wall:.3f}s cpu={cpu:.3f}s "
              f"us/step(wall)={wall / max(steps, 1) * 1e6:.1f} best_ret={max(returns):.1f} "
              f"mean_ret={np.mean(returns):.1f} mean_size={np.mean(sizes):.1f} front={len(front)}", flush=True)

    total_wall, total_cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    gens_wall = sum(w for w, _ in per_gen)
    gens_steps = sum(s for _, s in per_gen)
    last3_wall = sum(w for w, _ in per_gen[-3:]) / len(per_gen[-3:])
    us_per_step = gens_wall / max(gens_steps, 1) * 1e6
    max_steps_per_gen = lam * args.episodes * MAX_EPISODE_STEPS

    summary = {
        "gens": args.gens,
        "mu": args.mu,
        "lam": lam,
        "episodes": args.episodes,
        "obs_mode": args.obs,
        "total_wall_s": round(total_wall, 3),
        "total_cpu_s": round(total_cpu, 3),
        "init_wall_s": round(init_wall, 3),
        "mean_gen_wall_s": round(gens_wall / len(per_gen), 3),
        "last3_gen_wall_s": round(last3_wall, 3),
        "env_steps_per_gen_mean": round(gens_steps / len(per_gen)),
        "us_per_env_step_incl_policy": round(us_per_step, 2),
        "compile_total_s": round(fitness.compile_seconds, 4),
        "extrap_gens": args.extrapolate,
        "extrap_wall_s_at_last3_rate": round(last3_wall * args.extrapolate, 1),
        "extrap_wall_s_upper_all_500": round(max_steps_per_gen * us_per_step * 1e-6 * args.extrapolate, 1),
        "max_env_steps_per_gen": max_steps_per_gen,
    }
    best = max(pop, key=lambda ind: (ind.fitness.values[0], -ind.fitness.values[1]))
    summary["best"] = {"ret": best.fitness.values[0], "size": len(best), "expr": str(best)}
    solved = [ind for ind in pop if ind.fitness.values[0] >= MAX_EPISODE_STEPS]
    if solved:
        smallest = min(solved, key=len)
        summary["smallest_500"] = {"size": len(smallest), "expr": str(smallest)}
    print("SUMMARY " + json.dumps(summary), flush=True)


if __name__ == "__main__":
    main()

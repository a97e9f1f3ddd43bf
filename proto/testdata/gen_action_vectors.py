#!/usr/bin/env python3
"""Generates ``action_vectors.json``: shared test vectors for how a program's outputs become an action and for
the behaviour descriptor of an episode (``docs/bytecode.md``, "Action mapping" and "Behaviour descriptor").

The rules below are written from the specification alone, with Python floats and integer arithmetic,
independently of both workers: the rounding to float32 is done by hand (and cross-checked against ``struct``),
the descriptor is summed in step order in f64. The Rust tests (``worker/core/tests/it/action_vectors.rs``) and the
Python worker (``py-worker/tests/test_action_vectors.py``) check their implementations against this file bit
for bit.

Run from the repository root: ``python3 proto/testdata/gen_action_vectors.py`` (rewrites the JSON next to this
script). The output is deterministic: random cases come from ``random.Random`` with a fixed seed.
"""

from __future__ import annotations

import math
import random
import struct

# The JSON layout (one case a line) and the writing are the bytecode vectors' (run as a script, this directory
# is on the path).
from gen_vectors import write

NAN = float("nan")
INF = float("inf")
MAX = 1.7976931348623157e308  # largest f64
TINY = 5e-324  # smallest f64 subnormal
F32_MAX = math.ldexp(2**24 - 1, 104)  # largest float32, 3.4028234663852886e38
F32_TINY = math.ldexp(1.0, -149)  # smallest float32 subnormal
F32_MIN_NORMAL = math.ldexp(1.0, -126)


# --- float32 rounding, by hand: round to nearest, ties to even, beyond the largest float32 to ±inf. ---


def round_f32(x: float) -> float:
    """The float32 nearest to ``x`` (ties to even), as a Python float; NaN stays NaN, the sign of zero is kept."""
    if x != x or x == 0.0 or math.isinf(x):
        return x
    a = abs(x)
    if a < F32_MIN_NORMAL:
        # Subnormal float32 range: a fixed quantum of 2^-149.
        q = math.ldexp(a, 149)  # exact: scaling by a power of two
        r = math.ldexp(round(q), -149)  # round() on a float is exact and ties to even
    else:
        _, e = math.frexp(a)  # a = m * 2^e with 0.5 <= m < 1
        if e > 128:  # a >= 2^128: far beyond the largest float32
            return math.copysign(INF, x)
        q = math.ldexp(a, 24 - e)  # in [2^23, 2^24): 24 significant bits above the point
        r = math.ldexp(round(q), e - 24)
        if r > F32_MAX:
            r = INF
    return math.copysign(r, x)


def f32_bits(x: float) -> int:
    return struct.unpack("<I", struct.pack("<f", x))[0]


def f64_bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def check_round_f32(x: float) -> None:
    """The hand-written rounding agrees with the C cast that ``struct`` uses (which refuses overflow)."""
    mine = round_f32(x)
    try:
        theirs = struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:
        assert math.isinf(mine) and math.copysign(1.0, mine) == math.copysign(1.0, x), x
        return
    if x != x:
        assert theirs != theirs
    else:
        assert f64_bits(mine) == f64_bits(theirs), (x, mine, theirs)


def is_f32(x: float) -> bool:
    return x != x or f64_bits(round_f32(x)) == f64_bits(x)


# --- The mapping rules, as docs/bytecode.md states them. ---


def discrete2(outputs: list[float]) -> int:
    return 1 if outputs[0] > 0.0 else 0


def discrete_n(outputs: list[float]) -> int:
    best, best_value = 0, -INF
    for i, v in enumerate(outputs):
        if v > best_value:  # strict: the first of equal values wins, NaN never wins
            best, best_value = i, v
    return best


def continuous(outputs: list[float], low: list[float], high: list[float]) -> list[float]:
    action = []
    for v, lo, hi in zip(outputs, low, high, strict=True):
        v = 0.0 if v != v else round_f32(v)
        # The clip is two comparisons in float32, in this order, so a value equal to a bound (-0.0 against
        # a bound of 0.0 included) is kept as it is.
        if v < lo:
            v = lo
        if v > hi:
            v = hi
        action.append(v)
    return action


def descriptor(observations: list[list[float]], indices: list[int]) -> list[float]:
    sums = [0.0] * len(indices)
    for obs in observations:
        for j, i in enumerate(indices):
            sums[j] += abs(obs[i])
    return [s / float(len(observations)) for s in sums]


def episode_return(rewards: list[float]) -> float:
    total = 0.0
    for r in rewards:
        total += r
    return total


# --- Cases. ---


def num64(x: float) -> dict:
    return {"bits": f"{f64_bits(x):016x}", "value": repr(x)}


def num32(x: float) -> dict:
    assert is_f32(x), x
    return {"bits": f"{f32_bits(x):08x}", "value": repr(x)}


def label(x: float) -> str:
    if x != x and math.copysign(1.0, x) < 0:
        return "mnan"
    return repr(x).replace("-", "m").replace("+", "").replace(".", "_")


actions: list[dict] = []
descriptors: list[dict] = []


def discrete2_case(name: str, x: float) -> None:
    actions.append({"name": f"discrete2_{name}", "kind": "discrete2", "outputs": [num64(x)], "action": discrete2([x])})


def discrete_n_case(name: str, outputs: list[float]) -> None:
    actions.append({
        "name": f"discrete_n_{name}",
        "kind": "discrete_n",
        "outputs": [num64(v) for v in outputs],
        "action": discrete_n(outputs),
    })


def continuous_case(name: str, outputs: list[float], low: list[float], high: list[float]) -> None:
    for v in outputs:
        check_round_f32(v)
    for lo, hi in zip(low, high, strict=True):
        assert is_f32(lo) and is_f32(hi) and lo == lo and hi == hi and lo <= hi, (lo, hi)
    actions.append({
        "name": f"continuous_{name}",
        "kind": "continuous",
        "outputs": [num64(v) for v in outputs],
        "low": [num32(v) for v in low],
        "high": [num32(v) for v in high],
        "action": [num32(v) for v in continuous(outputs, low, high)],
    })


# Discrete-2: only a strictly positive output (not zero of either sign, not NaN) takes action 1.
for x in [1.0, 0.5, TINY, MAX, INF, F32_TINY / 4, 0.0, -0.0, -TINY, -1.0, -MAX, -INF, NAN, -NAN, 1e-300, -1e-300]:
    discrete2_case(label(x), x)
discrete2_case("nan_payload", struct.unpack("<d", struct.pack("<Q", 0x7FF0_0000_0000_0001))[0])

# Discrete-n: the first largest wins; NaN never wins; all-NaN and all -inf give 0.
for name, outputs in [
    ("increasing", [1.0, 2.0, 3.0]),
    ("decreasing", [3.0, 2.0, 1.0]),
    ("middle", [1.0, 3.0, 2.0]),
    ("tie_first_two", [5.0, 5.0, 1.0]),
    ("tie_last_two", [2.0, 5.0, 5.0]),
    ("tie_all", [7.0, 7.0, 7.0]),
    ("tie_signed_zeros", [-0.0, 0.0]),
    ("tie_signed_zeros_reversed", [0.0, -0.0]),
    ("tie_negative", [-1.0, -1.0, -2.0]),
    ("nan_first", [NAN, -1.0, -2.0]),
    ("nan_middle", [0.0, NAN, -1.0]),
    ("nan_last", [-5.0, -3.0, NAN]),
    ("nan_then_inf", [-1.0, NAN, INF]),
    ("all_nan", [NAN, NAN, NAN]),
    ("all_neg_inf", [-INF, -INF, -INF]),
    ("neg_inf_then_zero", [-INF, -INF, 0.0]),
    ("nan_and_neg_inf", [NAN, -INF, NAN]),
    ("inf_tie", [INF, INF]),
    ("max_vs_inf", [MAX, INF, MAX]),
    ("tiny_differences", [1.0, math.nextafter(1.0, INF), 1.0]),
    ("subnormals", [TINY, 2 * TINY, 0.0]),
    ("negative_tiny", [-TINY, -0.0, -2 * TINY]),
    ("two_actions", [0.25, -0.25]),
    ("one_output", [42.0]),
    ("five_actions", [-3.0, 0.5, 0.5000000000000001, 0.4999999999999999, -INF]),
]:
    discrete_n_case(name, outputs)

# Continuous: bounds of gymnasium's spaces, then rounding, overflow, NaN, infinities, signed zeros, exact bounds.
PEND = ([-2.0], [2.0])  # Pendulum-v1
MCC = ([-1.0], [1.0])  # MountainCarContinuous-v0
for x in [0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 1.5, -1.5, 2.0, -2.0, 2.5, -2.5, 0.1, -0.1, 1 / 3, 1e-40, -1e-40,
          1e-46, -1e-46, TINY, -TINY, F32_MAX, 1e300, -1e300, MAX, -MAX, INF, -INF, NAN, -NAN,
          math.nextafter(2.0, INF), math.nextafter(2.0, 0.0), math.nextafter(-2.0, -INF), math.nextafter(-2.0, 0.0)]:
    continuous_case(f"pendulum({label(x)})", [x], *PEND)
for x in [0.0, -0.0, 0.999, 1.0, -1.0, math.nextafter(1.0, INF), 1.0 + 2**-24, 1.0 + 2**-23, -1.0 - 2**-24,
          -1.0 - 2**-23, 7.5, INF, -INF, NAN]:
    continuous_case(f"mountain_car({label(x)})", [x], *MCC)

# Float32 rounding of f64 outputs inside wide bounds: ties go to even, just above a tie goes up.
WIDE = ([round_f32(-1e30)], [round_f32(1e30)])
ONE = 1.0
for name, x in [
    ("0_1", 0.1),
    ("1_3", 1 / 3),
    ("m2_3", -2 / 3),
    ("pi", math.pi),
    ("e", math.e),
    ("1_plus_half_ulp_tie_even_down", ONE + 2**-24),
    ("1_plus_half_ulp_and_a_bit", ONE + 2**-24 + 2**-52),
    ("1_plus_half_ulp_less_a_bit", ONE + 2**-24 - 2**-53),
    ("1_plus_three_half_ulps_tie_even_up", ONE + 3 * 2**-24),
    ("m1_minus_half_ulp_tie", -ONE - 2**-24),
    ("m1_minus_three_half_ulps_tie", -ONE - 3 * 2**-24),
    ("16777217", 16777217.0),
    ("16777219", 16777219.0),
    ("123456_789", 123456.789),
    ("m987654321_123", -987654321.123),
    ("large_1e20", 1e20),
    ("f64_next_after_f32_value", math.nextafter(0.5, INF)),
]:
    continuous_case(f"round({name})", [x], *WIDE)

# Subnormal float32 results and underflow to signed zero (bounds that include zero on both sides).
SMALL = ([-1.0], [1.0])
for name, x in [
    ("1e-40", 1e-40),
    ("m1e-40", -1e-40),
    ("f32_tiny", F32_TINY),
    ("m_f32_tiny", -F32_TINY),
    ("half_f32_tiny_tie_to_zero", F32_TINY / 2),
    ("m_half_f32_tiny_tie_to_zero", -F32_TINY / 2),
    ("half_f32_tiny_and_a_bit", math.nextafter(F32_TINY / 2, INF)),
    ("three_halves_f32_tiny_tie_to_even", 3 * F32_TINY / 2),
    ("five_halves_f32_tiny_tie_to_even", 5 * F32_TINY / 2),
    ("below_min_normal", math.nextafter(F32_MIN_NORMAL, 0.0)),
    ("f32_min_normal", F32_MIN_NORMAL),
    ("1e-46", 1e-46),
    ("m1e-46", -1e-46),
    ("f64_tiny", TINY),
    ("m_f64_tiny", -TINY),
    ("1e-300", 1e-300),
]:
    continuous_case(f"subnormal({name})", [x], *SMALL)

# Overflow: the largest float32, the values on either side of the rounding midpoint above it, infinity.
MIDPOINT = math.ldexp(2**25 - 1, 103)  # halfway between F32_MAX and 2^128: ties to even, i.e. to infinity
UNBOUNDED = ([-INF], [INF])
for name, x in [
    ("f32_max", F32_MAX),
    ("just_below_midpoint", math.nextafter(MIDPOINT, 0.0)),
    ("midpoint", MIDPOINT),
    ("just_above_midpoint", math.nextafter(MIDPOINT, INF)),
    ("2_128", math.ldexp(1.0, 128)),
    ("1e39", 1e39),
    ("f64_max", MAX),
    ("inf", INF),
]:
    for sign, v in [("", x), ("m", -x)]:
        continuous_case(f"overflow_unbounded({sign}{name})", [v], *UNBOUNDED)
        continuous_case(f"overflow_clipped({sign}{name})", [v], [-3.0], [3.0])
for x in [0.0, -0.0, 1.5, NAN, 1e-46, -1e-46]:
    continuous_case(f"unbounded({label(x)})", [x], *UNBOUNDED)
continuous_case("half_unbounded_low(m1e300)", [-1e300], [-INF], [1.0])
continuous_case("half_unbounded_low(5)", [5.0], [-INF], [1.0])
continuous_case("half_unbounded_high(1e300)", [1e300], [0.0], [INF])
continuous_case("half_unbounded_high(m5)", [-5.0], [0.0], [INF])

# Bounds that exclude zero: NaN becomes 0.0, which is then clipped.
for lo, hi in [(0.5, 1.0), (-1.0, -0.5), (2.0, 2.0), (-INF, -1.0), (1.0, INF)]:
    continuous_case(f"nan_into[{label(lo)},{label(hi)}]", [NAN], [lo], [hi])

# Signed zeros against zero bounds: a value equal to a bound is kept as it is (including its sign).
for lo, hi in [(0.0, 1.0), (-1.0, 0.0), (-0.0, 1.0), (-1.0, -0.0), (0.0, 0.0), (-0.0, 0.0), (-0.0, -0.0)]:
    for name, x in [("0", 0.0), ("m0", -0.0), ("m1e-46", -1e-46), ("1e-46", 1e-46), ("m1", -1.0), ("1", 1.0),
                    ("nan", NAN)]:
        continuous_case(f"zero_bounds[{label(lo)},{label(hi)}]({name})", [x], [lo], [hi])

# Values exactly at bounds that are not short decimals, and f64 values that round onto such a bound.
B = round_f32(0.1)  # 0.10000000149011612
for name, x in [
    ("bound", B),
    ("0_1_rounds_onto_bound", 0.1),
    ("just_above_bound_rounds_onto_it", math.nextafter(B, INF)),
    ("just_below_bound_rounds_onto_it", math.nextafter(B, 0.0)),
    ("next_f32_above_bound", math.nextafter(B, INF) + 2**-27),
    ("m_bound", -B),
    ("m0_1_rounds_onto_m_bound", -0.1),
]:
    continuous_case(f"odd_bounds({name})", [x], [-B], [B])
lo3, hi3 = round_f32(-1 / 3), round_f32(2 / 3)
for name, x in [("m1_3", -1 / 3), ("2_3", 2 / 3), ("m0_4", -0.4), ("0_7", 0.7), ("0", 0.0)]:
    continuous_case(f"thirds_bounds({name})", [x], [lo3], [hi3])

# Several dimensions at once, each clipped to its own bounds (a MuJoCo-like box and mixed bounds).
continuous_case("multi_hopper", [0.3, -1.7, 1e300, NAN, -0.0, 0.1], [-1.0] * 6, [1.0] * 6)
continuous_case("multi_mixed", [5.0, -5.0, 0.25, NAN, 1e40, -1e-46], [-2.0, -INF, 0.5, 0.5, -1.0, 0.0],
                [2.0, 0.0, INF, 1.0, INF, 1.0])
continuous_case("multi_car_racing_like", [0.5, -0.5, 2.0], [-1.0, 0.0, 0.0], [1.0, 1.0, 1.0])

# Random outputs and bounds (bounds are float32 values with low <= high).
rng = random.Random(20250601)
for p in range(40):
    dims = rng.randint(1, 8)
    low, high = [], []
    for _ in range(dims):
        a = round_f32(rng.choice([rng.uniform(-3, 3), -1.0, -2.0, -0.4, 0.0, -INF]))
        b = round_f32(rng.choice([rng.uniform(0, 3), 1.0, 2.0, 0.4, 0.0, INF]))
        low.append(min(a, b))
        high.append(max(a, b))
    outputs = [rng.choice([rng.gauss(0, 2), rng.gauss(0, 1e-3), rng.uniform(-1e40, 1e40), NAN, INF, -INF, 0.0,
                           -0.0, rng.gauss(0, 1) * 1e-44])
               for _ in range(dims)]
    continuous_case(f"random_{p}", outputs, low, high)
for p in range(20):
    n = rng.randint(2, 9)
    outputs = [rng.choice([float(rng.randint(-3, 3)), rng.gauss(0, 1), NAN, -INF, INF, 0.0, -0.0]) for _ in range(n)]
    discrete_n_case(f"random_{p}", outputs)
for p in range(10):
    discrete2_case(f"random_{p}", rng.choice([rng.gauss(0, 1), rng.gauss(0, 1e-300)]))


# --- Behaviour descriptors: the observations after each step (the reset observation is not counted). ---


def descriptor_case(name: str, reset: list[float], observations: list[list[float]], indices: list[int],
                    rewards: list[float] | None = None, float32: bool = False) -> None:
    dim = len(reset)
    assert observations and all(len(o) == dim for o in observations)
    assert all(0 <= i < dim for i in indices)
    if rewards is None:
        rewards = [1.0] * len(observations)
    assert len(rewards) == len(observations)
    if float32:
        assert all(is_f32(x) for o in [reset, *observations] for x in o), name
    descriptors.append({
        "name": name,
        # True when every observation is a float32 value (as native and gymnasium classic-control
        # observations are): the Python test then replays them through a float32 observation space.
        "float32": float32,
        "indices": indices,
        "reset": [num64(x) for x in reset],
        "observations": [[num64(x) for x in o] for o in observations],
        "rewards": [num64(r) for r in rewards],
        "steps": len(observations),
        "return": num64(episode_return(rewards)),
        "descriptor": [num64(d) for d in descriptor(observations, indices)],
    })


descriptor_case("one_step", [9.0, 9.0], [[1.5, -2.5]], [0, 1])
descriptor_case("reset_not_counted", [1e300, -1e300], [[1.0, 2.0], [3.0, 4.0]], [0, 1])
descriptor_case("abs_of_negatives", [0.0, 0.0, 0.0], [[-1.0, 2.0, -3.0], [-4.0, -5.0, 6.0]], [0, 1, 2])
descriptor_case("signed_zeros", [0.0], [[-0.0], [-0.0], [0.0]], [0])
descriptor_case("no_indices", [0.0, 0.0], [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]], [])
descriptor_case("repeated_and_reordered_indices", [0.0, 0.0, 0.0, 0.0],
                [[1.0, 2.0, 3.0, 4.0], [-0.5, 0.25, -0.125, 8.0]], [3, 0, 3, 2, 0])
descriptor_case("divide_by_three", [0.0], [[1.0], [0.0], [0.0]], [0])
descriptor_case("divide_by_seven", [0.0, 0.0], [[0.1, 0.2]] * 7, [1, 0])
# Summation order matters in f64: 1e16 + 1 + 1 rounds differently from 1 + 1 + 1e16.
descriptor_case("step_order_big_first", [0.0], [[1e16], [1.0], [1.0], [-1e16]], [0])
descriptor_case("step_order_big_last", [0.0], [[1.0], [1.0], [1e16], [-1e16]], [0])
descriptor_case("step_order_cancellation", [0.0], [[0.1], [0.2], [0.3], [-0.6], [1e-17]], [0])
descriptor_case("overflow_to_inf", [0.0], [[MAX], [-MAX]], [0])
descriptor_case("infinity", [0.0, 0.0], [[INF, 1.0], [-INF, 2.0]], [0, 1])
descriptor_case("subnormals", [0.0], [[TINY], [-TINY], [TINY], [3 * TINY]], [0])
descriptor_case("nan_observation", [0.0, 0.0], [[1.0, NAN], [2.0, 3.0]], [0, 1])
descriptor_case("rewards_summed_in_order", [0.0], [[1.0], [1.0], [1.0], [1.0]], [0],
                rewards=[1e16, 1.0, 1.0, -1e16])
descriptor_case("negative_and_fractional_rewards", [0.0], [[0.5], [0.5], [0.5]], [0], rewards=[-0.1, -0.2, -0.3])

# Float32 observations (CartPole-like: x, x_dot, theta, theta_dot), descriptor of x and theta.
rng = random.Random(20250602)


def f32_obs(dim: int, scale: float) -> list[float]:
    return [round_f32(rng.gauss(0, scale)) for _ in range(dim)]


descriptor_case("cartpole_like_10_steps", f32_obs(4, 0.05), [f32_obs(4, 0.5) for _ in range(10)], [0, 2],
                float32=True)
descriptor_case("cartpole_like_200_steps", f32_obs(4, 0.05), [f32_obs(4, 0.5) for _ in range(200)], [0, 2],
                float32=True)
descriptor_case("pendulum_like_200_steps", f32_obs(3, 1.0), [f32_obs(3, 1.0) for _ in range(200)], [0, 1, 2],
                rewards=[-round_f32(rng.uniform(0, 16)) for _ in range(200)], float32=True)
for p in range(20):
    dim = rng.randint(1, 8)
    steps = rng.choice([1, 2, 3, rng.randint(4, 30), rng.randint(30, 120)])
    indices = [rng.randrange(dim) for _ in range(rng.randint(0, dim + 2))]
    scale = rng.choice([1e-3, 1.0, 1e3, 1e100])
    observations = [[rng.gauss(0, scale) for _ in range(dim)] for _ in range(steps)]
    rewards = [rng.choice([1.0, -1.0, rng.gauss(0, 10)]) for _ in range(steps)]
    descriptor_case(f"random_{p}", [rng.gauss(0, scale) for _ in range(dim)], observations, indices, rewards)

document = {
    "format": "gprl-action-vectors",
    "generator": "proto/testdata/gen_action_vectors.py",
    "notes": [
        "f64 numbers ('outputs', observations, rewards, descriptors, returns) are 16 hex digits of the u64 bit "
        "pattern, most significant first ('bits'), with Python's repr ('value').",
        "float32 numbers ('low', 'high', continuous 'action') are 8 hex digits of the u32 bit pattern ('bits'), "
        "with Python's repr of the value widened to f64 ('value').",
        "Action cases: 'kind' is continuous, discrete2 or discrete_n; a discrete 'action' is the index chosen "
        "(before any Discrete(n, start) offset), a continuous one the float32 vector handed to the environment. "
        "Every action is compared bit for bit, the sign of zero included.",
        "Descriptor cases: an episode whose environment returns 'reset' from reset and then 'observations[k]' "
        "with reward 'rewards[k]' from step k, terminating at the last step; 'descriptor' is the mean of "
        "|obs[i]| over the observations after each step for each of 'indices', 'return' the sum of the rewards "
        "in step order. Compared bit for bit; an expected NaN matches any NaN.",
    ],
    "actions": actions,
    "descriptors": descriptors,
}


def self_check() -> None:
    """The hand-written float32 rounding against the C cast on values around every interesting boundary."""
    r = random.Random(7)
    probes = [0.1, 1 / 3, F32_MAX, MIDPOINT, F32_TINY, F32_TINY / 2, 3 * F32_TINY / 2, F32_MIN_NORMAL, TINY, MAX]
    for x in list(probes):
        probes += [math.nextafter(x, INF), math.nextafter(x, 0.0)]
    probes += [r.uniform(-1, 1) * 10 ** r.randint(-50, 40) for _ in range(20000)]
    probes += [math.ldexp(r.randint(1, 2**53 - 1), r.randint(-1100, 80)) for _ in range(20000)]
    for x in probes:
        check_round_f32(x)
        check_round_f32(-x)
    assert f32_bits(round_f32(-1e-46)) == 0x8000_0000
    assert round_f32(MIDPOINT) == INF and round_f32(math.nextafter(MIDPOINT, 0.0)) == F32_MAX


if __name__ == "__main__":
    self_check()
    path = write("action_vectors.json", document, actions, descriptors)
    kinds = {k: sum(1 for c in actions if c["kind"] == k) for k in ("discrete2", "discrete_n", "continuous")}
    print(f"wrote {path}: {len(actions)} action cases {kinds}, {len(descriptors)} descriptor cases")

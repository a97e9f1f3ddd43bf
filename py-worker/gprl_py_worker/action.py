"""How a program's outputs become a gymnasium action (the rules of ``worker/src/action.rs``).

* continuous: each output is cast to float32 (NaN becomes 0.0, ±inf and overflow saturate to ±inf) and
  clipped to the box bounds; the environment gets a float32 array, exactly what gymnasium's own clipping
  would have given it.
* discrete-2: action 1 when the single output is > 0, else 0 (NaN gives 0).
* discrete-n: the index of the first largest output; NaN never wins, and all-NaN gives 0.

The mappers work on Python floats: clipping in float64 against float32 bounds and rounding afterwards gives the
same float32 as rounding first and clipping in float32 (rounding is monotonic and the bounds are float32
values), and costs one array construction per step instead of several numpy calls.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from . import bytecode as bc

#: Outputs in, the action handed to ``env.step`` out.
Mapper = Callable[[Sequence[float]], object]


def discrete2(outputs: Sequence[float]) -> int:
    """Action 1 when ``outputs[0] > 0``, else 0."""
    return 1 if outputs[0] > 0.0 else 0


def discrete_n(outputs: Sequence[float]) -> int:
    """The first index of the largest output; NaN never wins and all-NaN (or all -inf) gives 0."""
    best = 0
    best_value = -math.inf
    for i, v in enumerate(outputs):
        if v > best_value:
            best = i
            best_value = v
    return best


def clip_box(outputs: Sequence[float], low: Sequence[float], high: Sequence[float]) -> np.ndarray:
    """The float32 action for box outputs: NaN to 0, clipped to ``[low, high]`` (float32 bounds)."""
    vals = []
    for v, lo, hi in zip(outputs, low, high):
        if v != v:  # NaN, without a call; the conditional clamps below keep Rust's clamp order (not min/max)
            v = 0.0
        vals.append(lo if v < lo else (hi if v > hi else v))
    if all(math.isfinite(b) for b in low) and all(math.isfinite(b) for b in high):
        return np.array(vals, dtype=np.float32)
    # Unbounded dimensions: values beyond float32's range become ±inf, as Rust's `as f32` gives.
    with np.errstate(over="ignore"):
        return np.array(vals, dtype=np.float32)


def make_mapper(action_kind: int, action_n: int, low: Sequence[float], high: Sequence[float], start: int = 0) -> Mapper:
    """A mapper for a program of ``action_kind`` driving an action space (``action_n`` actions, or a box).

    ``start`` is the first action of a discrete space (gymnasium's ``Discrete(n, start)``); the program's
    choice ``i`` becomes ``start + i``. The program must already have passed
    :func:`~gprl_py_worker.bytecode.check_env_fit` for this space.
    """
    if action_kind == bc.DISCRETE_2:
        if start == 0:
            return discrete2
        return lambda outputs: start + discrete2(outputs)
    if action_kind == bc.DISCRETE_N:
        if start == 0:
            return discrete_n
        return lambda outputs: start + discrete_n(outputs)
    lows = tuple(float(v) for v in low)
    highs = tuple(float(v) for v in high)
    if action_n != 0 or len(lows) != len(highs):
        raise ValueError("a continuous program needs a box action space")
    if all(math.isfinite(b) for b in lows + highs):
        # The common, bounded case, written out for speed.
        def bounded(outputs: Sequence[float]) -> np.ndarray:
            vals = []
            for v, lo, hi in zip(outputs, lows, highs):
                if v != v:  # NaN
                    v = 0.0
                vals.append(lo if v < lo else (hi if v > hi else v))
            return np.array(vals, dtype=np.float32)

        return bounded
    return lambda outputs: clip_box(outputs, lows, highs)

"""How a program's outputs become a gymnasium action (the rules of ``worker/core/src/action.rs`` and
``docs/bytecode.md``, checked against ``proto/testdata/action_vectors.json``).

* continuous: each output is first rounded to float32 (NaN becomes 0.0, ±inf and overflow saturate to ±inf, a
  magnitude up to 2^-150 becomes a zero of the output's sign) and then clipped to the box's float32 bounds by two
  comparisons (``low`` if ``v < low``, else ``high`` if ``v > high``, else ``v``), so a value equal to a bound
  keeps its own bits: ``-0.0`` stays ``-0.0`` against a bound of ``0.0``, as in Rust and numpy's ``clip``. The
  environment gets a float32 array.
* discrete-2: action 1 when the single output is > 0, else 0 (NaN gives 0).
* discrete-n: the index of the first largest output; NaN never wins, and all-NaN gives 0.

Rounding first and clipping afterwards is not the same as clipping in float64 and rounding afterwards: the two
differ in the sign of a zero (an output in ``[-2^-150, 0)`` against a bound of ``0.0`` must give ``-0.0``, not
the bound; an output in ``(0, 2^-150]`` against a bound of ``-0.0`` must give ``0.0``). :func:`clip_box` does
the rule literally. The mappers :func:`make_mapper` builds for the per-step hot path compare the float64 output
with per-dimension thresholds instead, which gives the same float32 without rounding each value twice: rounding is
monotonic and the bounds are float32 values, so ``v < low`` and ``round(v) < low`` pick the same result, except
for a bound of ``0.0``, where ``round(v) < 0.0`` exactly when ``v < -2^-150`` (``-2^-150`` itself rounds to
``-0.0``, ties to even), and symmetrically ``round(v) > -0.0`` exactly when ``v > 2^-150``. The values that
pass unclipped are rounded once, by the float32 array construction.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable, Sequence

import numpy as np

from . import bytecode as bc

#: Outputs in, the action handed to ``env.step`` out.
Mapper = Callable[[Sequence[float]], object]

#: Half the smallest float32 subnormal: the largest magnitude that rounds to a zero (ties to even).
HALF_F32_TINY = math.ldexp(1.0, -150)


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
    """The float32 action for box outputs, by the rule as written: round each output to float32 (NaN to 0), then
    clip it to ``[low, high]`` (float32 bounds) with the two comparisons."""
    vals = []
    # array("f") is the C cast to float: round to nearest (ties to even), overflow to ±inf, the sign of zero kept.
    for v, lo, hi in zip(array("f", outputs), low, high):
        if v != v:  # NaN, without a call; the conditional clamps below keep Rust's clamp order (not min/max)
            v = 0.0
        vals.append(lo if v < lo else (hi if v > hi else v))
    return np.array(vals, dtype=np.float32)


def _thresholds(low: Sequence[float], high: Sequence[float]) -> tuple[tuple[float, float, float, float], ...]:
    """Per dimension ``(below, low, above, high)``: a float64 output ``v`` gets ``low`` when ``v < below`` and
    ``high`` when ``v > above``, exactly when its float32 rounding is below ``low`` or above ``high`` (or equal
    to a nonzero bound, where the bound is the same float32)."""
    dims = []
    for lo, hi in zip(low, high):
        below = -HALF_F32_TINY if lo == 0.0 and math.copysign(1.0, lo) > 0.0 else lo
        above = HALF_F32_TINY if hi == 0.0 and math.copysign(1.0, hi) < 0.0 else hi
        dims.append((below, lo, above, hi))
    return tuple(dims)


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
    dims = _thresholds(lows, highs)

    # The hot path: one loop over Python floats, one array construction (see the module docstring).
    def bounded(outputs: Sequence[float]) -> np.ndarray:
        vals = []
        for v, (below, lo, above, hi) in zip(outputs, dims):
            if v != v:  # NaN
                v = 0.0
            vals.append(lo if v < below else (hi if v > above else v))
        return np.array(vals, dtype=np.float32)

    if len(dims) == 1:
        # One action (Pendulum, MountainCarContinuous, InvertedPendulum): the same rule without the loop, which
        # is a third of the mapper's time per step.
        ((below0, lo0, above0, hi0),) = dims

        def bounded(outputs: Sequence[float]) -> np.ndarray:
            v = outputs[0]
            if v != v:
                v = 0.0
            return np.array((lo0 if v < below0 else (hi0 if v > above0 else v),), dtype=np.float32)

    if all(math.isfinite(b) for b in lows + highs):
        return bounded

    def unbounded(outputs: Sequence[float]) -> np.ndarray:
        # Values beyond float32's range become ±inf, as Rust's `as f32` gives, without numpy's overflow warning.
        with np.errstate(over="ignore"):
            return bounded(outputs)

    return unbounded

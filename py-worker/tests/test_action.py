"""Action mapping: the rules of worker/core/src/action.rs and docs/bytecode.md."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gprl_py_worker import action
from gprl_py_worker import bytecode as bc

NAN, INF = math.nan, math.inf


def test_discrete2_thresholds_at_zero_and_nan_gives_zero():
    assert action.discrete2([0.5]) == 1
    assert action.discrete2([0.0]) == 0
    assert action.discrete2([-0.0]) == 0
    assert action.discrete2([NAN]) == 0
    assert action.discrete2([INF]) == 1


def test_discrete_n_takes_the_first_largest_and_nan_never_wins():
    assert action.discrete_n([1.0, 3.0, 3.0, 2.0]) == 1
    assert action.discrete_n([NAN, 0.5, NAN]) == 1
    assert action.discrete_n([NAN, NAN]) == 0
    assert action.discrete_n([-INF, -INF]) == 0
    assert action.discrete_n([-INF, -1e308]) == 1


def test_box_mapping_casts_to_float32_clips_and_zeroes_nan():
    mapper = action.make_mapper(bc.CONTINUOUS, 0, [-1.0, -1.0, -3.0], [1.0, 1.0, 3.0])
    out = mapper([NAN, 2.5, -INF])
    assert out.dtype == np.float32
    assert out.tolist() == [0.0, 1.0, -3.0]
    # A value inside the bounds is rounded to float32 exactly as a cast would.
    v = 0.1234567890123
    assert mapper([v, -v, 1e-50]).tolist() == [float(np.float32(v)), float(np.float32(-v)), 0.0]


def test_box_mapping_matches_cast_then_clip_on_many_values():
    rng = np.random.default_rng(7)
    low = np.array([-1.0, -0.4, 0.0], dtype=np.float32)
    high = np.array([1.0, 0.4, 2.0], dtype=np.float32)
    mapper = action.make_mapper(bc.CONTINUOUS, 0, low.tolist(), high.tolist())
    for _ in range(2000):
        outputs = (rng.standard_normal(3) * rng.choice([1e-3, 1.0, 1e3])).tolist()
        want = np.clip(np.array(outputs, dtype=np.float32), low, high)
        assert mapper(outputs).tobytes() == want.tobytes()


def _round_then_clip(outputs, low, high):
    """The rule of docs/bytecode.md with numpy's cast: round to float32 (NaN to 0), then the two comparisons."""
    with np.errstate(over="ignore"):
        rounded = np.array(outputs, dtype=np.float64).astype(np.float32).tolist()
    vals = []
    for v, lo, hi in zip(rounded, low, high):
        v = 0.0 if v != v else v
        if v < lo:
            v = lo
        elif v > hi:
            v = hi
        vals.append(v)
    return np.array(vals, dtype=np.float32)


def test_box_mapping_rounds_first_then_clips_keeping_signed_zeros():
    # Outputs around every place where clipping in float64 and rounding afterwards would differ in a bit: zeros
    # of both signs, the rounding edge +-2^-150 (and its float64 neighbours), subnormals, the float32 range.
    half = math.ldexp(1.0, -150)
    edges = [0.0, half, math.nextafter(half, 0.0), math.nextafter(half, 1.0), math.ldexp(1.0, -149), 1e-46,
             math.ldexp(3.0, -151), 1e-300, 5e-324, 1.0, 3.4028234663852886e38, 3.4028235677973362e38,
             3.4028235677973366e38, 1e300, INF]
    values = [s * v for v in edges for s in (1.0, -1.0)] + [NAN]
    bounds = [0.0, -0.0, 1.0, -1.0, 1e-45, -1e-45, 3.4028234663852886e38, -3.4028234663852886e38, INF, -INF]
    boxes = [(lo, hi) for lo in bounds for hi in bounds if lo <= hi]
    for lo, hi in boxes:
        mapper = action.make_mapper(bc.CONTINUOUS, 0, [lo], [hi])
        for v in values:
            want = _round_then_clip([v], [lo], [hi]).tobytes()
            assert mapper([v]).tobytes() == want, (v, lo, hi)
            assert action.clip_box([v], [lo], [hi]).tobytes() == want, (v, lo, hi)
    assert action.make_mapper(bc.CONTINUOUS, 0, [0.0], [1.0])([-1e-46]).tobytes() == np.float32(-0.0).tobytes()
    assert action.make_mapper(bc.CONTINUOUS, 0, [-1.0], [-0.0])([1e-46]).tobytes() == np.float32(0.0).tobytes()


def test_unbounded_box_saturates_to_infinity_like_rust_casts():
    mapper = action.make_mapper(bc.CONTINUOUS, 0, [-INF], [INF])
    assert mapper([1e300]).tolist() == [INF]
    assert mapper([-1e300]).tolist() == [-INF]
    assert mapper([NAN]).tolist() == [0.0]


def test_discrete_start_offsets_the_choice():
    mapper = action.make_mapper(bc.DISCRETE_N, 3, [], [], start=-1)
    assert mapper([0.0, 5.0, 1.0]) == 0


def test_continuous_program_needs_a_box():
    with pytest.raises(ValueError, match="box"):
        action.make_mapper(bc.CONTINUOUS, 2, [], [])

//! `x ** 2` exactly as CPython and numpy compute it on glibc: through the C library's `pow(x, 2.0)` and
//! `powf(x, 2.0f)`, which are not correctly rounded (glibc documents 0.54 ULP worst case for `pow` and 0.82
//! ULP for `powf`), so `x * x` differs from them in the last bit about once in a thousand squares.
//!
//! Calling `pow` on every square costs ~13 ns, a third of Acrobot's step. These functions compute the exact
//! square and return the nearest float when the exact value is so close to it that the library, within its
//! error bound, cannot return the other neighbour; only the remaining cases (about 1 in 8 for `pow`, 1 in 3
//! for `powf`) call the library. The result is the library's, bit for bit, at a fraction of the cost.

/// glibc's worst-case ULP error of `pow`, rounded up with margin.
const POW_MAX_ULP_ERROR: f64 = 0.55;
/// glibc's worst-case ULP error of `powf`, rounded up with margin.
const POWF_MAX_ULP_ERROR: f64 = 0.85;

/// The C library's `pow(x, 2.0)`, hidden from the optimiser (which would rewrite it as `x * x`).
#[cold]
#[inline(never)]
fn libm_pow2(x: f64) -> f64 {
    x.powf(std::hint::black_box(2.0))
}

/// The C library's `powf(x, 2.0f)`, hidden from the optimiser.
#[cold]
#[inline(never)]
fn libm_powf2(x: f32) -> f32 {
    x.powf(std::hint::black_box(2.0))
}

/// `x ** 2` for a float64, as CPython's `float.__pow__` and numpy's float64 scalars compute it.
#[inline]
pub(crate) fn py_square(x: f64) -> f64 {
    let hi = x * x;
    let bits = hi.to_bits();
    let exponent = (bits >> 52) & 0x7ff;
    // Tiny, huge, infinite or NaN squares, and exact powers of two (whose lower neighbour is half an ulp
    // closer), go to the library: the error term below is only exact for moderate, non-binade-edge values.
    if !(200..=1800).contains(&exponent) || bits & ((1 << 52) - 1) == 0 {
        return libm_pow2(x);
    }
    // Dekker's exact product: x * x == hi + lo exactly (Veltkamp split into 26-bit halves).
    let c = 134_217_729.0 * x;
    let xh = c - (c - x);
    let xl = x - xh;
    let lo = ((xh * xh - hi) + 2.0 * xh * xl) + xl * xl;
    let ulp = f64::from_bits((exponent - 52) << 52);
    // The exact square lies |lo| from hi and at least ulp - |lo| from the other neighbour.
    if lo.abs() < (1.0 - POW_MAX_ULP_ERROR) * ulp {
        hi
    } else {
        libm_pow2(x)
    }
}

/// `x ** 2` for a numpy float32 scalar (`powf`).
#[inline]
pub(crate) fn np_square_f32(x: f32) -> f32 {
    // A float32 square is exact in float64 (48 significant bits at most).
    let exact = f64::from(x) * f64::from(x);
    let hi = exact as f32;
    let bits = hi.to_bits();
    let exponent = (bits >> 23) & 0xff;
    if !(30..=220).contains(&exponent) || bits & ((1 << 23) - 1) == 0 {
        return libm_powf2(x);
    }
    let ulp = f64::from(f32::from_bits((exponent - 23) << 23));
    if (exact - f64::from(hi)).abs() < (1.0 - POWF_MAX_ULP_ERROR) * ulp {
        hi
    } else {
        libm_powf2(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{rng_from_seed, uniform};

    #[test]
    fn squares_match_the_c_library_bit_for_bit() {
        let mut rng = rng_from_seed(11);
        let mut fast = 0;
        for i in 0..400_000 {
            // Magnitudes from 1e-6 to 1e6, both signs, plus the edge cases below.
            let x = uniform(&mut rng, -1.0, 1.0) * 10f64.powi((i % 13) - 6);
            assert_eq!(py_square(x).to_bits(), libm_pow2(x).to_bits(), "{x:e}");
            let y = x as f32;
            assert_eq!(np_square_f32(y).to_bits(), libm_powf2(y).to_bits(), "{y:e}");
            fast += usize::from(x * x == libm_pow2(x));
        }
        assert!(
            fast > 399_000,
            "x * x alone should already agree almost always ({fast})"
        );
        for x in [
            0.0,
            -0.0,
            1.0,
            -2.0,
            1e-200,
            1e200,
            1e-320,
            f64::INFINITY,
            f64::NAN,
            f64::MAX,
        ] {
            assert_eq!(py_square(x).to_bits(), libm_pow2(x).to_bits(), "{x:e}");
            let y = x as f32;
            assert_eq!(np_square_f32(y).to_bits(), libm_powf2(y).to_bits(), "{y:e}");
        }
    }
}

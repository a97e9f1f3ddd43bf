//! What the two shared-vector tests (`vectors.rs`, `action_vectors.rs`) read the same way: numbers written
//! as a bit pattern plus a readable value, and the one failure report listing every mismatch.

// Each test binary uses only part of this module.
#![allow(dead_code)]

use std::num::ParseIntError;

use serde::Deserialize;

/// An f64 as a bit pattern plus a readable value.
#[derive(Deserialize)]
pub struct F64 {
    /// 16 hex digits of the u64 bit pattern.
    bits: String,
    /// Python's `repr` of the value.
    value: String,
}

impl F64 {
    /// The value the bit pattern holds, checked against the readable form.
    pub fn get(&self, case: &str) -> f64 {
        checked(
            case,
            &self.bits,
            &self.value,
            |b| u64::from_str_radix(b, 16).map(f64::from_bits),
            |x| x,
        )
    }
}

/// A float32 as a bit pattern plus the readable value widened to f64.
#[derive(Deserialize)]
pub struct F32 {
    /// 8 hex digits of the u32 bit pattern.
    bits: String,
    /// Python's `repr` of the value (as an f64, which holds every float32 exactly).
    value: String,
}

impl F32 {
    /// The value the bit pattern holds, checked against the readable form.
    pub fn get(&self, case: &str) -> f32 {
        checked(
            case,
            &self.bits,
            &self.value,
            |b| u32::from_str_radix(b, 16).map(f32::from_bits),
            f64::from,
        )
    }
}

/// The number whose bit pattern is `bits` (hex, read by `from_hex`), after checking that it is the number
/// `value` says (`widen` gives it as the f64 to compare with; a NaN matches any NaN).
fn checked<T: Copy>(
    case: &str,
    bits: &str,
    value: &str,
    from_hex: impl Fn(&str) -> Result<T, ParseIntError>,
    widen: impl Fn(T) -> f64,
) -> T {
    let x = from_hex(bits).unwrap_or_else(|e| panic!("{case}: bits: {e}"));
    let readable: f64 = value.parse().unwrap_or_else(|e| panic!("{case}: value {value:?}: {e}"));
    let wide = widen(x);
    assert!(
        (wide.is_nan() && readable.is_nan()) || wide.to_bits() == readable.to_bits(),
        "{case}: bits {bits} and value {value} disagree"
    );
    x
}

/// Asserts that no case failed, listing every failure otherwise.
pub fn assert_no_mismatches(failures: &[String]) {
    assert!(
        failures.is_empty(),
        "{} mismatches:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

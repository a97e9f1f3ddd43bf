//! Choosing the returned policy from the final population.

use gprl_engine::finish::pick::{Candidate, PickConfig, PickError, PickRule, pick};

fn c(id: u64, mean: f64, evaluations: u64, complexity: u32) -> Candidate {
    Candidate {
        id,
        mean,
        evaluations,
        complexity,
    }
}

fn rule(rule: PickRule) -> PickConfig {
    PickConfig {
        rule,
        ..PickConfig::default()
    }
}

#[test]
fn tolerance_takes_the_simplest_near_the_best() {
    let pop = [
        c(1, 500.0, 100, 21),
        c(2, 495.0, 90, 5),  // within 2 % of 500 (≥ 490)
        c(3, 489.0, 100, 3), // just outside
        c(4, 499.0, 50, 1),  // too few evaluations (< 0.8 · 100)
    ];
    assert_eq!(pick(&pop, &PickConfig::default()), Ok(1));
    assert_eq!(pick(&pop, &rule(PickRule::Tolerance(0.0))), Ok(0));
    assert_eq!(pick(&pop, &rule(PickRule::Tolerance(0.03))), Ok(2));
    assert_eq!(pick(&pop, &rule(PickRule::Best)), Ok(0));
}

#[test]
fn tolerance_is_relative_to_the_magnitude_for_negative_returns() {
    // Best −80: threshold −80 − 0.02 · 80 = −81.6.
    let pop = [c(1, -80.0, 10, 30), c(2, -81.5, 10, 7), c(3, -82.0, 10, 3)];
    assert_eq!(pick(&pop, &PickConfig::default()), Ok(1));
    // A best of exactly 0 uses the spread of the means (here 10 → threshold −0.2).
    let zero = [c(1, 0.0, 10, 9), c(2, -0.1, 10, 4), c(3, -10.0, 10, 1)];
    assert_eq!(pick(&zero, &PickConfig::default()), Ok(1));
}

#[test]
fn knee_is_the_front_point_farthest_from_the_extremes_line() {
    // Front: (1, 0), (3, 90), (10, 100). Normalised gains x + y − 1: 0, (7/9 + 0.9 − 1) > 0, 0.
    let pop = [
        c(1, 0.0, 10, 1),
        c(2, 90.0, 10, 3),
        c(3, 100.0, 10, 10),
        c(4, 50.0, 10, 9),
    ];
    assert_eq!(pick(&pop, &rule(PickRule::Knee)), Ok(1));
}

#[test]
fn bad_settings_and_empty_populations_are_errors() {
    assert_eq!(pick(&[], &PickConfig::default()), Err(PickError::Empty));
    let pop = [c(1, 1.0, 1, 1)];
    assert_eq!(
        pick(&pop, &rule(PickRule::Tolerance(-1.0))),
        Err(PickError::BadTolerance(-1.0))
    );
    let frac = PickConfig {
        min_evaluations: 1.5,
        ..PickConfig::default()
    };
    assert_eq!(pick(&pop, &frac), Err(PickError::BadFraction(1.5)));
}

#[test]
fn a_candidate_with_a_non_finite_mean_never_qualifies_and_never_panics() {
    // Before: a NaN best made the tolerance threshold NaN, no candidate qualified and pick panicked.
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let pop = [c(1, bad, 100, 1), c(2, 10.0, 90, 5), c(3, 9.9, 90, 3)];
        for r in [PickRule::Tolerance(0.02), PickRule::Best, PickRule::Knee] {
            let got = pick(&pop, &rule(r.clone()));
            assert!(matches!(got, Ok(1) | Ok(2)), "{bad} {r:?}: {got:?}");
        }
        // Its evaluations do not set the floor either: 90 of the others' 90 qualify.
        assert_eq!(pick(&pop, &PickConfig::default()), Ok(2));
        assert_eq!(pick(&[c(1, bad, 10, 1)], &PickConfig::default()), Err(PickError::Empty));
    }
}

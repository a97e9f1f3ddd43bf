//! NSGA-II against hand-computed fronts, crowding distances and selections.

use gprl_core::rng::rng_from_seed;
use gprl_engine::search::select::{crowding_distance, non_dominated_sort, rank, select, tournament_dcd};

/// Checks the fronts of `points` and the crowding distance of every point within its front.
fn check(points: &[[f64; 2]], fronts: &[&[usize]], crowding: &[f64]) {
    let got = non_dominated_sort(points);
    let want: Vec<Vec<usize>> = fronts.iter().map(|f| f.to_vec()).collect();
    assert_eq!(got, want, "fronts of {points:?}");
    let r = rank(points);
    for (i, (&g, &w)) in r.crowding.iter().zip(crowding).enumerate() {
        let same = (g.is_infinite() && w.is_infinite()) || (g - w).abs() < 1e-12;
        assert!(same, "crowding of point {i} in {points:?}: got {g}, want {w}");
    }
    for (k, front) in got.iter().enumerate() {
        assert!(front.iter().all(|&i| r.rank[i] == k));
    }
}

const INF: f64 = f64::INFINITY;

/// (score, −complexity) points: A..F of the hand computation in the comments.
const SIX: [[f64; 2]; 6] = [
    [10.0, -5.0], // A: best score
    [8.0, -3.0],  // B
    [6.0, -1.0],  // C: simplest
    [7.0, -4.0],  // D: dominated by B only
    [5.0, -2.0],  // E: dominated by C only
    [4.0, -6.0],  // F: dominated by everyone
];

#[test]
fn three_fronts_with_hand_computed_crowding() {
    // Front 0 = {A, B, C}. Score order C, B, A: B gets (10 − 6) / (2 · 4) = 0.5; complexity order
    // A, B, C: B gets (−1 − −5) / (2 · 4) = 0.5. Two-member and one-member fronts are all extremes.
    check(&SIX, &[&[0, 1, 2], &[3, 4], &[5]], &[INF, 1.0, INF, INF, INF, INF]);
}

#[test]
fn uneven_spacing_crowding() {
    // One front of four. Score range 4 → norm 8: (2,−3) gets (3 − 1)/8 = 0.25, (3,−2) gets (5 − 2)/8 = 0.375.
    // Complexity range 3 → norm 6: both interior points get 2/6.
    let pts = [[1.0, -1.0], [2.0, -2.0], [3.0, -3.0], [5.0, -4.0]];
    check(&pts, &[&[0, 1, 2, 3]], &[INF, 0.25 + 1.0 / 3.0, 0.375 + 1.0 / 3.0, INF]);
}

#[test]
fn duplicates_share_a_front_and_flat_objectives_add_nothing() {
    // Equal points do not dominate each other; a strictly simpler equal-score point dominates both. In a
    // flat front every objective is constant: the extremes (first and last by index) are +∞, the rest 0.
    let pts = [[5.0, -2.0], [5.0, -2.0], [5.0, -1.0]];
    check(&pts, &[&[2], &[0, 1]], &[INF, INF, INF]);
    let flat = [[5.0, -2.0], [5.0, -2.0], [5.0, -2.0]];
    check(&flat, &[&[0, 1, 2]], &[INF, 0.0, INF]);
}

#[test]
fn crowding_of_a_subset_uses_only_its_members() {
    let d = crowding_distance(&SIX, &[0, 1, 2]);
    assert_eq!(d, vec![INF, 1.0, INF]);
    assert!(crowding_distance(&SIX, &[]).is_empty());
}

#[test]
fn selection_fills_fronts_then_cuts_by_crowding() {
    // μ = 4: front 0 (3) + one of front 1; D and E tie at +∞ → the lower index, D.
    assert_eq!(select(&SIX, 4), vec![0, 1, 2, 3]);
    // μ = 2: front 0 is cut; A and C (+∞) beat B (1.0).
    assert_eq!(select(&SIX, 2), vec![0, 2]);
    assert_eq!(select(&SIX, 6), vec![0, 1, 2, 3, 4, 5]);
    assert_eq!(select(&SIX, 10).len(), 6);
}

#[test]
fn tournaments_are_deterministic_and_sized() {
    let r = rank(&SIX);
    let a = tournament_dcd(&r, 10, &mut rng_from_seed(5));
    let b = tournament_dcd(&r, 10, &mut rng_from_seed(5));
    assert_eq!(a, b);
    assert_eq!(a.len(), 10);
    // F (rank 2) loses every tournament it enters.
    assert!(!a.contains(&5), "{a:?}");
}

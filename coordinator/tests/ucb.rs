//! The UCB bandit: values, batch choice and the per-generation budget λ + T·k.

use std::f64::consts::SQRT_2;

use gprl_coordinator::evaluator::EpisodeResult;
use gprl_coordinator::ucb::{Arm, ReturnStats, UcbConfig, choose, evaluate_generation, ucb_value};

/// An episode that returned `r` in `steps` steps, with descriptor `[r]`.
fn result(r: f64, steps: u64) -> EpisodeResult {
    EpisodeResult {
        episode_return: r,
        steps,
        descriptor: vec![r],
    }
}

fn arm(id: u64, returns: &[f64]) -> Arm {
    let stats = ReturnStats::of(returns);
    Arm {
        id,
        stats,
        n_start: stats.n,
    }
}

#[test]
fn value_follows_the_formula() {
    let s = ReturnStats::of(&[10.0, 12.0]);
    // mean 11, n 2, n' 2, T 5: 11 + √2 · sqrt(ln(5 + 2 + 1) / 2).
    let want = 11.0 + SQRT_2 * ((8.0f64).ln() / 2.0).sqrt();
    assert!((ucb_value(&s, 2, 5, SQRT_2) - want).abs() < 1e-12);
    assert_eq!(ucb_value(&ReturnStats::default(), 0, 5, SQRT_2), f64::INFINITY);
    assert_eq!(ucb_value(&s, 2, 5, 0.0), 11.0);
}

#[test]
fn choose_takes_the_k_highest_with_id_tie_break() {
    // T = 5, c = √2. a: 10 + √2·sqrt(ln 6) ≈ 11.89; b: 11 + √2·sqrt(ln 10 / 4) ≈ 12.07; c: +∞;
    // d: 11.5 + √2·sqrt(ln 8 / 2) ≈ 12.94.
    let arms = [
        arm(1, &[10.0]),
        arm(2, &[11.0, 11.0, 11.0, 11.0]),
        arm(3, &[]),
        arm(4, &[11.0, 12.0]),
    ];
    assert_eq!(choose(&arms, 3, 5, SQRT_2), vec![2, 3, 1]);
    assert_eq!(choose(&arms, 10, 5, SQRT_2), vec![2, 3, 1, 0]);
    // Equal values: lower id first, whatever the position.
    let tied = [arm(9, &[1.0]), arm(4, &[1.0]), arm(7, &[1.0])];
    assert_eq!(choose(&tied, 2, 5, SQRT_2), vec![1, 2]);
}

#[test]
fn a_generation_costs_fresh_plus_t_times_k() {
    // 6 parents with returns, 10 offspring without: 10 + 3 · 4 episodes in 1 + 3 batches.
    let mut arms: Vec<Arm> = (0..6).map(|i| arm(i, &[i as f64, i as f64])).collect();
    arms.extend((6..16).map(|i| arm(i, &[])));
    let cfg = UcbConfig { c: SQRT_2, k: 4 };
    let mut batches: Vec<Vec<usize>> = Vec::new();
    let mut observed: Vec<(usize, f64)> = Vec::new();
    let spend = evaluate_generation(
        &mut arms,
        3,
        &cfg,
        |arms, picked| {
            batches.push(picked.to_vec());
            Ok::<_, ()>(picked.iter().map(|&i| result(arms[i].id as f64, 7)).collect())
        },
        |i, r| observed.push((i, r.descriptor[0])),
    )
    .unwrap();
    assert_eq!(spend.episodes, 10 + 3 * 4);
    assert_eq!(spend.batches, 4);
    // Whole results come back: every step is counted, and every result reaches the caller in commit order.
    assert_eq!(spend.steps, 7 * (10 + 3 * 4));
    let flat: Vec<usize> = batches.concat();
    assert_eq!(observed.iter().map(|o| o.0).collect::<Vec<_>>(), flat);
    assert!(observed.iter().all(|&(i, d)| d == arms[i].id as f64));
    assert_eq!(
        batches[0],
        (6..16).collect::<Vec<_>>(),
        "every offspring gets one episode first"
    );
    for b in &batches[1..] {
        assert_eq!(b.len(), 4);
        let mut d = b.clone();
        d.sort_unstable();
        d.dedup();
        assert_eq!(d.len(), 4, "a policy runs at most once per batch");
    }
    let total: u64 = arms.iter().map(|a| a.stats.n).sum();
    assert_eq!(total, 12 + 22, "parents keep their returns");
    // n' is the count at the start of the generation.
    assert!(arms[..6].iter().all(|a| a.n_start == 2));
    assert!(arms[6..].iter().all(|a| a.n_start == 0));
}

#[test]
fn good_policies_get_more_episodes() {
    // Deterministic returns equal to the id: the bandit concentrates on high ids but explores.
    let mut arms: Vec<Arm> = (0..20).map(|i| arm(i, &[])).collect();
    let cfg = UcbConfig { c: 1.0, k: 2 };
    evaluate_generation(
        &mut arms,
        40,
        &cfg,
        |arms, picked| Ok::<_, ()>(picked.iter().map(|&i| result(arms[i].id as f64, 1)).collect()),
        |_, _| {},
    )
    .unwrap();
    assert!(
        arms[19].stats.n > arms[0].stats.n * 5,
        "{:?}",
        arms.iter().map(|a| a.stats.n).collect::<Vec<_>>()
    );
}

#[test]
fn an_error_stops_the_generation() {
    let mut arms: Vec<Arm> = (0..4).map(|i| arm(i, &[1.0])).collect();
    let mut calls = 0;
    let r = evaluate_generation(
        &mut arms,
        5,
        &UcbConfig::default(),
        |_, _| {
            calls += 1;
            if calls == 2 {
                Err("stop")
            } else {
                Ok(vec![result(1.0, 1); 4])
            }
        },
        |_, _| {},
    );
    assert_eq!(r, Err("stop"));
    assert_eq!(calls, 2);
}

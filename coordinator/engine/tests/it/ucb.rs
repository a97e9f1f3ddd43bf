//! The UCB bandit: values, batch choice and the per-generation budget λ + T·k.

use std::f64::consts::SQRT_2;

use gprl_engine::eval::EpisodeResult;
use gprl_engine::eval::ucb::{
    Arm, ReturnStats, Survival, UcbConfig, choose, evaluate_generation, ucb_value, ucb_value_pending,
};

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
        pending: 0,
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
fn survival_scores_are_the_mean_or_the_upper_bound() {
    let s = ReturnStats::of(&[10.0, 12.0]);
    assert_eq!(Survival::Mean.score(&s, 2, 5, SQRT_2), 11.0);
    assert_eq!(
        Survival::UpperBound.score(&s, 2, 5, SQRT_2),
        ucb_value(&s, 2, 5, SQRT_2)
    );
    // A one-episode offspring gets the larger benefit of the doubt.
    let fresh = ReturnStats::of(&[11.0]);
    assert!(Survival::UpperBound.score(&fresh, 0, 5, SQRT_2) > Survival::UpperBound.score(&s, 2, 5, SQRT_2));
    // The paper's is left out of a written section, the code's is written and read back.
    let paper = toml::to_string(&UcbConfig::default()).unwrap();
    assert!(!paper.contains("survival"), "{paper}");
    let code: UcbConfig = toml::from_str("survival = \"upper_bound\"").unwrap();
    assert_eq!(code.survival, Survival::UpperBound);
    assert!(toml::from_str::<UcbConfig>("survival = \"ucb\"").is_err());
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
    let cfg = UcbConfig {
        c: SQRT_2,
        k: 4,
        lag: 0,
        ..UcbConfig::default()
    };
    let mut batches: Vec<Vec<usize>> = Vec::new();
    let mut observed: Vec<(usize, f64)> = Vec::new();
    let spend = evaluate_generation(
        &mut arms,
        3,
        &cfg,
        0,
        |arms, picked| {
            batches.push(picked.to_vec());
            Ok::<_, ()>(picked.iter().map(|&i| result(arms[i].id as f64, 7)).collect())
        },
        Ok,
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
    let cfg = UcbConfig {
        c: 1.0,
        k: 2,
        lag: 0,
        ..UcbConfig::default()
    };
    evaluate_generation(
        &mut arms,
        40,
        &cfg,
        0,
        |arms, picked| Ok::<_, ()>(picked.iter().map(|&i| result(arms[i].id as f64, 1)).collect()),
        Ok,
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
        0,
        |_, _| {
            calls += 1;
            if calls == 2 {
                Err("stop")
            } else {
                Ok(vec![result(1.0, 1); 4])
            }
        },
        Ok,
        |_, _| {},
    );
    assert_eq!(r, Err("stop"));
    assert_eq!(calls, 2);
}

/// A pipelined generation where every result is a pure function of (arm id, episode index), recording the
/// rounds as they are submitted and how many were in flight at each submission.
struct Pipelined {
    /// Each submitted round: (arm index, episode index) per job.
    rounds: Vec<Vec<(usize, u64)>>,
    /// Rounds in flight right after each submission.
    depth: Vec<usize>,
    /// The arms after the generation.
    arms: Vec<Arm>,
}

fn pipelined(lag: u32, budget: u32) -> Pipelined {
    // 4 parents with returns, 6 offspring without; returns favour high ids but are noisy in the episode index.
    let mut arms: Vec<Arm> = (0..4).map(|i| arm(i, &[i as f64])).collect();
    arms.extend((4..10).map(|i| arm(i, &[])));
    let cfg = UcbConfig {
        c: SQRT_2,
        k: 3,
        lag,
        ..UcbConfig::default()
    };
    let mut rounds: Vec<Vec<(usize, u64)>> = Vec::new();
    let mut depth = Vec::new();
    let mut waiting = 0usize;
    let value = |id: u64, e: u64| id as f64 + ((id * 7 + e * 13) % 5) as f64;
    let ids: Vec<u64> = arms.iter().map(|a| a.id).collect();
    let waits = std::cell::Cell::new(0usize);
    evaluate_generation(
        &mut arms,
        budget,
        &cfg,
        0,
        |arms, picked| {
            let round: Vec<(usize, u64)> = picked.iter().map(|&i| (i, arms[i].next_episode())).collect();
            rounds.push(round.clone());
            waiting += 1;
            depth.push(waiting - waits.get());
            Ok::<_, ()>(round)
        },
        |round| {
            waits.set(waits.get() + 1);
            Ok(round.iter().map(|&(i, e)| result(value(ids[i], e), 1)).collect())
        },
        |_, _| {},
    )
    .unwrap();
    Pipelined { rounds, depth, arms }
}

#[test]
fn lag_zero_chooses_each_round_after_the_last_one_committed() {
    let p = pipelined(0, 5);
    assert_eq!(p.rounds.len(), 1 + 5);
    assert!(p.depth.iter().all(|&d| d == 1), "{:?}", p.depth);
}

#[test]
fn with_a_lag_rounds_overlap_but_never_more_than_lag_plus_one() {
    for lag in [1, 2, 4] {
        let p = pipelined(lag, 8);
        assert_eq!(
            p.rounds.len(),
            1 + 8,
            "round 0 (the offspring) and the T rounds form one stream"
        );
        assert_eq!(
            *p.depth.iter().max().unwrap(),
            lag as usize + 1,
            "lag {lag}: {:?}",
            p.depth
        );
        // Two in-flight episodes of one policy never share an episode index, so never a seed.
        let mut seen = std::collections::BTreeSet::new();
        for &(i, e) in p.rounds.iter().flatten() {
            assert!(seen.insert((i, e)), "lag {lag}: arm {i} episode {e} twice");
        }
        // Every episode was committed: the counts are the sums of the rounds.
        let total: u64 = p.arms.iter().map(|a| a.stats.n).sum();
        assert_eq!(
            total,
            4 + 6 + 8 * 3,
            "lag {lag}: the parents' returns, round 0, then T rounds of k"
        );
        assert!(p.arms.iter().all(|a| a.pending == 0));
        // The same inputs give the same rounds: nothing but the committed results and the lag decides.
        assert_eq!(pipelined(lag, 8).rounds, p.rounds);
    }
}

#[test]
fn virtual_visits_count_in_n_but_not_in_the_mean() {
    let s = ReturnStats::of(&[10.0, 12.0]);
    // mean 11, n 2 committed + 2 pending = 4, n' 2, T 5: 11 + √2 · sqrt(ln 8 / 4).
    let want = 11.0 + SQRT_2 * ((8.0f64).ln() / 4.0).sqrt();
    assert!((ucb_value_pending(&s, 2, 2, 5, SQRT_2) - want).abs() < 1e-12);
    assert_eq!(ucb_value_pending(&s, 0, 2, 5, SQRT_2), ucb_value(&s, 2, 5, SQRT_2));
    // Never simulated: +∞; only in flight: it waits for its first result.
    assert_eq!(
        ucb_value_pending(&ReturnStats::default(), 0, 0, 5, SQRT_2),
        f64::INFINITY
    );
    assert_eq!(
        ucb_value_pending(&ReturnStats::default(), 1, 0, 5, SQRT_2),
        f64::NEG_INFINITY
    );
    // With lag 1, round 1 is chosen while round 0 (the six offspring) is in flight: from the parents only.
    let p = pipelined(1, 3);
    assert_eq!(
        p.rounds[0].iter().map(|r| r.0).collect::<Vec<_>>(),
        vec![4, 5, 6, 7, 8, 9]
    );
    assert!(p.rounds[1].iter().all(|&(i, _)| i < 4), "{:?}", p.rounds[1]);
}

#[test]
fn the_boundary_rule_simulates_the_policies_nearest_the_survival_boundary() {
    use gprl_engine::eval::ucb::{Rule, boundary_values, choose_by};
    // Means 10, 8, 6, 4, 2 with two survivors: the boundary is 7, midway between the 2nd (8) and 3rd (6).
    let arms: Vec<Arm> = [10.0, 8.0, 6.0, 4.0, 2.0]
        .iter()
        .enumerate()
        .map(|(i, &x)| arm(i as u64, &[x]))
        .collect();
    let cfg = UcbConfig {
        c: 0.0,
        k: 2,
        rule: Rule::Boundary,
        ..UcbConfig::default()
    };
    // With c = 0 a value is minus the distance to the boundary: 8 and 6 (1 away) before 10 and 4 (3 away).
    assert_eq!(choose_by(&arms, &cfg, 2, 1), vec![1, 2]);
    let values = boundary_values(&arms, 2, 1, 0.0).unwrap();
    assert_eq!(values, vec![-3.0, -1.0, -1.0, -3.0, -5.0]);
    // The paper's rule picks the highest means instead.
    let paper = UcbConfig {
        rule: Rule::Ucb,
        ..cfg.clone()
    };
    assert_eq!(choose_by(&arms, &paper, 2, 1), vec![0, 1]);
    // A wide confidence interval keeps a far arm in play: one return against the others' many.
    let mut arms = arms;
    for a in &mut arms[1..] {
        for _ in 0..99 {
            a.stats.push(a.stats.mean);
        }
        a.n_start = a.stats.n;
    }
    let wide = UcbConfig { c: 10.0, ..cfg.clone() };
    assert_eq!(
        choose_by(&arms, &wide, 2, 1)[0],
        0,
        "the once-played arm is the least sure"
    );
    // Mixed: the highest upper bound first (with c = 0, the best mean), then the nearest the boundary.
    let mixed = UcbConfig {
        rule: Rule::Mixed,
        k: 3,
        ..cfg.clone()
    };
    let first = choose_by(
        &arms[..],
        &UcbConfig {
            c: 0.0,
            ..mixed.clone()
        },
        2,
        1,
    );
    assert_eq!(first.len(), 3);
    assert_eq!(first[..2], [0, 1], "⌈3/2⌉ = 2 by UCB: the two best means");
    assert_eq!(first[2], 2, "then the nearest the boundary not yet chosen");
    // No more ranked arms than survivors: no boundary, the paper's round.
    assert!(boundary_values(&arms[..2], 2, 1, 0.0).is_none());
    assert_eq!(choose_by(&arms[..2], &cfg, 2, 1), choose(&arms[..2], 2, 1, 0.0));
}

#[test]
fn the_race_plays_the_unsettled_arms_fewest_episodes_first_and_fills_with_the_papers_choice() {
    use gprl_engine::eval::ucb::{Rule, choose_by, unsettled};
    // Two survivors, c = 10 in the returns' unit: the width 10·sqrt(ln(1 + n + 1) / n) is 1.22 at n = 400,
    // 8.33 at 2 and 10.48 at 1. Intervals: arm 0 [98.78, 101.22] and arm 1 [88.78, 91.22] (the two best means),
    // arm 2 [76.67, 93.33], arm 3 [69.52, 90.48], arm 4 [−51.22, −48.78].
    let many = |x: f64| vec![x; 400];
    let arms = vec![
        arm(0, &many(100.0)),
        arm(1, &many(90.0)),
        arm(2, &[85.0, 85.0]),
        arm(3, &[80.0]),
        arm(4, &many(-50.0)),
    ];
    // Arm 0 is in (above every upper bound outside), arm 4 out (below every lower bound inside); arms 1, 2 and 3
    // straddle the cut, and play fewest episodes first.
    assert_eq!(unsettled(&arms, 2, 1, 10.0).unwrap(), vec![3, 2, 1]);
    let cfg = UcbConfig {
        c: 10.0,
        k: 3,
        rule: Rule::Race,
        ..UcbConfig::default()
    };
    assert_eq!(choose_by(&arms, &cfg, 2, 1), vec![3, 2, 1]);
    assert_eq!(choose_by(&arms, &UcbConfig { k: 1, ..cfg.clone() }, 2, 1), vec![3]);
    // A fourth place goes by the paper's rule to the settled arm of highest upper bound.
    assert_eq!(
        choose_by(&arms, &UcbConfig { k: 4, ..cfg.clone() }, 2, 1),
        vec![3, 2, 1, 0]
    );
    // With c = 0 every interval is a point: all settle, and the round is the paper's.
    assert!(unsettled(&arms, 2, 1, 0.0).unwrap().is_empty());
    assert_eq!(
        choose_by(&arms, &UcbConfig { c: 0.0, ..cfg.clone() }, 2, 1),
        choose(&arms, 3, 1, 0.0)
    );
    // An episode in flight is a virtual visit: it narrows arm 3's interval to [71.67, 88.33], below the cut.
    let mut pending = arms.clone();
    pending[3].pending = 1;
    assert_eq!(unsettled(&pending, 2, 1, 10.0).unwrap(), vec![2, 1]);
    // A never-simulated arm is played first; one whose only episode is in flight waits; an invalid one never;
    // at equal counts the higher mean goes first (arm 8, mean 82, before arm 3, mean 80).
    let mut more = arms.clone();
    more.push(arm(5, &[]));
    more.push(Arm {
        pending: 1,
        ..arm(6, &[])
    });
    more.push(arm(7, &[f64::NAN]));
    more.push(arm(8, &[82.0]));
    assert_eq!(unsettled(&more, 2, 1, 10.0).unwrap(), vec![5, 8, 3, 2, 1]);
    // No more ranked arms than survivors: no cut, the paper's round.
    assert!(unsettled(&arms[..2], 2, 1, 10.0).is_none());
    assert_eq!(choose_by(&arms[..2], &cfg, 2, 1), choose(&arms[..2], 3, 1, 10.0));
}

#[test]
fn a_spread_width_is_the_papers_in_units_of_the_pooled_standard_deviation() {
    use gprl_engine::eval::ucb::{Width, choose_by, spread};
    // Within-arm deviations: arm 0 has m2 = 2 over 1 degree of freedom, arm 1 m2 = 8 over 2; pooled 10 / 3.
    let arms = vec![
        arm(0, &[1.0, 3.0]),
        arm(1, &[0.0, 2.0, 4.0]),
        arm(2, &[50.0]),
        arm(3, &[f64::NAN]),
    ];
    assert!((spread(&arms) - (10.0f64 / 3.0).sqrt()).abs() < 1e-12);
    // Before any arm has two returns: the spread of the means (population standard deviation); then 1.
    assert_eq!(spread(&[arm(0, &[1.0]), arm(1, &[3.0])]), 1.0);
    assert_eq!(spread(&[arm(0, &[1.0]), arm(1, &[5.0])]), 2.0);
    assert_eq!(spread(&[arm(0, &[1.0]), arm(1, &[])]), 1.0);
    // The rounds then choose as the paper's rule with c·spread.
    let many: Vec<Arm> = (0..12)
        .map(|i| {
            arm(
                i,
                &[i as f64 * 3.0, (i * i % 7) as f64, -(i as f64)][..(i as usize % 3 + 1)],
            )
        })
        .collect();
    let s = spread(&many);
    let cfg = UcbConfig {
        c: 0.7,
        k: 5,
        width: Width::Spread,
        ..UcbConfig::default()
    };
    assert_eq!(choose_by(&many, &cfg, 4, 3), choose(&many, 5, 3, 0.7 * s));
    assert_ne!(
        choose(&many, 5, 3, 0.7 * s),
        choose(&many, 5, 3, 0.7),
        "the test's arms tell the two widths apart"
    );
}

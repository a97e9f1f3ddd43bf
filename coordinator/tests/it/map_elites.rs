//! MAP-Elites: the grid's binning, insertion, replacement and noisy-mean rules worked by hand (one `check`
//! helper), parent choice, the NSGA-II pass's seeds, the forced first episodes, variation keeping programs
//! valid for both genomes, the configuration and presets, and the engine end to end (the same result for any
//! thread count, a run resumed after a stop in either phase equal to the uninterrupted one, archive files).

use crate::common;

use std::collections::BTreeMap;
use std::sync::Arc;

use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_coordinator::output::RunDir;
use gprl_coordinator::session::{self, StopFlag, TrainOutcome};
use gprl_core::bytecode::Limits;
use gprl_core::envs::{self, EnvSpec};
use gprl_core::episode::EpisodeResult;
use gprl_core::rng::rng_from_seed;
use gprl_engine::config::presets;
use gprl_engine::config::{ConfigError, RunConfig, Selection};
use gprl_engine::eval::PolicyCode;
use gprl_engine::eval::ucb::{Arm, ReturnStats, UcbConfig, evaluate_generation_with};
use gprl_engine::genome::linear::LinearProgram;
use gprl_engine::genome::tree::Team;
use gprl_engine::genome::{Genome, GenomeKind, Shape};
use gprl_engine::population::{DescriptorMean, Individual};
use gprl_engine::progress::Silent;
use gprl_engine::search::map_elites::{Feature, MapElites, bin, cell_of, parents, place, seeds};
use gprl_engine::search::{Breeding, Search};

use common::StopAt;

/// Two features over [0, 1] in 10 intervals (cell = floor(10·v), clamped).
const UNIT: [Feature; 2] = [
    Feature {
        index: 0,
        low: 0.0,
        high: 1.0,
        bins: 10,
    },
    Feature {
        index: 1,
        low: 0.0,
        high: 1.0,
        bins: 10,
    },
];

/// A policy with no genome: id, mean return over `n` returns, and mean descriptor.
fn policy(id: u64, mean: f64, n: u64, descriptor: &[f64]) -> Individual<()> {
    Individual {
        id,
        genome: (),
        code: Arc::new(PolicyCode::new(vec![id as u8])),
        complexity: 1,
        stats: ReturnStats {
            n,
            mean,
            m2: 0.0,
            rejected: 0,
        },
        descriptor: DescriptorMean {
            n,
            mean: descriptor.to_vec(),
        },
    }
}

/// Places `policies` in a grid of [`UNIT`] with `capacity` per cell and checks the archive: each cell's ids best
/// first, and the members by increasing id.
fn check(capacity: usize, policies: Vec<Individual<()>>, want: &[([u32; 2], &[u64])]) -> Vec<Individual<()>> {
    let archive = place(&UNIT, capacity, policies);
    let got: BTreeMap<[u32; 2], Vec<u64>> = archive
        .cells
        .iter()
        .map(|(&c, list)| (c, list.iter().map(|&i| archive.members[i].id).collect()))
        .collect();
    let want_map: BTreeMap<[u32; 2], Vec<u64>> = want.iter().map(|(c, ids)| (*c, ids.to_vec())).collect();
    assert_eq!(got, want_map);
    let ids: Vec<u64> = archive.members.iter().map(|m| m.id).collect();
    let mut sorted = ids.clone();
    sorted.sort_unstable();
    assert_eq!(ids, sorted, "members by increasing id");
    archive.members
}

#[test]
fn binning_clamps_out_of_range_values_to_the_edge_cells() {
    let f = UNIT[0];
    // floor(10·v): 0.05 → 0, 0.1 → 1, 0.55 → 5, 0.99 → 9.
    assert_eq!(
        [bin(&f, 0.05), bin(&f, 0.1), bin(&f, 0.55), bin(&f, 0.99)],
        [0, 1, 5, 9]
    );
    // Below low: the first interval; at or above high: the last.
    assert_eq!([bin(&f, -0.3), bin(&f, 1.0), bin(&f, 7.5)], [0, 9, 9]);
    // A range that does not start at 0: [0, 2.5] in 10 → width 0.25; 0.6 → floor(2.4) = 2.
    let hip = Feature {
        index: 4,
        low: 0.0,
        high: 2.5,
        bins: 10,
    };
    assert_eq!(bin(&hip, 0.6), 2);
    let odd = Feature {
        index: 0,
        low: -1.0,
        high: 1.0,
        bins: 4,
    };
    // (v + 1)/2·4: −1 → 0, −0.01 → 1.98 → 1, 0 → 2, 0.5 → 3.
    assert_eq!(
        [bin(&odd, -1.0), bin(&odd, -0.01), bin(&odd, 0.0), bin(&odd, 0.5)],
        [0, 1, 2, 3]
    );
    assert_eq!(cell_of(&UNIT, &[0.31, 2.0]), Some([3, 9]));
    assert_eq!(cell_of(&UNIT, &[]), None, "no descriptor, no cell");
}

#[test]
fn insertion_fills_a_cell_then_replaces_its_worst() {
    // Capacity 2. A (5) and B (3) in cell (1, 2); C (7) alone in (0, 0).
    let a = || policy(1, 5.0, 3, &[0.15, 0.25]);
    let b = || policy(2, 3.0, 3, &[0.12, 0.29]);
    let c = || policy(3, 7.0, 3, &[0.0, 0.05]);
    check(2, vec![a(), b(), c()], &[([0, 0], &[3]), ([1, 2], &[1, 2])]);
    // D (4) comes to the full cell (1, 2): better than B, the worst, which is dropped.
    let d = || policy(4, 4.0, 3, &[0.19, 0.2]);
    check(2, vec![a(), b(), c(), d()], &[([0, 0], &[3]), ([1, 2], &[1, 4])]);
    // E (2) is worse than both: dropped. F ties D (4): the older, D, keeps its place.
    let e = policy(5, 2.0, 3, &[0.1, 0.2]);
    let f = policy(6, 4.0, 3, &[0.1, 0.2]);
    let kept = check(2, vec![a(), c(), d(), e, f], &[([0, 0], &[3]), ([1, 2], &[1, 4])]);
    assert_eq!(kept.iter().map(|m| m.id).collect::<Vec<_>>(), vec![1, 3, 4]);
    // The order policies come in does not matter, and placing an archive again gives the same archive.
    let again = check(
        2,
        kept.into_iter().rev().collect(),
        &[([0, 0], &[3]), ([1, 2], &[1, 4])],
    );
    assert_eq!(again.len(), 3);
    // A policy without a descriptor has no cell and leaves.
    check(2, vec![policy(9, 100.0, 1, &[])], &[]);
}

#[test]
fn a_lucky_elite_loses_its_place_as_its_mean_falls() {
    // Capacity 1. L was lucky: 90 on its first 3 episodes, and holds cell (5, 5) against N (60).
    let lucky = policy(1, 90.0, 3, &[0.5, 0.5]);
    let next = policy(2, 60.0, 3, &[0.55, 0.52]);
    let kept = check(1, vec![lucky, next], &[([5, 5], &[1])]);
    // The bandit re-simulates it (the highest mean on few episodes): 3 more returns of 20 bring its running mean
    // to (3·90 + 3·20)/6 = 55, and its descriptor's running mean to (3·0.5 + 3·0.35)/6 = 0.425 on the first
    // feature.
    let mut l = kept.into_iter().next().unwrap();
    l.stats = ReturnStats::of(&[90.0, 90.0, 90.0]);
    l.descriptor = DescriptorMean::default();
    for _ in 0..3 {
        l.descriptor.push(&[0.5, 0.5]);
    }
    for _ in 0..3 {
        l.stats.push(20.0);
        l.descriptor.push(&[0.35, 0.5]);
    }
    assert_eq!(l.stats.mean, 55.0);
    assert!((l.descriptor.mean[0] - 0.425).abs() < 1e-12);
    // It moved to cell (4, 5); a newcomer M (58) in (5, 5) takes the cell it left.
    let m = policy(3, 58.0, 3, &[0.51, 0.5]);
    check(1, vec![l.clone(), m], &[([4, 5], &[1]), ([5, 5], &[3])]);
    // Had it stayed (same descriptor), a newcomer at 58 would now beat its 55.
    l.descriptor = DescriptorMean {
        n: 6,
        mean: vec![0.5, 0.5],
    };
    check(1, vec![l, policy(3, 58.0, 3, &[0.51, 0.5])], &[([5, 5], &[3])]);
}

#[test]
fn parents_are_a_uniform_cell_then_a_uniform_member() {
    // Cell (0, 0) holds one policy, cell (9, 9) nine: each cell is drawn half the time, so policy 0 is a parent
    // about half the time and each of the nine about 1/18 of it.
    let mut ps = vec![policy(0, 1.0, 1, &[0.0, 0.0])];
    ps.extend((1..10).map(|i| policy(i, i as f64, 1, &[0.95, 0.95])));
    let archive = place(&UNIT, 10, ps);
    let mut rng = rng_from_seed(4);
    let drawn = parents(&archive, 18_000, &mut rng);
    let mut counts = [0usize; 10];
    for &i in &drawn {
        counts[archive.members[i].id as usize] += 1;
    }
    assert!((8_500..9_500).contains(&counts[0]), "{counts:?}");
    assert!(counts[1..].iter().all(|&c| (800..1_200).contains(&c)), "{counts:?}");
    assert_eq!(
        parents(&archive, 5, &mut rng_from_seed(1)),
        parents(&archive, 5, &mut rng_from_seed(1))
    );
    assert!(parents(&place::<()>(&UNIT, 10, Vec::new()), 5, &mut rng).is_empty());
}

#[test]
fn the_nsga2_pass_is_seeded_above_the_threshold_or_with_the_best_mu() {
    let members: Vec<Individual<()>> = [3.0, 9.0, 5.0, 9.0, 1.0]
        .iter()
        .enumerate()
        .map(|(i, &m)| policy(i as u64, m, 1, &[0.5, 0.5]))
        .collect();
    let ids = |v: Vec<Individual<()>>| v.into_iter().map(|m| m.id).collect::<Vec<_>>();
    assert_eq!(ids(seeds(&members, Some(4.0), 2)), vec![1, 2, 3], "mean ≥ 4, by id");
    // No threshold: the best μ = 3 by mean (9, 9, 5).
    assert_eq!(ids(seeds(&members, None, 3)), vec![1, 2, 3]);
    assert_eq!(ids(seeds(&members, None, 1)), vec![1], "ties go to the lower id");
    assert_eq!(ids(seeds(&members, Some(100.0), 3)), vec![1], "at least the best");
}

#[test]
fn new_policies_get_their_first_episodes_and_elites_one_more_with_distinct_seeds() {
    // Two parents with returns and two new policies; 3 first episodes, then one UCB round of k = 2.
    let arm = |id, xs: &[f64]| Arm {
        id,
        stats: ReturnStats::of(xs),
        n_start: 0,
        pending: 0,
    };
    let mut arms = vec![arm(0, &[1.0, 1.0]), arm(1, &[5.0]), arm(2, &[]), arm(3, &[])];
    let mut sent: Vec<Vec<(u64, u64)>> = Vec::new();
    let cfg = UcbConfig {
        c: 0.0,
        k: 2,
        lag: 0,
        ..UcbConfig::default()
    };
    // Policy 0, a cell's elite, is re-simulated once more before the bandit's round.
    let spend = evaluate_generation_with(
        &mut arms,
        3,
        &[0],
        1,
        &cfg,
        0,
        |arms, picked| {
            sent.push(picked.iter().map(|&i| (arms[i].id, arms[i].next_episode())).collect());
            Ok::<_, ()>(picked.iter().map(|&i| arms[i].id as f64).collect::<Vec<_>>())
        },
        |returns| {
            Ok(returns
                .into_iter()
                .map(|r| EpisodeResult {
                    episode_return: r,
                    steps: 1,
                    descriptor: Vec::new(),
                })
                .collect())
        },
        |_, _| {},
    )
    .unwrap();
    // Rounds 0, 1, 2: both new policies, episode indices 0, 1, 2; round 3: policy 0's episode 2 (its return
    // 0 takes its mean to 2/3); then the 2 best means with c = 0: policy 1 (5, its episode 1) and policy 3
    // (3, its episode 3), not 2 (2) or 0 (2/3).
    assert_eq!(
        sent,
        vec![
            vec![(2, 0), (3, 0)],
            vec![(2, 1), (3, 1)],
            vec![(2, 2), (3, 2)],
            vec![(0, 2)],
            vec![(1, 1), (3, 3)]
        ]
    );
    assert_eq!(spend.episodes, 9);
    assert_eq!(arms.iter().map(|a| a.stats.n).collect::<Vec<_>>(), vec![3, 2, 3, 4]);
}

/// A small MAP-Elites run on MountainCarContinuous-v0: 8 generations of the grid then 4 of the NSGA-II pass.
pub(crate) const SMALL: &str = "
seed = 5
[evolution]
selection = \"map_elites\"
mu = 12
lambda = 20
generations = 12
[map_elites]
initial = 40
nsga2_generations = 4
[ucb]
k = 4
[schedule]
steps = []
last = 2
[test]
episodes = 20
";

fn small(kind: GenomeKind) -> (RunConfig, EnvSpec) {
    let cfg = RunConfig::build_for(
        Some("MountainCarContinuous-v0"),
        Some(kind),
        Some(("small.toml", SMALL)),
        None,
    )
    .unwrap();
    (cfg, envs::make("MountainCarContinuous-v0").unwrap().spec().clone())
}

fn fresh_dir(name: &str) -> RunDir {
    common::fresh_dir("map-elites", name)
}

fn read(dir: &RunDir, name: &str) -> Vec<u8> {
    std::fs::read(dir.file(name)).unwrap_or_else(|e| panic!("{}: {e}", dir.file(name).display()))
}

/// Trains in `dir` on `threads` threads, stopping after generation `at` if given.
fn train(cfg: &RunConfig, env: &EnvSpec, threads: usize, dir: &RunDir, at: Option<u32>) -> TrainOutcome {
    let stop = StopFlag::new();
    let evaluator = EmbeddedEvaluator::new(threads);
    match at {
        Some(at) => session::train(cfg, env, &evaluator, dir, &stop, &mut StopAt { at, stop: stop.clone() }),
        None => session::train(cfg, env, &evaluator, dir, &stop, &mut Silent),
    }
    .unwrap()
}

/// The files two runs must share byte for byte.
const SAME: [&str; 4] = ["front.json", "policy.json", "archive.json", "archive.svg"];

#[test]
fn a_run_is_the_same_on_any_thread_count_and_after_a_resume_in_either_phase() {
    for kind in [GenomeKind::Tree, GenomeKind::Linear] {
        let (cfg, env) = small(kind);
        let whole = fresh_dir(&format!("whole-{}", kind.as_str()));
        assert!(matches!(train(&cfg, &env, 2, &whole, None), TrainOutcome::Finished(_)));
        let one = fresh_dir(&format!("one-{}", kind.as_str()));
        train(&cfg, &env, 1, &one, None);
        for f in SAME {
            assert_eq!(
                read(&whole, f),
                read(&one, f),
                "{} {f}: 1 thread against 2",
                kind.as_str()
            );
        }
        // Stopped in the grid phase (generation 3) and in the NSGA-II pass (generation 10), resumed on another
        // thread count: the uninterrupted result.
        for at in [3, 10] {
            let cut = fresh_dir(&format!("cut{at}-{}", kind.as_str()));
            assert_eq!(
                train(&cfg, &env, 2, &cut, Some(at)),
                TrainOutcome::Stopped { generation: Some(at) }
            );
            let ck = gprl_coordinator::output::checkpoint::load(&cut).unwrap();
            // The archive travels beside the population only during the pass (generations 9..=12).
            assert_eq!(ck.archive.is_some(), at > 8, "generation {at}");
            let live: serde_json::Value = serde_json::from_slice(&read(&cut, "archive.json")).unwrap();
            assert_eq!(live["generation"], at);
            assert!(live["chosen"].is_null());
            session::resume(&cut, &EmbeddedEvaluator::new(1), &StopFlag::new(), &mut Silent).unwrap();
            for f in SAME {
                assert_eq!(
                    read(&whole, f),
                    read(&cut, f),
                    "{} {f}: resumed after {at}",
                    kind.as_str()
                );
            }
        }
        // The archive file: the shape other programs read.
        let a: serde_json::Value = serde_json::from_slice(&read(&whole, "archive.json")).unwrap();
        let policy: serde_json::Value = serde_json::from_slice(&read(&whole, "policy.json")).unwrap();
        assert_eq!(a["format"], 1);
        assert_eq!(a["generation"], 12);
        // The chosen policy's archive entry: a tuned policy (the MountainCarContinuous preset tunes) is marked at
        // the cell of the policy it was tuned from.
        let in_archive = if policy["tuned_from"].is_null() {
            &policy["id"]
        } else {
            &policy["tuned_from"]
        };
        assert_eq!(&a["chosen"], in_archive);
        assert_eq!(a["features"][0]["name"], "position");
        assert_eq!(a["features"][1]["name"], "velocity");
        assert_eq!(a["features"][1]["high"], 0.07);
        assert_eq!(a["features"][1]["bins"], 10);
        let cells = a["cells"].as_array().unwrap();
        assert!(cells.len() >= 2, "{} cells", cells.len());
        let mut previous = None;
        for c in cells {
            let cell = (c["cell"][0].as_u64().unwrap(), c["cell"][1].as_u64().unwrap());
            assert!(cell.0 < 10 && cell.1 < 10);
            assert!(previous < Some(cell), "cells in (i, j) order");
            previous = Some(cell);
            let ms = c["members"].as_array().unwrap();
            assert!(!ms.is_empty() && ms.len() <= 10);
            let means: Vec<f64> = ms.iter().map(|m| m["mean"].as_f64().unwrap()).collect();
            assert!(means.windows(2).all(|w| w[0] >= w[1]), "best first: {means:?}");
            for m in ms {
                assert!(m["episodes"].as_u64().unwrap() >= 3, "3 first episodes: {m}");
                assert!(m["complexity"].as_u64().is_some() && m["formula"].as_str().is_some_and(|f| !f.is_empty()));
            }
        }
        let svg = String::from_utf8(read(&whole, "archive.svg")).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains("#FF0000"),
            "the chosen cell is marked"
        );
        let _ = std::fs::remove_dir_all(&whole.path);
    }
}

#[test]
fn mutations_keep_programs_valid_for_both_genomes() {
    fn offspring_compile<G: Genome>(env_id: &str, kind: GenomeKind) {
        let mut cfg = presets::preset_with(env_id, kind, Selection::MapElites);
        // Any two observations will do (the descriptors below are made up).
        cfg.map_elites.as_mut().unwrap().features = vec![UNIT[0], UNIT[1]];
        let env = envs::make(env_id).unwrap().spec().clone();
        let shape = Shape::of(&env);
        let b = Breeding::<G> {
            shape: &shape,
            genome: cfg.genome_section::<G>(),
        };
        let m = cfg.map_elites.as_ref().unwrap();
        let mut search = MapElites::<G>::new(&cfg.evolution, m);
        let mut rng = rng_from_seed(8);
        // 60 random policies spread over the grid by made-up descriptors, then 20 rounds of offspring, each
        // bred from the archive of the one before.
        let mut next_id = 0u64;
        let mut members: Vec<Individual<G>> = Vec::new();
        for g in search.initial(&b, &mut rng).into_iter().take(60) {
            let mut ind = Individual::new(next_id, g, &shape).unwrap();
            ind.stats = ReturnStats::of(&[next_id as f64]);
            ind.descriptor
                .push(&[(next_id % 7) as f64 * 0.15, (next_id % 5) as f64 * 0.2]);
            members.push(ind);
            next_id += 1;
        }
        search.restore(members);
        for _ in 0..20 {
            let mut kids = Vec::new();
            for g in search.offspring(&b, &mut rng) {
                let program = g.compile(&shape).unwrap();
                program.validate(&Limits::default()).unwrap();
                let mut ind = Individual::new(next_id, g, &shape).unwrap();
                ind.stats = ReturnStats::of(&[(next_id % 13) as f64]);
                ind.descriptor
                    .push(&[(next_id % 9) as f64 * 0.13, (next_id % 4) as f64 * 0.3]);
                kids.push(ind);
                next_id += 1;
            }
            assert_eq!(kids.len(), cfg.evolution.lambda);
            let pool = search.pool(kids);
            let means: Vec<f64> = pool.iter().map(|m| m.stats.mean).collect();
            search.tell(pool, &means, &mut rng);
            assert!(search.members().len() <= 100 * 10);
        }
    }
    offspring_compile::<Team>("MountainCarContinuous-v0", GenomeKind::Tree);
    offspring_compile::<LinearProgram>("MountainCarContinuous-v0", GenomeKind::Linear);
    offspring_compile::<Team>("Acrobot-v1", GenomeKind::Tree);
    offspring_compile::<LinearProgram>("Acrobot-v1", GenomeKind::Linear);
}

#[test]
fn presets_and_configuration() {
    let walker = RunConfig::build(
        Some("BipedalWalker-v3"),
        Some(("qd.toml", "[evolution]\nselection = \"map_elites\"\n")),
        None,
    )
    .unwrap();
    let m = walker.map_elites.as_ref().unwrap();
    assert_eq!(walker.evolution.selection, Selection::MapElites);
    let axes: Vec<(u32, f64, f64, u32)> = m.features.iter().map(|f| (f.index, f.low, f.high, f.bins)).collect();
    assert_eq!(axes, vec![(4, 0.0, 2.5, 10), (9, 0.0, 2.5, 10)]);
    assert_eq!(
        (
            m.initial,
            m.episodes,
            m.cell_capacity,
            m.nsga2_generations,
            m.seed_threshold
        ),
        (1000, 3, 10, 100, None)
    );
    // The MuJoCo/Box2D family's budget: 2000 generations of the grid, then the 100 of the pass; μ = λ = 500.
    assert_eq!(
        (
            walker.evolution.generations,
            walker.evolution.mu,
            walker.evolution.lambda
        ),
        (2100, 500, 500)
    );
    let hopper = presets::preset_with("Hopper-v5", GenomeKind::Linear, Selection::MapElites);
    let axes: Vec<(u32, f64, f64)> = hopper
        .map_elites
        .as_ref()
        .unwrap()
        .features
        .iter()
        .map(|f| (f.index, f.low, f.high))
        .collect();
    assert_eq!(axes, vec![(3, 0.0, 1.2), (4, 0.0, 1.2)]);
    assert_eq!(hopper.linear.calc_registers, 16);
    // The plain presets are untouched.
    assert_eq!(presets::preset("Hopper-v5").map_elites, None);
    assert_eq!(presets::preset("Hopper-v5").evolution.generations, 2000);
    // The printed configuration reads back to itself.
    let text = walker.to_toml().unwrap();
    assert!(text.contains("[[map_elites.features]]"), "{text}");
    assert_eq!(
        RunConfig::build(None, Some(("config.toml", &text)), None).unwrap(),
        walker
    );
    // An environment without MAP-Elites features needs them.
    let err = RunConfig::build(
        Some("Pendulum-v1"),
        Some(("qd.toml", "[evolution]\nselection = \"map_elites\"\n")),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("map_elites.features") && err.contains("exactly two"),
        "{err}"
    );
    let ok = "[evolution]\nselection = \"map_elites\"\n[[map_elites.features]]\nindex = 2\nlow = 0.0\nhigh = 8.0\n\
              [[map_elites.features]]\nindex = 0\nlow = 0\nhigh = 1\nbins = 5\n";
    let p = RunConfig::build(Some("Pendulum-v1"), Some(("qd.toml", ok)), None).unwrap();
    assert_eq!(p.map_elites.as_ref().unwrap().features[1].bins, 5);
    // Bad values name their key.
    for (text, key) in [
        ("[map_elites]\ncell_capacity = 0\n", "map_elites.cell_capacity"),
        (
            "[map_elites]\nnsga2_generations = 2100\n",
            "map_elites.nsga2_generations",
        ),
        ("[map_elites]\ninitial = 0\n", "map_elites.initial"),
        ("[map_elites]\nepisodes = 0\n", "map_elites.episodes"),
        (
            "[[map_elites.features]]\nindex = 4\nlow = 1.0\nhigh = 1.0\n[[map_elites.features]]\nindex = 9\nlow = 0.0\nhigh = 1.0\n",
            "map_elites.features",
        ),
    ] {
        let text = format!("[evolution]\nselection = \"map_elites\"\n{text}");
        match RunConfig::build(Some("BipedalWalker-v3"), Some(("qd.toml", &text)), None) {
            Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{text}"),
            other => panic!("{text}: expected {key} to be refused, got {other:?}"),
        }
    }
    // A [map_elites] section without the search that uses it is a mistake, said so.
    let err = RunConfig::build(
        Some("BipedalWalker-v3"),
        Some(("qd.toml", "[map_elites]\ninitial = 5\n")),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("selection = \"map_elites\""), "{err}");
    // A feature index past the environment's observations is refused before the run writes anything.
    let (mut cfg, env) = small(GenomeKind::Tree);
    cfg.map_elites.as_mut().unwrap().features[1].index = 2;
    let dir = fresh_dir("bad-index");
    let err = session::train(
        &cfg,
        &env,
        &EmbeddedEvaluator::new(1),
        &dir,
        &StopFlag::new(),
        &mut Silent,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("map_elites.features") && err.contains("2 observations"),
        "{err}"
    );
    assert!(!dir.file("config.toml").exists());
}

//! The reported Pareto front: one entry per distinct simplified bytecode, standing for its copies, while the
//! population (and so evolution) keeps every member.

use std::collections::{BTreeMap, BTreeSet};

use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_coordinator::output::RunDir;
use gprl_coordinator::output::front::{FrontEntry, distinct};
use gprl_coordinator::session::{self, FINAL_OUTPUTS, StopFlag, TrainOutcome};
use gprl_core::envs;
use gprl_engine::config::RunConfig;
use gprl_engine::genome::{SavedGenome, Shape};
use gprl_engine::progress::Silent;
use gprl_engine::search::select;

fn entry(id: u64, mean: f64, evaluations: u64, complexity: u32, chosen: bool) -> FrontEntry {
    FrontEntry {
        id,
        mean,
        std: 0.0,
        evaluations,
        complexity,
        simplified_complexity: complexity,
        features: Vec::new(),
        formula: format!("policy {id}"),
        bytecode: String::new(),
        chosen,
        validation_mean: None,
        validation_std: None,
        tuned_from: None,
        duplicates: 0,
        duplicate_ids: Vec::new(),
    }
}

#[test]
fn copies_collapse_into_the_most_evaluated_member_or_the_chosen_one() {
    let a = b"same policy".to_vec();
    let b = b"another".to_vec();
    let c = b"third".to_vec();
    let members = vec![
        (entry(7, 500.0, 40, 3, false), a.clone()),
        (entry(3, 500.0, 90, 3, false), a.clone()),
        (entry(9, 500.0, 90, 5, false), a.clone()),
        (entry(4, 480.0, 200, 1, false), b.clone()),
        (entry(12, 499.0, 10, 2, false), c.clone()),
        (entry(11, 499.5, 10, 2, true), c.clone()),
    ];
    let front = distinct(members);
    let ids: Vec<u64> = front.iter().map(|e| e.id).collect();
    // Sorted by complexity, then decreasing mean.
    assert_eq!(ids, [4, 11, 3]);
    assert_eq!((front[0].duplicates, front[0].duplicate_ids.clone()), (0, vec![]));
    // The chosen policy represents its copies even with fewer evaluations.
    assert!(front[1].chosen);
    assert_eq!((front[1].duplicates, front[1].duplicate_ids.clone()), (1, vec![12]));
    // Most evaluations; on a tie the lower complexity (same mean), and its own figures are kept.
    assert_eq!((front[2].duplicates, front[2].duplicate_ids.clone()), (2, vec![7, 9]));
    assert_eq!((front[2].evaluations, front[2].complexity), (90, 3));
    assert!(distinct(Vec::new()).is_empty());
}

fn fresh_dir(name: &str) -> RunDir {
    crate::common::fresh_dir("front", name)
}

/// A CartPole run long enough for NSGA-II to keep several copies of a perfect policy on its front.
const CONVERGED: &str = "
seed = 1
[evolution]
mu = 40
lambda = 40
generations = 25
[ucb]
k = 8
[schedule]
last = 6
steps = [{ until = 5, budget = 2 }]
[test]
episodes = 20
";

#[test]
fn the_reported_front_lists_each_distinct_policy_of_the_population_front_once() {
    let cfg = RunConfig::build(Some("CartPole-v1"), Some(("converged.toml", CONVERGED)), None).unwrap();
    let env = envs::make("CartPole-v1").unwrap().spec().clone();
    let dir = fresh_dir("distinct");
    let outcome = session::train(
        &cfg,
        &env,
        &EmbeddedEvaluator::new(2),
        &dir,
        &StopFlag::new(),
        &mut Silent,
    )
    .unwrap();
    let TrainOutcome::Finished(summary) = outcome else {
        panic!("the run did not finish: {outcome:?}");
    };
    let ck = gprl_coordinator::output::checkpoint::load(&dir).unwrap();
    assert!(session::is_finished(&dir, &ck));
    for name in FINAL_OUTPUTS {
        assert!(dir.file(name).exists(), "{name} missing");
    }
    assert_eq!(ck.population.len(), 40, "the population keeps every copy");

    // The population's own front, and each member's simplified bytecode.
    let kind = Shape::of(&env).kind;
    let team = |p: &gprl_engine::population::SavedIndividual| match &p.genome {
        SavedGenome::Tree { team } => team.clone(),
        SavedGenome::Linear { .. } => panic!("a tree run holds tree genomes"),
    };
    let points: Vec<[f64; 2]> = ck
        .population
        .iter()
        .map(|p| [p.stats.mean, -f64::from(team(p).complexity())])
        .collect();
    let front_ids: BTreeSet<u64> = select::non_dominated_sort(&points)[0]
        .iter()
        .map(|&i| ck.population[i].id)
        .collect();
    let key: BTreeMap<u64, Vec<u8>> = ck
        .population
        .iter()
        .map(|p| {
            (
                p.id,
                team(p).simplified().canonical().compile(env.obs_dim(), kind).encode(),
            )
        })
        .collect();

    let reported = &summary.front.front;
    let mut covered = BTreeSet::new();
    let mut keys = BTreeSet::new();
    for e in reported {
        assert_eq!(e.duplicates, e.duplicate_ids.len());
        assert!(keys.insert(key[&e.id].clone()), "policy {} is listed twice", e.id);
        for id in std::iter::once(&e.id).chain(&e.duplicate_ids) {
            assert!(front_ids.contains(id), "{id} is not on the population's front");
            assert_eq!(key[id], key[&e.id], "{id} is not a copy of {}", e.id);
            assert!(covered.insert(*id), "{id} is counted twice");
        }
    }
    assert_eq!(covered, front_ids, "every front member is listed or counted");
    assert!(
        reported.len() < front_ids.len(),
        "this configuration's front holds copies ({} members): {reported:#?}",
        front_ids.len()
    );
    // The files say the same: front.json is the summary, front.csv one line per distinct policy.
    let json: gprl_coordinator::output::front::FrontFile = dir.read_json("front.json").unwrap();
    assert_eq!(&json.front, reported);
    let csv = std::fs::read_to_string(dir.file("front.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + reported.len());
    assert!(csv.lines().next().unwrap().ends_with(",duplicates,duplicate_ids"));
}

//! Changing a run's total generations on resume (`Checkpoint::set_generations`, what `gprl train --resume DIR
//! --generations N` does): a finished run taken further, or a stopped one ended early, gives the files of the
//! run started with that total, byte for byte, for NSGA-II and for MAP-Elites in either phase; a total the run
//! cannot have is refused with the total it could have, and leaves the checkpoint as it was.

use crate::common;

use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_coordinator::output::RunDir;
use gprl_coordinator::session::{self, StopFlag, TrainOutcome};
use gprl_core::envs::{self, EnvSpec};
use gprl_engine::config::RunConfig;
use gprl_engine::progress::Silent;

use common::StopAt;

/// NSGA-II on CartPole-v1, 10 generations.
const NSGA2: &str = "
seed = 4
[evolution]
mu = 16
lambda = 16
generations = 10
[ucb]
k = 4
[schedule]
last = 3
steps = [{ until = 4, budget = 2 }]
[test]
episodes = 20
";

/// MAP-Elites on MountainCarContinuous-v0, the MAP-Elites tests' small run (8 generations of the grid, then 4 of
/// the NSGA-II pass), without validation or tuning.
fn map_elites() -> String {
    format!(
        "{}[validation]\nepisodes = 0\n[tuning]\nmembers = 0\n",
        crate::map_elites::SMALL
    )
}

/// The configuration `text` for `env_id` with `generations` (and, when given, the NSGA-II pass's length).
fn config(env_id: &str, text: &str, generations: u32, pass: Option<u32>) -> (RunConfig, EnvSpec) {
    let mut cfg = RunConfig::build_for(Some(env_id), None, Some(("small.toml", text)), None).unwrap();
    cfg.evolution.generations = generations;
    if let Some(p) = pass {
        cfg.map_elites.as_mut().unwrap().nsga2_generations = p;
    }
    cfg.validate().unwrap();
    (cfg, envs::make(env_id).unwrap().spec().clone())
}

fn fresh_dir(name: &str) -> RunDir {
    common::fresh_dir("generations", name)
}

/// Trains `cfg` in a fresh directory called `name`, stopping after generation `at` if given.
fn train(name: &str, (cfg, env): &(RunConfig, EnvSpec), at: Option<u32>) -> RunDir {
    let dir = fresh_dir(name);
    let stop = StopFlag::new();
    let evaluator = EmbeddedEvaluator::new(2);
    let outcome = match at {
        Some(at) => session::train(
            cfg,
            env,
            &evaluator,
            &dir,
            &stop,
            &mut StopAt { at, stop: stop.clone() },
        ),
        None => session::train(cfg, env, &evaluator, &dir, &stop, &mut Silent),
    }
    .unwrap();
    match at {
        Some(at) => assert_eq!(outcome, TrainOutcome::Stopped { generation: Some(at) }),
        None => assert!(matches!(outcome, TrainOutcome::Finished(_)), "{name}: {outcome:?}"),
    }
    dir
}

/// Sets `dir`'s total to `generations` (the refusal, if any, is returned) and, when accepted, resumes it to the end.
fn change(dir: &RunDir, generations: u32) -> Result<u32, String> {
    let mut ck = gprl_coordinator::output::checkpoint::load(dir).unwrap();
    let before = ck.clone();
    match ck.set_generations(generations) {
        Ok(previous) => {
            gprl_coordinator::output::checkpoint::save(&ck, dir).unwrap();
            session::resume(dir, &EmbeddedEvaluator::new(1), &StopFlag::new(), &mut Silent).unwrap();
            Ok(previous)
        }
        Err(problem) => {
            assert_eq!(ck, before, "a refused total changes nothing");
            Err(problem)
        }
    }
}

/// `got` holds the same final files as `want`, byte for byte.
fn check_same(what: &str, want: &RunDir, got: &RunDir, files: &[&str]) {
    for f in files {
        let read = |d: &RunDir| std::fs::read(d.file(f)).unwrap_or_else(|e| panic!("{}: {e}", d.file(f).display()));
        assert!(
            read(want) == read(got),
            "{what}: {f} differs from the run started with that total"
        );
    }
    // The history too, but for its last column (wall seconds).
    let rows = |d: &RunDir| -> Vec<String> {
        let text = std::fs::read_to_string(d.file("history.csv")).unwrap();
        text.lines().map(|l| l[..l.rfind(',').unwrap()].to_string()).collect()
    };
    assert_eq!(rows(want), rows(got), "{what}: history.csv");
}

const FILES: [&str; 3] = ["front.json", "policy.json", "config.toml"];

#[test]
fn an_nsga2_run_extended_or_ended_early_is_the_run_started_with_that_total() {
    let six = train("six", &config("CartPole-v1", NSGA2, 6, None), None);
    let ten = train("ten", &config("CartPole-v1", NSGA2, 10, None), None);
    // A finished 6-generation run taken on to 10.
    assert_eq!(change(&six, 10), Ok(6));
    check_same("6 extended to 10", &ten, &six, &FILES);
    // A 10-generation run stopped after 4 and ended there: the 4-generation run.
    let four = train("four", &config("CartPole-v1", NSGA2, 4, None), None);
    let cut = train("cut", &config("CartPole-v1", NSGA2, 10, None), Some(4));
    assert_eq!(
        change(&cut, 3),
        Err("the run has completed generation 4; its total cannot be less (3 asked)".to_string())
    );
    assert_eq!(change(&cut, 4), Ok(10));
    check_same("10 ended at 4", &four, &cut, &FILES);
    // Out of the configuration's range: the configuration's own message.
    let err = change(&ten, 2_000_000).unwrap_err();
    assert!(err.contains("evolution.generations"), "{err}");
    for d in [six, ten, four, cut] {
        let _ = std::fs::remove_dir_all(&d.path);
    }
}

#[test]
fn a_map_elites_run_keeps_its_pass_after_the_grid_or_where_the_grid_ended() {
    const ME_FILES: [&str; 5] = [
        "front.json",
        "policy.json",
        "config.toml",
        "archive.json",
        "archive.svg",
    ];
    let env = "MountainCarContinuous-v0";
    // Stopped in the grid phase (generation 3 of a 12 = 8 + 4 run): the pass still needs its 4 generations after
    // generation 3, so 7 is the least total, and the result is the 7 = 3 + 4 run.
    let cut = train("me-cut", &config(env, &map_elites(), 12, None), Some(3));
    assert_eq!(
        change(&cut, 6),
        Err(
            "generation 3 is in MAP-Elites' grid phase and the NSGA-II pass after it takes \
             map_elites.nsga2_generations = 4 generations: the total must be at least 7"
                .to_string()
        )
    );
    assert_eq!(change(&cut, 7), Ok(12));
    let seven = train("me-seven", &config(env, &map_elites(), 7, Some(4)), None);
    check_same("grid stopped at 3, total 7", &seven, &cut, &ME_FILES);
    // A finished run (its pass after generation 8) taken on to 14: the grid still ends at 8, the pass runs 6.
    let twelve = train("me-twelve", &config(env, &map_elites(), 12, None), None);
    assert_eq!(
        change(&twelve, 8),
        Err("the run has completed generation 12; its total cannot be less (8 asked)".to_string())
    );
    assert_eq!(change(&twelve, 14), Ok(12));
    let fourteen = train("me-fourteen", &config(env, &map_elites(), 14, Some(6)), None);
    check_same("pass extended from 4 to 6", &fourteen, &twelve, &ME_FILES);
    assert_eq!(
        gprl_coordinator::output::checkpoint::load(&twelve)
            .unwrap()
            .config
            .map_elites
            .unwrap()
            .nsga2_generations,
        6
    );
    for d in [cut, seven, twelve, fourteen] {
        let _ = std::fs::remove_dir_all(&d.path);
    }
}

/// Trains `cfg` in a fresh directory called `name` with this session's training limited to `time`.
fn train_within(name: &str, (cfg, env): &(RunConfig, EnvSpec), time: std::time::Duration) -> RunDir {
    let dir = fresh_dir(name);
    let outcome = session::train_within(
        cfg,
        env,
        &EmbeddedEvaluator::new(2),
        &dir,
        &StopFlag::new(),
        &mut Silent,
        Some(time),
    )
    .unwrap();
    assert!(matches!(outcome, TrainOutcome::Finished(_)), "{name}: {outcome:?}");
    dir
}

fn run_json(dir: &RunDir) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.file("run.json")).unwrap()).unwrap()
}

#[test]
fn a_time_limit_ends_the_run_at_a_generation_it_may_end_at_as_the_run_of_that_total() {
    use std::time::Duration;
    // No time at all: NSGA-II ends at generation 1 (a run has at least one), the 1-generation run.
    let timed = train_within("time-nsga2", &config("CartPole-v1", NSGA2, 10, None), Duration::ZERO);
    let one = train("time-one", &config("CartPole-v1", NSGA2, 1, None), None);
    check_same("ended by the time limit at 1", &one, &timed, &FILES);
    let info = run_json(&timed);
    assert_eq!(
        (info["generations"].as_u64(), info["planned_generations"].as_u64()),
        (Some(1), Some(10))
    );
    // The checkpoint is the ended run's: resumed, it is finished; taken further, it is the longer run.
    let ck = gprl_coordinator::output::checkpoint::load(&timed).unwrap();
    assert!(session::is_finished(&timed, &ck));
    assert_eq!(change(&timed, 10), Ok(1));
    let ten = train("time-ten", &config("CartPole-v1", NSGA2, 10, None), None);
    check_same("ended at 1, then taken on to 10", &ten, &timed, &FILES);
    // A limit the run keeps within changes nothing but run.json's record of it.
    let roomy = train_within(
        "time-roomy",
        &config("CartPole-v1", NSGA2, 10, None),
        Duration::from_secs(3600),
    );
    check_same("within its limit", &ten, &roomy, &FILES);
    let info = run_json(&roomy);
    assert_eq!(info["time_limit_seconds"].as_f64(), Some(3600.0));
    assert!(info.get("planned_generations").is_none(), "{info}");
    assert!(run_json(&ten).get("time_limit_seconds").is_none());
    // MAP-Elites cannot end inside its grid phase (8 generations, then a pass of 4): it ends at the pass's first
    // generation, the 9 = 8 + 1 run.
    let env = "MountainCarContinuous-v0";
    let me = train_within("time-me", &config(env, &map_elites(), 12, None), Duration::ZERO);
    let nine = train("time-me-nine", &config(env, &map_elites(), 9, Some(1)), None);
    check_same("MAP-Elites ended by the time limit", &nine, &me, &FILES);
    for d in [timed, one, ten, roomy, me, nine] {
        let _ = std::fs::remove_dir_all(&d.path);
    }
}

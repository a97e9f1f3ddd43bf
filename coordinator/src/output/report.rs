//! The final report of a finished run, assembled from the search's members, the chosen policy and its test:
//! `front.json`/`front.csv`, `policy.json`, `run.json` and `pareto.svg`. Pure data in, files out, so the
//! engine only says what happened and this module says how it is written down.

use gprl_core::envs::EnvSpec;

use super::front::{self, FrontEntry, FrontFile};
use super::pareto::{self, ParetoPlot, PlotPoint};
use super::policy::PolicyFile;
use super::run_info::RunInfo;
use super::{OutputError, RunDir};
use gprl_engine::config::RunConfig;
use gprl_engine::eval::ucb::ReturnStats;
use gprl_engine::genome::{Genome, GenomeVisitor, Shape};
use gprl_engine::population::SavedIndividual;
use gprl_engine::population::{Individual, objectives};
use gprl_engine::progress::FrontMembers;
use gprl_engine::run::Totals;
use gprl_engine::search::select;

/// What the run did, besides its members: the counters of `run.json`.
#[derive(Clone, Debug, PartialEq)]
pub struct RunTotals {
    /// The engine's totals (training, validation and tuning spend, sessions, invalid policies, wall times).
    pub run: Totals,
    /// The evaluator, as described on the progress line.
    pub evaluator: String,
    /// The session's wall-clock limit (`gprl train --time`), if it had one.
    pub time: Option<TimeEnd>,
}

/// A session's wall-clock limit and what it did to the run (`run.json`'s `time_limit_seconds` and
/// `planned_generations`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimeEnd {
    /// The limit, in seconds.
    pub limit_seconds: f64,
    /// The generations the run had planned, when the limit ended it before them.
    pub planned_generations: Option<u32>,
}

/// The validated finalists of a run with `[validation]` ([`gprl_engine::finish`]): the front the report lists is
/// theirs, over validation means.
#[derive(Debug)]
pub struct Validation<'a, G> {
    /// The training front, then the tuned policies.
    pub finalists: &'a [Individual<G>],
    /// Their validation statistics, aligned.
    pub stats: &'a [ReturnStats],
    /// For each tuned policy, its id and its original's id.
    pub tuned_from: &'a [(u64, u64)],
}

/// The chosen policy's test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TestResult {
    /// Its returns (the rejected ones counted in `stats.rejected`).
    pub stats: ReturnStats,
    /// The steps they took.
    pub steps: u64,
}

/// Everything a finished run writes.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// `front.json` (and `front.csv`).
    pub front: FrontFile,
    /// `policy.json`.
    pub policy: PolicyFile,
    /// `run.json`.
    pub run: RunInfo,
    /// `pareto.svg`.
    pub plot: ParetoPlot,
}

/// Why a report cannot be assembled: a member's genome has no readable form (its id and why).
#[derive(Debug, Clone, PartialEq)]
pub struct Unreadable {
    /// The policy.
    pub id: u64,
    /// Why.
    pub error: String,
}

/// The front entry of `m` and its dedup key (also what `front.json` is checked against, [`super::front_check`]).
pub(super) fn entry<G: Genome>(
    m: &Individual<G>,
    env: &EnvSpec,
    shape: &Shape,
    chosen: u64,
) -> Result<(FrontEntry, Vec<u8>), Unreadable> {
    let readable = m
        .genome
        .readable(env, shape)
        .map_err(|error| Unreadable { id: m.id, error })?;
    let features = front::feature_names(env, &readable.features);
    let entry = FrontEntry {
        validation_mean: None,
        validation_std: None,
        tuned_from: None,
        id: m.id,
        mean: m.stats.mean,
        std: m.stats.std(),
        evaluations: m.stats.n,
        complexity: m.complexity,
        simplified_complexity: readable.simplified_complexity,
        features,
        formula: readable.formula,
        bytecode: hex::encode(m.code.bytes()),
        chosen: m.id == chosen,
        duplicates: 0,
        duplicate_ids: Vec::new(),
    };
    Ok((entry, readable.dedup_key))
}

/// The front of `members` as `front.json` would list it with `chosen` picked, for the live page: members whose
/// genome has no readable form are left out (the final report names them as an error).
pub fn live_front<G: Genome>(env: &EnvSpec, members: &[Individual<G>], chosen: Option<u64>) -> Vec<FrontEntry> {
    let shape = Shape::of(env);
    let first_front = select::first_front(&objectives(members));
    let entries = first_front
        .iter()
        .filter_map(|&i| entry(&members[i], env, &shape, chosen.unwrap_or(u64::MAX)).ok())
        .collect();
    front::distinct(entries)
}

/// The front of a generation's detail (the live page's), from its members as files hold them: each is rebuilt
/// as its genome ([`GenomeKind::visit`](gprl_engine::genome::GenomeKind::visit)) and listed as [`live_front`]
/// lists it, then the entry of the pick when the front does not hold it ([`live_entries`]); a member that cannot
/// be rebuilt is left out.
pub fn live_front_of(front: &FrontMembers, chosen: Option<u64>) -> (Vec<FrontEntry>, Vec<FrontEntry>) {
    /// [`live_front_of`] once the genome is known.
    struct Live<'a> {
        /// The members.
        front: &'a FrontMembers,
        /// The chosen policy.
        chosen: Option<u64>,
    }
    impl GenomeVisitor for Live<'_> {
        type Output = (Vec<FrontEntry>, Vec<FrontEntry>);
        fn visit<G: Genome>(self) -> Self::Output {
            let shape = Shape::of(&self.front.env);
            let rebuild = |list: &[SavedIndividual]| -> Vec<Individual<G>> {
                list.iter()
                    .cloned()
                    .filter_map(|m| Individual::restore(m, &shape).ok())
                    .collect()
            };
            let env = &self.front.env;
            (
                live_front(env, &rebuild(&self.front.members), self.chosen),
                live_entries(env, &rebuild(&self.front.off_front), self.chosen),
            )
        }
    }
    front.genome.visit(Live { front, chosen })
}

/// The entries of `members` as the live page lists them, with `chosen` marked, in their order and without
/// the front's filter (for the pick when the front does not hold it); unreadable members are left out.
pub fn live_entries<G: Genome>(env: &EnvSpec, members: &[Individual<G>], chosen: Option<u64>) -> Vec<FrontEntry> {
    let shape = Shape::of(env);
    members
        .iter()
        .filter_map(|m| entry(m, env, &shape, chosen.unwrap_or(u64::MAX)).ok())
        .map(|(e, _)| e)
        .collect()
}

/// Assembles the report of a run whose search holds `members`, of which `chosen` was picked and tested; with
/// `validation`, among its finalists, whose front (over validation means) is the one listed.
pub fn assemble<G: Genome>(
    cfg: &RunConfig,
    env: &EnvSpec,
    members: &[Individual<G>],
    chosen: &Individual<G>,
    test: TestResult,
    totals: &RunTotals,
    validation: Option<Validation<'_, G>>,
) -> Result<Report, Unreadable> {
    let shape = Shape::of(env);
    let front = FrontFile {
        env: env.id.clone(),
        seed: cfg.seed,
        generations: cfg.evolution.generations,
        front: front::distinct(front_entries(env, &shape, members, chosen.id, validation.as_ref())?),
    };
    let policy = policy_file(cfg, env, &shape, chosen, test, validation.as_ref())?;
    let run = run_info(cfg, env, test, totals);
    let plot = pareto_plot(cfg, env, members, chosen, &front, validation.as_ref());
    Ok(Report {
        front,
        policy,
        run,
        plot,
    })
}

/// The entries of the listed front, before duplicates are merged: the first front of `members` over training
/// means or, with `validation`, of its finalists over validation means, each with its validation statistics.
fn front_entries<G: Genome>(
    env: &EnvSpec,
    shape: &Shape,
    members: &[Individual<G>],
    chosen: u64,
    validation: Option<&Validation<'_, G>>,
) -> Result<Vec<(FrontEntry, Vec<u8>)>, Unreadable> {
    match validation {
        None => {
            let points = objectives(members);
            // The members stay as the search left them; only the report lists each distinct policy once.
            let first_front = select::first_front(&points);
            first_front
                .iter()
                .map(|&i| entry(&members[i], env, shape, chosen))
                .collect()
        }
        Some(v) => {
            let points: Vec<[f64; 2]> = v
                .finalists
                .iter()
                .zip(v.stats)
                .map(|(m, s)| [s.mean, -f64::from(m.complexity)])
                .collect();
            let first_front = select::first_front(&points);
            first_front
                .iter()
                .map(|&i| {
                    let m = &v.finalists[i];
                    let (mut e, key) = entry(m, env, shape, chosen)?;
                    e.validation_mean = Some(v.stats[i].mean);
                    e.validation_std = Some(v.stats[i].std());
                    e.tuned_from = v.tuned_from.iter().find(|t| t.0 == m.id).map(|t| t.1);
                    Ok((e, key))
                })
                .collect()
        }
    }
}

/// `policy.json` of `chosen`: its readable form, test, training and (with `validation`) validation statistics,
/// and the genome that verifies it.
fn policy_file<G: Genome>(
    cfg: &RunConfig,
    env: &EnvSpec,
    shape: &Shape,
    chosen: &Individual<G>,
    test: TestResult,
    validation: Option<&Validation<'_, G>>,
) -> Result<PolicyFile, Unreadable> {
    let chosen_validation = validation.and_then(|v| {
        let i = v.finalists.iter().position(|m| m.id == chosen.id)?;
        Some((v.stats[i], v.tuned_from.iter().find(|t| t.0 == chosen.id).map(|t| t.1)))
    });
    let chosen_entry = entry(chosen, env, shape, chosen.id)?.0;
    Ok(PolicyFile {
        formula: chosen_entry.formula,
        formula_note: G::FORMULA_NOTE.to_string(),
        complexity: chosen.complexity,
        simplified_complexity: chosen_entry.simplified_complexity,
        features: chosen_entry.features,
        bytecode: chosen_entry.bytecode,
        bytecode_sha256: Some(chosen.code.hash().to_string()),
        test_mean: test.stats.mean,
        test_std: test.stats.std(),
        test_episodes: test.stats.episodes(),
        test_invalid_episodes: test.stats.rejected,
        test_seed: cfg.seed,
        id: chosen.id,
        train_mean: chosen.stats.mean,
        train_std: chosen.stats.std(),
        train_evaluations: chosen.stats.n,
        validation_mean: chosen_validation.map(|(s, _)| s.mean),
        validation_std: chosen_validation.map(|(s, _)| s.std()),
        validation_episodes: chosen_validation.map(|(s, _)| s.episodes()),
        tuned_from: chosen_validation.and_then(|(_, t)| t),
        pick: cfg.pick.rule.clone(),
        env: env.clone(),
        obs_names: env.obs_names.clone(),
        action_kind: shape.kind,
        genome_kind: G::KIND,
        genome: chosen.genome.save(),
    })
}

/// `run.json`: the training totals with the test's, the validation's and the tuning's spend added.
fn run_info(cfg: &RunConfig, env: &EnvSpec, test: TestResult, totals: &RunTotals) -> RunInfo {
    let evaluator = &totals.evaluator;
    let time = totals.time;
    let totals = &totals.run;
    let wall = totals.train_wall + totals.test_wall;
    let per_train_second = |x: u64| {
        if totals.train_wall > 0.0 {
            x as f64 / totals.train_wall
        } else {
            0.0
        }
    };
    RunInfo {
        env: env.id.clone(),
        seed: cfg.seed,
        generations: cfg.evolution.generations,
        episodes: totals
            .training
            .episodes
            .saturating_add(test.stats.episodes())
            .saturating_add(totals.validation.episodes)
            .saturating_add(totals.tuning.episodes),
        steps: totals
            .training
            .steps
            .saturating_add(test.steps)
            .saturating_add(totals.validation.steps)
            .saturating_add(totals.tuning.steps),
        wall_seconds: wall,
        train_episodes: totals.training.episodes,
        train_steps: totals.training.steps,
        train_wall_seconds: totals.train_wall,
        test_episodes: test.stats.episodes(),
        test_steps: test.steps,
        batches: totals.training.batches,
        steps_per_second: per_train_second(totals.training.steps),
        episodes_per_second: per_train_second(totals.training.episodes),
        evaluator: evaluator.clone(),
        sessions: totals.sessions,
        invalid_policies: totals.invalid_policies,
        invalid_episodes: totals.invalid_episodes.saturating_add(test.stats.rejected),
        validation_episodes: totals.validation.episodes,
        validation_steps: totals.validation.steps,
        tuning_episodes: totals.tuning.episodes,
        tuning_steps: totals.tuning.steps,
        culled_offspring: totals.culled,
        budget_episodes: cfg.budget.episodes,
        budget_spent: if cfg.budget.is_off() {
            0
        } else {
            totals
                .training
                .episodes
                .saturating_add(totals.validation.episodes)
                .saturating_add(totals.tuning.episodes)
        },
        time_limit_seconds: time.map(|t| t.limit_seconds),
        planned_generations: time.and_then(|t| t.planned_generations),
    }
}

/// `pareto.svg`'s data: the population (with the tuned policies), the listed front and the chosen policy.
fn pareto_plot<G: Genome>(
    cfg: &RunConfig,
    env: &EnvSpec,
    members: &[Individual<G>],
    chosen: &Individual<G>,
    front: &FrontFile,
    validation: Option<&Validation<'_, G>>,
) -> ParetoPlot {
    let point = |m: &Individual<G>| PlotPoint {
        complexity: m.complexity,
        mean: m.stats.mean,
    };
    // Tuned policies are in the population the plot shows too.
    let tuned = validation
        .into_iter()
        .flat_map(|v| v.finalists.iter().filter(|m| v.tuned_from.iter().any(|t| t.0 == m.id)));
    let off_front = !front
        .front
        .iter()
        .any(|e| e.id == chosen.id || e.duplicate_ids.contains(&chosen.id));
    ParetoPlot {
        // With [validation] the front is the one over validation means, but every point is drawn at its training
        // mean (the population has no validation means): say so, or points above the front look like a bug.
        y_label: if validation.is_some() {
            "mean training return (front chosen on validation means)".to_string()
        } else {
            "mean training return".to_string()
        },
        chosen_label: if off_front {
            format!(
                "chosen: off the front (pick.min_evaluations = {}: only policies with ≥ {:.0}% of the most episodes)",
                cfg.pick.min_evaluations,
                cfg.pick.min_evaluations * 100.0
            )
        } else {
            "chosen".to_string()
        },
        title: format!("{} (seed {}): mean return vs complexity", env.id, cfg.seed),
        population: members.iter().chain(tuned).map(point).collect(),
        front: front
            .front
            .iter()
            .map(|e| PlotPoint {
                complexity: e.complexity,
                mean: e.mean,
            })
            .collect(),
        chosen: point(chosen),
    }
}

/// The line of the printed summary that puts the chosen policy's training, validation and test means side by
/// side (runs with `[validation]`; `None` otherwise), e.g. `means: training 99.27 (43 episodes), validation
/// 93.10 ± 20.40 (500), test 92.85 ± 21.02 (1000)`, and whose constants it was tuned from.
pub fn means_line(p: &PolicyFile) -> Option<String> {
    let (mean, std, n) = (p.validation_mean?, p.validation_std?, p.validation_episodes?);
    let tuned = p
        .tuned_from
        .map_or(String::new(), |id| format!("; constants tuned from policy #{id}"));
    Some(format!(
        "means: training {:.2} ({} episodes), validation {mean:.2} ± {std:.2} ({n}), test {:.2} ± {:.2} ({}){tuned}",
        p.train_mean, p.train_evaluations, p.test_mean, p.test_std, p.test_episodes
    ))
}

/// Whether the chosen policy `id` is missing from the listed front: the pick's evaluation floor
/// (`pick.min_evaluations`) can choose a policy that members with fewer episodes dominate.
pub fn chosen_off_front(id: u64, front: &FrontFile) -> bool {
    !front.front.iter().any(|e| e.id == id || e.duplicate_ids.contains(&id))
}

/// Why the chosen policy is not on the front, for the summary and `gprl show`, with the run's floor
/// `min_evaluations` (`None` when it is not known).
pub fn off_front_note(min_evaluations: Option<f64>) -> String {
    let floor = match min_evaluations {
        Some(m) => format!(
            "at least {:.0}% as many episodes as the most-evaluated member (pick.min_evaluations = {m})",
            m * 100.0
        ),
        None => "enough episodes (pick.min_evaluations)".to_string(),
    };
    format!(
        "the chosen policy is not on the front: the pick considers only policies evaluated on {floor}, and the \
         members that dominate it had fewer, so their means are less sure (docs/runs.md, \"Which policy is returned\")"
    )
}

/// Writes every file of `report` into `dir`, in the order of [`crate::session::FINAL_OUTPUTS`].
pub fn write(dir: &RunDir, report: &Report) -> Result<(), OutputError> {
    front::write(dir, &report.front)?;
    dir.write_json("policy.json", &report.policy)?;
    dir.write_json("run.json", &report.run)?;
    pareto::write(dir, &report.plot)
}

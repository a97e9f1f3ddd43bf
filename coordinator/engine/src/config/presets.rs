//! Built-in run configurations per environment, from the paper's Table 3 and the authors' published code:
//!
//! - classic control (`CartPole-v1`, `Acrobot-v1`, `MountainCar-v0`, `Pendulum-v1`): μ = λ = 100, the
//!   classic function set {+, −, ×, ÷, if}, T = 5/10/20/50 switching at generations 50/100/190, and the
//!   paper's Table 3 value of [`CLASSIC_CONTROL_GENERATIONS`] = 500 generations (the schedule's last step,
//!   T = 50, then runs from generation 190 to 500).
//!
//!   Option, the authors' code: it ran 200 generations (its schedule was designed to end at 190). Where the
//!   code and the paper disagree the paper's text is the spec, so 200 is not the default; get it with a config
//!   file holding `[evolution]` and `generations = 200` (`gprl train --env CartPole-v1 --config code.toml`),
//!   which spends a fifth of the episodes (69 700 instead of 339 700 with μ = λ = 100, k = 16). Measured on
//!   2 cores, seeds 0/1/2, 1000 test episodes: CartPole 488/500/500 at 500 generations (complexity 3/5/5,
//!   5–9 s) and 485/500/484 at 200 (3/5/3, 2 s); Acrobot −80/−76/−76 at 500 (13–15 s) and −82/−79/−78 at
//!   200 (3–4 s); Pendulum −168/−158/−154 at 500 (8–10 s) and −179/−195/−158 at 200.
//! - `MountainCarContinuous-v0`: μ = 250, λ = 500, 300 generations, T = 25/50/100/250 switching at 25/50/90.
//! - everything else (MuJoCo, Box2D): μ = λ = 500, the extended set {+, −, ×, ÷, if, exp, log, sin},
//!   2000 generations, T = 25/50/100/250 switching at 1000/1500/1950.
//!
//! Every preset uses c = √2, k = 16, crossover 0.1 / mutation 0.9, the tolerance pick (0.02) among
//! policies with ≥ 0.8 × the largest evaluation count, and 1000 test episodes. Beyond the paper, tree GP's
//! MountainCarContinuous and Pendulum presets pick on validation episodes (`[validation] episodes = 500`,
//! [`crate::finish::validate`]) and MountainCarContinuous's also tunes the constants of its first three choices
//! (`[tuning] members = 3`, [`crate::tune`]), where both measured better; `[validation] episodes = 0` and
//! `[tuning] members = 0` give the paper's protocol.
//!
//! With an episode budget smaller than the preset's whole run, [`for_budget`] adjusts the preset for it
//! (validation past the front for CartPole-v1 and MountainCarContinuous-v0, a tighter pick for the latter,
//! constant tuning for InvertedDoublePendulum-v5);
//! without one, nothing here changes.
//!
//! Linear GP ([`preset_for`] with [`GenomeKind::Linear`], `--genome linear`) takes the same family's sizes,
//! generations, schedule and function-set family, with the paper's linear-GP search: mutation only
//! (crossover 0, mutation 1), tournaments of 5 in (μ+λ), and the best mean returned ("for linear GP, the best
//! individual according to the score", §4.1); its `[linear]` section is the authors' code's but for 3
//! constants instead of 10 ([`crate::genome::linear::LinearConfig`]'s defaults, [`crate::genome::linear::DEFAULT_CONSTANTS`]).
//!
//! MAP-Elites ([`preset_with`] with [`Selection::MapElites`]; a file's `[evolution] selection = "map_elites"`
//! chooses it, see [`crate::config::layers`]) is a layer over the genome's preset: the paper's §5.2.2 (a 10 × 10 grid
//! over the two features of the environment's [`MAP_ELITES`] row, 10 policies per cell, 1000 initial random
//! policies, 3 episodes per new policy, mutation only) for the family's generations, then the 100-generation
//! NSGA-II pass, so `evolution.generations` is the family's + 100 (2000 + 100 for BipedalWalker-v3 and
//! Hopper-v5); everything else (λ, μ of the pass, bandit, schedule, pick) stays the genome's preset's, and linear
//! GP gets 16 calculation registers, the authors' code's for MAP-Elites.

use crate::config::{AUTO_IMPLEMENTATION, BudgetConfig, EnvConfig, EvolutionConfig, RunConfig, Selection, TestConfig};
use crate::eval::EvaluationConfig;
use crate::eval::schedule::Schedule;
use crate::eval::ucb::UcbConfig;
use crate::finish::pick::{PickConfig, PickRule};
use crate::finish::validate::{DEFAULT_VALIDATION_EPISODES, ValidationConfig};
use crate::genome::linear::LinearConfig;
use crate::genome::tree::{FunctionSet, TreeConfig};
use crate::genome::{GenomeConfig, GenomeKind};
use crate::search::map_elites::{Feature, MapElitesConfig};
use crate::teacher::TeacherConfig;
use crate::tune::{DEFAULT_TUNING_MEMBERS, OffspringTuningConfig, TuningConfig};

/// Generations of the classic-control presets (the paper's Table 3; the authors' code ran 200, see the
/// module doc).
pub const CLASSIC_CONTROL_GENERATIONS: u32 = 500;

/// Generations of the authors' code for classic control: a documented option, not a preset.
pub const CODE_CLASSIC_CONTROL_GENERATIONS: u32 = 200;

/// Which family of presets an environment belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Family {
    /// CartPole, Acrobot, MountainCar (discrete) and Pendulum.
    ClassicControl,
    /// MountainCarContinuous, which the authors ran with a larger population.
    MountainCarContinuous,
    /// MuJoCo and Box2D tasks (any other id).
    MujocoBox2d,
}

/// What sets one family's preset apart; everything else is the same for all.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Preset {
    /// The family.
    pub family: Family,
    /// Parents μ.
    pub mu: usize,
    /// Offspring λ.
    pub lambda: usize,
    /// Generations after the initial one.
    pub generations: u32,
    /// The tree function set.
    pub function_set: FunctionSet,
    /// The budget schedule.
    pub schedule: fn() -> Schedule,
}

/// The presets, one row per family.
pub(crate) const PRESETS: [Preset; 3] = [
    Preset {
        family: Family::ClassicControl,
        mu: 100,
        lambda: 100,
        generations: CLASSIC_CONTROL_GENERATIONS,
        function_set: FunctionSet::Classic,
        schedule: Schedule::classic_control,
    },
    Preset {
        family: Family::MountainCarContinuous,
        mu: 250,
        lambda: 500,
        generations: 300,
        function_set: FunctionSet::Classic,
        schedule: Schedule::mountain_car_continuous,
    },
    Preset {
        family: Family::MujocoBox2d,
        mu: 500,
        lambda: 500,
        generations: 2000,
        function_set: FunctionSet::Extended,
        schedule: Schedule::mujoco_box2d,
    },
];

/// The environments with a family of their own; every other id is [`Family::MujocoBox2d`].
pub(crate) const FAMILIES: [(&str, Family); 5] = [
    ("CartPole-v1", Family::ClassicControl),
    ("Acrobot-v1", Family::ClassicControl),
    ("MountainCar-v0", Family::ClassicControl),
    ("Pendulum-v1", Family::ClassicControl),
    ("MountainCarContinuous-v0", Family::MountainCarContinuous),
];

/// The family of `env_id`.
pub(crate) fn family(env_id: &str) -> Family {
    FAMILIES
        .iter()
        .find(|(id, _)| *id == env_id)
        .map_or(Family::MujocoBox2d, |(_, f)| *f)
}

/// One environment's MAP-Elites behaviour features: (observation index, low, high) for each axis.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MapElitesPreset {
    /// The gymnasium id.
    pub env: &'static str,
    /// The two axes: the mean |obs[index]| over the episode binned over [low, high].
    pub features: [(u32, f64, f64); 2],
}

/// The environments with MAP-Elites features: the paper's (BipedalWalker's hip angles; Hopper's leg and foot
/// joint angles, which are gymnasium Hopper-v5's observations 3 and 4, where the paper's pybullet Hopper had 11
/// and 13), and MountainCarContinuous-v0's |position| and |velocity| as a native test bed.
pub(crate) const MAP_ELITES: [MapElitesPreset; 3] = [
    MapElitesPreset {
        env: "BipedalWalker-v3",
        features: [(4, 0.0, 2.5), (9, 0.0, 2.5)],
    },
    MapElitesPreset {
        env: "Hopper-v5",
        features: [(3, 0.0, 1.2), (4, 0.0, 1.2)],
    },
    MapElitesPreset {
        env: "MountainCarContinuous-v0",
        features: [(0, 0.0, 1.2), (1, 0.0, 0.07)],
    },
];

/// Generations of the NSGA-II pass that follows MAP-Elites (the paper: "a hundred").
pub(crate) const MAP_ELITES_NSGA2_GENERATIONS: u32 = 100;

/// Linear GP's calculation registers under MAP-Elites (the authors' code: 16, against 4 otherwise).
pub(crate) const MAP_ELITES_LINEAR_CALC_REGISTERS: usize = 16;

/// The preset of `env_id` for genome `kind` and search `selection`: [`preset_for`], with the MAP-Elites layer
/// of the module doc for [`Selection::MapElites`] (its features empty for an environment without a
/// [`MAP_ELITES`] row: the user's file must give them).
pub fn preset_with(env_id: &str, kind: GenomeKind, selection: Selection) -> RunConfig {
    let mut cfg = preset_for(env_id, kind);
    if selection != Selection::MapElites {
        return cfg;
    }
    let features = MAP_ELITES
        .iter()
        .find(|p| p.env == env_id)
        .map(|p| {
            p.features
                .iter()
                .map(|&(index, low, high)| Feature {
                    index,
                    low,
                    high,
                    bins: 10,
                })
                .collect()
        })
        .unwrap_or_default();
    cfg.evolution.selection = Selection::MapElites;
    cfg.evolution.generations += MAP_ELITES_NSGA2_GENERATIONS;
    cfg.map_elites = Some(MapElitesConfig {
        features,
        nsga2_generations: MAP_ELITES_NSGA2_GENERATIONS,
        ..MapElitesConfig::default()
    });
    if kind == GenomeKind::Linear {
        cfg.linear.calc_registers = MAP_ELITES_LINEAR_CALC_REGISTERS;
    }
    cfg
}

/// The preset run configuration of `env_id` (seed 0), tree GP.
pub fn preset(env_id: &str) -> RunConfig {
    preset_for(env_id, GenomeKind::Tree)
}

/// The preset run configuration of `env_id` (seed 0) for genome `kind` (see the module doc).
pub fn preset_for(env_id: &str, kind: GenomeKind) -> RunConfig {
    let family = family(env_id);
    let row = PRESETS
        .iter()
        .find(|p| p.family == family)
        .expect("every family has a preset row");
    let mut cfg = RunConfig {
        seed: 0,
        env: EnvConfig {
            id: env_id.to_string(),
            implementation: AUTO_IMPLEMENTATION.to_string(),
        },
        genome: GenomeConfig { kind },
        evolution: EvolutionConfig {
            mu: row.mu,
            lambda: row.lambda,
            generations: row.generations,
            ..EvolutionConfig::default()
        },
        tree: TreeConfig {
            function_set: row.function_set,
            ..TreeConfig::default()
        },
        linear: LinearConfig {
            function_set: row.function_set,
            ..LinearConfig::default()
        },
        ucb: UcbConfig::default(),
        schedule: (row.schedule)(),
        pick: PickConfig::default(),
        test: TestConfig::default(),
        map_elites: None,
        validation: ValidationConfig::default(),
        tuning: TuningConfig::default(),
        offspring_tuning: OffspringTuningConfig::default(),
        teacher: TeacherConfig::default(),
        evaluation: EvaluationConfig::default(),
        budget: BudgetConfig::default(),
    };
    match kind {
        GenomeKind::Tree => {
            // Measured on seeds 0–4 (docs/results.md, "Validation pick and constant tuning"): picking on 500
            // validation episodes per front policy lifted the mean test score of MountainCarContinuous
            // (93.42 → 96.13) and Pendulum (−162.60 → −159.86), where the pick on training means kept lucky
            // policies; tuning the constants lifted MountainCarContinuous again (→ 97.91), and nothing else.
            // Acrobot (−1.02) and CartPole (no change) keep the paper's pick on training means.
            if family == Family::MountainCarContinuous || env_id == "Pendulum-v1" {
                cfg.validation = ValidationConfig {
                    episodes: DEFAULT_VALIDATION_EPISODES,
                    population: false,
                };
            }
            if family == Family::MountainCarContinuous {
                cfg.tuning = TuningConfig {
                    members: DEFAULT_TUNING_MEMBERS,
                    ..TuningConfig::default()
                };
            }
        }
        GenomeKind::Linear => {
            cfg.evolution.p_crossover = 0.0;
            cfg.evolution.p_mutation = 1.0;
            cfg.evolution.selection = Selection::Tournament;
            cfg.pick.rule = PickRule::Best;
        }
    }
    cfg
}

/// Validation episodes per policy of CartPole-v1 under a budget smaller than its preset's: a policy's returns are
/// mostly 500 with rare failures, so 100 tell a 485 policy from a 500 one, for a tenth of a 1e4 budget.
pub const BUDGET_CARTPOLE_VALIDATION: u64 = 100;

/// MountainCarContinuous-v0's pick tolerance under a budget smaller than its preset's: 2 % of a 99 mean keeps the
/// one-constant `a·velocity` (97.5) beside the 99.3 policies; 0.5 % does not.
pub const BUDGET_MOUNTAIN_CAR_TOLERANCE: f64 = 0.005;

/// MountainCarContinuous-v0's pick tolerance under a budget of less than a quarter of the episodes its preset's
/// generations take: none (the best validation mean, the simplest of equals). At a tenth of the paper's episodes it
/// beat 0.5 % on 10 of 16 tuning seeds (201–216) and lost on 3 (+0.10 on the mean of the tests), and on 7 of 12
/// fresh ones, losing on 1 (+0.42). At the paper's full budget (250 generations) it did not (−0.37 by the paper's
/// protocol on seeds 31–33, a winner's curse of the validation), so [`BUDGET_MOUNTAIN_CAR_TOLERANCE`] stays there.
pub const BUDGET_MOUNTAIN_CAR_SMALL_TOLERANCE: f64 = 0.0;

/// InvertedDoublePendulum-v5 under a budget smaller than its preset's: the constants of the pick's first
/// [`BUDGET_IDP_TUNING`]`.members` policies tuned, which needs a validation pick
/// ([`BUDGET_IDP_VALIDATION`] episodes each). At 3e4 episodes its policies are near-linear feedbacks
/// (`cart_vel·cos_hinge2 − 10.39·sin_hinge2 − …`) whose constants decide how long they balance.
pub const BUDGET_IDP_TUNING: TuningConfig = TuningConfig {
    members: 3,
    iterations: 20,
    episodes: 10,
    sigma: 0.1,
    strategy: crate::tune::Strategy::OnePlusOne,
    population: crate::tune::DEFAULT_TUNING_POPULATION,
};

/// Validation episodes per finalist of InvertedDoublePendulum-v5 under a budget (see [`BUDGET_IDP_TUNING`]).
pub const BUDGET_IDP_VALIDATION: u64 = 50;

/// The share of a small budget InvertedDoublePendulum-v5 gives its linear teacher (`[teacher] episodes` = the
/// budget / this): CMA-ES found the linear feedback that holds both poles in 2 500–7 700 episodes (docs/results.md,
/// "A linear teacher"), a fifth of 3e4.
pub const BUDGET_IDP_TEACHER_SHARE: u64 = 5;

/// The share of a budget LunarLanderContinuous-v3 gives its linear teacher (the budget / this): on tuning seed
/// 101 at 1e5, 10 000 episodes of CMA-ES reached 297.70 in its last generation, and the run tested at 288.65
/// (docs/results.md, "A linear teacher").
pub const BUDGET_LUNAR_LANDER_TEACHER_SHARE: u64 = 10;

/// LunarLanderContinuous-v3 gets its linear teacher under budgets below this: measured at 1e4 and 1e5, not at
/// the paper's 1e6.
pub const BUDGET_LUNAR_LANDER_TEACHER_BELOW: u64 = 300_000;

/// InvertedDoublePendulum-v5 gets its linear teacher under budgets below this: measured at 3e3 and 3e4, not at
/// the paper's 3e5, whose column was measured without it.
pub const BUDGET_IDP_TEACHER_BELOW: u64 = 100_000;

/// The preset `cfg` (as [`preset_with`] made it) for a run with a budget of `episodes`: sets `[budget]`, and
/// where the budget cannot buy the preset's own generations, tree GP's settings measured best at a tenth of the
/// paper's episodes on tuning seeds 101–106, adopted where they beat the preset by more than the seeds' spread
/// (docs/results.md, "Presets per budget"):
///
/// - CartPole-v1: `[validation] episodes = 100, population = true` (fewer episodes where 100 for each of
///   `budget.finalists` would take more than a tenth of the budget, and none where that leaves none). At 1e4
///   episodes the simplest policy that played 500 on its few training episodes (complexity 3, 485 on a test)
///   dominates the 500 policies of complexity 5 and keeps them off the first front; validating the members in
///   the pick's order finds them.
/// - MountainCarContinuous-v0: `[validation] population = true` and `pick` tolerance 0.005: the front's simple
///   `a·velocity` policy (97.5) no longer stands in for the 99.3 ones of complexity 8–23. Where the budget is
///   less than a quarter of the preset's episodes, tolerance 0 ([`BUDGET_MOUNTAIN_CAR_SMALL_TOLERANCE`]).
/// - InvertedDoublePendulum-v5: `[tuning]` of 3 members (20 comparisons of 10 episodes each) and
///   `[validation] episodes = 50`, which tuning needs ([`BUDGET_IDP_TUNING`]), where they leave the budget a
///   generation after the initial one; below that, the preset. Where the budget is less than a quarter of the
///   preset's episodes and below [`BUDGET_IDP_TEACHER_BELOW`], a linear teacher ([`crate::teacher`]) on a
///   fifth of it ([`BUDGET_IDP_TEACHER_SHARE`]), where it leaves a generation after the initial one: it finds the
///   linear feedback that holds both poles, which the preset's search found on one seed in three at the full
///   budget.
/// - LunarLanderContinuous-v3: below [`BUDGET_LUNAR_LANDER_TEACHER_BELOW`], a linear teacher on a tenth of the
///   budget ([`BUDGET_LUNAR_LANDER_TEACHER_SHARE`]), where it leaves a generation after the initial one.
/// - Acrobot-v1, Pendulum-v1, MountainCar-v0, linear GP and MAP-Elites keep their preset: nothing measured
///   better by more than the spread of the tuning seeds (Pendulum's flat T = 2 was 1.1 points ahead there, with
///   a spread of 6.5, and behind on the fresh seeds).
///
/// A file's keys are layered over it as over any preset.
pub fn for_budget(cfg: &mut RunConfig, episodes: u64) {
    let full = cfg.most_episodes(cfg.evolution.generations);
    cfg.budget.episodes = episodes;
    if episodes >= full || cfg.evolution.selection == Selection::MapElites || cfg.genome.kind != GenomeKind::Tree {
        return;
    }
    match cfg.env.id.as_str() {
        "CartPole-v1" => {
            // At most a tenth of the budget on validation (100 episodes each for 10 finalists at 1e4).
            let most = episodes / 10 / cfg.budget.finalists.max(1) as u64;
            cfg.validation = ValidationConfig {
                episodes: BUDGET_CARTPOLE_VALIDATION.min(most),
                population: true,
            };
        }
        "MountainCarContinuous-v0" => {
            cfg.validation.population = true;
            let small = episodes.saturating_mul(4) < full;
            cfg.pick.rule = PickRule::Tolerance(if small {
                BUDGET_MOUNTAIN_CAR_SMALL_TOLERANCE
            } else {
                BUDGET_MOUNTAIN_CAR_TOLERANCE
            });
        }
        "InvertedDoublePendulum-v5" => {
            let mut tuned = cfg.clone();
            tuned.validation = ValidationConfig {
                episodes: BUDGET_IDP_VALIDATION,
                population: false,
            };
            tuned.tuning = BUDGET_IDP_TUNING;
            // The teacher only under a small budget: the full-budget column was measured without it.
            let teacher =
                (episodes.saturating_mul(4) < full && episodes < BUDGET_IDP_TEACHER_BELOW).then(|| TeacherConfig {
                    episodes: episodes / BUDGET_IDP_TEACHER_SHARE,
                    ..TeacherConfig::default()
                });
            // Below ~3.7e3 episodes the tuning and its validation leave no generation after the initial one;
            // the preset without them still runs there (1% of the paper's episodes, 3e3, buys two). The first
            // of these that leaves one is the preset for the budget.
            let plain = cfg.clone();
            let mut choices = Vec::new();
            if let Some(t) = teacher.filter(|t| t.validate().is_ok()) {
                let (mut a, mut b) = (tuned.clone(), plain.clone());
                a.teacher = t.clone();
                b.teacher = t;
                choices.extend([a, b]);
            }
            choices.push(tuned);
            if let Some(c) = choices.into_iter().find(|c| c.most_episodes(1) <= episodes) {
                *cfg = c;
            }
        }
        "LunarLanderContinuous-v3" if episodes < BUDGET_LUNAR_LANDER_TEACHER_BELOW => {
            let teacher = TeacherConfig {
                episodes: episodes / BUDGET_LUNAR_LANDER_TEACHER_SHARE,
                ..TeacherConfig::default()
            };
            let mut taught = cfg.clone();
            taught.teacher = teacher;
            if taught.teacher.validate().is_ok() && taught.most_episodes(1) <= episodes {
                *cfg = taught;
            }
        }
        _ => {}
    }
}

//! The run configuration: one [`RunConfig`] with nested sections, its TOML form and its validation.
//!
//! A `RunConfig` is always complete: it comes from a preset ([`crate::config::presets`], data) with the user's file
//! and flags layered over it ([`crate::config::layers`]), or from a checkpoint. The sections' `Default`s are the
//! classic-control preset's values; they fill the keys a user's file leaves out only while that file is
//! checked on its own ([`crate::config::layers`]), never a run.

pub(crate) mod layers;
pub mod presets;

use serde::{Deserialize, Serialize};

use crate::eval::EvaluationConfig;
use crate::eval::schedule::{Schedule, ScheduleError};
use crate::eval::ucb::UcbConfig;
use crate::finish::pick::{PickConfig, PickError};
use crate::finish::validate::ValidationConfig;
use crate::genome::linear::{LinearConfig, LinearConfigError};
use crate::genome::tree::{TreeConfig, TreeConfigError};
use crate::genome::{Genome, GenomeConfig, GenomeKind};
use crate::invalid::Invalid;
use crate::search::map_elites::MapElitesConfig;
pub use crate::search::{DEFAULT_TOURNAMENT_SIZE, EvolutionConfig, MAX_GENERATIONS, MAX_POOL, Selection};
use crate::teacher::TeacherConfig;
use crate::tune::{OffspringTuningConfig, TuningConfig};
pub use layers::merge as merge_tables;

/// Everything that determines a run's result (thread counts and output paths do not). Every key is present:
/// there is no default environment, so there is no `Default`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// The run seed: episode seeds and the evolution RNG derive from it.
    pub seed: u64,
    /// Which environment.
    pub env: EnvConfig,
    /// Which genome (tree GP unless it says otherwise; configurations written before it existed are tree GP).
    #[serde(default)]
    pub genome: GenomeConfig,
    /// Population sizes, generations, variation rates and selection.
    pub evolution: EvolutionConfig,
    /// Tree GP settings (function set, depths, constants).
    pub tree: TreeConfig,
    /// Linear GP settings (registers, lengths, variation); used when `genome.kind = "linear"`.
    #[serde(default)]
    pub linear: LinearConfig,
    /// The UCB bandit evaluation.
    pub ucb: UcbConfig,
    /// Budget T per generation.
    pub schedule: Schedule,
    /// How the returned policy is chosen (`pick = "knee"`, `"best"`, `{ tolerance = 0.02 }`, …).
    pub pick: PickConfig,
    /// The final test of the chosen policy.
    pub test: TestConfig,
    /// MAP-Elites' grid and phases; present exactly when `evolution.selection = "map_elites"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub map_elites: Option<MapElitesConfig>,
    /// The validation of the final front before the pick ([`crate::finish::validate`]); off (and left out of the
    /// file) unless `episodes > 0`.
    #[serde(default, skip_serializing_if = "ValidationConfig::is_off")]
    pub validation: ValidationConfig,
    /// The constant tuning of the best front members ([`crate::tune`]); off (and left out of the file) unless
    /// `members > 0`.
    #[serde(default, skip_serializing_if = "TuningConfig::is_off")]
    pub tuning: TuningConfig,
    /// The constant tuning of each generation's best policies during evolution ([`crate::tune`]); off (and left
    /// out of the file) unless `members > 0`.
    #[serde(default, skip_serializing_if = "OffspringTuningConfig::is_off")]
    pub offspring_tuning: OffspringTuningConfig,
    /// The linear teacher that seeds the initial population ([`crate::teacher`]); off (and left out of the file)
    /// unless `episodes > 0`.
    #[serde(default, skip_serializing_if = "TeacherConfig::is_off")]
    pub teacher: TeacherConfig,
    /// How episodes are spent beyond the bandit ([`EvaluationConfig`]); off (and left out of the file) by default.
    #[serde(default, skip_serializing_if = "EvaluationConfig::is_off")]
    pub evaluation: EvaluationConfig,
    /// The run's episode budget ([`BudgetConfig`]); off (and left out of the file) unless `episodes > 0`.
    #[serde(default, skip_serializing_if = "BudgetConfig::is_off")]
    pub budget: BudgetConfig,
}

/// The `[budget]` section: the most episodes a run may spend, training, validation and tuning together (the
/// final test is apart). With a budget, `evolution.generations` is what the budget buys
/// ([`RunConfig::fit_budget`]): the most generations whose planned episodes, with the final phase's reserve,
/// fit in it. The reserve is the validation of `finalists` policies (and the tuning at its most); the final
/// phase then validates the front in the pick's order while what the training left covers it
/// ([`crate::finish`]), so a front larger than the reserve uses what the training's plan did not spend.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BudgetConfig {
    /// Episodes (0: no budget; the run spends what its generations plan).
    pub episodes: u64,
    /// Front policies whose validation the budget reserves before it buys generations (at most μ count);
    /// used only with `[validation]`.
    pub finalists: usize,
}

/// The default of `budget.finalists`: the final fronts of the classic-control presets hold 4–10 policies
/// (docs/results.md), and the pick's first few choices are where it decides.
pub const DEFAULT_BUDGET_FINALISTS: usize = 10;

impl Default for BudgetConfig {
    fn default() -> BudgetConfig {
        BudgetConfig {
            episodes: 0,
            finalists: DEFAULT_BUDGET_FINALISTS,
        }
    }
}

impl BudgetConfig {
    /// Whether there is no budget (then the configuration file leaves the section out, as before it existed).
    pub fn is_off(&self) -> bool {
        self.episodes == 0
    }

    /// Checks the section; the error names the key.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        if !self.is_off() && self.finalists == 0 {
            return Err(Invalid::new(
                "budget.finalists",
                &self.finalists,
                "must be at least 1: the pick needs a validated policy to choose",
            ));
        }
        Ok(())
    }
}

/// The `[env]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvConfig {
    /// The gymnasium id, e.g. `CartPole-v1` (`--env` overrides it).
    pub id: String,
    /// Which implementation runs it, one of [`ENV_IMPLEMENTATIONS`] (`--env-impl` overrides it).
    #[serde(default = "auto_implementation")]
    pub implementation: String,
}

/// [`AUTO_IMPLEMENTATION`], owned (the default of `env.implementation`).
fn auto_implementation() -> String {
    AUTO_IMPLEMENTATION.to_string()
}

/// `env.implementation` meaning "gprl's native copy if it has one, else whatever a worker registers".
pub const AUTO_IMPLEMENTATION: &str = "auto";

/// The allowed values of `env.implementation` and `--env-impl`: `auto`, gprl's native copy, gymnasium (run by
/// Python workers), and the `gprl-test` environments of workers started with `--test-envs`.
pub(crate) const ENV_IMPLEMENTATIONS: [&str; 4] = [
    AUTO_IMPLEMENTATION,
    gprl_core::envs::NATIVE_IMPLEMENTATION,
    "gymnasium",
    gprl_core::test_envs::TEST_IMPLEMENTATION,
];

/// Checks an implementation name against [`ENV_IMPLEMENTATIONS`]; the error lists the allowed values.
pub fn check_implementation(value: &str) -> Result<(), String> {
    if ENV_IMPLEMENTATIONS.contains(&value) {
        Ok(())
    } else {
        Err(format!("must be one of {}", ENV_IMPLEMENTATIONS.join(", ")))
    }
}

/// The `[test]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TestConfig {
    /// Fresh episodes simulated for the chosen policy (the paper: 1000).
    pub episodes: u64,
}

impl Default for TestConfig {
    fn default() -> TestConfig {
        TestConfig { episodes: 1000 }
    }
}

/// Most rounds `[ucb] lag` may put in flight ahead of the committed results: far more than keeps any cluster
/// busy (each round in flight is k episodes), small enough that a typo cannot queue millions of jobs.
pub(crate) const MAX_LAG: u32 = 10_000;

/// Why a configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {error}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// TOML syntax error, unknown key or wrong type (the message names the key, line and column).
    #[error("config {path}: {error}")]
    Toml {
        /// The file.
        path: String,
        /// The parser's error.
        error: Box<toml::de::Error>,
    },
    /// No environment given on the command line or in the file.
    #[error("no environment: pass --env ENV or set env.id in the config file")]
    NoEnv,
    /// A value outside its allowed range.
    #[error("{key} = {value}: {message}")]
    Invalid {
        /// The offending key, e.g. `evolution.mu`.
        key: &'static str,
        /// Its value.
        value: String,
        /// What is allowed.
        message: String,
    },
    /// A bad `[tree]` section.
    #[error("tree.{0}")]
    Tree(TreeConfigError),
    /// A bad `[linear]` section.
    #[error("linear.{0}")]
    Linear(LinearConfigError),
    /// A bad `[schedule]` section.
    #[error(transparent)]
    Schedule(#[from] ScheduleError),
    /// A bad `pick` value.
    #[error(transparent)]
    Pick(#[from] PickError),
    /// The configuration could not be turned into TOML (should not happen).
    #[error("cannot write the configuration as TOML: {0}")]
    Serialize(toml::ser::Error),
}

impl From<Invalid> for ConfigError {
    fn from(e: Invalid) -> ConfigError {
        ConfigError::Invalid {
            key: e.key,
            value: e.value,
            message: e.message,
        }
    }
}

impl EnvConfig {
    /// Checks the section's own keys.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        check_implementation(&self.implementation)
            .map_err(|m| Invalid::new("env.implementation", &self.implementation, m))
    }
}

impl TestConfig {
    /// Checks the section's own keys.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        if self.episodes == 0 {
            return Err(Invalid::new("test.episodes", &self.episodes, "must be at least 1"));
        }
        Ok(())
    }
}

impl RunConfig {
    /// The most episodes the run can spend in generations `0..=generations` and its final phase: the training's
    /// plan (`fresh + T·k` per generation, offspring tuning at its most, the teacher's generations) and, with `[validation]`, every finalist
    /// validated (the front, at most μ, or with a budget at most `budget.finalists`, and the tuned policies) and
    /// the tuning at its most. An upper bound: a generation with invalid policies, or a front smaller than μ,
    /// spends less.
    pub fn most_episodes(&self, generations: u32) -> u64 {
        let e = &self.evolution;
        let training = self
            .schedule
            .total_episodes(generations, e.mu, e.lambda, self.ucb.k)
            .saturating_add(self.offspring_tuning.max_episodes_until(generations))
            .saturating_add(self.teacher.max_episodes());
        let final_phase = if self.validation.is_off() {
            0
        } else {
            let front = if self.budget.is_off() {
                e.mu
            } else {
                e.mu.min(self.budget.finalists)
            };
            let finalists = (front as u64).saturating_add(self.tuning.members as u64);
            self.validation
                .episodes
                .saturating_mul(finalists)
                .saturating_add(self.tuning.max_episodes())
        };
        training.saturating_add(final_phase)
    }

    /// With a `[budget]`, sets `evolution.generations` to the most generations whose episodes
    /// ([`RunConfig::most_episodes`]) fit in it, at most [`MAX_GENERATIONS`]; an error says what the budget must
    /// at least be when not even generation 1 fits. Without one, changes nothing.
    pub fn fit_budget(&mut self) -> Result<(), ConfigError> {
        let budget = self.budget.episodes;
        if budget == 0 {
            return Ok(());
        }
        if self.evolution.selection == Selection::MapElites {
            return Err(Invalid::new(
                "budget.episodes",
                &budget,
                "a budget is not planned for MAP-Elites yet (its grid re-simulates each cell's elite every \
                 generation); give evolution.generations instead",
            )
            .into());
        }
        // Episodes grow with the generations: the last that fits, by bisection over 1..=MAX_GENERATIONS.
        let (mut lo, mut hi) = (0u32, MAX_GENERATIONS);
        while lo < hi {
            let mid = lo + (hi - lo).div_ceil(2);
            if self.most_episodes(mid) <= budget {
                lo = mid;
            } else {
                hi = mid - 1;
            }
        }
        if lo == 0 {
            return Err(Invalid::new(
                "budget.episodes",
                &budget,
                format!(
                    "buys no generation after the initial one: generation 1 and the final phase take up to {} \
                     episodes with this configuration{}",
                    self.most_episodes(1),
                    if self.teacher.is_off() {
                        String::new()
                    } else {
                        format!(" (the linear teacher's {} among them)", self.teacher.max_episodes())
                    }
                ),
            )
            .into());
        }
        self.evolution.generations = lo;
        Ok(())
    }

    /// The section of genome `G` (`[tree]` for tree teams, `[linear]` for linear programs): the one place that
    /// maps a genome type to its field, so the engine hands each genome its own settings and nothing else.
    pub fn genome_section<G: Genome>(&self) -> &G::Config {
        let sections: [&dyn std::any::Any; 2] = [&self.tree, &self.linear];
        sections
            .into_iter()
            .find_map(|s| s.downcast_ref::<G::Config>())
            .expect("every genome's settings are a section of RunConfig (a test visits each GenomeKind)")
    }

    /// The configuration as TOML (what `--print-config` prints and `config.toml` holds).
    pub fn to_toml(&self) -> Result<String, ConfigError> {
        toml::to_string(self).map_err(ConfigError::Serialize)
    }

    /// Checks every value's range: each section checks its own keys, then what lies between sections.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.env.id.is_empty() {
            return Err(ConfigError::NoEnv);
        }
        self.env.validate()?;
        // TOML integers are signed 64-bit: a larger seed could not be written to config.toml.
        if self.seed > i64::MAX as u64 {
            return Err(Invalid::new("seed", &self.seed, "must be at most 9223372036854775807").into());
        }
        self.evolution.validate()?;
        self.ucb.validate(MAX_LAG)?;
        self.test.validate()?;
        self.tree.validate().map_err(ConfigError::Tree)?;
        self.linear.validate().map_err(ConfigError::Linear)?;
        self.schedule.validate()?;
        self.pick.validate()?;
        match (&self.map_elites, self.evolution.selection) {
            (Some(m), Selection::MapElites) => m.validate(&self.evolution).map_err(ConfigError::from)?,
            (None, Selection::MapElites) => {
                return Err(ConfigError::from(Invalid::new(
                    "evolution.selection",
                    &"map_elites",
                    format!(
                        "MAP-Elites needs a [map_elites] section with two behaviour features; {} has no MAP-Elites \
                         preset (BipedalWalker-v3, Hopper-v5 and MountainCarContinuous-v0 have), so give \
                         [[map_elites.features]] with index, low and high",
                        self.env.id
                    ),
                )));
            }
            (Some(_), _) => {
                return Err(ConfigError::from(Invalid::new(
                    "map_elites",
                    &"(a section)",
                    "is used only with evolution.selection = \"map_elites\": set that, or leave the section out",
                )));
            }
            (None, _) => {}
        }
        self.validation.validate()?;
        self.tuning.validate()?;
        self.offspring_tuning.validate()?;
        self.budget.validate()?;
        self.teacher.validate()?;
        if !self.teacher.is_off() && self.genome.kind != GenomeKind::Tree {
            return Err(ConfigError::from(Invalid::new(
                "teacher.episodes",
                &self.teacher.episodes,
                format!(
                    "the linear teacher seeds tree GP's initial population, and {} GP has no seed form yet: use \
                     genome.kind = \"tree\", or teacher.episodes = 0",
                    self.genome.kind.as_str()
                ),
            )));
        }
        if !self.budget.is_off() && self.most_episodes(self.evolution.generations) > self.budget.episodes {
            return Err(Invalid::new(
                "evolution.generations",
                &self.evolution.generations,
                format!(
                    "can spend up to {} episodes, more than budget.episodes = {} (leave evolution.generations to \
                     the budget, or raise it)",
                    self.most_episodes(self.evolution.generations),
                    self.budget.episodes
                ),
            )
            .into());
        }
        if !self.offspring_tuning.is_off() && self.evolution.selection == Selection::MapElites {
            return Err(ConfigError::from(Invalid::new(
                "offspring_tuning.members",
                &self.offspring_tuning.members,
                "offspring tuning is for NSGA-II and tournament selection: MAP-Elites places a policy by the \
                 behaviour its training episodes measured, which tuning episodes do not; set members = 0",
            )));
        }
        if !self.tuning.is_off() && self.validation.is_off() {
            return Err(ConfigError::from(Invalid::new(
                "tuning.members",
                &self.tuning.members,
                "tuning needs validation: set [validation] episodes > 0 (a tuned policy's mean on the episodes it \
                 was tuned on is biased upward, so the pick compares validation means), or tuning.members = 0",
            )));
        }
        Ok(())
    }
}

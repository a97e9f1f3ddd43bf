//! The effective configuration, built in layers: the environment's preset ([`crate::config::presets`]), then the
//! user's TOML file merged over it key by key (tables merge, arrays and values replace; `pick`, one choice,
//! replaces as a whole), then command-line flags. Every section denies unknown keys, and the file is first
//! checked on its own ([`FileConfig`]) so that an unknown or ill-typed key is reported with its name, line
//! and column.
//!
//! This module sits above both [`crate::config`] (the types) and [`crate::config::presets`] (the data), so neither
//! of them needs the other's layering.

use serde::Deserialize;

use crate::config::presets;
use crate::config::{BudgetConfig, ConfigError, EvolutionConfig, RunConfig, Selection, TestConfig};
use crate::eval::EvaluationConfig;
use crate::eval::schedule::Schedule;
use crate::eval::ucb::UcbConfig;
use crate::finish::pick::PickConfig;
use crate::finish::validate::ValidationConfig;
use crate::genome::linear::LinearConfig;
use crate::genome::tree::TreeConfig;
use crate::genome::{GenomeConfig, GenomeKind};
use crate::search::map_elites::MapElitesConfig;
use crate::teacher::TeacherConfig;
use crate::tune::{OffspringTuningConfig, TuningConfig};

/// A user's configuration file as written: [`RunConfig`]'s keys, every one optional (the preset gives the
/// rest). Read only to check the file on its own, so that errors point at the user's line; a test checks that
/// it accepts every key a [`RunConfig`] writes.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)] // Parsed for its errors; the values are taken from the merged table.
struct FileConfig {
    /// `seed`.
    seed: Option<u64>,
    /// `[env]`.
    env: Option<FileEnv>,
    /// `[genome]`.
    genome: Option<GenomeConfig>,
    /// `[evolution]`.
    evolution: Option<EvolutionConfig>,
    /// `[tree]`.
    tree: Option<TreeConfig>,
    /// `[linear]`.
    linear: Option<LinearConfig>,
    /// `[ucb]`.
    ucb: Option<UcbConfig>,
    /// `[schedule]`.
    schedule: Option<Schedule>,
    /// `pick`.
    pick: Option<PickConfig>,
    /// `[test]`.
    test: Option<TestConfig>,
    /// `[map_elites]`.
    map_elites: Option<MapElitesConfig>,
    /// `[validation]`.
    validation: Option<ValidationConfig>,
    /// `[tuning]`.
    tuning: Option<TuningConfig>,
    /// `[offspring_tuning]`.
    offspring_tuning: Option<OffspringTuningConfig>,
    /// `[teacher]`.
    teacher: Option<TeacherConfig>,
    /// `[evaluation]`.
    evaluation: Option<EvaluationConfig>,
    /// `[budget]`.
    budget: Option<BudgetConfig>,
}

/// The `[env]` section of a user's file.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileEnv {
    /// `env.id`.
    id: Option<String>,
    /// `env.implementation`.
    #[allow(dead_code)] // Checked for its type; the value comes from the merged table.
    implementation: Option<String>,
}

/// Recursively merges `over` into `base`: tables merge key by key, anything else replaces (the layering of
/// [`RunConfig::build_with`], which `gprl train --set` also uses over a file's table).
pub fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

impl RunConfig {
    /// The effective configuration: the preset of the environment (`env`, or else the file's `env.id`),
    /// the TOML text `file` (with its display name for errors) merged over it, then `seed` if given.
    pub fn build(env: Option<&str>, file: Option<(&str, &str)>, seed: Option<u64>) -> Result<RunConfig, ConfigError> {
        RunConfig::build_for(env, None, file, seed)
    }

    /// As [`RunConfig::build`] for the genome `genome` (`--genome`), or else the file's `genome.kind`, or else
    /// tree GP: the preset is that genome's ([`presets::preset_for`]), and `genome` also overrides the file.
    pub fn build_for(
        env: Option<&str>,
        genome: Option<GenomeKind>,
        file: Option<(&str, &str)>,
        seed: Option<u64>,
    ) -> Result<RunConfig, ConfigError> {
        RunConfig::build_with(env, genome, file, seed, None)
    }

    /// As [`RunConfig::build_for`] with the episode budget `budget` (`--episodes`), or else the file's
    /// `[budget] episodes`: with a budget the preset is the one for that budget ([`presets::for_budget`]), and
    /// the file's keys are layered over it as over any preset.
    pub fn build_with(
        env: Option<&str>,
        genome: Option<GenomeKind>,
        file: Option<(&str, &str)>,
        seed: Option<u64>,
        budget: Option<u64>,
    ) -> Result<RunConfig, ConfigError> {
        if budget == Some(0) {
            return Err(ConfigError::Invalid {
                key: "budget.episodes",
                value: "0".to_string(),
                message: "a budget must be at least 1 episode (leave it out for no budget)".to_string(),
            });
        }
        let mut file_budget = None;
        let mut user = toml::Table::new();
        let mut file_env = None;
        let mut file_genome = None;
        let mut file_selection = None;
        let mut file_generations = false;
        if let Some((path, text)) = file {
            let toml_err = |e: toml::de::Error| ConfigError::Toml {
                path: path.to_string(),
                error: Box::new(e),
            };
            // Checked alone first: errors then point at the user's own key and line.
            let alone: FileConfig = toml::from_str(text).map_err(toml_err)?;
            file_env = alone.env.and_then(|e| e.id).filter(|id| !id.is_empty());
            file_genome = alone.genome.map(|g| g.kind);
            // The search, like the genome, chooses the preset's layer (MAP-Elites has one of its own).
            file_selection = alone.evolution.as_ref().map(|e| e.selection);
            file_budget = alone.budget.filter(|b| !b.is_off()).map(|b| b.episodes);
            user = text.parse::<toml::Table>().map_err(toml_err)?;
            file_generations = user.get("evolution").and_then(|e| e.get("generations")).is_some();
        }
        let id = env.map(str::to_string).or(file_env).ok_or(ConfigError::NoEnv)?;
        let kind = genome.or(file_genome).unwrap_or_default();
        let selection: Selection = file_selection.unwrap_or_default();
        let mut preset = presets::preset_with(&id, kind, selection);
        // A file that gives both its budget and its generations (a budgeted run's own config.toml) keeps its
        // generations, as long as the budget covers them (`validate` says so otherwise). Anywhere else the
        // budget decides them: a budget from the command line over a file's generations, or a file's alone.
        let keep_generations = file_generations && file_budget.is_some() && budget.is_none();
        let budget = budget.or(file_budget);
        if let Some(episodes) = budget {
            presets::for_budget(&mut preset, episodes);
        }
        let mut table = toml::Table::try_from(preset).map_err(ConfigError::Serialize)?;
        // `pick` names one rule: a file's `{ rule = "knee" }` must not inherit the preset's `tolerance`.
        if user.contains_key("pick") {
            table.remove("pick");
        }
        let file_has_teacher = user.contains_key("teacher");
        merge(&mut table, user);
        let mut cfg: RunConfig = toml::Value::Table(table).try_into().map_err(|e| ConfigError::Toml {
            path: file.map_or("<preset>", |f| f.0).to_string(),
            error: Box::new(e),
        })?;
        cfg.env.id = id;
        cfg.genome.kind = kind;
        if let Some(s) = seed {
            cfg.seed = s;
        }
        if let Some(episodes) = budget {
            cfg.budget.episodes = episodes;
        }
        // A file that gives its budget and generations is a whole configuration (a budgeted run's config.toml),
        // whose sections left out are off: the budget's preset must not bring its teacher back into a run that
        // had none (one written before the teacher existed, or run with teacher.episodes = 0).
        if keep_generations && !file_has_teacher {
            cfg.teacher = TeacherConfig::default();
        }
        if !keep_generations {
            cfg.fit_budget()?;
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_may_hold_every_key_a_run_config_writes() {
        for id in ["CartPole-v1", "MountainCarContinuous-v0", "Hopper-v5"] {
            let text = presets::preset(id).to_toml().expect("a preset is TOML");
            let file: FileConfig = toml::from_str(&text).unwrap_or_else(|e| panic!("{id}: {e}\n{text}"));
            assert_eq!(file.env.and_then(|e| e.id).as_deref(), Some(id));
            // And what it says is what the run gets.
            assert_eq!(
                RunConfig::build(None, Some(("preset.toml", &text)), None).unwrap(),
                presets::preset(id)
            );
        }
    }
}

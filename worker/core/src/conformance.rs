//! Replays gymnasium traces (recorded by `py-worker/tools/record_traces.py`) against the native environments
//! and measures how far they drift: for every recorded step, set the native environment to the recorded state
//! and elapsed step count, step once with the recorded action, and compare next state, observation, reward
//! and the terminated/truncated flags.
//!
//! A trace is JSON Lines: a header `{"env": ID, "gymnasium": VERSION, "seed": S}`, then one object per step
//! with `state`, `action` (an index, or a list of floats for box spaces), `next_state`, `obs`, `reward`,
//! `terminated` and `truncated`. Steps of one episode follow each other; a line that terminated or was
//! truncated ends the episode, and the next line starts a fresh one.

use crate::envs::{self, Action, EnvError};
use serde::Deserialize;
use std::fmt;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// The deviations a trace may show and still pass.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerances {
    /// Largest allowed absolute deviation of the next state and of the reward.
    pub state: f64,
    /// Largest allowed absolute deviation of the (float32) observation.
    pub obs: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Tolerances { state: 1e-9, obs: 1e-6 }
    }
}

/// The outcome of replaying one trace.
#[derive(Clone, Debug, PartialEq)]
pub struct ConformanceReport {
    /// The trace's name (its path, for files).
    pub source: String,
    /// The environment id from the header.
    pub env: String,
    /// The gymnasium version that recorded the trace.
    pub gymnasium: String,
    /// Number of steps replayed.
    pub steps: usize,
    /// Number of episodes (runs of steps ended by termination or truncation, plus an unfinished last one).
    pub episodes: usize,
    /// Recorded steps that terminated.
    pub recorded_terminations: usize,
    /// Recorded steps that were truncated.
    pub recorded_truncations: usize,
    /// Largest absolute deviation of any next-state component.
    pub max_state_dev: f64,
    /// Largest absolute deviation of any observation component.
    pub max_obs_dev: f64,
    /// Largest absolute deviation of the reward.
    pub max_reward_dev: f64,
    /// Steps whose `terminated` flag differs.
    pub terminated_mismatches: usize,
    /// Steps whose `truncated` flag differs.
    pub truncated_mismatches: usize,
    /// The line (1-based) of the first step that broke a tolerance or whose flags differ, if any.
    pub first_failure_line: Option<usize>,
    /// The tolerances the report was judged by.
    pub tolerances: Tolerances,
}

impl ConformanceReport {
    /// True if every deviation is within tolerance and no flag differs.
    pub fn passed(&self) -> bool {
        self.max_state_dev <= self.tolerances.state
            && self.max_reward_dev <= self.tolerances.state
            && self.max_obs_dev <= self.tolerances.obs
            && self.terminated_mismatches == 0
            && self.truncated_mismatches == 0
    }
}

impl fmt::Display for ConformanceReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {}: {} steps, {} episodes, max dev state {:.3e} obs {:.3e} reward {:.3e}, flag mismatches \
             terminated {} truncated {}",
            if self.passed() { "PASS" } else { "FAIL" },
            self.source,
            self.steps,
            self.episodes,
            self.max_state_dev,
            self.max_obs_dev,
            self.max_reward_dev,
            self.terminated_mismatches,
            self.truncated_mismatches,
        )?;
        if let Some(line) = self.first_failure_line {
            write!(f, " (first failure at line {line})")?;
        }
        Ok(())
    }
}

/// Why a trace could not be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ConformanceError {
    /// The file could not be opened or read.
    #[error("{source_name}: cannot read: {error}")]
    Io {
        /// The trace's name.
        source_name: String,
        /// The underlying error.
        error: std::io::Error,
    },
    /// The trace has no header line.
    #[error("{source_name}: empty trace (no header line)")]
    Empty {
        /// The trace's name.
        source_name: String,
    },
    /// A line is not the JSON it should be.
    #[error("{source_name}:{line}: {message}")]
    Parse {
        /// The trace's name.
        source_name: String,
        /// The 1-based line number.
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// The environment rejected the header's id, a state or an action.
    #[error("{source_name}:{line}: {error}")]
    Env {
        /// The trace's name.
        source_name: String,
        /// The 1-based line number.
        line: usize,
        /// The environment's error.
        error: EnvError,
    },
}

/// The first line of a trace.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    /// The gymnasium id.
    env: String,
    /// The gymnasium version.
    gymnasium: String,
    /// The base seed of the recording (informational).
    #[allow(dead_code)]
    seed: u64,
}

/// A recorded action: an index or a list of box values.
#[derive(Deserialize)]
#[serde(untagged)]
enum RecordedAction {
    /// A discrete action.
    Discrete(u32),
    /// A continuous action (float32 values written as float64).
    Continuous(Vec<f64>),
}

/// One recorded step.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StepLine {
    /// `env.unwrapped.state` before the step.
    state: Vec<f64>,
    /// The action passed to `env.step`.
    action: RecordedAction,
    /// `env.unwrapped.state` after the step.
    next_state: Vec<f64>,
    /// The observation returned by the step.
    obs: Vec<f64>,
    /// The reward returned by the step.
    reward: f64,
    /// The terminated flag returned by the step.
    terminated: bool,
    /// The truncated flag returned by the step.
    truncated: bool,
}

/// Absolute deviation, with NaN on one side only counting as infinite (and NaN on both as none).
fn deviation(expected: f64, got: f64) -> f64 {
    match (expected.is_nan(), got.is_nan()) {
        (true, true) => 0.0,
        (false, false) if expected == got => 0.0,
        (false, false) => (expected - got).abs(),
        _ => f64::INFINITY,
    }
}

/// The largest deviation between two equally long vectors.
fn max_deviation(expected: &[f64], got: &[f64]) -> f64 {
    expected
        .iter()
        .zip(got)
        .map(|(&e, &g)| deviation(e, g))
        .fold(0.0, f64::max)
}

/// Replays the trace file at `path`.
pub fn check_trace_file(path: &Path, tolerances: Tolerances) -> Result<ConformanceReport, ConformanceError> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|error| ConformanceError::Io {
        source_name: name.clone(),
        error,
    })?;
    check_trace(std::io::BufReader::new(file), &name, tolerances)
}

/// Replays a trace read from `reader`; `source_name` names it in the report and in errors.
pub fn check_trace(
    reader: impl BufRead,
    source_name: &str,
    tolerances: Tolerances,
) -> Result<ConformanceReport, ConformanceError> {
    let parse_error = |line: usize, message: String| ConformanceError::Parse {
        source_name: source_name.to_string(),
        line,
        message,
    };
    let env_error = |line: usize, error: EnvError| ConformanceError::Env {
        source_name: source_name.to_string(),
        line,
        error,
    };
    let mut lines = reader.lines().enumerate().map(|(i, l)| (i + 1, l));
    let (_, first) = lines.next().ok_or_else(|| ConformanceError::Empty {
        source_name: source_name.to_string(),
    })?;
    let first = first.map_err(|error| ConformanceError::Io {
        source_name: source_name.to_string(),
        error,
    })?;
    let header: Header = serde_json::from_str(&first).map_err(|e| parse_error(1, format!("bad header: {e}")))?;
    let mut env = envs::make(&header.env).map_err(|e| env_error(1, e))?;
    let spec = env.spec().clone();
    let state_len = env.state().len();

    let mut report = ConformanceReport {
        source: source_name.to_string(),
        env: header.env,
        gymnasium: header.gymnasium,
        steps: 0,
        episodes: 0,
        recorded_terminations: 0,
        recorded_truncations: 0,
        max_state_dev: 0.0,
        max_obs_dev: 0.0,
        max_reward_dev: 0.0,
        terminated_mismatches: 0,
        truncated_mismatches: 0,
        first_failure_line: None,
        tolerances,
    };
    let mut obs = vec![0.0; spec.obs_dim()];
    let mut action_values: Vec<f32> = Vec::new();
    let mut elapsed: u32 = 0;
    for (number, line) in lines {
        let line = line.map_err(|error| ConformanceError::Io {
            source_name: source_name.to_string(),
            error,
        })?;
        if line.trim().is_empty() {
            continue;
        }
        let step: StepLine = serde_json::from_str(&line).map_err(|e| parse_error(number, format!("bad step: {e}")))?;
        if step.next_state.len() != state_len {
            return Err(parse_error(
                number,
                format!("next_state has {} values, expected {state_len}", step.next_state.len()),
            ));
        }
        if step.obs.len() != spec.obs_dim() {
            return Err(parse_error(
                number,
                format!("obs has {} values, expected {}", step.obs.len(), spec.obs_dim()),
            ));
        }
        if elapsed == 0 {
            report.episodes += 1;
        }
        env.set_state(&step.state, elapsed).map_err(|e| env_error(number, e))?;
        let action = match &step.action {
            RecordedAction::Discrete(a) => Action::Discrete(*a),
            RecordedAction::Continuous(values) => {
                action_values.clear();
                // The trace holds float32 values written as float64, so the cast is exact.
                action_values.extend(values.iter().map(|&v| v as f32));
                Action::Continuous(&action_values)
            }
        };
        envs::check_action(&spec, action).map_err(|e| env_error(number, e))?;
        let outcome = env.step(action, &mut obs);

        let state_dev = max_deviation(&step.next_state, &env.state());
        let obs_dev = max_deviation(&step.obs, &obs);
        let reward_dev = deviation(step.reward, outcome.reward);
        let terminated_differs = outcome.terminated != step.terminated;
        let truncated_differs = outcome.truncated != step.truncated;
        report.max_state_dev = report.max_state_dev.max(state_dev);
        report.max_obs_dev = report.max_obs_dev.max(obs_dev);
        report.max_reward_dev = report.max_reward_dev.max(reward_dev);
        report.terminated_mismatches += usize::from(terminated_differs);
        report.truncated_mismatches += usize::from(truncated_differs);
        let failed = state_dev > tolerances.state
            || reward_dev > tolerances.state
            || obs_dev > tolerances.obs
            || terminated_differs
            || truncated_differs;
        if failed && report.first_failure_line.is_none() {
            report.first_failure_line = Some(number);
        }
        report.steps += 1;
        report.recorded_terminations += usize::from(step.terminated);
        report.recorded_truncations += usize::from(step.truncated);
        // The recorded flags decide where the trace's episodes end, whatever the native env said.
        elapsed = if step.terminated || step.truncated {
            0
        } else {
            elapsed.saturating_add(1)
        };
    }
    Ok(report)
}

/// Replays every trace in `paths`, stopping at the first that cannot be read.
pub fn check_trace_files(
    paths: &[PathBuf],
    tolerances: Tolerances,
) -> Result<Vec<ConformanceReport>, ConformanceError> {
    paths.iter().map(|p| check_trace_file(p, tolerances)).collect()
}

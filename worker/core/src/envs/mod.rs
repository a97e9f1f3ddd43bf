//! Native environments that reproduce gymnasium 1.4.0's classic-control tasks exactly (dynamics, rewards,
//! termination, time limits, observation construction), plus the registry that makes them by id.
//!
//! Every environment keeps its state in f64 as gymnasium does; observations are float32 values (widened to
//! f64 for the policy), continuous actions are float32 as gymnasium's Box spaces declare.

pub mod acrobot;
pub mod cartpole;
pub mod mountain_car;
pub mod mountain_car_continuous;
pub mod pendulum;
mod square;

pub(crate) use square::{np_square_f32, py_square};

use std::fmt;

/// The implementation name of gprl's own environments; gymnasium's are `"gymnasium"`.
pub const NATIVE_IMPLEMENTATION: &str = "gprl-native";

/// An action passed to [`Env::step`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action<'a> {
    /// An index into a discrete space.
    Discrete(u32),
    /// One float32 value per dimension of a box space; values may lie outside the bounds (the environment
    /// clips, as gymnasium's do).
    Continuous(&'a [f32]),
}

/// The action space of an environment.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum ActionSpace {
    /// `n` actions, named one by one.
    Discrete { n: u32, names: Vec<String> },
    /// A box of float32 bounds, one name per dimension.
    Box {
        low: Vec<f32>,
        high: Vec<f32>,
        names: Vec<String>,
    },
}

impl ActionSpace {
    /// Number of discrete actions, or of box dimensions.
    pub fn len(&self) -> usize {
        match self {
            ActionSpace::Discrete { n, .. } => *n as usize,
            ActionSpace::Box { low, .. } => low.len(),
        }
    }

    /// The same space without its action names (which mapping outputs to actions does not need).
    pub fn bounds_only(&self) -> ActionSpace {
        match self {
            ActionSpace::Discrete { n, .. } => ActionSpace::Discrete {
                n: *n,
                names: Vec::new(),
            },
            ActionSpace::Box { low, high, .. } => ActionSpace::Box {
                low: low.clone(),
                high: high.clone(),
                names: Vec::new(),
            },
        }
    }

    /// True for a space with no actions (never the case for a valid environment).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What identifies and describes an environment. Two specs with the same `id` but another
/// `implementation` or `version` are different environments.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EnvSpec {
    /// The gymnasium id, e.g. `CartPole-v1`.
    pub id: String,
    /// Who implements it: [`NATIVE_IMPLEMENTATION`] or `gymnasium`.
    pub implementation: String,
    /// The implementation's version, e.g. `1.4.0` for gymnasium or gprl's own revision for native ones.
    pub version: String,
    /// One name per observation dimension (`x`, `x_dot`, `theta`, `theta_dot`, …).
    pub obs_names: Vec<String>,
    /// The action space.
    pub action: ActionSpace,
    /// Steps after which an episode is truncated.
    pub max_episode_steps: u32,
}

impl EnvSpec {
    /// Number of observation dimensions.
    pub fn obs_dim(&self) -> usize {
        self.obs_names.len()
    }
}

/// The outcome of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// The reward of this step.
    pub reward: f64,
    /// The task reached a terminal state.
    pub terminated: bool,
    /// The time limit was reached (gymnasium's `TimeLimit`: elapsed steps >= the limit, even on a terminal step).
    pub truncated: bool,
}

/// A simulated environment. One instance runs one episode at a time; `reset` starts the next.
pub trait Env: Send {
    /// The environment's identity and spaces.
    fn spec(&self) -> &EnvSpec;
    /// Starts an episode whose initial state is drawn from a portable RNG seeded by `seed`, and writes the
    /// first observation (`obs.len() == spec().obs_dim()`).
    fn reset(&mut self, seed: u64, obs: &mut [f64]);
    /// Advances one step and writes the next observation. The time limit counts steps since `reset`.
    fn step(&mut self, action: Action<'_>, obs: &mut [f64]) -> Step;
    /// The internal state, as gymnasium's `env.unwrapped.state` (float64).
    fn state(&self) -> Vec<f64>;
    /// Sets the internal state and the number of steps already taken in this episode (for conformance
    /// replays). Fails if `state` has the wrong length.
    fn set_state(&mut self, state: &[f64], elapsed_steps: u32) -> Result<(), EnvError>;
}

/// Errors from making or driving an environment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// No native environment has this id.
    #[error("unknown environment `{id}`{}; native environments are: {known}", did_you_mean(id))]
    Unknown { id: String, known: String },
    /// A state of the wrong length was given.
    #[error("environment `{id}`: state has {got} values, expected {expected}")]
    StateLength { id: String, got: usize, expected: usize },
    /// An action that does not fit the action space.
    #[error("environment `{id}`: {message}")]
    BadAction { id: String, message: String },
}

/// One row of the native registry: an environment's id, the version it declares, and how to make it.
#[derive(Clone, Copy, Debug)]
pub struct NativeEnv {
    /// The gymnasium id, e.g. `CartPole-v1`.
    pub id: &'static str,
    /// The version the environment declares (its module's `VERSION`), part of its identity on the wire.
    pub version: &'static str,
    /// Makes a fresh instance (call [`Env::reset`] before stepping).
    pub make: fn() -> Box<dyn Env>,
}

/// The native registry, in a stable order. Each environment declares its own `ID` and `VERSION` in its
/// module: gymnasium 1.4.0 semantics, then gprl's revision. A change that can alter an episode bumps that
/// environment's version, so that workers with the old and the new code never serve one run together. A new
/// native environment is a module of this directory and one row here.
pub const NATIVE: [NativeEnv; 5] = [
    NativeEnv {
        id: cartpole::ID,
        version: cartpole::VERSION,
        make: || Box::new(cartpole::CartPole::new()),
    },
    NativeEnv {
        id: acrobot::ID,
        version: acrobot::VERSION,
        make: || Box::new(acrobot::Acrobot::new()),
    },
    NativeEnv {
        id: mountain_car::ID,
        version: mountain_car::VERSION,
        make: || Box::new(mountain_car::MountainCar::new()),
    },
    NativeEnv {
        id: mountain_car_continuous::ID,
        version: mountain_car_continuous::VERSION,
        make: || Box::new(mountain_car_continuous::MountainCarContinuous::new()),
    },
    NativeEnv {
        id: pendulum::ID,
        version: pendulum::VERSION,
        make: || Box::new(pendulum::Pendulum::new()),
    },
];

/// The ids of all native environments, in the registry's order.
pub const NATIVE_IDS: [&str; NATIVE.len()] = {
    let mut ids = [""; NATIVE.len()];
    let mut i = 0;
    while i < NATIVE.len() {
        ids[i] = NATIVE[i].id;
        i += 1;
    }
    ids
};

/// The registry row of the native environment `id`.
pub fn native(id: &str) -> Result<&'static NativeEnv, EnvError> {
    NATIVE.iter().find(|e| e.id == id).ok_or_else(|| EnvError::Unknown {
        id: id.to_string(),
        known: NATIVE_IDS.join(", "),
    })
}

/// The native id that `id`, which is not one, was most likely meant to be: the same but for letter case, or
/// at most two edits away (insertions, deletions, substitutions; case ignored) and closer than any other.
/// `CartPol-v1` and `cartpole-v1` are CartPole-v1; `Hopper-v5` is none, and so is a native id itself.
pub fn close_native_id(id: &str) -> Option<&'static str> {
    if NATIVE_IDS.contains(&id) {
        return None;
    }
    let wanted: Vec<char> = id.to_lowercase().chars().collect();
    let (distance, best) = NATIVE_IDS
        .iter()
        .map(|&n| (edit_distance(&wanted, &n.to_lowercase().chars().collect::<Vec<_>>()), n))
        .min()?;
    // Two edits in an id of a few letters would make anything a typo of anything.
    (distance <= 2 && distance * 4 <= wanted.len()).then_some(best)
}

/// `; did you mean `X`?` when `id` is close to the native id X ([`close_native_id`]), else empty.
pub fn did_you_mean(id: &str) -> String {
    close_native_id(id).map_or_else(String::new, |n| format!("; did you mean `{n}`?"))
}

/// The Levenshtein distance of two strings.
fn edit_distance(a: &[char], b: &[char]) -> usize {
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.iter().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let above = row[j + 1];
            row[j + 1] = (above + 1).min(row[j] + 1).min(diagonal + usize::from(ca != cb));
            diagonal = above;
        }
    }
    row[b.len()]
}

/// Makes a native environment by gymnasium id.
pub fn make(id: &str) -> Result<Box<dyn Env>, EnvError> {
    Ok((native(id)?.make)())
}

/// The specs of all native environments.
pub fn native_specs() -> Vec<EnvSpec> {
    NATIVE.iter().map(|e| (e.make)().spec().clone()).collect()
}

/// Discrete action names as owned strings (for building specs).
pub(crate) fn names(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// Checks that `action` fits `spec`'s action space (index below n, or one value per box dimension).
pub fn check_action(spec: &EnvSpec, action: Action<'_>) -> Result<(), EnvError> {
    let message = match (&spec.action, action) {
        (ActionSpace::Discrete { n, .. }, Action::Discrete(a)) if a < *n => return Ok(()),
        (ActionSpace::Discrete { n, .. }, Action::Discrete(a)) => format!("discrete action {a} is not below {n}"),
        (ActionSpace::Box { low, .. }, Action::Continuous(v)) if v.len() == low.len() => return Ok(()),
        (ActionSpace::Box { low, .. }, Action::Continuous(v)) => {
            format!("continuous action has {} values, expected {}", v.len(), low.len())
        }
        (ActionSpace::Discrete { .. }, Action::Continuous(_)) => "continuous action for a discrete space".to_string(),
        (ActionSpace::Box { .. }, Action::Discrete(_)) => "discrete action for a box space".to_string(),
    };
    Err(EnvError::BadAction {
        id: spec.id.clone(),
        message,
    })
}

/// Panics with [`check_action`]'s message; kept out of line so that the step loops stay small.
#[cold]
#[inline(never)]
pub(crate) fn bad_action(spec: &EnvSpec, action: Action<'_>) -> ! {
    match check_action(spec, action) {
        Err(e) => panic!("{e}"),
        Ok(()) => panic!("environment `{}`: action {action:?} rejected", spec.id),
    }
}

/// The error for a state of the wrong length, or `Ok` if `state` has `expected` values.
pub(crate) fn check_state_len(spec: &EnvSpec, state: &[f64], expected: usize) -> Result<(), EnvError> {
    if state.len() == expected {
        Ok(())
    } else {
        Err(EnvError::StateLength {
            id: spec.id.clone(),
            got: state.len(),
            expected,
        })
    }
}

impl fmt::Display for EnvSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({} {})", self.id, self.implementation, self.version)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_typo_of_a_native_id_names_it_and_other_ids_name_none() {
        for (typo, meant) in [
            ("CartPol-v1", "CartPole-v1"),
            ("cartpole-v1", "CartPole-v1"),
            ("CARTPOLE-V1", "CartPole-v1"),
            ("CartPole-v0", "CartPole-v1"),
            ("Pendulum-v0", "Pendulum-v1"),
            ("MountainCarContinous-v0", "MountainCarContinuous-v0"),
            ("acrobot-v1", "Acrobot-v1"),
        ] {
            assert_eq!(close_native_id(typo), Some(meant), "{typo}");
        }
        for other in ["Hopper-v5", "LunarLander-v3", "CartPole-v1", "ab", ""] {
            assert_eq!(close_native_id(other), None, "{other}");
        }
        let e = make("CartPol-v1").err().unwrap().to_string();
        assert!(
            e.starts_with("unknown environment `CartPol-v1`; did you mean `CartPole-v1`?"),
            "{e}"
        );
        let e = make("Nope-v0").err().unwrap().to_string();
        assert!(!e.contains("did you mean"), "{e}");
    }
}

//! Built-in run configurations per environment, from the paper's Table 3 and the authors' code (digest):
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
//! policies with ≥ 0.8 × the largest evaluation count, and 1000 test episodes.

use crate::config::{EnvConfig, EvolutionConfig, RunConfig};
use crate::schedule::Schedule;
use crate::tree::{FunctionSet, TreeConfig};

/// Generations of the classic-control presets (the paper's Table 3; the authors' code ran 200, see the
/// module doc).
pub const CLASSIC_CONTROL_GENERATIONS: u32 = 500;

/// Generations of the authors' code for classic control: a documented option, not a preset.
pub const CODE_CLASSIC_CONTROL_GENERATIONS: u32 = 200;

/// Which family of presets an environment belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    /// CartPole, Acrobot, MountainCar (discrete) and Pendulum.
    ClassicControl,
    /// MountainCarContinuous, which the authors ran with a larger population.
    MountainCarContinuous,
    /// MuJoCo and Box2D tasks (any other id).
    MujocoBox2d,
}

/// The family of `env_id`.
pub fn family(env_id: &str) -> Family {
    match env_id {
        "CartPole-v1" | "Acrobot-v1" | "MountainCar-v0" | "Pendulum-v1" => Family::ClassicControl,
        "MountainCarContinuous-v0" => Family::MountainCarContinuous,
        _ => Family::MujocoBox2d,
    }
}

/// The preset run configuration of `env_id` (seed 0).
pub fn preset(env_id: &str) -> RunConfig {
    let (evolution, function_set, schedule) = match family(env_id) {
        Family::ClassicControl => (
            evolution(100, 100, CLASSIC_CONTROL_GENERATIONS),
            FunctionSet::Classic,
            Schedule::classic_control(),
        ),
        Family::MountainCarContinuous => (
            evolution(250, 500, 300),
            FunctionSet::Classic,
            Schedule::mountain_car_continuous(),
        ),
        Family::MujocoBox2d => (
            evolution(500, 500, 2000),
            FunctionSet::Extended,
            Schedule::mujoco_box2d(),
        ),
    };
    RunConfig {
        env: EnvConfig {
            id: env_id.to_string(),
            ..EnvConfig::default()
        },
        evolution,
        tree: TreeConfig {
            function_set,
            ..TreeConfig::default()
        },
        schedule,
        ..RunConfig::default()
    }
}

/// An evolution section with the paper's variation rates.
fn evolution(mu: usize, lambda: usize, generations: u32) -> EvolutionConfig {
    EvolutionConfig {
        mu,
        lambda,
        generations,
        ..EvolutionConfig::default()
    }
}

//! Built-in run configurations per environment, from the paper's Table 3 and the authors' code (digest):
//!
//! - classic control (`CartPole-v1`, `Acrobot-v1`, `MountainCar-v0`, `Pendulum-v1`): μ = λ = 100, the
//!   classic function set {+, −, ×, ÷, if}, T = 5/10/20/50 switching at generations 50/100/190, and 200
//!   generations. The paper's Table 3 says 500 generations; the authors' code (whose schedule ends at
//!   generation 190) ran 200, which is what the schedule was designed for, so 200 is the default here;
//!   set `evolution.generations = 500` for the table's value. Exception, tuned: `Pendulum-v1` runs the
//!   table's 500 generations, because with 200 one seed in four ended below the −200 target (seeds 0–3 gave
//!   −179, −195, −158, −219 at 200 generations and −168, −158, −154, −164 at 500; about 8 s on 2 cores).
//! - `MountainCarContinuous-v0`: μ = 250, λ = 500, 300 generations, T = 25/50/100/250 switching at 25/50/90.
//! - everything else (MuJoCo, Box2D): μ = λ = 500, the extended set {+, −, ×, ÷, if, exp, log, sin},
//!   2000 generations, T = 25/50/100/250 switching at 1000/1500/1950.
//!
//! Every preset uses c = √2, k = 16, crossover 0.1 / mutation 0.9, the tolerance pick (0.02) among
//! policies with ≥ 0.8 × the largest evaluation count, and 1000 test episodes.

use crate::config::{EnvConfig, EvolutionConfig, RunConfig};
use crate::schedule::Schedule;
use crate::tree::{FunctionSet, TreeConfig};

/// Generations of the `Pendulum-v1` preset (the paper's Table 3 value; see the module doc).
pub const PENDULUM_GENERATIONS: u32 = 500;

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
    let (mut evolution, function_set, schedule) = match family(env_id) {
        Family::ClassicControl => (
            evolution(100, 100, 200),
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
    if env_id == "Pendulum-v1" {
        evolution.generations = PENDULUM_GENERATIONS;
    }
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

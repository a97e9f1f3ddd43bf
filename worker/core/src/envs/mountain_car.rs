//! MountainCar-v0 as gymnasium 1.4.0 computes it: the under-powered car in a valley, float64 state, reward -1
//! per step until the car reaches position 0.5, and the `TimeLimit` truncation at 200 steps.

use super::{
    Action, ActionSpace, Env, EnvError, EnvSpec, NATIVE_IMPLEMENTATION, Step, bad_action, check_state_len, names,
};
use crate::rng::{rng_from_seed, uniform};

/// The gymnasium id.
pub const ID: &str = "MountainCar-v0";

/// This environment's version (see [`super::NATIVE`]).
pub const VERSION: &str = "1.4.0-gprl1";

const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.5;
const GOAL_VELOCITY: f64 = 0.0;
const FORCE: f64 = 0.001;
const GRAVITY: f64 = 0.0025;
const MAX_EPISODE_STEPS: u32 = 200;

/// The discrete mountain-car task (gymnasium `MountainCar-v0`).
pub struct MountainCar {
    /// The environment's identity and spaces.
    spec: EnvSpec,
    /// `(position, velocity)` in float64.
    state: [f64; 2],
    /// Steps since the last reset (the `TimeLimit` wrapper's counter).
    elapsed: u32,
}

/// `np.clip` of a float64 scalar: `min(max(x, lo), hi)` with NaN passing through.
#[inline]
fn clip(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

impl MountainCar {
    /// A car at rest at the bottom; call [`Env::reset`] before stepping.
    pub fn new() -> Self {
        MountainCar {
            spec: EnvSpec {
                id: ID.to_string(),
                implementation: NATIVE_IMPLEMENTATION.to_string(),
                version: VERSION.to_string(),
                obs_names: names(&["position", "velocity"]),
                action: ActionSpace::Discrete {
                    n: 3,
                    names: names(&["left", "none", "right"]),
                },
                max_episode_steps: MAX_EPISODE_STEPS,
            },
            state: [-0.5, 0.0],
            elapsed: 0,
        }
    }

    /// Writes the float32 observation.
    #[inline]
    fn write_obs(&self, obs: &mut [f64]) {
        obs[0] = (self.state[0] as f32) as f64;
        obs[1] = (self.state[1] as f32) as f64;
    }
}

impl Default for MountainCar {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for MountainCar {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f64]) {
        let mut rng = rng_from_seed(seed);
        self.state = [uniform(&mut rng, -0.6, -0.4), 0.0];
        self.elapsed = 0;
        self.write_obs(obs);
    }

    fn step(&mut self, action: Action<'_>, obs: &mut [f64]) -> Step {
        let push = match action {
            Action::Discrete(a) if a < 3 => (a as f64 - 1.0) * FORCE,
            other => bad_action(&self.spec, other),
        };
        let [mut position, mut velocity] = self.state;
        velocity += push + (3.0 * position).cos() * (-GRAVITY);
        velocity = clip(velocity, -MAX_SPEED, MAX_SPEED);
        position += velocity;
        position = clip(position, MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        let terminated = position >= GOAL_POSITION && velocity >= GOAL_VELOCITY;
        self.state = [position, velocity];
        self.elapsed = self.elapsed.saturating_add(1);
        self.write_obs(obs);
        Step {
            reward: -1.0,
            terminated,
            truncated: self.elapsed >= MAX_EPISODE_STEPS,
        }
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64], elapsed_steps: u32) -> Result<(), EnvError> {
        check_state_len(&self.spec, state, 2)?;
        self.state.copy_from_slice(state);
        self.elapsed = elapsed_steps;
        Ok(())
    }
}

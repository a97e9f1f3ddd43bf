//! CartPole-v1 as gymnasium 1.4.0 computes it: Euler integration of the Barto–Sutton–Anderson cart-pole in
//! float64, reward 1 per step (including the terminating one), termination outside ±2.4 m or ±12°, and the
//! `TimeLimit` truncation at 500 steps.

use super::{
    Action, ActionSpace, Env, EnvError, EnvSpec, NATIVE_IMPLEMENTATION, Step, bad_action, check_state_len, names,
};
use crate::rng::{rng_from_seed, uniform};

/// The gymnasium id.
pub const ID: &str = "CartPole-v1";

/// This environment's version (see [`super::NATIVE`]).
pub const VERSION: &str = "1.4.0-gprl1";

const GRAVITY: f64 = 9.8;
const MASSCART: f64 = 1.0;
const MASSPOLE: f64 = 0.1;
const TOTAL_MASS: f64 = MASSPOLE + MASSCART;
/// Half the pole's length, as gymnasium's `length`.
const LENGTH: f64 = 0.5;
const POLEMASS_LENGTH: f64 = MASSPOLE * LENGTH;
const FORCE_MAG: f64 = 10.0;
/// Seconds between state updates.
const TAU: f64 = 0.02;
/// `12 * 2 * math.pi / 360`, evaluated left to right as Python does.
const THETA_THRESHOLD_RADIANS: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
const X_THRESHOLD: f64 = 2.4;
const MAX_EPISODE_STEPS: u32 = 500;

/// The cart-pole balancing task (gymnasium `CartPole-v1`).
pub struct CartPole {
    /// The environment's identity and spaces.
    spec: EnvSpec,
    /// `(x, x_dot, theta, theta_dot)` in float64.
    state: [f64; 4],
    /// Steps since the last reset (the `TimeLimit` wrapper's counter).
    elapsed: u32,
    /// Whether a step already returned `terminated` (gymnasium's `steps_beyond_terminated is not None`): later
    /// steps then give reward 0.
    terminated_before: bool,
}

impl CartPole {
    /// A cart-pole at the origin; call [`Env::reset`] before stepping.
    pub fn new() -> Self {
        CartPole {
            spec: EnvSpec {
                id: ID.to_string(),
                implementation: NATIVE_IMPLEMENTATION.to_string(),
                version: VERSION.to_string(),
                obs_names: names(&["x", "x_dot", "theta", "theta_dot"]),
                action: ActionSpace::Discrete {
                    n: 2,
                    names: names(&["push_left", "push_right"]),
                },
                max_episode_steps: MAX_EPISODE_STEPS,
            },
            state: [0.0; 4],
            elapsed: 0,
            terminated_before: false,
        }
    }

    /// Writes the float32 observation (the state rounded to float32, widened back).
    #[inline]
    fn write_obs(&self, obs: &mut [f64]) {
        for (o, &s) in obs.iter_mut().zip(&self.state) {
            *o = (s as f32) as f64;
        }
    }
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for CartPole {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f64]) {
        let mut rng = rng_from_seed(seed);
        for s in &mut self.state {
            *s = uniform(&mut rng, -0.05, 0.05);
        }
        self.elapsed = 0;
        self.terminated_before = false;
        self.write_obs(obs);
    }

    fn step(&mut self, action: Action<'_>, obs: &mut [f64]) -> Step {
        let force = match action {
            Action::Discrete(1) => FORCE_MAG,
            Action::Discrete(0) => -FORCE_MAG,
            other => bad_action(&self.spec, other),
        };
        let [x, x_dot, theta, theta_dot] = self.state;
        let costheta = theta.cos();
        let sintheta = theta.sin();
        // Same operations in the same order as gymnasium (np.square is a plain multiplication).
        let temp = (force + POLEMASS_LENGTH * (theta_dot * theta_dot) * sintheta) / TOTAL_MASS;
        let thetaacc = (GRAVITY * sintheta - costheta * temp)
            / (LENGTH * (4.0 / 3.0 - MASSPOLE * (costheta * costheta) / TOTAL_MASS));
        let xacc = temp - POLEMASS_LENGTH * thetaacc * costheta / TOTAL_MASS;
        let x = x + TAU * x_dot;
        let x_dot = x_dot + TAU * xacc;
        let theta = theta + TAU * theta_dot;
        let theta_dot = theta_dot + TAU * thetaacc;
        self.state = [x, x_dot, theta, theta_dot];

        // Four comparisons, not a range test: a NaN state must not terminate, as in gymnasium.
        #[allow(clippy::manual_range_contains)]
        let terminated =
            x < -X_THRESHOLD || x > X_THRESHOLD || theta < -THETA_THRESHOLD_RADIANS || theta > THETA_THRESHOLD_RADIANS;
        let reward = if !terminated {
            1.0
        } else if !self.terminated_before {
            self.terminated_before = true;
            1.0
        } else {
            0.0
        };
        self.elapsed = self.elapsed.saturating_add(1);
        self.write_obs(obs);
        Step {
            reward,
            terminated,
            truncated: self.elapsed >= MAX_EPISODE_STEPS,
        }
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64], elapsed_steps: u32) -> Result<(), EnvError> {
        check_state_len(&self.spec, state, 4)?;
        self.state.copy_from_slice(state);
        self.elapsed = elapsed_steps;
        self.terminated_before = false;
        Ok(())
    }
}

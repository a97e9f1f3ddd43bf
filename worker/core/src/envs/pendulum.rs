//! Pendulum-v1 as gymnasium 1.4.0 computes it, numpy 2 promotion rules included: the clipped torque is a
//! numpy float32, so `u**2`, `0.001 * u**2` and `3.0 / (m * l**2) * u` are float32 before they meet the
//! float64 state. Reward `-(θ² + 0.1·θ̇² + 0.001·u²)` with θ normalised to [-π, π); never terminates;
//! `TimeLimit` truncation at 200 steps.

use super::{
    Action, ActionSpace, Env, EnvError, EnvSpec, NATIVE_IMPLEMENTATION, Step, bad_action, check_state_len, names,
    np_square_f32, py_square,
};
use crate::rng::{rng_from_seed, uniform};
use std::f64::consts::PI;

/// The gymnasium id.
pub const ID: &str = "Pendulum-v1";

/// This environment's version (see [`super::NATIVE`]).
pub const VERSION: &str = "1.4.0-gprl1";

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;
const MAX_EPISODE_STEPS: u32 = 200;

/// The inverted-pendulum swing-up task (gymnasium `Pendulum-v1`).
pub struct Pendulum {
    /// The environment's identity and spaces.
    spec: EnvSpec,
    /// `(theta, theta_dot)` in float64; theta is not wrapped (gymnasium lets it grow).
    state: [f64; 2],
    /// Steps since the last reset (the `TimeLimit` wrapper's counter).
    elapsed: u32,
}

/// Gymnasium's `angle_normalize`: `((x + π) % (2π)) - π` with Python's floored modulo (the result takes the
/// divisor's sign).
#[inline]
fn angle_normalize(x: f64) -> f64 {
    let b = 2.0 * PI;
    let mut m = (x + PI) % b;
    if m != 0.0 && (m < 0.0) != (b < 0.0) {
        m += b;
    } else if m == 0.0 {
        m = 0.0f64.copysign(b);
    }
    m - PI
}

/// `np.clip` of a float32 scalar with float32 bounds (NaN passes through).
#[inline]
fn clip_f32(x: f32, lo: f32, hi: f32) -> f32 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

impl Pendulum {
    /// A pendulum hanging at rest; call [`Env::reset`] before stepping.
    pub fn new() -> Self {
        Pendulum {
            spec: EnvSpec {
                id: ID.to_string(),
                implementation: NATIVE_IMPLEMENTATION.to_string(),
                version: VERSION.to_string(),
                obs_names: names(&["cos_theta", "sin_theta", "theta_dot"]),
                action: ActionSpace::Box {
                    low: vec![-MAX_TORQUE],
                    high: vec![MAX_TORQUE],
                    names: names(&["torque"]),
                },
                max_episode_steps: MAX_EPISODE_STEPS,
            },
            state: [PI, 0.0],
            elapsed: 0,
        }
    }

    /// Writes gymnasium's `_get_obs`: `(cos θ, sin θ, θ̇)` as float32.
    #[inline]
    fn write_obs(&self, obs: &mut [f64]) {
        let [theta, theta_dot] = self.state;
        obs[0] = (theta.cos() as f32) as f64;
        obs[1] = (theta.sin() as f32) as f64;
        obs[2] = (theta_dot as f32) as f64;
    }
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f64]) {
        let mut rng = rng_from_seed(seed);
        let theta = uniform(&mut rng, -PI, PI);
        let theta_dot = uniform(&mut rng, -1.0, 1.0);
        self.state = [theta, theta_dot];
        self.elapsed = 0;
        self.write_obs(obs);
    }

    fn step(&mut self, action: Action<'_>, obs: &mut [f64]) -> Step {
        let u = match action {
            Action::Continuous(&[u]) => clip_f32(u, -MAX_TORQUE, MAX_TORQUE),
            other => bad_action(&self.spec, other),
        };
        let [th, thdot] = self.state;
        // float32 pieces: Python float constants are weak and take u's float32 type.
        let u_cost = 0.001f64 as f32 * np_square_f32(u);
        let u_accel = (3.0 / (M * (L * L))) as f32 * u;
        let costs = py_square(angle_normalize(th)) + 0.1 * py_square(thdot) + u_cost as f64;
        let newthdot = thdot + (3.0 * G / (2.0 * L) * th.sin() + u_accel as f64) * DT;
        let newthdot = newthdot.clamp(-MAX_SPEED, MAX_SPEED);
        let newth = th + newthdot * DT;
        self.state = [newth, newthdot];
        self.elapsed = self.elapsed.saturating_add(1);
        self.write_obs(obs);
        Step {
            reward: -costs,
            terminated: false,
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

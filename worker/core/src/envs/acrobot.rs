//! Acrobot-v1 as gymnasium 1.4.0 computes it: the two-link pendulum with the "book" dynamics, one RK4 step of
//! 0.2 s per action, angles wrapped to [-π, π] and velocities bounded, reward -1 per step until the tip
//! swings above the bar, and the `TimeLimit` truncation at 500 steps.

use super::{
    Action, ActionSpace, Env, EnvError, EnvSpec, NATIVE_IMPLEMENTATION, Step, bad_action, check_state_len, names,
    py_square,
};
use crate::rng::{rng_from_seed, uniform};
use std::f64::consts::PI;

/// The gymnasium id.
pub const ID: &str = "Acrobot-v1";

/// This environment's version (see [`super::NATIVE`]).
pub const VERSION: &str = "1.4.0-gprl1";

/// Integration time step in seconds.
const DT: f64 = 0.2;
const LINK_LENGTH_1: f64 = 1.0;
const LINK_MASS_1: f64 = 1.0;
const LINK_MASS_2: f64 = 1.0;
const LINK_COM_POS_1: f64 = 0.5;
const LINK_COM_POS_2: f64 = 0.5;
const LINK_MOI: f64 = 1.0;
const MAX_VEL_1: f64 = 4.0 * PI;
const MAX_VEL_2: f64 = 9.0 * PI;
const GRAVITY: f64 = 9.8;
/// The torque of each discrete action.
const AVAIL_TORQUE: [f64; 3] = [-1.0, 0.0, 1.0];
const MAX_EPISODE_STEPS: u32 = 500;

/// The acrobot swing-up task (gymnasium `Acrobot-v1`).
pub struct Acrobot {
    /// The environment's identity and spaces.
    spec: EnvSpec,
    /// `(theta1, theta2, theta1_dot, theta2_dot)`; float32 values after a reset, float64 after a step, as in
    /// gymnasium.
    state: [f64; 4],
    /// Steps since the last reset (the `TimeLimit` wrapper's counter).
    elapsed: u32,
}

/// Gymnasium's `_dsdt`: the time derivative of `(theta1, theta2, dtheta1, dtheta2)` under torque `a`, written
/// with the same operations in the same order ("book" dynamics).
#[inline]
fn dsdt(s: &[f64; 4], a: f64) -> [f64; 4] {
    let (m1, m2, l1, lc1, lc2) = (LINK_MASS_1, LINK_MASS_2, LINK_LENGTH_1, LINK_COM_POS_1, LINK_COM_POS_2);
    let (i1, i2, g) = (LINK_MOI, LINK_MOI, GRAVITY);
    let [theta1, theta2, dtheta1, dtheta2] = *s;
    // The constant powers (0.5**2, 1.0**2) are exact, so plain products give Python's values.
    let cos_theta2 = theta2.cos();
    let sin_theta2 = theta2.sin();
    let d1 = m1 * (lc1 * lc1) + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * cos_theta2) + i1 + i2;
    let d2 = m2 * (lc2 * lc2 + l1 * lc2 * cos_theta2) + i2;
    let phi2 = m2 * lc2 * g * (theta1 + theta2 - PI / 2.0).cos();
    let phi1 = -m2 * l1 * lc2 * py_square(dtheta2) * sin_theta2 - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * sin_theta2
        + (m1 * lc1 + m2 * l1) * g * (theta1 - PI / 2.0).cos()
        + phi2;
    let ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * py_square(dtheta1) * sin_theta2 - phi2)
        / (m2 * (lc2 * lc2) + i2 - py_square(d2) / d1);
    let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
    [dtheta1, dtheta2, ddtheta1, ddtheta2]
}

/// `y + h * k`, elementwise.
#[inline]
fn axpy(y: &[f64; 4], h: f64, k: &[f64; 4]) -> [f64; 4] {
    [y[0] + h * k[0], y[1] + h * k[1], y[2] + h * k[2], y[3] + h * k[3]]
}

/// Gymnasium's `rk4` over `t = [0, dt]`: one classic Runge–Kutta step (the torque, the fifth component of the
/// augmented state, has derivative 0 and stays constant).
#[inline]
fn rk4(y0: &[f64; 4], a: f64) -> [f64; 4] {
    let dt = DT - 0.0;
    let dt2 = dt / 2.0;
    let k1 = dsdt(y0, a);
    let k2 = dsdt(&axpy(y0, dt2, &k1), a);
    let k3 = dsdt(&axpy(y0, dt2, &k2), a);
    let k4 = dsdt(&axpy(y0, dt, &k3), a);
    let h = dt / 6.0;
    let mut out = [0.0; 4];
    for i in 0..4 {
        out[i] = y0[i] + h * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    out
}

/// Gymnasium's `wrap`: shifts `x` by whole periods `hi - lo` until it lies in `[lo, hi]`.
#[inline]
fn wrap(mut x: f64, lo: f64, hi: f64) -> f64 {
    let diff = hi - lo;
    while x > hi {
        x -= diff;
    }
    while x < lo {
        x += diff;
    }
    x
}

/// Gymnasium's `bound`: Python's `min(max(x, lo), hi)` (which keeps the first argument on ties and NaN).
#[inline]
fn bound(x: f64, lo: f64, hi: f64) -> f64 {
    let y = if lo > x { lo } else { x };
    if hi < y { hi } else { y }
}

impl Acrobot {
    /// An acrobot hanging straight down; call [`Env::reset`] before stepping.
    pub fn new() -> Self {
        Acrobot {
            spec: EnvSpec {
                id: ID.to_string(),
                implementation: NATIVE_IMPLEMENTATION.to_string(),
                version: VERSION.to_string(),
                obs_names: names(&[
                    "cos_theta1",
                    "sin_theta1",
                    "cos_theta2",
                    "sin_theta2",
                    "theta1_dot",
                    "theta2_dot",
                ]),
                action: ActionSpace::Discrete {
                    n: 3,
                    names: names(&["torque_neg", "torque_zero", "torque_pos"]),
                },
                max_episode_steps: MAX_EPISODE_STEPS,
            },
            state: [0.0; 4],
            elapsed: 0,
        }
    }

    /// Writes gymnasium's `_get_ob`: cosines and sines of both angles, then both velocities, as float32.
    #[inline]
    fn write_obs(&self, obs: &mut [f64]) {
        let s = &self.state;
        let values = [s[0].cos(), s[0].sin(), s[1].cos(), s[1].sin(), s[2], s[3]];
        for (o, v) in obs.iter_mut().zip(values) {
            *o = (v as f32) as f64;
        }
    }
}

impl Default for Acrobot {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for Acrobot {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f64]) {
        let mut rng = rng_from_seed(seed);
        // Gymnasium casts the initial state to float32.
        for s in &mut self.state {
            *s = (uniform(&mut rng, -0.1, 0.1) as f32) as f64;
        }
        self.elapsed = 0;
        self.write_obs(obs);
    }

    fn step(&mut self, action: Action<'_>, obs: &mut [f64]) -> Step {
        let torque = match action {
            Action::Discrete(a) if a < 3 => AVAIL_TORQUE[a as usize],
            other => bad_action(&self.spec, other),
        };
        let mut ns = rk4(&self.state, torque);
        ns[0] = wrap(ns[0], -PI, PI);
        ns[1] = wrap(ns[1], -PI, PI);
        ns[2] = bound(ns[2], -MAX_VEL_1, MAX_VEL_1);
        ns[3] = bound(ns[3], -MAX_VEL_2, MAX_VEL_2);
        self.state = ns;
        let terminated = -ns[0].cos() - (ns[1] + ns[0]).cos() > 1.0;
        self.elapsed = self.elapsed.saturating_add(1);
        self.write_obs(obs);
        Step {
            reward: if terminated { 0.0 } else { -1.0 },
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
        Ok(())
    }
}

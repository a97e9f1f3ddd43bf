//! MountainCarContinuous-v0 as gymnasium 1.4.0 computes it, numpy 2 promotion rules included: the state is a
//! float64 array after `reset` but a float32 array after every step, and an in-bounds float32 force keeps the
//! force term in float32 (Python floats are "weak" scalars that take the numpy operand's type). Reward 100 on
//! reaching position 0.45, minus 0.1·action² every step; `TimeLimit` truncation at 999 steps.

use super::{
    Action, ActionSpace, Env, EnvError, EnvSpec, NATIVE_IMPLEMENTATION, Step, bad_action, check_state_len, names,
};
use crate::rng::{rng_from_seed, uniform};

/// The gymnasium id.
pub const ID: &str = "MountainCarContinuous-v0";

/// This environment's version (see [`super::NATIVE`]).
pub const VERSION: &str = "1.4.0-gprl1";

const MIN_ACTION: f32 = -1.0;
const MAX_ACTION: f32 = 1.0;
const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.45;
const GOAL_VELOCITY: f64 = 0.0;
const POWER: f64 = 0.0015;
const MAX_EPISODE_STEPS: u32 = 999;

/// The continuous mountain-car task (gymnasium `MountainCarContinuous-v0`).
pub struct MountainCarContinuous {
    /// The environment's identity and spaces.
    spec: EnvSpec,
    /// `(position, velocity)`, widened to f64.
    state: [f64; 2],
    /// Whether gymnasium's state array is float32 (after a step) rather than float64 (after a reset).
    state_is_f32: bool,
    /// Steps since the last reset (the `TimeLimit` wrapper's counter).
    elapsed: u32,
}

/// A scalar as the step sees it: its value and whether it is a numpy float32 (otherwise a numpy float64 or
/// a Python float, which behave alike here because the other operand is never a float32 of the other kind).
#[derive(Clone, Copy)]
struct Scalar {
    /// The value, exactly (a float32 value when `f32` is set).
    v: f64,
    /// True for a numpy float32.
    f32: bool,
}

impl Scalar {
    /// `self + rhs` where `rhs` is weak (a Python float) or of the same type: float32 arithmetic on float32.
    #[inline]
    fn add(self, rhs: f64) -> Scalar {
        if self.f32 {
            Scalar {
                v: (self.v as f32 + rhs as f32) as f64,
                f32: true,
            }
        } else {
            Scalar {
                v: self.v + rhs,
                f32: false,
            }
        }
    }

    /// `self > c` for a Python float `c` (numpy compares a float32 with `c` cast to float32).
    #[inline]
    fn gt(self, c: f64) -> bool {
        if self.f32 {
            (self.v as f32) > c as f32
        } else {
            self.v > c
        }
    }

    /// `self < c` for a Python float `c`.
    #[inline]
    fn lt(self, c: f64) -> bool {
        if self.f32 {
            (self.v as f32) < c as f32
        } else {
            self.v < c
        }
    }

    /// `self >= c` for a Python float `c`.
    #[inline]
    fn ge(self, c: f64) -> bool {
        if self.f32 {
            (self.v as f32) >= c as f32
        } else {
            self.v >= c
        }
    }

    /// `self == c` for a Python float `c`.
    #[inline]
    fn eq(self, c: f64) -> bool {
        if self.f32 {
            (self.v as f32) == c as f32
        } else {
            self.v == c
        }
    }

    /// A Python float (or int) constant.
    #[inline]
    fn py(v: f64) -> Scalar {
        Scalar { v, f32: false }
    }
}

impl MountainCarContinuous {
    /// A car at rest at the bottom; call [`Env::reset`] before stepping.
    pub fn new() -> Self {
        MountainCarContinuous {
            spec: EnvSpec {
                id: ID.to_string(),
                implementation: NATIVE_IMPLEMENTATION.to_string(),
                version: VERSION.to_string(),
                obs_names: names(&["position", "velocity"]),
                action: ActionSpace::Box {
                    low: vec![MIN_ACTION],
                    high: vec![MAX_ACTION],
                    names: names(&["force"]),
                },
                max_episode_steps: MAX_EPISODE_STEPS,
            },
            state: [-0.5, 0.0],
            state_is_f32: false,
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

impl Default for MountainCarContinuous {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for MountainCarContinuous {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f64]) {
        let mut rng = rng_from_seed(seed);
        self.state = [uniform(&mut rng, -0.6, -0.4), 0.0];
        self.state_is_f32 = false;
        self.elapsed = 0;
        self.write_obs(obs);
    }

    fn step(&mut self, action: Action<'_>, obs: &mut [f64]) -> Step {
        let a = match action {
            Action::Continuous(&[a]) => a,
            other => bad_action(&self.spec, other),
        };
        let mut position = Scalar {
            v: self.state[0],
            f32: self.state_is_f32,
        };
        let mut velocity = Scalar {
            v: self.state[1],
            f32: self.state_is_f32,
        };
        // `min(max(action[0], -1.0), 1.0)`: Python's min/max return the bound (a Python float) only when it
        // strictly wins, so an in-bounds action stays a float32 (NaN too).
        let force = if MIN_ACTION > a {
            Scalar::py(MIN_ACTION as f64)
        } else if MAX_ACTION < a {
            Scalar::py(MAX_ACTION as f64)
        } else {
            Scalar { v: a as f64, f32: true }
        };
        // `3 * position` takes the position's type; math.cos works in float64.
        let three_position = if position.f32 {
            (3.0f32 * position.v as f32) as f64
        } else {
            3.0 * position.v
        };
        let gravity_term = 0.0025 * three_position.cos();
        // `force * power - gravity_term`: float32 throughout for a float32 force.
        let delta = if force.f32 {
            ((force.v as f32) * (POWER as f32) - gravity_term as f32) as f64
        } else {
            force.v * POWER - gravity_term
        };
        // A float32 delta added to a float64 velocity is exact in float64; to a float32 one, float32 arithmetic.
        velocity = velocity.add(delta);
        if velocity.gt(MAX_SPEED) {
            velocity = Scalar::py(MAX_SPEED);
        }
        if velocity.lt(-MAX_SPEED) {
            velocity = Scalar::py(-MAX_SPEED);
        }
        position = position.add(velocity.v);
        if position.gt(MAX_POSITION) {
            position = Scalar::py(MAX_POSITION);
        }
        if position.lt(MIN_POSITION) {
            position = Scalar::py(MIN_POSITION);
        }
        if position.eq(MIN_POSITION) && velocity.lt(0.0) {
            velocity = Scalar::py(0.0);
        }
        let terminated = position.ge(GOAL_POSITION) && velocity.ge(GOAL_VELOCITY);
        // `math.pow(action[0], 2)` of the unclipped action: exact in float64 for a float32 value.
        let a = a as f64;
        let reward = (if terminated { 100.0 } else { 0.0 }) - a * a * 0.1;

        self.state = [(position.v as f32) as f64, (velocity.v as f32) as f64];
        self.state_is_f32 = true;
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

    /// Sets the state. Gymnasium's state is float64 only right after a reset, so `elapsed_steps == 0` takes
    /// `state` as float64 and any later step count rounds it to float32, as gymnasium's array would hold it.
    fn set_state(&mut self, state: &[f64], elapsed_steps: u32) -> Result<(), EnvError> {
        check_state_len(&self.spec, state, 2)?;
        self.state_is_f32 = elapsed_steps > 0;
        for (s, &v) in self.state.iter_mut().zip(state) {
            *s = if self.state_is_f32 { (v as f32) as f64 } else { v };
        }
        self.elapsed = elapsed_steps;
        Ok(())
    }
}

//! The per-generation simulation budget T(generation) of the UCB evaluation: piecewise constant, growing
//! as the population converges and score differences become subtle (paper §3; the values are the authors' published code's).

use serde::{Deserialize, Serialize};

/// One piece of the schedule: generations below `until` (and at or above the previous piece's `until`)
/// get `budget` UCB rounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleStep {
    /// First generation that no longer uses this piece (exclusive bound).
    pub until: u32,
    /// UCB rounds T per generation in this piece.
    pub budget: u32,
}

/// A piecewise-constant budget: `steps` in increasing `until` order, then `last` for every later
/// generation. Generation 0 is the initial population.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Schedule {
    /// The pieces, by increasing `until`.
    pub steps: Vec<ScheduleStep>,
    /// Budget for generations at or after the last piece's `until`.
    pub last: u32,
}

/// A schedule that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScheduleError {
    /// Two consecutive pieces are not in strictly increasing `until` order.
    #[error("schedule.steps[{index}].until = {until} must be greater than the previous piece's until = {previous}")]
    NotIncreasing {
        /// Index of the offending piece.
        index: usize,
        /// Its `until`.
        until: u32,
        /// The previous piece's `until`.
        previous: u32,
    },
}

impl Schedule {
    /// A schedule from `(until, budget)` pairs and the final budget.
    pub fn new(steps: &[(u32, u32)], last: u32) -> Schedule {
        Schedule {
            steps: steps
                .iter()
                .map(|&(until, budget)| ScheduleStep { until, budget })
                .collect(),
            last,
        }
    }

    /// Classic control (the authors' code): 5 below generation 50, 10 below 100, 20 below 190, then 50.
    pub fn classic_control() -> Schedule {
        Schedule::new(&[(50, 5), (100, 10), (190, 20)], 50)
    }

    /// MountainCarContinuous (the authors' code): 25 below 25, 50 below 50, 100 below 90, then 250.
    pub fn mountain_car_continuous() -> Schedule {
        Schedule::new(&[(25, 25), (50, 50), (90, 100)], 250)
    }

    /// MuJoCo/Box2D (the authors' code): 25 below 1000, 50 below 1500, 100 below 1950, then 250.
    pub fn mujoco_box2d() -> Schedule {
        Schedule::new(&[(1000, 25), (1500, 50), (1950, 100)], 250)
    }

    /// Checks that the pieces are in strictly increasing `until` order.
    pub fn validate(&self) -> Result<(), ScheduleError> {
        for (index, w) in self.steps.windows(2).enumerate() {
            if w[1].until <= w[0].until {
                return Err(ScheduleError::NotIncreasing {
                    index: index + 1,
                    until: w[1].until,
                    previous: w[0].until,
                });
            }
        }
        Ok(())
    }

    /// The budget T of `generation`.
    pub fn budget(&self, generation: u32) -> u32 {
        self.steps
            .iter()
            .find(|s| generation < s.until)
            .map_or(self.last, |s| s.budget)
    }

    /// Episodes the run spends in generations `0..=generations`, each costing `fresh + T·k` episodes
    /// (`fresh` = μ for generation 0, λ afterwards; `k` clamped to the population size).
    pub fn total_episodes(&self, generations: u32, mu: usize, lambda: usize, k: usize) -> u64 {
        (0..=generations)
            .map(|g| {
                let (fresh, pool) = if g == 0 { (mu, mu) } else { (lambda, mu + lambda) };
                fresh as u64 + u64::from(self.budget(g)) * k.min(pool) as u64
            })
            .sum()
    }
}

impl Default for Schedule {
    fn default() -> Schedule {
        Schedule::classic_control()
    }
}

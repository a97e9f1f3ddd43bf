//! One episode: a validated program driving an environment from a seed. An episode is a pure function of
//! (bytecode, environment, seed).

use crate::action::map_action;
use crate::bytecode::{Program, Vm};
use crate::envs::{Env, EnvSpec};

/// What an episode produced: the one result type of the embedded threads, local slots, remote workers and the
/// coordinator's evaluators.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeResult {
    /// Sum of rewards, undiscounted.
    pub episode_return: f64,
    /// Number of steps taken.
    pub steps: u64,
    /// Mean of |obs[i]| over the episode's observations after each step, for each requested index.
    pub descriptor: Vec<f64>,
}

/// The behaviour descriptor as an episode runs: for each requested observation index, the sum of `|obs[i]|`
/// over the observations after each step, added in step order, then divided by the number of steps (as f64).
/// The reset observation is not counted. [`run_episode`] uses it; the shared vectors
/// (`proto/testdata/action_vectors.json`) check it directly.
#[derive(Clone, Debug, PartialEq)]
pub struct DescriptorAccumulator<'a> {
    indices: &'a [usize],
    sums: Vec<f64>,
    steps: u64,
}

impl<'a> DescriptorAccumulator<'a> {
    /// An accumulator for `indices` (valid observation indices; repeats allowed), with nothing observed yet.
    pub fn new(indices: &'a [usize]) -> Self {
        DescriptorAccumulator {
            indices,
            sums: vec![0.0; indices.len()],
            steps: 0,
        }
    }

    /// Adds the observation after one step.
    #[inline]
    pub fn observe(&mut self, obs: &[f64]) {
        for (s, &i) in self.sums.iter_mut().zip(self.indices) {
            *s += obs[i].abs();
        }
        self.steps += 1;
    }

    /// The descriptor: each sum divided by the number of observations (NaN for each index if there were none).
    pub fn finish(self) -> Vec<f64> {
        let steps = self.steps as f64;
        self.sums.into_iter().map(|s| s / steps).collect()
    }
}

/// Checks that `program` fits the environment `spec`: input count, output count and action kind.
pub fn check_fits(program: &Program, spec: &EnvSpec) -> Result<(), crate::bytecode::BytecodeError> {
    crate::bytecode::validate::check_env_fit(program, spec)
}

/// Runs one episode of `env` from `seed` under the policy in `vm` (built from a program that passed
/// [`check_fits`] for this environment). `descriptor_indices` must be valid observation indices.
pub fn run_episode(vm: &mut Vm, env: &mut dyn Env, seed: u64, descriptor_indices: &[usize]) -> EpisodeResult {
    let mut obs = vec![0.0; env.spec().obs_dim()];
    let mut outputs = vec![0.0; vm.n_outputs()];
    // The bounds alone, copied once: the spec cannot stay borrowed while the environment steps, and copying
    // the names too would allocate for every episode.
    let space = env.spec().action.bounds_only();
    let mut scratch = Vec::with_capacity(space.len());
    let mut descriptor = DescriptorAccumulator::new(descriptor_indices);
    env.reset(seed, &mut obs);
    let mut total = 0.0;
    let mut steps = 0u64;
    loop {
        vm.eval(&obs, &mut outputs);
        let action = map_action(vm.action_kind(), &outputs, &space, &mut scratch);
        let step = env.step(action, &mut obs);
        total += step.reward;
        steps += 1;
        descriptor.observe(&obs);
        // The time limit bounds every loop: each env truncates at spec.max_episode_steps.
        if step.terminated || step.truncated {
            break;
        }
    }
    EpisodeResult {
        episode_return: total,
        steps,
        descriptor: descriptor.finish(),
    }
}

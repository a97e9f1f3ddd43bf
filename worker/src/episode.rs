//! One episode: a validated program driving an environment from a seed. An episode is a pure function of
//! (bytecode, environment, seed).

use crate::action::map_action;
use crate::bytecode::{Program, Vm};
use crate::envs::{Env, EnvSpec};

/// What an episode produced.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeOutcome {
    /// Sum of rewards, undiscounted.
    pub episode_return: f64,
    /// Number of steps taken.
    pub steps: u64,
    /// Mean of |obs[i]| over the episode's observations after each step, for each requested index.
    pub descriptor: Vec<f64>,
}

/// Checks that `program` fits the environment `spec`: input count, output count and action kind.
pub fn check_fits(program: &Program, spec: &EnvSpec) -> Result<(), crate::bytecode::BytecodeError> {
    crate::bytecode::validate::check_env_fit(program, spec)
}

/// Runs one episode of `env` from `seed` under the policy in `vm` (built from a program that passed
/// [`check_fits`] for this environment). `descriptor_indices` must be valid observation indices.
pub fn run_episode(vm: &mut Vm, env: &mut dyn Env, seed: u64, descriptor_indices: &[usize]) -> EpisodeOutcome {
    let spec = env.spec().clone();
    let mut obs = vec![0.0; spec.obs_dim()];
    let mut outputs = vec![0.0; vm.n_outputs()];
    let mut scratch = Vec::with_capacity(spec.action.len());
    let mut sums = vec![0.0; descriptor_indices.len()];
    env.reset(seed, &mut obs);
    let mut total = 0.0;
    let mut steps = 0u64;
    loop {
        vm.eval(&obs, &mut outputs);
        let action = map_action(vm.action_kind(), &outputs, &spec.action, &mut scratch);
        let step = env.step(action, &mut obs);
        total += step.reward;
        steps += 1;
        for (s, &i) in sums.iter_mut().zip(descriptor_indices) {
            *s += obs[i].abs();
        }
        // The time limit bounds every loop: each env truncates at spec.max_episode_steps.
        if step.terminated || step.truncated {
            break;
        }
    }
    EpisodeOutcome {
        episode_return: total,
        steps,
        descriptor: sums.into_iter().map(|s| s / steps as f64).collect(),
    }
}

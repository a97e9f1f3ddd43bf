//! Environments for testing and benchmarking the distributed machinery, served only when a worker is started
//! with `--test-envs` (implementation `gprl-test`): `gprl-test/Instant-v0` costs nothing, so a benchmark
//! measures dispatch alone; `gprl-test/Sleep10ms-v0` takes a fixed 10 ms per episode, so a benchmark can
//! compare achieved with ideal throughput; `gprl-test/HeavyTail-v0` takes a heavy-tailed time; and
//! `gprl-test/NaN-v0` returns rewards that are not numbers for some actions (as a simulation that blows up
//! does), so a test can watch the coordinator treat such policies as invalid ([`nan_reward`]).
//!
//! All are one-step episodes whose return is a pure function of the seed (`unit_f64` of the seed's stream) and,
//! for `NaN-v0`, of the action, so a test can check every result exactly. A worker can also be made flaky ([`Flaky`]): its first few
//! test-environment episodes panic in `reset`, which the job runner's panic policy turns into retryable
//! failures, so a test can watch the coordinator retry them elsewhere.
//!
//! None of this is on the production job path: [`add_to`] adds these environments to a [`Catalog`] as extra
//! rows (the flakiness lives inside their instances), and a catalog without them never looks at them. The sleeping one sleeps to a deadline ([`sleep_until`]), so an
//! episode lasts its 10 ms and little more, however late the OS wakes sleeping threads.

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use std::sync::Arc;

use crate::envs::{Action, ActionSpace, Env, EnvError, EnvSpec, Step};
use crate::rng::{rng_from_seed, unit_f64};
use crate::runner::Catalog;

/// The implementation name of the test environments.
pub const TEST_IMPLEMENTATION: &str = "gprl-test";
/// The version of the test environments.
pub const TEST_VERSION: &str = "1";
/// Id of the environment whose episodes cost nothing.
pub const INSTANT_ID: &str = "gprl-test/Instant-v0";
/// Id of the environment whose episodes take 10 ms.
pub const SLEEP_ID: &str = "gprl-test/Sleep10ms-v0";
/// Id of the environment whose episodes take a heavy-tailed time that is a pure function of the seed: 40%
/// uniform in 2–20 ms, the rest 100 ms (shaped like early falls and full-length episodes).
pub const HEAVY_TAIL_ID: &str = "gprl-test/HeavyTail-v0";
/// Id of the instant environment whose reward for action 1 ("right") is NaN, ±inf or 1e308 for some seeds
/// ([`nan_reward`]).
pub const NAN_ID: &str = "gprl-test/NaN-v0";
/// The ids of all test environments.
pub const TEST_IDS: [&str; 4] = [INSTANT_ID, SLEEP_ID, HEAVY_TAIL_ID, NAN_ID];

/// How long an episode of test environment `id` with `seed` lasts (`None` for an id that is not one).
pub fn episode_duration(id: &str, seed: u64) -> Option<Duration> {
    durations(id).map(|duration| duration(seed))
}

/// The duration of each episode of test environment `id`, by seed.
fn durations(id: &str) -> Option<fn(u64) -> Duration> {
    match id {
        INSTANT_ID | NAN_ID => Some(|_| Duration::ZERO),
        SLEEP_ID => Some(|_| Duration::from_millis(10)),
        HEAVY_TAIL_ID => Some(heavy_tail),
        _ => None,
    }
}

/// The heavy-tailed duration of the episode with `seed`, from a stream of its own (the return's stream is
/// the seed's, so duration and return are independent).
fn heavy_tail(seed: u64) -> Duration {
    let mut rng = rng_from_seed(seed ^ 0x6865_6176_795f_7461);
    if unit_f64(&mut rng) < 0.4 {
        Duration::from_micros(2_000 + (unit_f64(&mut rng) * 18_000.0) as u64)
    } else {
        Duration::from_millis(100)
    }
}

/// The return every test-environment episode with `seed` yields (for `NaN-v0`: with action 0).
pub fn expected_return(seed: u64) -> f64 {
    unit_f64(&mut rng_from_seed(seed))
}

/// The reward of `NaN-v0` for `action` when the episode's value (its observation, [`expected_return`]) is `x`:
/// `x` for action 0; for action 1, NaN below 0.1, +inf below 0.2, −inf below 0.3, 1e308 (finite, but beyond any
/// reward scale) below 0.5, and `2x` from 0.5 on. So the policy "right when x ≥ 0.5" is valid and best (mean
/// 0.875), and a policy that goes right below 0.5 is invalid as soon as one of its seeds lands there.
pub fn nan_reward(x: f64, action: Action<'_>) -> f64 {
    match action {
        Action::Discrete(1) => match x {
            x if x < 0.1 => f64::NAN,
            x if x < 0.2 => f64::INFINITY,
            x if x < 0.3 => f64::NEG_INFINITY,
            x if x < 0.5 => 1e308,
            x => 2.0 * x,
        },
        _ => x,
    }
}

/// The reward of the other test environments: the episode's value, whatever the action.
fn value_reward(x: f64, _action: Action<'_>) -> f64 {
    x
}

/// A one-step environment that optionally sleeps in its step.
pub struct OneStep {
    /// Its identity and spaces.
    spec: EnvSpec,
    /// How long an episode with a given seed lasts (chosen once, from the id).
    duration: fn(u64) -> Duration,
    /// The reward of the step, from the episode's value and the action (chosen once, from the id).
    reward: fn(f64, Action<'_>) -> f64,
    /// The current episode's duration (set by `reset` from the seed).
    sleep: Duration,
    /// The current episode's value: its observation and reward.
    value: f64,
    /// How late the OS has been waking this thread lately (see [`sleep_until`]).
    lateness: Duration,
}

impl OneStep {
    fn new(id: &str) -> OneStep {
        OneStep {
            spec: EnvSpec {
                id: id.to_string(),
                implementation: TEST_IMPLEMENTATION.to_string(),
                version: TEST_VERSION.to_string(),
                obs_names: vec!["x".to_string()],
                action: ActionSpace::Discrete {
                    n: 2,
                    names: vec!["left".to_string(), "right".to_string()],
                },
                max_episode_steps: 1,
            },
            duration: durations(id).unwrap_or(|_| Duration::ZERO),
            reward: if id == NAN_ID { nan_reward } else { value_reward },
            sleep: Duration::ZERO,
            value: 0.0,
            lateness: INITIAL_LATENESS,
        }
    }
}

/// The first guess of how late a sleeping thread wakes (Linux's default timer slack is 50 µs).
const INITIAL_LATENESS: Duration = Duration::from_micros(100);
/// Most of a sleep given up to waking early, so a bad estimate cannot turn the sleep into a spin.
const MAX_LATENESS: Duration = Duration::from_millis(1);

/// Below this much time left, [`sleep_until`] yields instead of sleeping (a sleep would overshoot more).
const SPIN_BELOW: Duration = Duration::from_micros(30);

/// Sleeps until `deadline` and returns no earlier. `lateness` is a running estimate of how late the OS wakes
/// this thread: the sleep asks to wake about that much before the deadline, so the episode ends close to its
/// deadline instead of one timer slack plus one scheduling delay after it. What is left after an early wake
/// is slept again, or yielded away when it is tiny: hundreds of slot threads spinning at once would starve
/// the threads that move the jobs. The estimate is kept per environment instance (one per slot thread) and
/// updated after every sleep.
pub fn sleep_until(deadline: Instant, lateness: &mut Duration) {
    loop {
        let now = Instant::now();
        if now >= deadline {
            return;
        }
        let left = deadline - now;
        if left <= SPIN_BELOW {
            std::thread::yield_now();
            continue;
        }
        // Aim a little short of the estimate: waking just after the deadline beats a second sleep.
        let asked = left.saturating_sub(*lateness * 3 / 4).max(SPIN_BELOW);
        let start = Instant::now();
        std::thread::sleep(asked);
        let late = start.elapsed().saturating_sub(asked);
        // An exponential average over about eight sleeps follows a machine's load without jitter.
        *lateness = ((*lateness * 7 + late) / 8).min(MAX_LATENESS);
    }
}

impl Env for OneStep {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f64]) {
        self.sleep = (self.duration)(seed);
        self.value = expected_return(seed);
        obs[0] = self.value;
    }

    fn step(&mut self, action: Action<'_>, obs: &mut [f64]) -> Step {
        if !self.sleep.is_zero() {
            sleep_until(Instant::now() + self.sleep, &mut self.lateness);
        }
        obs[0] = self.value;
        Step {
            reward: (self.reward)(self.value, action),
            terminated: true,
            truncated: false,
        }
    }

    fn state(&self) -> Vec<f64> {
        vec![self.value]
    }

    fn set_state(&mut self, state: &[f64], _elapsed_steps: u32) -> Result<(), EnvError> {
        match state {
            [v] => {
                self.value = *v;
                Ok(())
            }
            _ => Err(EnvError::StateLength {
                id: self.spec.id.clone(),
                got: state.len(),
                expected: 1,
            }),
        }
    }
}

/// How many test-environment episodes a flaky worker still fails on purpose (shared by its slots).
#[derive(Debug, Default)]
pub struct Flaky {
    left: AtomicU32,
}

impl Flaky {
    /// Fails the next `n` episodes asked about.
    pub fn new(n: u32) -> Flaky {
        Flaky {
            left: AtomicU32::new(n),
        }
    }

    /// True, using up one failure, while failures are left.
    pub fn take(&self) -> bool {
        self.left
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| n.checked_sub(1))
            .is_ok()
    }

    /// Failures left.
    pub fn left(&self) -> u32 {
        self.left.load(Ordering::SeqCst)
    }
}

/// Makes a test environment by id, if it is one.
pub fn make(id: &str) -> Option<Box<dyn Env>> {
    match id {
        INSTANT_ID | SLEEP_ID | HEAVY_TAIL_ID | NAN_ID => Some(Box::new(OneStep::new(id))),
        _ => None,
    }
}

/// The specs of all test environments.
pub fn specs() -> Vec<EnvSpec> {
    TEST_IDS
        .iter()
        .filter_map(|id| make(id).map(|e| e.spec().clone()))
        .collect()
}

/// The catalog a process serves: the native environments, plus the test ones (with `flaky_episodes` failures)
/// when `test_envs` is set (workers started with `--test-envs`).
pub fn catalog(test_envs: bool, flaky_episodes: u32) -> Catalog {
    if test_envs {
        add_to(Catalog::native(), flaky_episodes)
    } else {
        Catalog::native()
    }
}

/// `catalog` with the test environments added; their first `flaky_episodes` episodes (counted over both, and
/// over every thread using the catalog) fail on purpose.
pub fn add_to(mut catalog: Catalog, flaky_episodes: u32) -> Catalog {
    let flaky = Arc::new(Flaky::new(flaky_episodes));
    for id in TEST_IDS {
        let flaky = Arc::clone(&flaky);
        catalog = catalog.with(Arc::new(move || {
            let inner = make(id).expect("every listed id is makeable");
            Box::new(FlakyEnv {
                inner,
                flaky: Arc::clone(&flaky),
            }) as Box<dyn Env>
        }));
    }
    catalog
}

/// A test environment whose `reset` panics while its [`Flaky`] budget lasts (a simulator that crashes).
struct FlakyEnv {
    /// The environment that runs once the budget is used up.
    inner: Box<dyn Env>,
    /// The budget, shared by every instance of the catalog.
    flaky: Arc<Flaky>,
}

impl Env for FlakyEnv {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }

    fn reset(&mut self, seed: u64, obs: &mut [f64]) {
        if self.flaky.take() {
            panic!(
                "{} failed on purpose (a worker started with --flaky-test-episodes; {} more to fail)",
                self.inner.spec().id,
                self.flaky.left()
            );
        }
        self.inner.reset(seed, obs);
    }

    fn step(&mut self, action: Action<'_>, obs: &mut [f64]) -> Step {
        self.inner.step(action, obs)
    }

    fn state(&self) -> Vec<f64> {
        self.inner.state()
    }

    fn set_state(&mut self, state: &[f64], elapsed_steps: u32) -> Result<(), EnvError> {
        self.inner.set_state(state, elapsed_steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_step_episodes_return_the_seed_value() {
        let mut env = make(INSTANT_ID).expect("instant env exists");
        let mut obs = [0.0];
        env.reset(42, &mut obs);
        let step = env.step(Action::Discrete(0), &mut obs);
        assert_eq!(step.reward, expected_return(42));
        assert!(step.terminated);
        assert_ne!(expected_return(42), expected_return(43));
        assert!(make("gprl-test/Nope-v0").is_none());
        assert_eq!(specs().len(), 4);
    }

    #[test]
    fn the_nan_environment_returns_non_numbers_for_action_1_below_one_half() {
        let mut env = make(NAN_ID).expect("NaN env exists");
        let mut obs = [0.0];
        let step = |env: &mut Box<dyn Env>, seed: u64, action: u32| {
            let mut obs = [0.0];
            env.reset(seed, &mut obs);
            (obs[0], env.step(Action::Discrete(action), &mut obs).reward)
        };
        let mut seen = [false; 5];
        for seed in 0..200 {
            let (x, left) = step(&mut env, seed, 0);
            assert_eq!((x, left), (expected_return(seed), expected_return(seed)));
            let (_, right) = step(&mut env, seed, 1);
            let band = match x {
                x if x < 0.1 => right.is_nan().then_some(0),
                x if x < 0.2 => (right == f64::INFINITY).then_some(1),
                x if x < 0.3 => (right == f64::NEG_INFINITY).then_some(2),
                x if x < 0.5 => (right == 1e308).then_some(3),
                x => (right == 2.0 * x).then_some(4),
            };
            seen[band.unwrap_or_else(|| panic!("seed {seed}: x = {x}, right = {right}"))] = true;
            // A pure function of (seed, action): the same again.
            assert_eq!(step(&mut env, seed, 1).1.to_bits(), right.to_bits());
        }
        assert_eq!(seen, [true; 5], "200 seeds reach every band");
        env.reset(0, &mut obs);
        assert!(env.step(Action::Discrete(0), &mut obs).terminated);
    }

    #[test]
    fn sleep_until_never_returns_before_its_deadline() {
        // A wildly wrong estimate (waking 1 ms early) must still not end a sleep early.
        let mut lateness = MAX_LATENESS;
        for _ in 0..20 {
            let deadline = Instant::now() + Duration::from_millis(2);
            sleep_until(deadline, &mut lateness);
            assert!(Instant::now() >= deadline);
            assert!(lateness <= MAX_LATENESS);
        }
        let mut env = make(SLEEP_ID).expect("sleep env exists");
        let mut obs = [0.0];
        env.reset(1, &mut obs);
        let t0 = Instant::now();
        env.step(Action::Discrete(0), &mut obs);
        assert!(t0.elapsed() >= Duration::from_millis(10));
    }

    #[test]
    fn heavy_tailed_durations_are_a_pure_function_of_the_seed() {
        let durations: Vec<Duration> = (0..10_000)
            .map(|s| episode_duration(HEAVY_TAIL_ID, s).unwrap())
            .collect();
        assert_eq!(durations, (0..10_000).map(heavy_tail).collect::<Vec<_>>());
        let short = durations.iter().filter(|d| **d < Duration::from_millis(100)).count();
        assert!((3_800..4_200).contains(&short), "{short} short episodes of 10 000");
        assert!(
            durations
                .iter()
                .all(|d| *d >= Duration::from_millis(2) && *d <= Duration::from_millis(100))
        );
        assert!(
            durations
                .iter()
                .filter(|d| **d < Duration::from_millis(100))
                .all(|d| *d < Duration::from_millis(20))
        );
        let mut env = make(HEAVY_TAIL_ID).expect("heavy-tailed env exists");
        let mut obs = [0.0];
        let seed = (0..).find(|&s| heavy_tail(s) < Duration::from_millis(20)).unwrap();
        env.reset(seed, &mut obs);
        let t0 = Instant::now();
        let step = env.step(Action::Discrete(0), &mut obs);
        assert!(t0.elapsed() >= heavy_tail(seed));
        assert_eq!(step.reward, expected_return(seed));
    }

    #[test]
    fn a_flaky_budget_is_used_up_exactly() {
        let flaky = Flaky::new(2);
        assert_eq!((flaky.take(), flaky.take(), flaky.take()), (true, true, false));
        assert_eq!(flaky.left(), 0);
        assert!(!Flaky::default().take());
    }
}

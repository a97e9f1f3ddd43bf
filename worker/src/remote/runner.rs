//! Running episode jobs on a worker: which environments this process can make ([`Catalog`]), the programs it
//! was sent, each decoded and validated once per hash ([`ProgramStore`]), and a per-thread [`JobRunner`] that
//! keeps one environment instance per key and turns every failure into a typed [`JobFailure`].
//!
//! The coordinator's in-process workers use the same runner, so local and remote episodes are computed by the
//! same code and give bit-identical results.

use std::collections::{HashMap, VecDeque};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, OnceLock, RwLock};

use crate::bytecode::validate::program_hash;
use crate::bytecode::{Limits, Program, Vm};
use crate::envs::{self, Env, EnvSpec, NATIVE_IMPLEMENTATION};
use crate::episode::{EpisodeOutcome, check_fits, run_episode};

use super::key::EnvKey;
use super::test_envs;

/// What kind of failure a job had; its wire name is [`FailureKind::as_str`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FailureKind {
    /// The program is invalid or does not fit the environment.
    Bytecode,
    /// The environment is not available here or failed.
    Env,
    /// The worker no longer holds the program; the coordinator should send it again.
    MissingProgram,
    /// The job itself is inconsistent (e.g. a descriptor index outside the observation).
    Malformed,
    /// Anything else (a panic caught in the simulator).
    Internal,
}

impl FailureKind {
    /// The machine-readable name used in `JobError.kind`.
    pub fn as_str(self) -> &'static str {
        match self {
            FailureKind::Bytecode => "bytecode",
            FailureKind::Env => "env",
            FailureKind::MissingProgram => "missing_program",
            FailureKind::Malformed => "malformed",
            FailureKind::Internal => "internal",
        }
    }

    /// The kind for a wire name; unknown names count as [`FailureKind::Internal`].
    pub fn parse(s: &str) -> FailureKind {
        match s {
            "bytecode" => FailureKind::Bytecode,
            "env" => FailureKind::Env,
            "missing_program" => FailureKind::MissingProgram,
            "malformed" => FailureKind::Malformed,
            _ => FailureKind::Internal,
        }
    }
}

/// Why a job failed.
#[derive(Clone, Debug, PartialEq)]
pub struct JobFailure {
    /// The kind of failure.
    pub kind: FailureKind,
    /// A human-readable explanation naming what was wrong.
    pub message: String,
    /// True when running the job again elsewhere may succeed.
    pub retryable: bool,
}

impl JobFailure {
    fn new(kind: FailureKind, message: impl Into<String>, retryable: bool) -> JobFailure {
        JobFailure {
            kind,
            message: message.into(),
            retryable,
        }
    }
}

/// The environments a process can make: the native ones, plus the test ones when enabled.
#[derive(Clone, Debug)]
pub struct Catalog {
    native: Vec<EnvSpec>,
    test_envs: bool,
    flaky: Arc<test_envs::Flaky>,
}

impl Catalog {
    /// The native environments, and the `gprl-test` ones if `test_envs`.
    pub fn new(test_envs: bool) -> Catalog {
        Catalog {
            native: envs::native_specs(),
            test_envs,
            flaky: Arc::new(test_envs::Flaky::default()),
        }
    }

    /// The same catalog, failing its first `n` test-environment episodes with a retryable error (a flaky
    /// worker, for tests of the coordinator's retries).
    pub fn with_flaky_test_episodes(mut self, n: u32) -> Catalog {
        self.flaky = Arc::new(test_envs::Flaky::new(n));
        self
    }

    /// The failure a flaky catalog gives instead of running an episode of `key`, while it has some left.
    fn flaky_failure(&self, key: &EnvKey) -> Option<JobFailure> {
        (self.test_envs && key.implementation == test_envs::TEST_IMPLEMENTATION && self.flaky.take()).then(|| {
            JobFailure::new(
                FailureKind::Env,
                format!(
                    "{key} failed on purpose (a worker started with --flaky-test-episodes; {} more to fail)",
                    self.flaky.left()
                ),
                true,
            )
        })
    }

    /// Every spec this process can run (what a worker registers).
    pub fn specs(&self) -> Vec<EnvSpec> {
        let mut all = self.native.clone();
        if self.test_envs {
            all.extend(test_envs::specs());
        }
        all
    }

    /// Makes an environment instance for `key`, which must match one of [`Catalog::specs`] exactly.
    pub fn make(&self, key: &EnvKey) -> Result<Box<dyn Env>, JobFailure> {
        let unavailable = || {
            JobFailure::new(
                FailureKind::Env,
                format!("environment {key} is not available on this worker"),
                true,
            )
        };
        let env: Box<dyn Env> = if key.implementation == NATIVE_IMPLEMENTATION {
            envs::make(&key.id).map_err(|_| unavailable())?
        } else if self.test_envs && key.implementation == test_envs::TEST_IMPLEMENTATION {
            test_envs::make(&key.id).ok_or_else(unavailable)?
        } else {
            return Err(unavailable());
        };
        if EnvKey::of(env.spec()) != *key {
            return Err(unavailable());
        }
        Ok(env)
    }
}

/// A program as received: its bytes and, once a job needs it, its decoded and validated form.
#[derive(Debug)]
pub struct StoredProgram {
    hash: String,
    bytes: Vec<u8>,
    decoded: OnceLock<Result<Program, String>>,
    fit: OnceLock<(EnvKey, Result<(), String>)>,
}

impl StoredProgram {
    fn new(hash: String, bytes: Vec<u8>) -> StoredProgram {
        StoredProgram {
            hash,
            bytes,
            decoded: OnceLock::new(),
            fit: OnceLock::new(),
        }
    }

    /// The hash the program was stored under.
    pub fn hash(&self) -> &str {
        &self.hash
    }

    /// The decoded program, validated once (also checking that the bytes match the hash they came under).
    fn program(&self) -> Result<&Program, JobFailure> {
        self.decoded
            .get_or_init(|| {
                let actual = program_hash(&self.bytes);
                if actual != self.hash {
                    return Err(format!(
                        "bytecode does not match its hash (sent as {}, is {actual})",
                        self.hash
                    ));
                }
                Program::decode(&self.bytes, &Limits::default()).map_err(|e| e.to_string())
            })
            .as_ref()
            .map_err(|m| JobFailure::new(FailureKind::Bytecode, format!("invalid bytecode: {m}"), false))
    }

    /// Checks that the program fits `spec`, caching the answer for the first environment asked about.
    fn check_fit(&self, program: &Program, spec: &EnvSpec) -> Result<(), JobFailure> {
        let key = EnvKey::of(spec);
        let compute = || check_fits(program, spec).map_err(|e| e.to_string());
        let (cached_key, cached) = self.fit.get_or_init(|| (key.clone(), compute()));
        let result = if *cached_key == key { cached.clone() } else { compute() };
        result.map_err(|m| JobFailure::new(FailureKind::Bytecode, format!("program does not fit {key}: {m}"), false))
    }
}

/// Programs by hash, shared by all slots of a worker. Bounded: the oldest programs are forgotten first (a job
/// for a forgotten one fails with [`FailureKind::MissingProgram`] and the coordinator sends it again).
#[derive(Debug)]
pub struct ProgramStore {
    inner: RwLock<StoreInner>,
    capacity: usize,
}

#[derive(Debug, Default)]
struct StoreInner {
    map: HashMap<String, Arc<StoredProgram>>,
    order: VecDeque<String>,
}

impl ProgramStore {
    /// A store that keeps at most `capacity` programs (at least one).
    pub fn new(capacity: usize) -> ProgramStore {
        ProgramStore {
            inner: RwLock::new(StoreInner::default()),
            capacity: capacity.max(1),
        }
    }

    /// Stores `bytes` under `hash` (replacing nothing if already present) and returns the entry.
    pub fn insert(&self, hash: String, bytes: Vec<u8>) -> Arc<StoredProgram> {
        let mut inner = self.inner.write().unwrap_or_else(|e| e.into_inner());
        if let Some(found) = inner.map.get(&hash) {
            return Arc::clone(found);
        }
        while inner.map.len() >= self.capacity {
            match inner.order.pop_front() {
                Some(old) => {
                    inner.map.remove(&old);
                }
                None => break,
            }
        }
        let entry = Arc::new(StoredProgram::new(hash.clone(), bytes));
        inner.order.push_back(hash.clone());
        inner.map.insert(hash, Arc::clone(&entry));
        entry
    }

    /// The program stored under `hash`, if still held.
    pub fn get(&self, hash: &str) -> Option<Arc<StoredProgram>> {
        self.inner
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .map
            .get(hash)
            .cloned()
    }

    /// Number of programs held.
    pub fn len(&self) -> usize {
        self.inner.read().unwrap_or_else(|e| e.into_inner()).map.len()
    }

    /// True when no program is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Runs jobs on one thread, keeping one environment instance per key.
pub struct JobRunner {
    catalog: Arc<Catalog>,
    envs: HashMap<EnvKey, Box<dyn Env>>,
    descriptor: Vec<usize>,
}

impl JobRunner {
    /// A runner making its environments from `catalog`.
    pub fn new(catalog: Arc<Catalog>) -> JobRunner {
        JobRunner {
            catalog,
            envs: HashMap::new(),
            descriptor: Vec::new(),
        }
    }

    /// Runs one episode of `program` in `env` from `seed`; never panics (a panic in the simulator becomes an
    /// internal, retryable failure and the environment instance is rebuilt).
    pub fn run(
        &mut self,
        program: &StoredProgram,
        env: &EnvKey,
        seed: u64,
        descriptor_indices: &[u32],
    ) -> Result<EpisodeOutcome, JobFailure> {
        let decoded = program.program()?;
        if let Some(failure) = self.catalog.flaky_failure(env) {
            return Err(failure);
        }
        if !self.envs.contains_key(env) {
            let made = self.catalog.make(env)?;
            self.envs.insert(env.clone(), made);
        }
        let instance = self
            .envs
            .get_mut(env)
            .ok_or_else(|| JobFailure::new(FailureKind::Internal, "environment instance vanished", true))?;
        let spec = instance.spec().clone();
        program.check_fit(decoded, &spec)?;
        self.descriptor.clear();
        for &i in descriptor_indices {
            if i as usize >= spec.obs_dim() {
                return Err(JobFailure::new(
                    FailureKind::Malformed,
                    format!(
                        "descriptor index {i} is outside the {} observation dimensions of {}",
                        spec.obs_dim(),
                        spec.id
                    ),
                    false,
                ));
            }
            self.descriptor.push(i as usize);
        }
        let mut vm = Vm::new(decoded);
        let descriptor = &self.descriptor;
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            run_episode(&mut vm, &mut **instance, seed, descriptor)
        }));
        outcome.map_err(|panic| {
            self.envs.remove(env);
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            JobFailure::new(FailureKind::Internal, format!("the simulator panicked: {what}"), true)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn store_forgets_oldest_beyond_capacity() {
        let store = ProgramStore::new(2);
        store.insert("a".into(), vec![1]);
        store.insert("b".into(), vec![2]);
        store.insert("c".into(), vec![3]);
        assert!(store.get("a").is_none());
        assert!(store.get("b").is_some() && store.get("c").is_some());
        assert_eq!(store.len(), 2);
    }

    #[test]
    fn bytes_that_do_not_match_their_hash_are_rejected() {
        let stored = StoredProgram::new("00".repeat(32), b"GPBC".to_vec());
        let err = stored.program().expect_err("hash mismatch must fail");
        assert_eq!(err.kind, FailureKind::Bytecode);
        assert!(err.message.contains("does not match its hash"), "{}", err.message);
        assert!(!err.retryable);
    }

    #[test]
    fn unknown_environments_are_reported_as_env_failures() {
        let catalog = Catalog::new(false);
        let key = EnvKey {
            id: test_envs::INSTANT_ID.into(),
            implementation: test_envs::TEST_IMPLEMENTATION.into(),
            version: test_envs::TEST_VERSION.into(),
        };
        let err = catalog.make(&key).err().expect("test envs are off");
        assert_eq!(err.kind, FailureKind::Env);
        assert!(Catalog::new(true).make(&key).is_ok());
        assert_eq!(
            FailureKind::parse(FailureKind::MissingProgram.as_str()),
            FailureKind::MissingProgram
        );
    }

    #[test]
    fn a_flaky_catalog_fails_its_first_test_episodes_retryably_then_runs_them() {
        let mut runner = JobRunner::new(Arc::new(Catalog::new(true).with_flaky_test_episodes(2)));
        let bytes = Program {
            n_inputs: 1,
            n_regs: 1,
            action: crate::bytecode::ActionKind::Discrete2,
            outputs: vec![0],
            code: vec![crate::bytecode::Instr::LoadInput { dst: 0, input: 0 }],
        }
        .encode();
        let program = StoredProgram::new(program_hash(&bytes), bytes);
        let key = EnvKey {
            id: test_envs::INSTANT_ID.into(),
            implementation: test_envs::TEST_IMPLEMENTATION.into(),
            version: test_envs::TEST_VERSION.into(),
        };
        for left in [1, 0] {
            let err = runner.run(&program, &key, 5, &[]).expect_err("flaky");
            assert_eq!((err.kind, err.retryable), (FailureKind::Env, true));
            assert!(err.message.contains(&format!("{left} more to fail")), "{}", err.message);
        }
        let outcome = runner.run(&program, &key, 5, &[]).expect("the budget is used up");
        assert_eq!(outcome.episode_return, test_envs::expected_return(5));
    }
}

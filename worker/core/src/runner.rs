//! The one job runner. Every place that simulates an episode — the coordinator's embedded threads, its local
//! slots and a remote worker's slots — goes through [`JobRunner::run`], so a job gives the same result, and
//! fails the same way, wherever it runs.
//!
//! - [`Catalog`]: the environments a process can make, as a table of rows (the native registry, plus any rows a
//!   caller adds, such as [`crate::test_envs`]); a job names its environment by [`EnvKey`].
//! - [`PolicyCode`]: a program as it travels (bytes and content hash), decoded and validated once however many
//!   threads run it.
//! - [`ProgramStore`]: a worker's bounded store of the programs it was sent, by hash.
//! - [`JobRunner`]: one per thread, with that thread's environment instances and VMs; its panic policy turns a
//!   panicking simulator into a retryable [`FailureKind::Internal`] failure and rebuilds the instance.

use std::collections::{HashMap, VecDeque};
use std::fmt;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, OnceLock, RwLock};

use crate::bytecode::validate::program_hash;
use crate::bytecode::{Limits, Program, Vm};
use crate::envs::{self, Env, EnvSpec, NATIVE_IMPLEMENTATION};
use crate::episode::{EpisodeResult, check_fits, run_episode};
use crate::key::EnvKey;

/// What kind of failure a job had. The wire carries it as the proto enum `JobErrorKind`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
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
    /// A short name for logs and messages (`bytecode`, `env`, `missing_program`, `malformed`, `internal`).
    pub fn as_str(self) -> &'static str {
        match self {
            FailureKind::Bytecode => "bytecode",
            FailureKind::Env => "env",
            FailureKind::MissingProgram => "missing_program",
            FailureKind::Malformed => "malformed",
            FailureKind::Internal => "internal",
        }
    }
}

impl fmt::Display for FailureKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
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
    /// A failure of `kind`.
    pub fn new(kind: FailureKind, message: impl Into<String>, retryable: bool) -> JobFailure {
        JobFailure {
            kind,
            message: message.into(),
            retryable,
        }
    }
}

/// Makes an environment instance of one catalog row.
pub type MakeEnv = Arc<dyn Fn() -> Box<dyn Env> + Send + Sync>;

/// One row of a [`Catalog`]: an environment's spec and how to make instances of it.
#[derive(Clone)]
struct Row {
    /// The spec every instance has.
    spec: EnvSpec,
    /// Its key (derived from `spec`, kept for lookups).
    key: EnvKey,
    /// Makes an instance.
    make: MakeEnv,
}

/// The environments a process can make: a table of (spec, constructor) rows.
#[derive(Clone)]
pub struct Catalog {
    /// The rows, in the order they were added (which is the order a worker registers them in).
    rows: Vec<Row>,
}

impl fmt::Debug for Catalog {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.rows.iter().map(|r| &r.key)).finish()
    }
}

impl Catalog {
    /// The native environments ([`envs::NATIVE`]).
    pub fn native() -> Catalog {
        let mut catalog = Catalog { rows: Vec::new() };
        for row in &envs::NATIVE {
            let make = row.make;
            catalog = catalog.with(Arc::new(make));
        }
        catalog
    }

    /// The same catalog with one more environment, made by `make` (its spec is read off one instance). A row
    /// with the key of an existing one replaces it.
    pub fn with(mut self, make: MakeEnv) -> Catalog {
        let spec = make().spec().clone();
        let key = EnvKey::of(&spec);
        self.rows.retain(|r| r.key != key);
        self.rows.push(Row { spec, key, make });
        self
    }

    /// Every spec this process can run (what a worker registers).
    pub fn specs(&self) -> Vec<EnvSpec> {
        self.rows.iter().map(|r| r.spec.clone()).collect()
    }

    /// The spec of `key`, if this catalog has it.
    pub fn spec(&self, key: &EnvKey) -> Option<&EnvSpec> {
        self.rows.iter().find(|r| r.key == *key).map(|r| &r.spec)
    }

    /// Makes an environment instance for `key`, which must match one of [`Catalog::specs`] exactly.
    pub fn make(&self, key: &EnvKey) -> Result<Box<dyn Env>, JobFailure> {
        let row = self.rows.iter().find(|r| r.key == *key).ok_or_else(|| {
            let hint = if key.implementation == NATIVE_IMPLEMENTATION {
                match envs::native(&key.id) {
                    Ok(row) if row.version != key.version => {
                        format!(" (this worker's native {} is version {})", key.id, row.version)
                    }
                    _ => String::new(),
                }
            } else {
                String::new()
            };
            JobFailure::new(
                FailureKind::Env,
                format!("environment {key} is not available on this worker{hint}"),
                true,
            )
        })?;
        Ok((row.make)())
    }
}

/// A policy as it travels: its bytecode and content hash, and, once a job needs it, its decoded and validated
/// form (computed once, by whichever thread gets there first, and shared through an `Arc`).
pub struct PolicyCode {
    /// The bytecode (`docs/bytecode.md`), as sent to workers.
    bytes: Vec<u8>,
    /// Hex SHA-256 of `bytes` (or, for bytes received from elsewhere, the hash they were sent under; a
    /// mismatch is found when the program is first decoded).
    hash: String,
    /// The decoded program, or why it was rejected.
    decoded: OnceLock<Result<Program, String>>,
    /// The first environment the program was checked against, and the answer.
    fit: OnceLock<(EnvKey, Result<(), String>)>,
    /// True when `hash` was computed here from `bytes` (not received), so decoding need not hash again.
    hash_computed: bool,
}

impl PolicyCode {
    /// Wraps encoded bytecode, computing its hash.
    pub fn new(bytes: Vec<u8>) -> PolicyCode {
        let hash = program_hash(&bytes);
        PolicyCode {
            hash_computed: true,
            ..PolicyCode::received(hash, bytes)
        }
    }

    /// Bytes as received under `hash`; decoding checks that they match it.
    pub fn received(hash: String, bytes: Vec<u8>) -> PolicyCode {
        PolicyCode {
            bytes,
            hash,
            decoded: OnceLock::new(),
            fit: OnceLock::new(),
            hash_computed: false,
        }
    }

    /// The bytecode.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The content hash the program is cached under.
    pub fn hash(&self) -> &str {
        &self.hash
    }

    /// The decoded program, validated once (also checking that the bytes match their hash).
    pub fn program(&self) -> Result<&Program, JobFailure> {
        self.decoded
            .get_or_init(|| {
                if !self.hash_computed {
                    let actual = program_hash(&self.bytes);
                    if actual != self.hash {
                        return Err(format!(
                            "bytecode does not match its hash (sent as {}, is {actual})",
                            self.hash
                        ));
                    }
                }
                Program::decode(&self.bytes, &Limits::default()).map_err(|e| e.to_string())
            })
            .as_ref()
            .map_err(|m| JobFailure::new(FailureKind::Bytecode, format!("invalid bytecode: {m}"), false))
    }

    /// Checks that the program fits `spec`, caching the answer for the first environment asked about.
    fn check_fit(&self, program: &Program, spec: &EnvSpec) -> Result<(), JobFailure> {
        let compute = || check_fits(program, spec).map_err(|e| e.to_string());
        let (cached_key, cached) = self.fit.get_or_init(|| (EnvKey::of(spec), compute()));
        // Compared field by field: this runs for every job, and building a key would allocate.
        let same = cached_key.id == spec.id
            && cached_key.implementation == spec.implementation
            && cached_key.version == spec.version;
        let result = if same { cached.clone() } else { compute() };
        result.map_err(|m| {
            JobFailure::new(
                FailureKind::Bytecode,
                format!("program does not fit {}: {m}", EnvKey::of(spec)),
                false,
            )
        })
    }
}

impl Clone for PolicyCode {
    /// A copy of the bytes and hash; the copy decodes again when first run.
    fn clone(&self) -> PolicyCode {
        PolicyCode {
            hash_computed: self.hash_computed,
            ..PolicyCode::received(self.hash.clone(), self.bytes.clone())
        }
    }
}

impl PartialEq for PolicyCode {
    fn eq(&self, other: &PolicyCode) -> bool {
        self.hash == other.hash && self.bytes == other.bytes
    }
}

impl fmt::Debug for PolicyCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PolicyCode")
            .field("hash", &self.hash)
            .field("bytes", &self.bytes.len())
            .finish()
    }
}

/// Programs by hash, shared by all slots of a worker. Bounded: the oldest programs are forgotten first (a job
/// for a forgotten one fails with [`FailureKind::MissingProgram`] and the coordinator sends it again).
#[derive(Debug)]
pub struct ProgramStore {
    /// The programs and their arrival order; written when a program arrives, read for every job.
    inner: RwLock<StoreInner>,
    /// Most programs held (at least one).
    capacity: usize,
}

/// The state behind [`ProgramStore`]'s lock.
#[derive(Debug, Default)]
struct StoreInner {
    /// Every program held, by hash.
    map: HashMap<String, Arc<PolicyCode>>,
    /// The hashes of `map` in arrival order, oldest first (the next to be forgotten).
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
    pub fn insert(&self, hash: String, bytes: Vec<u8>) -> Arc<PolicyCode> {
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
        let entry = Arc::new(PolicyCode::received(hash.clone(), bytes));
        inner.order.push_back(hash.clone());
        inner.map.insert(hash, Arc::clone(&entry));
        entry
    }

    /// The program stored under `hash`, if still held.
    pub fn get(&self, hash: &str) -> Option<Arc<PolicyCode>> {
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

/// Most VMs a runner keeps; the cache is emptied when full (a generation touches μ + λ programs, and UCB
/// rounds run the same ones again and again).
const MAX_CACHED_VMS: usize = 4096;

/// Runs jobs on one thread, keeping one environment instance per key and one VM per program.
pub struct JobRunner {
    /// Where environment instances come from.
    catalog: Arc<Catalog>,
    /// This thread's environment instances with their keys (rebuilt after a panic). A list: a thread serves
    /// one environment or a few, and comparing keys costs less than hashing them for every job.
    envs: Vec<(EnvKey, Box<dyn Env>)>,
    /// This thread's VMs, by the address of the program they were built from, with its hash: building a VM
    /// costs more than a short episode's steps. The hash is compared on every hit, so a program freed and
    /// another allocated at the same address never reuses the old VM.
    vms: HashMap<usize, (String, Vm)>,
    /// The descriptor indices of the current job, as `usize` (kept to reuse the allocation).
    descriptor: Vec<usize>,
}

impl JobRunner {
    /// A runner making its environments from `catalog`.
    pub fn new(catalog: Arc<Catalog>) -> JobRunner {
        JobRunner {
            catalog,
            envs: Vec::new(),
            vms: HashMap::new(),
            descriptor: Vec::new(),
        }
    }

    /// Runs one episode of `program` in `env` from `seed`; never panics (a panic in the simulator becomes an
    /// internal, retryable failure and the environment instance is rebuilt).
    pub fn run(
        &mut self,
        program: &PolicyCode,
        env: &EnvKey,
        seed: u64,
        descriptor_indices: &[u32],
    ) -> Result<EpisodeResult, JobFailure> {
        let decoded = program.program()?;
        let slot = match self.envs.iter().position(|(k, _)| k == env) {
            Some(slot) => slot,
            None => {
                let made = self.catalog.make(env)?;
                self.envs.push((env.clone(), made));
                self.envs.len() - 1
            }
        };
        let instance = &mut self.envs[slot].1;
        let spec = instance.spec();
        program.check_fit(decoded, spec)?;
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
        let address = program as *const PolicyCode as usize;
        if self.vms.get(&address).is_none_or(|(hash, _)| hash != program.hash()) {
            if self.vms.len() >= MAX_CACHED_VMS {
                self.vms.clear();
            }
            self.vms.insert(address, (program.hash().to_string(), Vm::new(decoded)));
        }
        let (_, vm) = self
            .vms
            .get_mut(&address)
            .ok_or_else(|| JobFailure::new(FailureKind::Internal, "VM vanished from the cache", true))?;
        let descriptor = &self.descriptor;
        let outcome = catch_unwind(AssertUnwindSafe(|| run_episode(vm, &mut **instance, seed, descriptor)));
        outcome.map_err(|panic| {
            self.envs.swap_remove(slot);
            self.vms.remove(&address);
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
    use crate::test_envs;

    fn test_key() -> EnvKey {
        EnvKey {
            id: test_envs::INSTANT_ID.into(),
            implementation: test_envs::TEST_IMPLEMENTATION.into(),
            version: test_envs::TEST_VERSION.into(),
        }
    }

    fn one_input_program() -> PolicyCode {
        PolicyCode::new(
            Program {
                n_inputs: 1,
                n_regs: 1,
                action: crate::bytecode::ActionKind::Discrete2,
                outputs: vec![0],
                code: vec![crate::bytecode::Instr::LoadInput { dst: 0, input: 0 }],
            }
            .encode(),
        )
    }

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
        let stored = PolicyCode::received("00".repeat(32), b"GPBC".to_vec());
        let err = stored.program().expect_err("hash mismatch must fail");
        assert_eq!(err.kind, FailureKind::Bytecode);
        assert!(err.message.contains("does not match its hash"), "{}", err.message);
        assert!(!err.retryable);
    }

    #[test]
    fn unknown_environments_are_reported_as_env_failures() {
        let err = Catalog::native()
            .make(&test_key())
            .err()
            .expect("test envs are not native");
        assert_eq!(err.kind, FailureKind::Env);
        assert!(err.retryable);
        assert!(test_envs::add_to(Catalog::native(), 0).make(&test_key()).is_ok());
        let mut old = EnvKey::of(&envs::native_specs()[0]);
        old.version = "0.9".into();
        let err = Catalog::native().make(&old).err().expect("another version");
        assert!(err.message.contains("is version 1.4.0-gprl1"), "{}", err.message);
    }

    #[test]
    fn a_panicking_simulator_is_a_retryable_internal_failure_and_the_instance_is_rebuilt() {
        let catalog = test_envs::add_to(Catalog::native(), 2);
        let mut runner = JobRunner::new(Arc::new(catalog));
        let program = one_input_program();
        for left in [1, 0] {
            let err = runner.run(&program, &test_key(), 5, &[]).expect_err("flaky");
            assert_eq!((err.kind, err.retryable), (FailureKind::Internal, true));
            assert!(err.message.contains(&format!("{left} more to fail")), "{}", err.message);
        }
        let outcome = runner
            .run(&program, &test_key(), 5, &[])
            .expect("the budget is used up");
        assert_eq!(outcome.episode_return, test_envs::expected_return(5));
        assert_eq!(outcome.steps, 1);
    }

    #[test]
    fn a_descriptor_index_outside_the_observation_is_malformed() {
        let mut runner = JobRunner::new(Arc::new(test_envs::add_to(Catalog::native(), 0)));
        let err = runner
            .run(&one_input_program(), &test_key(), 5, &[1])
            .expect_err("index 1 of 1");
        assert_eq!((err.kind, err.retryable), (FailureKind::Malformed, false));
        let ok = runner.run(&one_input_program(), &test_key(), 5, &[0]).expect("index 0");
        assert_eq!(ok.descriptor, vec![test_envs::expected_return(5).abs()]);
    }
}

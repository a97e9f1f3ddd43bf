//! Conversions between the worker's domain types and the wire messages of `gprl.v1`, in one place.

use gprl_proto::v1;

use gprl_core::envs::{ActionSpace, EnvSpec};
use gprl_core::episode::EpisodeResult;

use gprl_core::EnvKey;
use gprl_core::{FailureKind, JobFailure};

/// The wire form of a spec. Observation bounds are not part of gprl's specs, so they travel as ±infinity.
pub fn spec_to_wire(spec: &EnvSpec) -> v1::EnvSpec {
    let n = spec.obs_dim();
    let action = match &spec.action {
        ActionSpace::Discrete { n, names } => v1::Space {
            discrete_n: *n,
            low: Vec::new(),
            high: Vec::new(),
            names: names.clone(),
        },
        ActionSpace::Box { low, high, names } => v1::Space {
            discrete_n: 0,
            low: low.iter().map(|&v| f64::from(v)).collect(),
            high: high.iter().map(|&v| f64::from(v)).collect(),
            names: names.clone(),
        },
    };
    v1::EnvSpec {
        id: spec.id.clone(),
        implementation: spec.implementation.clone(),
        version: spec.version.clone(),
        observation: Some(v1::Space {
            discrete_n: 0,
            low: vec![f64::NEG_INFINITY; n],
            high: vec![f64::INFINITY; n],
            names: spec.obs_names.clone(),
        }),
        action: Some(action),
        max_episode_steps: spec.max_episode_steps,
    }
}

/// The key a job's environment reference names.
pub fn key_from_wire(env: &v1::EnvRef) -> EnvKey {
    EnvKey {
        id: env.id.clone(),
        implementation: env.implementation.clone(),
        version: env.version.clone(),
    }
}

/// The wire result of a job.
pub fn result_to_wire(lease_id: u64, outcome: Result<EpisodeResult, JobFailure>) -> v1::JobResult {
    match outcome {
        Ok(o) => v1::JobResult {
            lease_id,
            episode_return: o.episode_return,
            steps: o.steps,
            descriptor: o.descriptor,
            error: None,
        },
        Err(f) => v1::JobResult {
            lease_id,
            episode_return: 0.0,
            steps: 0,
            descriptor: Vec::new(),
            error: Some(v1::JobError {
                message: f.message,
                retryable: f.retryable,
                // The string for coordinators older than `error_kind`.
                #[allow(deprecated)]
                kind: f.kind.as_str().to_string(),
                error_kind: kind_to_wire(f.kind) as i32,
            }),
        },
    }
}

/// The wire enum of a failure kind.
pub fn kind_to_wire(kind: FailureKind) -> v1::JobErrorKind {
    match kind {
        FailureKind::Bytecode => v1::JobErrorKind::Bytecode,
        FailureKind::Env => v1::JobErrorKind::Env,
        FailureKind::MissingProgram => v1::JobErrorKind::MissingProgram,
        FailureKind::Malformed => v1::JobErrorKind::Malformed,
        FailureKind::Internal => v1::JobErrorKind::Internal,
    }
}

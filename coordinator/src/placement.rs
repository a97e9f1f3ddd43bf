//! Where a command's episodes run: the one decision `gprl train`, `--resume`, `eval` and `bench` share.
//!
//! Without distributed options, episodes run on the embedded evaluator, which needs gprl's native copy of the
//! environment (for a known spec, exactly that spec); with them, on a cluster of local and remote workers
//! ([`crate::distributed::start_run`]), which can also learn an environment's spec from a registering worker.

use std::sync::Arc;

use gprl_core::envs::{self, EnvSpec, NATIVE_IDS, NATIVE_IMPLEMENTATION};

use crate::distributed::{self, DistributedError, DistributedOptions, EnvRequest};
use crate::embedded::EmbeddedEvaluator;
use gprl_engine::config::AUTO_IMPLEMENTATION;
use gprl_engine::eval::Evaluator;
use gprl_engine::run::StopFlag;

/// Where episodes may run.
#[derive(Clone, Debug)]
pub struct EvaluatorOptions {
    /// Embedded evaluation threads (`None`: the number of cores).
    pub threads: Option<usize>,
    /// Distributed evaluation, when asked for.
    pub distributed: Option<DistributedOptions>,
}

/// Why episodes cannot run as asked.
#[derive(Debug, thiserror::Error)]
pub enum PlacementError {
    /// Zero embedded threads.
    #[error("--threads must be at least 1")]
    Threads,
    /// An implementation only remote workers provide, without distributed evaluation.
    #[error(
        "{id} implementation `{implementation}` runs only on remote workers: add --listen HOST:PORT and start \
         workers with `{} --coordinator http://HOST:PORT`",
        worker_command(implementation)
    )]
    RemoteOnly {
        /// The environment id.
        id: String,
        /// The implementation asked for.
        implementation: String,
    },
    /// An id gprl has no native copy of, without distributed evaluation.
    #[error(
        "{id} is not one of gprl's native environments ({}){}; if it is a gymnasium id, it runs on Python workers: \
         add --listen HOST:PORT (and --local-workers 0) and start `gprl-py-worker --coordinator http://HOST:PORT` \
         on the machines that have gymnasium",
        NATIVE_IDS.join(", "),
        envs::did_you_mean(id)
    )]
    NotNative {
        /// The environment id.
        id: String,
    },
    /// A known spec that gprl's native copy does not match, without distributed evaluation.
    #[error("{wanted} is not this gprl's native {}: they differ in {}", native.id, spec_differences(wanted, native))]
    NativeDiffers {
        /// The spec asked for.
        wanted: Box<EnvSpec>,
        /// gprl's native spec of the same id.
        native: Box<EnvSpec>,
    },
    /// The distributed evaluator did not start.
    #[error(transparent)]
    Distributed(#[from] DistributedError),
}

/// The environment and the evaluator for `env` under `opts`.
pub fn evaluator_for(
    opts: &EvaluatorOptions,
    env: EnvRequest<'_>,
    stop: &StopFlag,
) -> Result<(EnvSpec, Arc<dyn Evaluator>), PlacementError> {
    if let Some(distributed) = &opts.distributed {
        return Ok(distributed::start_run(distributed.clone(), env, stop)?);
    }
    let spec = match env {
        EnvRequest::Configured { id, implementation } => {
            if implementation != AUTO_IMPLEMENTATION && implementation != NATIVE_IMPLEMENTATION {
                return Err(PlacementError::RemoteOnly {
                    id: id.to_string(),
                    implementation: implementation.to_string(),
                });
            }
            native_spec(id)?
        }
        EnvRequest::Known(wanted) => {
            let native = native_spec(&wanted.id)?;
            if native != *wanted {
                return Err(PlacementError::NativeDiffers {
                    wanted: Box::new(wanted.clone()),
                    native: Box::new(native),
                });
            }
            native
        }
    };
    let threads = opts.threads.unwrap_or_else(EmbeddedEvaluator::default_threads);
    if threads == 0 {
        return Err(PlacementError::Threads);
    }
    Ok((spec, Arc::new(EmbeddedEvaluator::new(threads))))
}

/// The spec of gprl's native copy of `id`.
pub fn native_spec(id: &str) -> Result<EnvSpec, PlacementError> {
    Ok(envs::make(id)
        .map_err(|_| PlacementError::NotNative { id: id.to_string() })?
        .spec()
        .clone())
}

/// The worker program that serves environments of `implementation`.
pub fn worker_command(implementation: &str) -> &'static str {
    if implementation == NATIVE_IMPLEMENTATION || implementation == AUTO_IMPLEMENTATION {
        "gprl-worker"
    } else {
        "gprl-py-worker"
    }
}

/// The fields in which two specs differ, with both values where they are short, e.g.
/// `implementation (gymnasium here, gprl-native there)`.
pub fn spec_differences(policy: &EnvSpec, other: &EnvSpec) -> String {
    let mut out = Vec::new();
    let mut short = |name: &str, a: &dyn std::fmt::Display, b: &dyn std::fmt::Display, differ: bool| {
        if differ {
            out.push(format!("{name} ({a} vs {b})"));
        }
    };
    short("id", &policy.id, &other.id, policy.id != other.id);
    short(
        "implementation",
        &policy.implementation,
        &other.implementation,
        policy.implementation != other.implementation,
    );
    short(
        "version",
        &policy.version,
        &other.version,
        policy.version != other.version,
    );
    short(
        "max_episode_steps",
        &policy.max_episode_steps,
        &other.max_episode_steps,
        policy.max_episode_steps != other.max_episode_steps,
    );
    if policy.obs_names != other.obs_names {
        out.push(format!(
            "obs_names ([{}] vs [{}])",
            policy.obs_names.join(", "),
            other.obs_names.join(", ")
        ));
    }
    if policy.action != other.action {
        out.push(format!("action ({:?} vs {:?})", policy.action, other.action));
    }
    out.join(", ")
}

//! Conversions between the wire messages of `gprl.v1` and the coordinator's domain types, in one place.
//! Everything that arrives is checked here; a malformed message becomes a [`ServiceError`] naming the field.

use gprl_core::envs::{ActionSpace, EnvSpec};
use gprl_core::{FailureKind, JobFailure};
use gprl_proto::v1;

use super::envs::EnvKey;
use super::scheduler::{MAX_SLOTS, PollAnswer, Registration, WorkerKind};
use super::status::ServiceError;
use gprl_engine::eval::EpisodeResult;

/// Most environments one registration may list (gymnasium's whole registry is about 60).
const MAX_ENVS: usize = 256;
/// Most dimensions of an observation or action (MuJoCo's Humanoid observes 348).
const MAX_DIMS: usize = 4096;
/// Longest string field accepted (names, ids).
const MAX_STRING: usize = 1024;
/// Most bytes of names, ids and bounds one registration's specs may hold together: the coordinator keeps
/// them, so this bounds what one registration can make it hold.
const MAX_SPEC_BYTES: usize = 4 << 20;
/// Longest worker name kept (it goes into every log line about the worker).
const MAX_NAME: usize = 128;

fn check_len(field: &str, s: &str) -> Result<(), ServiceError> {
    if s.len() > MAX_STRING {
        return Err(ServiceError::InvalidArgument(format!(
            "{field} is {} bytes long, more than the {MAX_STRING} allowed",
            s.len()
        )));
    }
    if s.chars().any(char::is_control) {
        return Err(ServiceError::InvalidArgument(format!(
            "{field} `{}` contains control characters",
            printable(s, 64)
        )));
    }
    Ok(())
}

/// `s` made safe to print: control characters (newlines that would forge log lines, terminal escape
/// sequences) written as escapes, and cut to `max` characters with an ellipsis. Every text a worker sends that
/// reaches a log or the terminal passes through here.
pub(crate) fn printable(s: &str, max: usize) -> String {
    let mut out = String::with_capacity(s.len().min(max + 8));
    for (i, c) in s.chars().enumerate() {
        if i == max {
            out.push('…');
            break;
        }
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// Bytes a spec occupies in the coordinator (strings and bounds), for [`MAX_SPEC_BYTES`].
fn spec_bytes(spec: &v1::EnvSpec) -> usize {
    let space = |s: &Option<v1::Space>| {
        s.as_ref().map_or(0, |s| {
            s.names.iter().map(String::len).sum::<usize>() + 8 * (s.low.len() + s.high.len())
        })
    };
    spec.id.len() + spec.implementation.len() + spec.version.len() + space(&spec.observation) + space(&spec.action)
}

/// The worker kind of a registration.
fn kind_from_wire(kind: i32) -> Result<WorkerKind, ServiceError> {
    match v1::WorkerKind::try_from(kind) {
        Ok(v1::WorkerKind::Rust) => Ok(WorkerKind::Rust),
        Ok(v1::WorkerKind::Python) => Ok(WorkerKind::Python),
        _ => Err(ServiceError::InvalidArgument(format!(
            "worker kind {kind} is not one of WORKER_KIND_RUST (1) or WORKER_KIND_PYTHON (2)"
        ))),
    }
}

/// A spec from the wire. Missing names are filled in (`obs_0`…, `action_0`…) from the space's size.
pub fn spec_from_wire(spec: &v1::EnvSpec) -> Result<EnvSpec, ServiceError> {
    let bad = |what: String| ServiceError::InvalidArgument(format!("environment `{}`: {what}", spec.id));
    for (field, value) in [
        ("id", &spec.id),
        ("implementation", &spec.implementation),
        ("version", &spec.version),
    ] {
        check_len(field, value)?;
        if value.is_empty() {
            return Err(bad(format!("{field} is empty")));
        }
    }
    let obs = spec
        .observation
        .as_ref()
        .ok_or_else(|| bad("no observation space".into()))?;
    if obs.discrete_n != 0 {
        return Err(bad(
            "discrete observation spaces are not supported (policies read real-valued inputs)".into(),
        ));
    }
    let dim = if obs.names.is_empty() {
        obs.low.len()
    } else {
        obs.names.len()
    };
    if dim == 0 || dim > MAX_DIMS {
        return Err(bad(format!(
            "observation has {dim} dimensions (1 to {MAX_DIMS} allowed)"
        )));
    }
    if !obs.low.is_empty() && (obs.low.len() != dim || obs.high.len() != dim) {
        return Err(bad(format!(
            "observation has {dim} names but {} lower and {} upper bounds",
            obs.low.len(),
            obs.high.len()
        )));
    }
    for name in obs.names.iter().chain(spec.action.iter().flat_map(|a| &a.names)) {
        check_len("a space's name", name)?;
    }
    let obs_names = names_or_default(&obs.names, dim, "obs");
    let act = spec.action.as_ref().ok_or_else(|| bad("no action space".into()))?;
    let action = if act.discrete_n > 0 {
        let n = act.discrete_n as usize;
        if n > MAX_DIMS || (!act.names.is_empty() && act.names.len() != n) {
            return Err(bad(format!(
                "{} action names for {n} discrete actions",
                act.names.len()
            )));
        }
        ActionSpace::Discrete {
            n: act.discrete_n,
            names: names_or_default(&act.names, n, "action"),
        }
    } else {
        let dim = act.low.len();
        if dim == 0 || dim > MAX_DIMS || act.high.len() != dim || (!act.names.is_empty() && act.names.len() != dim) {
            return Err(bad(format!(
                "box action space has {} lower bounds, {} upper bounds and {} names",
                act.low.len(),
                act.high.len(),
                act.names.len()
            )));
        }
        if act
            .low
            .iter()
            .zip(&act.high)
            .any(|(l, h)| l.partial_cmp(h).is_none_or(|o| o.is_gt()))
        {
            return Err(bad(
                "box action space has a lower bound above its upper bound (or NaN)".into()
            ));
        }
        ActionSpace::Box {
            // Bounds are float32 values widened to float64 on the wire, so narrowing is exact.
            low: act.low.iter().map(|&v| v as f32).collect(),
            high: act.high.iter().map(|&v| v as f32).collect(),
            names: names_or_default(&act.names, dim, "action"),
        }
    };
    if spec.max_episode_steps == 0 {
        return Err(bad(
            "max_episode_steps is 0: gprl needs a time limit so every episode ends".into(),
        ));
    }
    Ok(EnvSpec {
        id: spec.id.clone(),
        implementation: spec.implementation.clone(),
        version: spec.version.clone(),
        obs_names,
        action,
        max_episode_steps: spec.max_episode_steps,
    })
}

fn names_or_default(names: &[String], n: usize, prefix: &str) -> Vec<String> {
    if names.is_empty() {
        (0..n).map(|i| format!("{prefix}_{i}")).collect()
    } else {
        names.to_vec()
    }
}

/// A registration from the wire (auth and version are checked by the caller).
pub(crate) fn registration_from_wire(req: &v1::RegisterRequest) -> Result<Registration, ServiceError> {
    let kind = kind_from_wire(req.kind)?;
    // The name is only for logs: any text is accepted, printed safely and cut short.
    let name = printable(&req.name, MAX_NAME);
    if req.slots == 0 || req.slots > MAX_SLOTS {
        return Err(ServiceError::InvalidArgument(format!(
            "slots is {}, must be between 1 and {MAX_SLOTS}",
            req.slots
        )));
    }
    let unavailable: Vec<(String, String)> = req
        .unavailable_envs
        .iter()
        .take(MAX_ENVS)
        .map(|f| (printable(&f.id, 128), printable(&f.error, MAX_STRING)))
        .collect();
    if (req.envs.is_empty() && unavailable.is_empty()) || req.envs.len() > MAX_ENVS {
        return Err(ServiceError::InvalidArgument(format!(
            "the registration lists {} environments (1 to {MAX_ENVS} allowed)",
            req.envs.len()
        )));
    }
    let bytes: usize = req.envs.iter().map(spec_bytes).sum();
    if bytes > MAX_SPEC_BYTES {
        return Err(ServiceError::InvalidArgument(format!(
            "the registration's environment specs hold {bytes} bytes of names and bounds, more than the \
             {MAX_SPEC_BYTES} allowed"
        )));
    }
    let envs = req.envs.iter().map(spec_from_wire).collect::<Result<Vec<_>, _>>()?;
    check_len("previous_worker_id", &req.previous_worker_id)?;
    check_len("credential", &req.credential)?;
    Ok(Registration {
        kind,
        name: if name.is_empty() { "unnamed".into() } else { name },
        slots: req.slots,
        envs,
        previous_id: (!req.previous_worker_id.is_empty()).then(|| req.previous_worker_id.clone()),
        unavailable,
        credential: req.credential.clone(),
    })
}

/// A failure kind from the wire: the enum, or, from a worker older than it (`UNSPECIFIED`), the deprecated
/// string. Unknown values of either count as internal failures.
pub fn failure_kind_from_wire(kind: i32, legacy: &str) -> FailureKind {
    match v1::JobErrorKind::try_from(kind) {
        Ok(v1::JobErrorKind::Bytecode) => FailureKind::Bytecode,
        Ok(v1::JobErrorKind::Env) => FailureKind::Env,
        Ok(v1::JobErrorKind::MissingProgram) => FailureKind::MissingProgram,
        Ok(v1::JobErrorKind::Malformed) => FailureKind::Malformed,
        Ok(v1::JobErrorKind::Internal) | Err(_) => FailureKind::Internal,
        Ok(v1::JobErrorKind::Unspecified) => match legacy {
            "bytecode" => FailureKind::Bytecode,
            "env" => FailureKind::Env,
            "missing_program" => FailureKind::MissingProgram,
            "malformed" => FailureKind::Malformed,
            _ => FailureKind::Internal,
        },
    }
}

/// The deprecated string kind of a job error (read only as a fallback for old workers).
#[allow(deprecated)]
fn legacy_kind(e: &v1::JobError) -> &str {
    &e.kind
}

/// A job's result from the wire: its lease id and its outcome.
pub(crate) fn result_from_wire(r: v1::JobResult) -> (u64, Result<EpisodeResult, JobFailure>) {
    let outcome = match r.error {
        Some(e) => Err(JobFailure {
            kind: failure_kind_from_wire(e.error_kind, legacy_kind(&e)),
            message: printable(&e.message, MAX_STRING),
            retryable: e.retryable,
        }),
        None => Ok(EpisodeResult {
            episode_return: r.episode_return,
            steps: r.steps,
            descriptor: r.descriptor,
        }),
    };
    (r.lease_id, outcome)
}

/// The wire reference of an environment key.
pub(crate) fn key_to_wire(key: &EnvKey) -> v1::EnvRef {
    v1::EnvRef {
        id: key.id.clone(),
        implementation: key.implementation.clone(),
        version: key.version.clone(),
    }
}

/// The wire form of a poll round's answer.
pub(crate) fn answer_to_wire(answer: PollAnswer, retry_after_ms: u32) -> v1::PollResponse {
    let retry = if answer.jobs.is_empty() && !answer.shutdown {
        retry_after_ms
    } else {
        0
    };
    v1::PollResponse {
        jobs: answer
            .jobs
            .into_iter()
            .map(|j| v1::Job {
                lease_id: j.lease_id,
                program_hash: j.policy.hash().to_string(),
                env_index: j.env_index,
                seed: j.seed,
                descriptor_indices: j.descriptor_indices,
            })
            .collect(),
        programs: answer
            .programs
            .iter()
            .map(|p| v1::Program {
                hash: p.hash().to_string(),
                bytecode: p.bytes().to_vec(),
            })
            .collect(),
        envs: answer.envs.iter().map(key_to_wire).collect(),
        shutdown: answer.shutdown,
        retry_after_ms: retry,
    }
}

/// The `WorkResponse` for what one grant on a Work stream hands out: the same jobs, programs and environments
/// as a `PollResponse` (streams have no retry hint: the coordinator sends when work is there).
pub(crate) fn answer_to_work(answer: PollAnswer) -> v1::WorkResponse {
    let poll = answer_to_wire(answer, 0);
    v1::WorkResponse {
        jobs: poll.jobs,
        programs: poll.programs,
        envs: poll.envs,
        shutdown: poll.shutdown,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wire_spec() -> v1::EnvSpec {
        v1::EnvSpec {
            id: "Hopper-v5".into(),
            implementation: "gymnasium".into(),
            version: "1.4.0".into(),
            observation: Some(v1::Space {
                discrete_n: 0,
                low: vec![f64::NEG_INFINITY; 3],
                high: vec![f64::INFINITY; 3],
                names: vec![],
            }),
            action: Some(v1::Space {
                discrete_n: 0,
                low: vec![-1.0, -0.5],
                high: vec![1.0, 0.5],
                names: vec![],
            }),
            max_episode_steps: 1000,
        }
    }

    #[test]
    fn specs_get_default_names() {
        let spec = spec_from_wire(&wire_spec()).expect("valid spec");
        assert_eq!(spec.obs_names, vec!["obs_0", "obs_1", "obs_2"]);
        assert_eq!(
            spec.action,
            ActionSpace::Box {
                low: vec![-1.0, -0.5],
                high: vec![1.0, 0.5],
                names: vec!["action_0".into(), "action_1".into()]
            }
        );
    }

    #[test]
    fn malformed_specs_are_rejected_naming_the_problem() {
        let check = |edit: &dyn Fn(&mut v1::EnvSpec), expect: &str| {
            let mut s = wire_spec();
            edit(&mut s);
            let err = spec_from_wire(&s).expect_err(expect).to_string();
            assert!(err.contains(expect), "{err} should mention {expect}");
        };
        check(&|s| s.observation = None, "no observation space");
        check(&|s| s.id.clear(), "id is empty");
        check(&|s| s.max_episode_steps = 0, "max_episode_steps is 0");
        check(
            &|s| {
                s.action.as_mut().unwrap().high.pop();
            },
            "2 lower bounds, 1 upper",
        );
        check(
            &|s| s.observation.as_mut().unwrap().discrete_n = 4,
            "discrete observation",
        );
        check(&|s| s.action.as_mut().unwrap().low[0] = 5.0, "lower bound above");
    }

    #[test]
    fn registrations_need_a_known_kind_and_sane_slots() {
        let mut req = v1::RegisterRequest {
            protocol_version: 1,
            kind: 1,
            token: String::new(),
            name: "w".into(),
            slots: 0,
            envs: vec![wire_spec()],
            previous_worker_id: String::new(),
            unavailable_envs: Vec::new(),
            credential: String::new(),
        };
        assert!(
            registration_from_wire(&req)
                .expect_err("0 slots")
                .to_string()
                .contains("slots is 0")
        );
        req.slots = 2;
        req.kind = 7;
        assert!(
            registration_from_wire(&req)
                .expect_err("bad kind")
                .to_string()
                .contains("worker kind 7")
        );
        req.kind = 2;
        let reg = registration_from_wire(&req).expect("valid");
        assert_eq!((reg.kind, reg.slots, reg.previous_id), (WorkerKind::Python, 2, None));
    }
}

/// The same properties as the fuzz target `coordinator/fuzz/fuzz_targets/requests.rs`, on random messages in
/// the normal test suite: conversion never panics, and what it keeps is bounded and printable.
#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;
    use prost::Message;

    proptest! {
        #[test]
        fn any_bytes_as_a_registration_convert_without_panicking(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            if let Ok(req) = v1::RegisterRequest::decode(bytes.as_slice())
                && let Ok(reg) = registration_from_wire(&req)
            {
                prop_assert!(reg.name.chars().all(|c| !c.is_control()));
                prop_assert!(reg.name.chars().count() <= MAX_NAME + 1);
            }
            if let Ok(req) = v1::WorkRequest::decode(bytes.as_slice()) {
                for r in req.results {
                    if let (_, Err(failure)) = result_from_wire(r) {
                        prop_assert!(failure.message.chars().all(|c| !c.is_control()));
                    }
                }
            }
        }

        #[test]
        fn worker_text_is_printable_and_cut(text in ".{0,300}", max in 1usize..200) {
            let out = printable(&text, max);
            prop_assert!(out.chars().all(|c| !c.is_control()));
            if text.chars().count() <= max && !text.chars().any(char::is_control) {
                prop_assert_eq!(out, text);
            }
        }
    }

    #[test]
    fn names_are_escaped_and_cut() {
        let mut req = v1::RegisterRequest {
            protocol_version: gprl_proto::PROTOCOL_VERSION,
            kind: v1::WorkerKind::Rust as i32,
            name: "evil\nWARN forged line \u{1b}[31m".into(),
            slots: 1,
            envs: gprl_core::envs::native_specs().iter().map(spec_wire).collect(),
            ..Default::default()
        };
        let reg = registration_from_wire(&req).unwrap();
        assert_eq!(reg.name, "evil\\nWARN forged line \\u{1b}[31m");
        req.name = "x".repeat(1 << 20);
        assert_eq!(registration_from_wire(&req).unwrap().name.chars().count(), MAX_NAME + 1);
        // Control characters in what identifies an environment are refused, not escaped.
        req.envs[0].id = "Cart\nPole".into();
        let err = registration_from_wire(&req).unwrap_err().to_string();
        assert!(err.contains("control characters"), "{err}");
    }

    fn spec_wire(spec: &EnvSpec) -> v1::EnvSpec {
        let space = |low: Vec<f64>, high: Vec<f64>, names: Vec<String>, n: u32| v1::Space {
            discrete_n: n,
            low,
            high,
            names,
        };
        let action = match &spec.action {
            ActionSpace::Discrete { n, names } => space(vec![], vec![], names.clone(), *n),
            ActionSpace::Box { low, high, names } => space(
                low.iter().map(|&v| f64::from(v)).collect(),
                high.iter().map(|&v| f64::from(v)).collect(),
                names.clone(),
                0,
            ),
        };
        v1::EnvSpec {
            id: spec.id.clone(),
            implementation: spec.implementation.clone(),
            version: spec.version.clone(),
            observation: Some(space(vec![], vec![], spec.obs_names.clone(), 0)),
            action: Some(action),
            max_episode_steps: spec.max_episode_steps,
        }
    }
}

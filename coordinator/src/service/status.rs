//! The service's errors and, in one place, how each becomes a gRPC status.

use tonic::{Code, Status};

/// Why a request to the coordinator service was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServiceError {
    /// No token, or the wrong one, while the coordinator requires one.
    #[error("{0}")]
    Unauthenticated(String),
    /// The worker speaks another protocol version.
    #[error(
        "protocol version mismatch: the worker speaks version {worker}, this coordinator speaks version {coordinator}"
    )]
    VersionMismatch {
        /// The version the worker quoted.
        worker: i32,
        /// The version this coordinator speaks.
        coordinator: i32,
    },
    /// A registration carries a spec that differs from the one already registered under its key.
    #[error("environment {key} is already registered with a different spec: {difference}")]
    SpecConflict {
        /// The environment key, as text.
        key: String,
        /// The first difference, in words.
        difference: String,
    },
    /// A message field is missing, out of range or inconsistent.
    #[error("invalid request: {0}")]
    InvalidArgument(String),
    /// A registration that only reports environments the worker cannot make.
    #[error("{0}")]
    NothingToRun(String),
    /// The coordinator holds as many sessions (or as much state) as it allows.
    #[error("resource exhausted: {0}")]
    Exhausted(String),
    /// A poll quotes a worker id this coordinator does not know (it restarted, or the session expired).
    #[error("unknown worker id `{0}` (the coordinator restarted or the session expired); register again")]
    UnknownWorker(String),
}

impl From<ServiceError> for Status {
    fn from(e: ServiceError) -> Status {
        let code = match &e {
            ServiceError::Unauthenticated(_) => Code::Unauthenticated,
            ServiceError::VersionMismatch { .. } | ServiceError::SpecConflict { .. } => Code::FailedPrecondition,
            ServiceError::InvalidArgument(_) => Code::InvalidArgument,
            ServiceError::UnknownWorker(_) => Code::NotFound,
            ServiceError::Exhausted(_) => Code::ResourceExhausted,
            ServiceError::NothingToRun(_) => Code::FailedPrecondition,
        };
        Status::new(code, e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_error_maps_to_its_grpc_code_and_keeps_the_message() {
        let cases = [
            (
                ServiceError::Unauthenticated("bad token".into()),
                Code::Unauthenticated,
                "bad token",
            ),
            (
                ServiceError::VersionMismatch {
                    worker: 2,
                    coordinator: 1,
                },
                Code::FailedPrecondition,
                "worker speaks version 2, this coordinator speaks version 1",
            ),
            (
                ServiceError::InvalidArgument("slots".into()),
                Code::InvalidArgument,
                "slots",
            ),
            (
                ServiceError::UnknownWorker("w1".into()),
                Code::NotFound,
                "register again",
            ),
        ];
        for (err, code, text) in cases {
            let status = Status::from(err);
            assert_eq!(status.code(), code);
            assert!(status.message().contains(text), "{}", status.message());
        }
    }
}

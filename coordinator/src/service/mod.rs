//! The coordinator's gRPC service for distributed evaluation: workers register the environments they can
//! run, pull leased batches of episode jobs with a long-poll that doubles as their heartbeat, and return
//! results that are counted exactly once.
//!
//! - [`scheduler`]: the shared state (lease table, sessions, environment registry) and its wake-ups;
//! - [`leases`]: the lease table itself, plain data;
//! - [`quorum`]: the replica quorum of verification, plain data, and [`identity`]: the worker credentials it
//!   counts parties by;
//! - [`server`]: the tonic service and [`server::run`], its entry point;
//! - [`local`]: in-process worker threads on the same table, and [`pipe`]: local slots whose episodes run in
//!   Python processes the coordinator starts and feeds over pipes;
//! - [`auth`], [`status`], [`convert`], [`envs`], [`metrics`]: token check, error → gRPC status mapping,
//!   wire conversions, environment identity, Prometheus endpoint.

pub(crate) mod auth;
pub mod convert;
pub(crate) mod envs;
pub(crate) mod identity;
pub(crate) mod leases;
pub(crate) mod local;
pub(crate) mod metrics;
pub(crate) mod pipe;
pub(crate) mod quorum;
pub(crate) mod scheduler;
pub(crate) mod server;
pub(crate) mod status;

pub(crate) use auth::Auth;
pub(crate) use envs::{EnvKey, EnvQuery};
pub use pipe::PipeOptions;
pub use scheduler::{Scheduler, SchedulerConfig, Snapshot, WorkerEvent, WorkerEventSink};
pub(crate) use server::{TlsIdentity, run};
pub(crate) use status::ServiceError;

//! gprl's Rust worker: the `gprl-worker` command ([`cli`]) and its connection to a coordinator ([`remote`]).
//! Everything that simulates — bytecode, environments, episodes, the job runner — is the simulation core,
//! `gprl-core`; this crate adds the gRPC client around it.

pub mod cli;
pub mod remote;

//! The gprl wire protocol: the code generated from `gprl/v1/gprl.proto`.
//!
//! This crate owns the wire and nothing else: domain types live in `gprl-core` and `gprl-coordinator`, and
//! each side converts to and from these messages in one module of its own (`gprl-worker`'s `remote::convert`,
//! the coordinator's `service::convert`). Besides the generated code it holds only how both sides read the
//! run's token ([`token`]).

pub mod token;

/// The protocol's messages and services (package `gprl.v1`; the protocol version inside is [`PROTOCOL_VERSION`]).
pub mod v1 {
    tonic::include_proto!("gprl.v1");
}

/// The protocol version this build speaks; a registration quoting another one is refused.
pub const PROTOCOL_VERSION: i32 = v1::ProtocolVersion::Current as i32;

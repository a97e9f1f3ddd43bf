//! gprl's worker library: the policy bytecode ([`bytecode`]), how outputs become actions ([`action`]),
//! gymnasium-exact native environments ([`envs`]), episodes ([`episode`]) and the conformance check against
//! gymnasium traces ([`conformance`]).

pub mod action;
pub mod bytecode;
pub mod cli;
pub mod conformance;
pub mod envs;
pub mod episode;
pub mod remote;
pub mod rng;

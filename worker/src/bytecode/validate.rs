//! PLACEHOLDER (being written): decoding and validation.
use super::*;
use crate::envs::EnvSpec;
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BytecodeError { #[error("x")] X }
#[derive(Debug, Clone, Copy)]
pub struct Limits { pub max_instructions: usize }
pub fn program_hash(bytes: &[u8]) -> String { use sha2::Digest; hex::encode(sha2::Sha256::digest(bytes)) }
pub fn check_env_fit(_p: &Program, _s: &EnvSpec) -> Result<(), BytecodeError> { todo!() }

//! The identity of an environment on the wire: (id, implementation, version).

use std::fmt;

use crate::envs::EnvSpec;

/// Which environment a job needs. Jobs go only to workers that registered this exact triple: gprl's native
/// `CartPole-v1` and gymnasium's are different environments, and so are two versions of one implementation.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct EnvKey {
    /// The gymnasium id, e.g. `CartPole-v1`.
    pub id: String,
    /// Who implements it: `gprl-native`, `gymnasium`, `gprl-test`.
    pub implementation: String,
    /// The implementation's version.
    pub version: String,
}

impl EnvKey {
    /// The key of a spec.
    pub fn of(spec: &EnvSpec) -> EnvKey {
        EnvKey {
            id: spec.id.clone(),
            implementation: spec.implementation.clone(),
            version: spec.version.clone(),
        }
    }
}

impl fmt::Display for EnvKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({} {})", self.id, self.implementation, self.version)
    }
}

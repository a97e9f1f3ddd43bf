//! The environments the coordinator knows: its native ones and those learned from worker registrations.
//! The identity of an environment is its [`EnvKey`]; two registrations of one key must carry the same spec.

pub(crate) use gprl_core::EnvKey;
use gprl_core::envs::{ActionSpace, EnvSpec};

use super::status::ServiceError;

/// What a run asks for before it knows the exact spec: an id, and optionally the implementation.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct EnvQuery {
    /// The gymnasium id, e.g. `Hopper-v5`.
    pub id: String,
    /// The implementation required (`gymnasium`, `gprl-native`), or `None` for any.
    pub implementation: Option<String>,
}

impl EnvQuery {
    /// True when `spec` answers this query.
    pub(crate) fn matches(&self, spec: &EnvSpec) -> bool {
        spec.id == self.id && self.implementation.as_ref().is_none_or(|i| *i == spec.implementation)
    }
}

impl std::fmt::Display for EnvQuery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.implementation {
            Some(i) => write!(f, "{} ({i})", self.id),
            None => write!(f, "{}", self.id),
        }
    }
}

/// Every spec seen, in the order first seen.
#[derive(Clone, Debug, Default)]
pub(crate) struct EnvRegistry {
    /// The known specs, at most one per [`EnvKey`] ([`EnvRegistry::add`] skips known keys), in the order first
    /// seen; [`EnvRegistry::remove`] drops those no session registers any more.
    specs: Vec<EnvSpec>,
    /// What `specs` hold in memory, by [`stored_bytes`]: kept with every addition and removal, so registrations
    /// can be held to a budget of what is stored, not of what was sent.
    stored: usize,
}

/// An estimate of the memory `spec` holds: the struct, its strings, and per name a `String` and its allocation
/// (which is what makes an expanded spec several times its wire size).
pub(crate) fn stored_bytes(spec: &EnvSpec) -> usize {
    /// A heap allocation's bookkeeping and rounding (glibc's smallest chunk is 32 bytes).
    const ALLOCATION: usize = 32;
    let text = |s: &String| s.len() + ALLOCATION;
    let names = |n: &[String]| n.iter().map(|s| std::mem::size_of::<String>() + text(s)).sum::<usize>();
    let action = match &spec.action {
        ActionSpace::Discrete { names: n, .. } => names(n),
        ActionSpace::Box { low, high, names: n } => 4 * (low.len() + high.len()) + 2 * ALLOCATION + names(n),
    };
    std::mem::size_of::<EnvSpec>()
        + text(&spec.id)
        + text(&spec.implementation)
        + text(&spec.version)
        + names(&spec.obs_names)
        + action
}

impl EnvRegistry {
    /// A registry that already knows `specs` (the coordinator's native environments).
    pub(crate) fn with(specs: Vec<EnvSpec>) -> EnvRegistry {
        let stored = specs.iter().map(stored_bytes).sum();
        EnvRegistry { specs, stored }
    }

    /// What the known specs hold in memory ([`stored_bytes`]).
    pub(crate) fn stored(&self) -> usize {
        self.stored
    }

    /// What [`EnvRegistry::add`] of `incoming` would add to [`EnvRegistry::stored`]: its specs not known yet,
    /// each key once.
    pub(crate) fn cost(&self, incoming: &[EnvSpec]) -> usize {
        incoming
            .iter()
            .enumerate()
            .filter(|&(i, spec)| {
                let key = EnvKey::of(spec);
                self.get(&key).is_none() && !incoming[..i].iter().any(|s| EnvKey::of(s) == key)
            })
            .map(|(_, spec)| stored_bytes(spec))
            .sum()
    }

    /// The spec registered under `key`.
    pub(crate) fn get(&self, key: &EnvKey) -> Option<&EnvSpec> {
        self.specs
            .iter()
            .find(|s| s.id == key.id && s.implementation == key.implementation && s.version == key.version)
    }

    /// Checks that `incoming` agrees with every known spec and with itself (same key, same spec).
    pub(crate) fn check(&self, incoming: &[EnvSpec]) -> Result<(), ServiceError> {
        for (i, spec) in incoming.iter().enumerate() {
            let key = EnvKey::of(spec);
            let earlier = incoming[..i].iter().find(|s| EnvKey::of(s) == key);
            for known in self.get(&key).into_iter().chain(earlier) {
                if let Some(difference) = spec_difference(known, spec) {
                    return Err(ServiceError::SpecConflict {
                        key: key.to_string(),
                        difference,
                    });
                }
            }
        }
        Ok(())
    }

    /// Adds the specs not known yet (call [`EnvRegistry::check`] first).
    pub(crate) fn add(&mut self, incoming: &[EnvSpec]) {
        for spec in incoming {
            if self.get(&EnvKey::of(spec)).is_none() {
                self.stored += stored_bytes(spec);
                self.specs.push(spec.clone());
            }
        }
    }

    /// Forgets the spec of `key` (the scheduler keeps the native and the run's keys).
    pub(crate) fn remove(&mut self, key: &EnvKey) {
        let stored = &mut self.stored;
        self.specs.retain(|s| {
            let gone = s.id == key.id && s.implementation == key.implementation && s.version == key.version;
            if gone {
                *stored -= stored_bytes(s);
            }
            !gone
        });
    }

    /// The first spec (in registration order) that answers `query`.
    pub(crate) fn find(&self, query: &EnvQuery) -> Option<&EnvSpec> {
        self.specs.iter().find(|s| query.matches(s))
    }
}

/// How two specs of one key differ, in words naming the first difference, or `None` if they are equal.
pub(crate) fn spec_difference(known: &EnvSpec, new: &EnvSpec) -> Option<String> {
    if known.obs_names.len() != new.obs_names.len() {
        return Some(format!(
            "observation has {} dimensions, the registered spec has {}",
            new.obs_names.len(),
            known.obs_names.len()
        ));
    }
    if known.obs_names != new.obs_names {
        return Some(format!(
            "observation names [{}] differ from the registered [{}]",
            new.obs_names.join(", "),
            known.obs_names.join(", ")
        ));
    }
    if known.max_episode_steps != new.max_episode_steps {
        return Some(format!(
            "max_episode_steps {} differs from the registered {}",
            new.max_episode_steps, known.max_episode_steps
        ));
    }
    if known.action != new.action {
        return Some(format!(
            "action space {} differs from the registered {}",
            describe_action(&new.action),
            describe_action(&known.action)
        ));
    }
    None
}

/// A compact description of an action space for error messages.
pub(crate) fn describe_action(action: &ActionSpace) -> String {
    match action {
        ActionSpace::Discrete { n, names } => format!("discrete {n} [{}]", names.join(", ")),
        ActionSpace::Box { low, high, names } => {
            let dims: Vec<String> = names
                .iter()
                .zip(low.iter().zip(high))
                .map(|(n, (l, h))| format!("{n} in [{l}, {h}]"))
                .collect();
            format!("box [{}]", dims.join(", "))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(steps: u32) -> EnvSpec {
        EnvSpec {
            id: "Hopper-v5".into(),
            implementation: "gymnasium".into(),
            version: "1.4.0".into(),
            obs_names: vec!["a".into(), "b".into()],
            action: ActionSpace::Box {
                low: vec![-1.0],
                high: vec![1.0],
                names: vec!["u".into()],
            },
            max_episode_steps: steps,
        }
    }

    #[test]
    fn a_conflicting_spec_is_rejected_naming_the_difference() {
        let mut reg = EnvRegistry::default();
        reg.check(&[spec(1000)]).expect("first registration is fine");
        reg.add(&[spec(1000)]);
        reg.check(&[spec(1000)]).expect("same spec again is fine");
        let err = reg.check(&[spec(500)]).expect_err("different time limit");
        let msg = err.to_string();
        assert!(
            msg.contains("Hopper-v5 (gymnasium 1.4.0)") && msg.contains("max_episode_steps 500"),
            "{msg}"
        );
        let err = EnvRegistry::default()
            .check(&[spec(1), spec(2)])
            .expect_err("self-conflict");
        assert!(err.to_string().contains("max_episode_steps"), "{err}");
    }

    #[test]
    fn queries_match_by_id_and_optional_implementation() {
        let reg = EnvRegistry::with(vec![spec(1000)]);
        let any = EnvQuery {
            id: "Hopper-v5".into(),
            implementation: None,
        };
        assert!(reg.find(&any).is_some());
        let native = EnvQuery {
            id: "Hopper-v5".into(),
            implementation: Some("gprl-native".into()),
        };
        assert!(reg.find(&native).is_none());
    }
}

//! The one error of a configuration section: which key, its value, and what is allowed. Every section that
//! checks itself ([`crate::search::EvolutionConfig::validate`], the bandit's, the tunings', MAP-Elites', …) says
//! what is wrong with it, and the run's configuration reports it as it is.

use std::fmt::Display;

/// A key whose value is outside what is allowed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{key} = {value}: {message}")]
pub(crate) struct Invalid {
    /// The key, e.g. `evolution.mu`.
    pub key: &'static str,
    /// Its value as written.
    pub value: String,
    /// What is allowed.
    pub message: String,
}

impl Invalid {
    /// `key = value` is not allowed, for `message`.
    pub(crate) fn new(key: &'static str, value: &dyn Display, message: impl Into<String>) -> Invalid {
        Invalid {
            key,
            value: value.to_string(),
            message: message.into(),
        }
    }
}

impl From<(&'static str, String, String)> for Invalid {
    fn from((key, value, message): (&'static str, String, String)) -> Invalid {
        Invalid { key, value, message }
    }
}

//! The shared-token check: a worker must quote the run's token when one is configured. The comparison
//! takes the same time wherever the first difference is, so the token cannot be guessed byte by byte.

use super::status::ServiceError;

/// The coordinator's token policy.
#[derive(Clone, Default)]
pub(crate) struct Auth {
    token: Option<String>,
}

impl std::fmt::Debug for Auth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print the secret.
        f.debug_struct("Auth")
            .field("token", &self.token.as_ref().map(|_| "<set>"))
            .finish()
    }
}

impl Auth {
    /// Requires `token` when it is `Some`.
    pub(crate) fn new(token: Option<String>) -> Auth {
        Auth { token }
    }

    /// True when a token is required.
    pub(crate) fn required(&self) -> bool {
        self.token.is_some()
    }

    /// Accepts `presented` if no token is configured or it equals the configured one.
    pub(crate) fn check(&self, presented: &str) -> Result<(), ServiceError> {
        let Some(expected) = &self.token else {
            return Ok(());
        };
        if presented.is_empty() {
            return Err(ServiceError::Unauthenticated(
                "this coordinator requires a token and the worker sent none (start the worker with --token-file)"
                    .into(),
            ));
        }
        if !constant_time_eq(expected.as_bytes(), presented.as_bytes()) {
            return Err(ServiceError::Unauthenticated(
                "the worker's token does not match the coordinator's (check --token-file on both sides)".into(),
            ));
        }
        Ok(())
    }
}

/// Equality of two byte strings in time that depends only on their lengths.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_checked_only_when_configured() {
        assert!(Auth::new(None).check("").is_ok());
        let auth = Auth::new(Some("s3cret".into()));
        assert!(auth.check("s3cret").is_ok());
        let none = auth.check("").expect_err("missing token");
        assert!(none.to_string().contains("sent none"));
        let wrong = auth.check("s3creT").expect_err("wrong token");
        assert!(wrong.to_string().contains("does not match"));
        assert!(auth.check("s3cret-longer").is_err());
        assert!(!format!("{auth:?}").contains("s3cret"));
    }
}

//! Checking a coordinator URL before any connection is tried: `http://HOST:PORT` or `https://HOST:PORT`,
//! with a host and an explicit port (a coordinator has no default port), so a typo is reported at once
//! instead of as a connection that keeps failing.

use super::RemoteError;

/// The parts of a checked coordinator URL.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CoordinatorUrl {
    /// True for `https://`.
    pub https: bool,
    /// The host name or address (IPv6 addresses without their brackets).
    pub host: String,
    /// The port.
    pub port: u16,
}

/// Checks that `url` is `http(s)://HOST:PORT` (optionally followed by `/`), naming what is wrong if not.
pub fn check_coordinator_url(url: &str) -> Result<CoordinatorUrl, RemoteError> {
    let bad = |why: &str| RemoteError::Config(format!("coordinator URL `{url}` {why} (expected http://HOST:PORT)"));
    let trimmed = url.trim();
    let (https, rest) = if let Some(rest) = trimmed.strip_prefix("https://") {
        (true, rest)
    } else if let Some(rest) = trimmed.strip_prefix("http://") {
        (false, rest)
    } else {
        return Err(bad("must start with http:// or https://"));
    };
    let (authority, path) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    if !(path.is_empty() || path == "/") {
        return Err(bad("has a path; give only the scheme, host and port"));
    }
    if authority.contains('@') {
        return Err(bad("has user information; pass the token with --token-file instead"));
    }
    // An IPv6 address is bracketed: the port separator is the colon after the closing bracket.
    let (host, port) = if let Some(inner) = authority.strip_prefix('[') {
        let Some((host, after)) = inner.split_once(']') else {
            return Err(bad("has an unclosed `[` in its host"));
        };
        (host, after.strip_prefix(':'))
    } else {
        match authority.rsplit_once(':') {
            Some((host, port)) => (host, Some(port)),
            None => (authority, None),
        }
    };
    if host.is_empty() {
        return Err(bad("has no host"));
    }
    let port = match port {
        None | Some("") => return Err(bad("has no port")),
        Some(p) => p,
    };
    let port: u16 = port
        .parse()
        .ok()
        .filter(|&p| p != 0)
        .ok_or_else(|| bad(&format!("has port `{port}`, not a number from 1 to 65535")))?;
    Ok(CoordinatorUrl {
        https,
        host: host.to_string(),
        port,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error_of(url: &str) -> String {
        check_coordinator_url(url).expect_err(url).to_string()
    }

    #[test]
    fn good_urls_give_their_parts() {
        let u = check_coordinator_url("http://127.0.0.1:50051").unwrap();
        assert_eq!((u.https, u.host.as_str(), u.port), (false, "127.0.0.1", 50051));
        let u = check_coordinator_url("https://coord.example:443/").unwrap();
        assert_eq!((u.https, u.host.as_str(), u.port), (true, "coord.example", 443));
        let u = check_coordinator_url("http://[::1]:7").unwrap();
        assert_eq!((u.host.as_str(), u.port), ("::1", 7));
    }

    #[test]
    fn bad_urls_name_what_is_missing() {
        assert!(error_of("http://127.0.0.1:").contains("has no port"));
        assert!(error_of("http://127.0.0.1").contains("has no port"));
        assert!(error_of("http://[::1]").contains("has no port"));
        assert!(error_of("http://:50051").contains("has no host"));
        assert!(error_of("127.0.0.1:50051").contains("must start with http:// or https://"));
        assert!(error_of("grpc://h:1").contains("must start with http://"));
        assert!(error_of("http://h:0").contains("port `0`"));
        assert!(error_of("http://h:99999").contains("port `99999`"));
        assert!(error_of("http://h:1x").contains("port `1x`"));
        assert!(error_of("http://h:1/v1").contains("has a path"));
        assert!(error_of("http://u:p@h:1").contains("user information"));
        assert!(error_of("http://[::1:5").contains("unclosed"));
        assert!(error_of("http://127.0.0.1:").contains("`http://127.0.0.1:`"));
    }
}

//! Checking a coordinator URL before any connection is tried: `http://HOST:PORT` or `https://HOST:PORT`,
//! with a host and an explicit port (a coordinator has no default port), so a typo is reported at once
//! instead of as a connection that keeps failing.

use http::Uri;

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
///
/// The URL is parsed by `http::Uri`, the parser tonic's `Endpoint` uses, so what passes here also connects.
pub fn check_coordinator_url(url: &str) -> Result<CoordinatorUrl, RemoteError> {
    let bad = |why: &str| RemoteError::Config(format!("coordinator URL `{url}` {why} (expected http://HOST:PORT)"));
    let trimmed = url.trim();
    // The scheme as written: `Uri` would also take `HTTP://`, and the Python worker does not.
    let (https, rest) = match trimmed.split_once("://") {
        Some(("https", rest)) => (true, rest),
        Some(("http", rest)) => (false, rest),
        _ => return Err(bad("must start with http:// or https://")),
    };
    let uri: Uri = trimmed.parse().map_err(|e| {
        if rest.is_empty() || rest == "/" {
            bad("has no host")
        } else if rest.starts_with('/') {
            bad("has a path; give only the scheme, host and port")
        } else if rest.contains('[') && !rest.contains(']') {
            bad("has an unclosed `[` in its host")
        } else {
            bad(&format!("is not a valid URL ({e})"))
        }
    })?;
    // `Uri` drops a fragment without a word; it is no more wanted than a path.
    if uri.path_and_query().is_some_and(|p| p.as_str() != "/") || trimmed.contains('#') {
        return Err(bad("has a path; give only the scheme, host and port"));
    }
    let authority = uri.authority().map_or("", |a| a.as_str());
    if authority.contains('@') {
        return Err(bad("has user information; pass the token with --token-file instead"));
    }
    // With no user information the authority is the host (IPv6 in brackets), then `:PORT`. The port is read
    // from the text after the host, not `Uri::port`, so a bad one can be quoted.
    let host = uri.host().unwrap_or("");
    let port = authority
        .strip_prefix(host)
        .and_then(|r| r.strip_prefix(':'))
        .filter(|p| !p.is_empty());
    let host = host.strip_prefix('[').and_then(|h| h.strip_suffix(']')).unwrap_or(host);
    if host.is_empty() {
        return Err(bad("has no host"));
    }
    let port = port.ok_or_else(|| bad("has no port"))?;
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

    #[test]
    fn edge_cases_keep_their_answers() {
        assert!(error_of("HTTP://h:1").contains("must start with http://"));
        assert!(error_of("http:/h:1").contains("must start with http://"));
        assert!(error_of("http://").contains("has no host"));
        assert!(error_of("http:///").contains("has no host"));
        assert!(error_of("http:///x").contains("has a path"));
        assert!(error_of("http://[::1]").contains("has no port"));
        assert!(error_of("http://[::1]:").contains("has no port"));
        assert!(error_of("http://[::1]x:5").contains("has no port"));
        assert!(error_of("http://h:65536").contains("port `65536`"));
        assert!(error_of("http://h:1?x").contains("has a path"));
        assert!(error_of("http://h:1#f").contains("has a path"));
        assert!(error_of("http://h:1/?").contains("has a path"));
        assert!(error_of("http://@h:1").contains("user information"));
        // What `Uri` (and so tonic's `Endpoint`) cannot parse is refused here already.
        assert!(error_of("http://h:1:2").contains("is not a valid URL"));
        assert!(error_of("http://h x:1").contains("is not a valid URL"));
        let u = check_coordinator_url("  https://[fe80::1%25eth0]:5/ ").unwrap();
        assert_eq!((u.https, u.host.as_str(), u.port), (true, "fe80::1%25eth0", 5));
        assert_eq!(check_coordinator_url("http://h:01").unwrap().port, 1);
    }
}

//! Telling a TLS/plain mismatch from an unreachable coordinator. A plain-text worker talking to a TLS
//! coordinator (or the reverse) sees only "h2 protocol error" or "transport error", which look like a network
//! fault and would be retried for the whole reconnect timeout. When a registration fails that way, the worker
//! asks the port directly what it speaks, and a mismatch stops it at once with the fix.

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// What a port answered to the HTTP/2 client preface.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Speaks {
    /// A TLS record (a TLS server rejecting a plain-text hello answers with an alert record).
    Tls,
    /// Anything else: an HTTP/2 SETTINGS frame from a plain gRPC server, or nothing.
    Other,
}

/// How long the probe waits for the port's first bytes.
const PROBE_TIMEOUT: Duration = Duration::from_secs(2);

/// Sends the HTTP/2 client preface to `host:port` and classifies the first bytes of the answer; `None` when
/// the port cannot be reached (then the failure is the network's, and retrying is right).
pub async fn probe(host: &str, port: u16) -> Option<Speaks> {
    let attempt = async {
        let mut stream = TcpStream::connect((host, port)).await.ok()?;
        stream.write_all(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n").await.ok()?;
        let mut head = [0u8; 3];
        let n = stream.read(&mut head).await.ok()?;
        Some(classify(&head[..n]))
    };
    tokio::time::timeout(PROBE_TIMEOUT, attempt).await.ok().flatten()
}

/// A TLS record starts with its content type (alert 0x15 or handshake 0x16) and the major version 3.
pub fn classify(head: &[u8]) -> Speaks {
    match head {
        [0x15 | 0x16, 0x03, ..] => Speaks::Tls,
        _ => Speaks::Other,
    }
}

/// Whether a failed TLS connection's error says the peer answered in plain text (rustls's words for a
/// record that is not TLS).
pub fn plain_peer(error: &str) -> bool {
    let e = error.to_ascii_lowercase();
    e.contains("invalidcontenttype") || e.contains("corrupt message") || e.contains("wrong version number")
}

/// Whether a failed TLS connection's error says this worker refused the coordinator's certificate (rustls's
/// words: wrong authority, wrong name, a CA certificate used as the server's own, expired): a setting to fix,
/// which retrying cannot.
pub fn certificate_refused(error: &str) -> bool {
    error.to_ascii_lowercase().contains("invalid peer certificate")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rustls_certificate_errors_are_recognised() {
        assert!(certificate_refused(
            "transport error: tls handshake eof: invalid peer certificate: UnknownIssuer"
        ));
        assert!(certificate_refused(
            "invalid peer certificate: Other(CaUsedAsEndEntity)"
        ));
        assert!(!certificate_refused(
            "tcp connect error: Connection refused (os error 111)"
        ));
    }

    #[test]
    fn tls_records_are_told_from_http2_frames() {
        // A TLS alert (fatal, decode_error) and a handshake record.
        assert_eq!(classify(&[0x15, 0x03, 0x03]), Speaks::Tls);
        assert_eq!(classify(&[0x16, 0x03, 0x01]), Speaks::Tls);
        // An HTTP/2 SETTINGS frame starts with a 24-bit length (e.g. 0x00 0x00 0x12).
        assert_eq!(classify(&[0x00, 0x00, 0x12]), Speaks::Other);
        assert_eq!(classify(&[]), Speaks::Other);
    }

    #[test]
    fn rustls_plain_text_errors_are_recognised() {
        assert!(plain_peer(
            "transport error: received corrupt message of type InvalidContentType"
        ));
        assert!(!plain_peer("connection refused"));
    }
}

//! Worker credentials: identities the coordinator's operator issues, one per worker (`gprl credential`), so that
//! verification counts parties and not sessions (docs/protocol.md, "Trust model"). A credential reads
//! `gprl1:<name>:<role>:<mac>`, where the role is `worker` or `trusted` and the MAC is HMAC-SHA256 of the part
//! before it under a key only the coordinator holds (`gprl train --credential-key`): a token holder cannot make
//! one up, and checking one at registration needs no table of issued credentials.

use sha2::{Digest, Sha256};

use super::quorum::Party;

/// The version prefix of a credential.
const PREFIX: &str = "gprl1";
/// Longest credential name.
const MAX_NAME: usize = 64;

/// Why a credential cannot be issued or is refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub(crate) enum CredentialError {
    /// The name is empty, too long, or holds other characters than letters, digits, `.`, `_` and `-`.
    #[error("a credential name is 1 to {MAX_NAME} letters, digits, '.', '_' or '-'; got {0:?}")]
    BadName(String),
    /// The text is not of the form `gprl1:<name>:<worker|trusted>:<64 hex digits>`.
    #[error(
        "the worker's credential is not of the form gprl1:NAME:worker|trusted:MAC (copy the line `gprl credential` printed)"
    )]
    Malformed,
    /// The MAC does not match: issued under another key, or edited.
    #[error("the worker's credential was not issued with this coordinator's --credential-key (or was edited)")]
    Forged,
    /// A credential came and the coordinator has no key to check it with.
    #[error("the worker presents a credential, and this coordinator has no --credential-key to check it with")]
    NoKey,
}

/// The coordinator's key for worker credentials; its `Debug` never shows it.
#[derive(Clone)]
pub struct CredentialKey(Vec<u8>);

impl std::fmt::Debug for CredentialKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("CredentialKey(<secret>)")
    }
}

impl CredentialKey {
    /// A key of these bytes (a key file's contents).
    pub(crate) fn new(bytes: Vec<u8>) -> CredentialKey {
        CredentialKey(bytes)
    }

    /// The credential of worker `name`, a referee when `trusted`.
    pub(crate) fn issue(&self, name: &str, trusted: bool) -> Result<String, CredentialError> {
        if name.is_empty()
            || name.len() > MAX_NAME
            || !name.bytes().all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b))
        {
            return Err(CredentialError::BadName(name.to_string()));
        }
        let body = format!("{PREFIX}:{name}:{}", if trusted { "trusted" } else { "worker" });
        Ok(format!("{body}:{}", hex::encode(hmac_sha256(&self.0, body.as_bytes()))))
    }
}

/// The party a registration's `credential` stands for: [`Party::Anonymous`] without one, the named party or a
/// referee for a credential issued under `key`; anything else is refused.
pub(crate) fn identify(key: Option<&CredentialKey>, credential: &str) -> Result<Party, CredentialError> {
    if credential.is_empty() {
        return Ok(Party::Anonymous);
    }
    let key = key.ok_or(CredentialError::NoKey)?;
    let (body, mac) = credential.rsplit_once(':').ok_or(CredentialError::Malformed)?;
    let mut parts = body.split(':');
    let (Some(PREFIX), Some(name), Some(role), None) = (parts.next(), parts.next(), parts.next(), parts.next()) else {
        return Err(CredentialError::Malformed);
    };
    let trusted = match role {
        "worker" => false,
        "trusted" => true,
        _ => return Err(CredentialError::Malformed),
    };
    let expected = key.issue(name, trusted).map_err(|_| CredentialError::Malformed)?;
    // Compared in time that depends only on the lengths, so a MAC cannot be guessed digit by digit.
    let same = expected.len() == credential.len()
        && expected
            .bytes()
            .zip(credential.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0;
    if !same {
        return Err(if mac.len() == 64 && mac.bytes().all(|b| b.is_ascii_hexdigit()) {
            CredentialError::Forged
        } else {
            CredentialError::Malformed
        });
    }
    Ok(if trusted {
        Party::Referee
    } else {
        Party::Named(name.to_string())
    })
}

/// HMAC-SHA256 (RFC 2104) of `message` under `key`.
fn hmac_sha256(key: &[u8], message: &[u8]) -> [u8; 32] {
    const BLOCK: usize = 64;
    let mut block = [0u8; BLOCK];
    if key.len() > BLOCK {
        block[..32].copy_from_slice(&Sha256::digest(key));
    } else {
        block[..key.len()].copy_from_slice(key);
    }
    let pad = |byte: u8| block.map(|b| b ^ byte);
    let inner = Sha256::new().chain_update(pad(0x36)).chain_update(message).finalize();
    Sha256::new()
        .chain_update(pad(0x5c))
        .chain_update(inner)
        .finalize()
        .into()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hmac_matches_rfc_4231() {
        // Test case 2 (a short key) and test case 6 (a key longer than the block).
        assert_eq!(
            hex::encode(hmac_sha256(b"Jefe", b"what do ya want for nothing?")),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
        assert_eq!(
            hex::encode(hmac_sha256(
                &[0xaa; 131],
                b"Test Using Larger Than Block-Size Key - Hash Key First"
            )),
            "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54"
        );
    }

    #[test]
    fn an_issued_credential_names_its_party_and_nothing_else_passes() {
        let key = CredentialKey::new(b"coordinator secret".to_vec());
        let alice = key.issue("alice", false).unwrap();
        let referee = key.issue("ref-1", true).unwrap();
        assert!(alice.starts_with("gprl1:alice:worker:"), "{alice}");
        assert_eq!(identify(Some(&key), &alice), Ok(Party::Named("alice".into())));
        assert_eq!(identify(Some(&key), &referee), Ok(Party::Referee));
        assert_eq!(identify(Some(&key), ""), Ok(Party::Anonymous));
        assert_eq!(identify(None, ""), Ok(Party::Anonymous));
        assert_eq!(identify(None, &alice), Err(CredentialError::NoKey));
        // Another key's credential, a renamed one, a promoted one and junk.
        let other = CredentialKey::new(b"another secret".to_vec())
            .issue("alice", false)
            .unwrap();
        assert_eq!(identify(Some(&key), &other), Err(CredentialError::Forged));
        let renamed = alice.replacen("alice", "bob", 1);
        assert_eq!(identify(Some(&key), &renamed), Err(CredentialError::Forged));
        let promoted = alice.replacen(":worker:", ":trusted:", 1);
        assert_eq!(identify(Some(&key), &promoted), Err(CredentialError::Forged));
        for junk in [
            "alice",
            "gprl1:alice:worker",
            "gprl1:a:b:worker:00",
            "gprl1:alice:admin:00",
            "x:y:z:w",
        ] {
            assert_eq!(identify(Some(&key), junk), Err(CredentialError::Malformed), "{junk}");
        }
        assert!(matches!(
            key.issue("no spaces", false),
            Err(CredentialError::BadName(_))
        ));
        assert!(matches!(key.issue("", false), Err(CredentialError::BadName(_))));
    }
}

//! Admission to a show (pure but for the nonce's randomness): a show key
//! shared by everyone who belongs to the show, and the proof a participant
//! gives that it holds it.
//!
//! When the server has a key it opens every connection with
//! `challenge:NONCE;`, 16 fresh random bytes in hex. A participant answers
//! after its hello with `auth:PROOF;`, PROOF the HMAC-SHA-256 under the key
//! of `chorus-auth-1:NONCE:NAME:ROLE`, in hex. The nonce makes each proof
//! good for one connection only (a captured proof replayed on another
//! connection meets another nonce), and the name and role inside it mean
//! that a participant admitted as a robot cannot say hello again as the
//! leader on the same proof. The key never crosses the network and never
//! appears in a log or an error.

use std::fmt;
use std::path::Path;

use hmac::{Hmac, Mac};
use sha2::Sha256;

use super::Role;

/// The shortest key accepted, bytes.
pub const MIN_KEY_LEN: usize = 16;

/// Bytes in a nonce (32 hex characters on the wire).
pub const NONCE_LEN: usize = 16;

/// A show's key. Its `Debug` says nothing of it.
#[derive(Clone, PartialEq, Eq)]
pub struct ShowKey(Vec<u8>);

impl fmt::Debug for ShowKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("ShowKey(…)")
    }
}

/// Why a key file cannot serve.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// It could not be read.
    #[error("the show key {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// It is too short to be a secret.
    #[error("the show key {path} holds {len} bytes; at least {MIN_KEY_LEN} are needed (e.g. `head -c 32 /dev/urandom | base64 > {path}`)")]
    TooShort {
        /// The file.
        path: String,
        /// Its length, trimmed.
        len: usize,
    },
}

impl ShowKey {
    /// A key from its bytes; `None` if shorter than [`MIN_KEY_LEN`].
    pub fn new(bytes: &[u8]) -> Option<Self> {
        (bytes.len() >= MIN_KEY_LEN).then(|| Self(bytes.to_vec()))
    }

    /// A fresh random key of 32 bytes, for a process that runs both the
    /// server and the participant that proves it (the studio's leader).
    pub fn generate() -> Result<Self, getrandom::Error> {
        let mut bytes = [0u8; 32];
        getrandom::fill(&mut bytes)?;
        Ok(Self(bytes.to_vec()))
    }

    /// The key in `path`: its contents, surrounding whitespace trimmed.
    pub fn from_file(path: &Path) -> Result<Self, KeyError> {
        let shown = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| KeyError::Read {
            path: shown.clone(),
            source,
        })?;
        let trimmed = bytes.trim_ascii();
        Self::new(trimmed).ok_or(KeyError::TooShort {
            path: shown,
            len: trimmed.len(),
        })
    }

    fn mac(&self, nonce: &str, name: &str, role: Role) -> Hmac<Sha256> {
        // HMAC takes a key of any length.
        let mut mac = <Hmac<Sha256> as Mac>::new_from_slice(&self.0).unwrap_or_else(|_| unreachable!());
        mac.update(format!("chorus-auth-1:{nonce}:{name}:{}", role.as_str()).as_bytes());
        mac
    }

    /// The proof for `nonce` of a participant that said hello as `name`,
    /// `role`: 64 hex characters.
    pub fn prove(&self, nonce: &str, name: &str, role: Role) -> String {
        hex(&self.mac(nonce, name, role).finalize().into_bytes())
    }

    /// Whether `proof` is the proof for `nonce`, `name`, `role`, compared in
    /// constant time.
    pub fn verify(&self, nonce: &str, name: &str, role: Role, proof: &str) -> bool {
        match unhex(proof) {
            Some(bytes) => self.mac(nonce, name, role).verify_slice(&bytes).is_ok(),
            None => false,
        }
    }
}

/// A fresh nonce from the operating system's generator, in hex.
pub fn fresh_nonce() -> Result<String, getrandom::Error> {
    let mut bytes = [0u8; NONCE_LEN];
    getrandom::fill(&mut bytes)?;
    Ok(hex(&bytes))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if s.len() % 2 != 0 {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

/// Whether `s` is a nonce or a proof as the wire carries them: 2 to 128
/// lowercase hex characters.
pub(crate) fn valid_hex(s: &str) -> bool {
    (2..=128).contains(&s.len())
        && s.len() % 2 == 0
        && s.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(k: &str) -> ShowKey {
        ShowKey::new(k.as_bytes()).expect("key")
    }

    #[test]
    fn a_proof_holds_for_its_nonce_name_and_role_only() {
        let k = key("a show key of the spring tour");
        let nonce = fresh_nonce().expect("nonce");
        assert_eq!(nonce.len(), 2 * NONCE_LEN);
        assert_ne!(nonce, fresh_nonce().expect("nonce"), "two nonces alike");
        let proof = k.prove(&nonce, "nao3", Role::Robot);
        assert_eq!(proof.len(), 64);
        assert!(valid_hex(&proof));
        assert!(k.verify(&nonce, "nao3", Role::Robot, &proof));
        let other = fresh_nonce().expect("nonce");
        assert!(
            !k.verify(&other, "nao3", Role::Robot, &proof),
            "replayed on another nonce"
        );
        assert!(!k.verify(&nonce, "nao3", Role::Leader, &proof), "promoted itself");
        assert!(!k.verify(&nonce, "nao4", Role::Robot, &proof), "another name");
        assert!(!key("another show's key, longer").verify(&nonce, "nao3", Role::Robot, &proof));
        assert!(!k.verify(&nonce, "nao3", Role::Robot, "zz"));
        // The example in docs/protocol.md (made with Python's hmac module).
        assert_eq!(
            key("the spring tour's show key").prove("0f1e2d3c4b5a69788796a5b4c3d2e1f0", "nao3", Role::Robot),
            "ef41cb817a746f6cb91c1845b258f8cc7f4f5f3b0cabecff2acf2bdea3b44731"
        );
        // HMAC-SHA-256 itself: RFC 4231, test case 2.
        let mut mac = <Hmac<Sha256> as Mac>::new_from_slice(b"Jefe").expect("mac");
        mac.update(b"what do ya want for nothing?");
        assert_eq!(
            hex(&mac.finalize().into_bytes()),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
    }

    #[test]
    fn a_short_or_missing_key_file_is_refused_without_its_contents() {
        assert!(ShowKey::new(b"short").is_none());
        let dir = std::env::temp_dir().join(format!("chorus-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let short = dir.join("short.key");
        std::fs::write(&short, "secret\n").expect("write");
        let e = ShowKey::from_file(&short).expect_err("short").to_string();
        assert!(e.contains("holds 6 bytes") && !e.contains("secret"), "{e}");
        let good = dir.join("good.key");
        std::fs::write(&good, "  0123456789abcdef0123\n").expect("write");
        assert_eq!(ShowKey::from_file(&good).expect("good"), key("0123456789abcdef0123"));
        assert!(format!("{:?}", key("0123456789abcdef0123")).contains('…'));
        assert!(ShowKey::from_file(&dir.join("none.key")).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

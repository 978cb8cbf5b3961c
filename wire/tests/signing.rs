//! Weights signatures through the wire format, and the key files: written, read back, refused
//! when they are not what they claim.

use std::path::PathBuf;

use lac_wire::msg::{Weights, WireSpaces, decode_weights, encode_weights};
use lac_wire::signing::{self, KeyError, SignatureError};

fn spaces() -> WireSpaces {
    WireSpaces {
        motion_dim: 38,
        force_steps: 25,
        force_channels: 3,
        action_dim: 9,
    }
}

fn weights() -> Weights {
    Weights::new(12, 1200, "sac", spaces(), (0..=255).collect())
}

/// A fresh directory under the target directory, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("lac-signing-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn a_signature_survives_the_wire_and_binds_version_updates_and_weights() {
    let key = signing::generate().expect("key");
    let public = key.verifying_key();
    let mut w = weights();
    signing::sign(&mut w, &key);
    let back = decode_weights(&encode_weights(&w)).expect("decode");
    assert_eq!(signing::verify(&back, &public), Ok(()));

    let mut relabelled = back.clone();
    relabelled.policy_version += 1;
    assert_eq!(
        signing::verify(&relabelled, &public),
        Err(SignatureError::Invalid)
    );
    let mut recounted = back.clone();
    recounted.updates -= 1;
    assert_eq!(
        signing::verify(&recounted, &public),
        Err(SignatureError::Invalid)
    );
    // Other weights under the old signature: rehashed so that the frame decodes.
    let mut swapped = Weights::new(12, 1200, "sac", spaces(), vec![9; 256]);
    swapped.signature = back.signature.clone();
    let swapped = decode_weights(&encode_weights(&swapped)).expect("decode");
    assert_eq!(
        signing::verify(&swapped, &public),
        Err(SignatureError::Invalid)
    );

    let other = signing::generate().expect("key").verifying_key();
    assert_eq!(signing::verify(&back, &other), Err(SignatureError::Invalid));
    let mut short = back.clone();
    short.signature = Some(vec![0; 63]);
    assert_eq!(
        signing::verify(&short, &public),
        Err(SignatureError::Malformed { len: 63 })
    );
    let mut unsigned = back;
    unsigned.signature = None;
    assert_eq!(
        signing::verify(&unsigned, &public),
        Err(SignatureError::Unsigned)
    );
}

#[test]
fn signed_bytes_are_the_documented_layout() {
    let w = weights();
    let bytes = signing::signed_bytes(&w);
    assert_eq!(&bytes[..13], b"lac-weights/1");
    assert_eq!(bytes[13..21], 12u64.to_le_bytes());
    assert_eq!(bytes[21..29], 1200u64.to_le_bytes());
    assert_eq!(bytes[29..], w.sha256);
}

#[test]
fn a_key_pair_is_written_read_back_and_never_overwritten() {
    let dir = TempDir::new("pair");
    let key = signing::generate().expect("key");
    let (secret, public) = signing::write_key_pair(&dir.0, "learner", &key).expect("write");
    assert_eq!(secret, dir.0.join("learner.key"));
    assert_eq!(public, dir.0.join("learner.pub"));
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt as _;
        let mode = std::fs::metadata(&secret)
            .expect("metadata")
            .permissions()
            .mode();
        assert_eq!(
            mode & 0o777,
            0o600,
            "the secret key is readable by its owner only"
        );
    }
    let text = std::fs::read_to_string(&public).expect("read");
    assert!(text.starts_with("lac-ed25519-public ") && text.len() == 19 + 64 + 1);

    let read = signing::read_signing_key(&secret).expect("secret back");
    assert_eq!(read.to_bytes(), key.to_bytes());
    let read_public = signing::read_verifying_key(&public).expect("public back");
    assert_eq!(read_public, key.verifying_key());

    let again = signing::generate().expect("key");
    match signing::write_key_pair(&dir.0, "learner", &again) {
        Err(KeyError::Exists { path }) => assert_eq!(path, secret),
        other => panic!("overwrote a key: {other:?}"),
    }
    assert_eq!(
        signing::read_signing_key(&secret)
            .expect("secret")
            .to_bytes(),
        key.to_bytes(),
        "the first key is untouched"
    );
}

#[test]
fn the_wrong_file_is_an_error_naming_it_and_the_expected_form() {
    let dir = TempDir::new("wrong");
    let key = signing::generate().expect("key");
    let (secret, public) = signing::write_key_pair(&dir.0, "learner", &key).expect("write");

    let err = signing::read_signing_key(&public).expect_err("a public key is not a secret key");
    assert_eq!(
        err.to_string(),
        format!(
            "{}: not a secret key file: expected one line `lac-ed25519-secret <64 hex digits>`",
            public.display()
        )
    );
    assert!(matches!(
        signing::read_verifying_key(&secret),
        Err(KeyError::Format {
            expected: "public",
            ..
        })
    ));
    for (name, text) in [
        ("short", "lac-ed25519-public abcd\n"),
        (
            "not-hex",
            &format!("lac-ed25519-public {}\n", "zz".repeat(32)),
        ),
        (
            "two-lines",
            &format!(
                "lac-ed25519-public {0}\nlac-ed25519-public {0}\n",
                "00".repeat(32)
            ),
        ),
        ("empty", ""),
    ] {
        let path = dir.0.join(format!("{name}.pub"));
        std::fs::write(&path, text).expect("write");
        assert!(
            matches!(
                signing::read_verifying_key(&path),
                Err(KeyError::Format { .. })
            ),
            "{name} was accepted"
        );
    }
    let missing = dir.0.join("missing.pub");
    let err = signing::read_verifying_key(&missing).expect_err("missing");
    assert!(err.to_string().starts_with(&missing.display().to_string()));
}

//! Tests of plan signing: round trips, every kind of tampering, key files as openssl writes
//! them, and the key choice rule.

use super::*;
#[cfg(feature = "zenoh")]
use crate::net::{NetConfig, ATTACHED_DEFAULTS};
use crate::v1::{Header, JointPlan, JointPoint};
use prost::Message;

/// A key pair written by `openssl genpkey -algorithm ed25519` / `openssl pkey -pubout`.
const OPENSSL_PRIVATE: &str = "-----BEGIN PRIVATE KEY-----
MC4CAQAwBQYDK2VwBCIEIAJiCPquInElnOHDDG/s2c1pWZPDW/AZrCy3C++RpPtA
-----END PRIVATE KEY-----
";
const OPENSSL_PUBLIC: &str = "-----BEGIN PUBLIC KEY-----
MCowBQYDK2VwAyEAjzVMlsmsvm5V3oW7RUPzw+7IA/MlWcwsoe3XyteoC3k=
-----END PUBLIC KEY-----
";

fn plan(seq: u64) -> Vec<u8> {
    JointPlan {
        header: Some(Header {
            stamp_s: 1.7e9 + seq as f64,
            seq,
            sender: "service".into(),
        }),
        points: vec![JointPoint {
            t_s: 1.7e9,
            q: vec![0.1; 7],
            qd: vec![0.0; 7],
            ..JointPoint::default()
        }],
        ..JointPlan::default()
    }
    .encode_to_vec()
}

#[test]
fn a_signed_plan_verifies_and_still_decodes_as_a_plan() {
    let (signer, _) = PlanSigner::generate().unwrap();
    let mut verifier = PlanVerifier::new(vec![signer.public_key()], "lwr");
    let body = plan(7);
    let wire = signer.sign("lwr", body.clone());
    assert_eq!(wire.len(), body.len() + TRAILER_LEN);
    assert_eq!(verifier.verify(&wire).unwrap(), &body[..]);
    let decoded = JointPlan::decode(&wire[..]).unwrap();
    assert_eq!(decoded.header.unwrap().seq, 7);
    assert_eq!(decoded.signature.len(), SIGNATURE_LEN);
}

#[test]
fn the_header_is_peeked_without_the_knots_and_admitted_bytes_keep_their_proof() {
    let [signer, other] = [(); 2].map(|_| PlanSigner::generate().unwrap().0);
    let wire = signer.sign("lwr", plan(9));
    let header = peek_plan_header(&wire).unwrap().unwrap();
    assert_eq!((header.seq, header.sender.as_str()), (9, "service"));
    // Not a message, or a plan without a header.
    assert!(peek_plan_header(&[0x07, 1, 2, 3]).is_err());
    assert_eq!(
        peek_plan_header(&JointPlan::default().encode_to_vec()),
        Ok(None)
    );
    // Knots that do not decode are not read: the peek still gives the header.
    let mut broken = plan(4);
    broken.extend_from_slice(&[0x1a, 0x02, 0xff, 0xff]); // a knot of two junk bytes
    assert_eq!(peek_plan_header(&broken).unwrap().map(|h| h.seq), Some(4));
    assert!(JointPlan::decode(&broken[..]).is_err());

    let mut verifier = PlanVerifier::new(vec![signer.public_key()], "lwr");
    assert_eq!(verifier.admit(wire.clone()).unwrap().bytes(), &wire[..]);
    let forged = other.sign("lwr", plan(9));
    assert_eq!(verifier.admit(forged), Err(SignatureError::Invalid));
}

#[test]
fn any_altered_byte_another_robot_another_key_or_no_signature_is_refused() {
    let (signer, _) = PlanSigner::generate().unwrap();
    let (other, _) = PlanSigner::generate().unwrap();
    let mut verifier = PlanVerifier::new(vec![signer.public_key()], "lwr");
    let wire = signer.sign("lwr", plan(3));
    for i in 0..wire.len() {
        let mut bad = wire.clone();
        bad[i] ^= 0x01;
        assert!(verifier.verify(&bad).is_err(), "byte {i} altered");
    }
    assert_eq!(
        verifier.verify(&signer.sign("lwr-b", plan(3))),
        Err(SignatureError::Invalid)
    );
    assert_eq!(
        verifier.verify(&other.sign("lwr", plan(3))),
        Err(SignatureError::Invalid)
    );
    assert_eq!(verifier.verify(&plan(3)), Err(SignatureError::Missing));
    assert_eq!(verifier.verify(&[]), Err(SignatureError::Missing));
    // The trailer's shape alone, which the bridge checks on arrival: every signed plan has it,
    // an unsigned one not.
    assert!(has_signature_trailer(&wire));
    assert!(!has_signature_trailer(&plan(3)) && !has_signature_trailer(&[]));
    assert!(!has_signature_trailer(&wire[..wire.len() - 1]));
    // A trailer cut or extended is refused too.
    assert!(verifier.verify(&wire[..wire.len() - 1]).is_err());
    let mut longer = wire.clone();
    longer.push(0);
    assert!(verifier.verify(&longer).is_err());
}

#[test]
fn a_rotation_trusts_both_keys() {
    let (old, _) = PlanSigner::generate().unwrap();
    let (new, _) = PlanSigner::generate().unwrap();
    let mut verifier = PlanVerifier::new(vec![old.public_key(), new.public_key()], "lwr");
    assert!(verifier.verify(&old.sign("lwr", plan(1))).is_ok());
    assert!(verifier.verify(&new.sign("lwr", plan(2))).is_ok());
}

#[test]
fn keys_as_openssl_writes_them_load_and_match() {
    let signer = PlanSigner::from_pem(OPENSSL_PRIVATE).unwrap();
    let key = PlanKey::from_pem(OPENSSL_PUBLIC).unwrap();
    assert_eq!(signer.public_key(), key);
    assert_eq!(PlanKey::from_pem(&key.to_pem()).unwrap(), key);
    assert_eq!(key.fingerprint().len(), 16);
    // Our own PEM round-trips too.
    let (generated, text) = PlanSigner::generate().unwrap();
    assert_eq!(
        PlanSigner::from_pem(&text).unwrap().public_key(),
        generated.public_key()
    );
    // The wrong halves or garbage are refused with a message, never a panic.
    assert!(PlanKey::from_pem(OPENSSL_PRIVATE).is_err());
    assert!(PlanSigner::from_pem(OPENSSL_PUBLIC).is_err());
    assert!(PlanKey::from_pem("not a key").is_err());
    assert!(PlanSigner::from_pem("").is_err());
}

#[test]
fn key_pairs_are_written_once_and_load_back() {
    let dir = std::env::temp_dir().join(format!("proto-keys-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (private, public, key) = write_key_pair(&dir).unwrap();
    assert_eq!(
        PlanSigner::from_pem_file(&private).unwrap().public_key(),
        key
    );
    assert_eq!(load_key(&KeyChoice::File(public)).unwrap(), key);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&private).unwrap().permissions().mode();
        assert_eq!(mode & 0o077, 0, "the private key is the owner's only");
    }
    assert!(write_key_pair(&dir).is_err(), "never overwrites");
    let _ = std::fs::remove_dir_all(&dir);
}

// Resolving a session needs zenoh.
#[cfg(feature = "zenoh")]
#[test]
fn only_loopback_nodes_fall_back_to_the_development_key() {
    let (_, local) = NetConfig::default().resolve(&ATTACHED_DEFAULTS).unwrap();
    assert!(matches!(
        choose_key(None, &local, "--plan-key"),
        Ok(KeyChoice::Dev(_))
    ));
    let (_, remote) = NetConfig::connecting(&["tcp/192.0.2.1:7447"])
        .resolve(&ATTACHED_DEFAULTS)
        .unwrap();
    let err = choose_key(None, &remote, "--plan-key").unwrap_err();
    assert!(err.0.contains("--plan-key"), "{err}");
    let given = Path::new("/etc/skillctl/keys/plan-signing.pub.pem");
    assert_eq!(
        choose_key(Some(given), &remote, "--plan-key").unwrap(),
        KeyChoice::File(given.to_owned())
    );
}

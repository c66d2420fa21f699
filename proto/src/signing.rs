//! Plans authentic end to end: the service signs every `JointPlan`, and the robot bridge
//! executes only plans that verify against the service's public key.
//!
//! # Why
//!
//! Access control at the routers judges *links*, not messages: whoever reaches the robot's
//! network through a permitted link, or through a node configured wrongly, could otherwise
//! command the robot. The robot must not depend on every node of every site being configured
//! right, so what it executes is authenticated end to end.
//!
//! # The signature
//!
//! Ed25519 (RFC 8032, through `ring`) over
//!
//! ```text
//! m = "skillctl/joint_plan/v1" ‖ 0x00 ‖ robot_id ‖ 0x00 ‖ P
//! ```
//!
//! where `P` is the plan's protobuf encoding without its signature. `P`'s header carries the
//! sender, `seq` and stamp, so all three are signed; `robot_id` binds the plan to one robot (a
//! plan for `lwr-a` does not verify at `lwr-b`). The signature travels as the plan's last
//! field, `JointPlan.signature` (field 15): the wire bytes are `P ‖ 0x7a 0x40 ‖ σ` (tag, length
//! 64, the signature), which every protobuf decoder reads as one `JointPlan`, so recordings,
//! Python clients and viewers need nothing new. Verification takes the bytes as received,
//! never a re-encoding.
//!
//! Replays of genuine plans are refused by the bridge's order and freshness checks, which run
//! only on verified plans (`robot_bridge::plan`): a forged plan cannot move that bookkeeping.
//!
//! # Keys
//!
//! A private key is a PKCS#8 PEM file (`service keygen DIR`, or `openssl genpkey -algorithm
//! ed25519`); a public key an SPKI PEM file (`openssl pkey -pubout`). Which key a node uses is
//! decided in one place, [`choose_key`]: the configured file; else, on loopback only (no zenoh
//! file, every endpoint on loopback: demos and tests), the per-user development key
//! ([`dev_key_path`], made on first use); a deployed node without a configured key refuses to
//! start.
//!
//! Contract: no panics on any input; errors are values naming the file.

use std::path::{Path, PathBuf};

use prost::Message;
use ring::signature::{self, Ed25519KeyPair, KeyPair, UnparsedPublicKey};

use crate::net::ResolvedNet;
use crate::v1::Header;

/// Domain separation of the signed message (never valid as another protocol's message).
pub const PLAN_DOMAIN: &[u8] = b"skillctl/joint_plan/v1\0";
/// Ed25519 signature length.
pub const SIGNATURE_LEN: usize = 64;
/// `JointPlan.signature`'s field number, and its tag byte (field 15, length-delimited).
pub const SIGNATURE_FIELD: u32 = 15;
const SIGNATURE_TAG: u8 = ((SIGNATURE_FIELD << 3) | 2) as u8;
/// The trailer appended to a plan: tag, length, signature.
pub const TRAILER_LEN: usize = 2 + SIGNATURE_LEN;

/// DER prefix of an Ed25519 SubjectPublicKeyInfo (RFC 8410); the 32-byte key follows.
const SPKI_PREFIX: [u8; 12] = [
    0x30, 0x2a, 0x30, 0x05, 0x06, 0x03, 0x2b, 0x65, 0x70, 0x03, 0x21, 0x00,
];

/// Why a key could not be had.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyError(pub String);

impl std::fmt::Display for KeyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "plan signing key: {}", self.0)
    }
}

impl std::error::Error for KeyError {}

/// Why a plan's signature was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SignatureError {
    /// No signature trailer.
    Missing,
    /// A trailer whose signature does not verify (forged, altered, other key or robot).
    Invalid,
}

/// A service's public key (what the bridge trusts).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct PlanKey([u8; 32]);

impl std::fmt::Debug for PlanKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PlanKey({})", self.fingerprint())
    }
}

impl PlanKey {
    /// From an SPKI PEM text (`-----BEGIN PUBLIC KEY-----`).
    pub fn from_pem(text: &str) -> Result<Self, KeyError> {
        let block = pem::parse(text).map_err(|e| KeyError(format!("not PEM: {e}")))?;
        let der = block.contents();
        if block.tag() != "PUBLIC KEY" || der.len() != 44 || der[..12] != SPKI_PREFIX {
            return Err(KeyError(format!(
                "not an Ed25519 public key (PEM `{}`, {} bytes)",
                block.tag(),
                der.len()
            )));
        }
        Ok(Self(std::array::from_fn(|i| der[12 + i])))
    }

    /// From an SPKI PEM file.
    pub fn from_pem_file(path: &Path) -> Result<Self, KeyError> {
        let text = read(path)?;
        Self::from_pem(&text).map_err(|e| KeyError(format!("{}: {}", path.display(), e.0)))
    }

    /// As an SPKI PEM text.
    pub fn to_pem(&self) -> String {
        let mut der = SPKI_PREFIX.to_vec();
        der.extend_from_slice(&self.0);
        pem::encode(&pem::Pem::new("PUBLIC KEY", der))
    }

    /// The first 8 bytes of SHA-256 of the key, in hex: what logs and `--check` show.
    pub fn fingerprint(&self) -> String {
        let digest = ring::digest::digest(&ring::digest::SHA256, &self.0);
        digest.as_ref()[..8]
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}

/// The service's private key: signs plans.
pub struct PlanSigner {
    pair: Ed25519KeyPair,
}

impl std::fmt::Debug for PlanSigner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PlanSigner({})", self.public_key().fingerprint())
    }
}

/// `m` of the module docs, into `out`.
fn signed_message(out: &mut Vec<u8>, robot_id: &str, plan: &[u8]) {
    out.clear();
    out.extend_from_slice(PLAN_DOMAIN);
    out.extend_from_slice(robot_id.as_bytes());
    out.push(0);
    out.extend_from_slice(plan);
}

impl PlanSigner {
    /// From a PKCS#8 document (v1 as openssl writes it, or v2).
    pub fn from_pkcs8(der: &[u8]) -> Result<Self, KeyError> {
        Ed25519KeyPair::from_pkcs8_maybe_unchecked(der)
            .map(|pair| Self { pair })
            .map_err(|e| KeyError(format!("not an Ed25519 PKCS#8 private key: {e}")))
    }

    /// From a PKCS#8 PEM text (`-----BEGIN PRIVATE KEY-----`).
    pub fn from_pem(text: &str) -> Result<Self, KeyError> {
        let block = pem::parse(text).map_err(|e| KeyError(format!("not PEM: {e}")))?;
        if block.tag() != "PRIVATE KEY" {
            return Err(KeyError(format!(
                "PEM `{}`, not `PRIVATE KEY`",
                block.tag()
            )));
        }
        Self::from_pkcs8(block.contents())
    }

    /// From a PKCS#8 PEM file.
    pub fn from_pem_file(path: &Path) -> Result<Self, KeyError> {
        let text = read(path)?;
        Self::from_pem(&text).map_err(|e| KeyError(format!("{}: {}", path.display(), e.0)))
    }

    /// A new random key, and its PKCS#8 PEM text.
    pub fn generate() -> Result<(Self, String), KeyError> {
        let rng = ring::rand::SystemRandom::new();
        let doc = Ed25519KeyPair::generate_pkcs8(&rng)
            .map_err(|_| KeyError("the system's random source failed".into()))?;
        let pem_text = pem::encode(&pem::Pem::new("PRIVATE KEY", doc.as_ref().to_vec()));
        Ok((Self::from_pkcs8(doc.as_ref())?, pem_text))
    }

    /// The matching public key.
    pub fn public_key(&self) -> PlanKey {
        let bytes = self.pair.public_key().as_ref();
        PlanKey(std::array::from_fn(|i| bytes[i]))
    }

    /// Appends the signature trailer to `plan` (a `JointPlan`'s encoding without signature)
    /// for robot `robot_id`; the result is what goes on the wire.
    pub fn sign(&self, robot_id: &str, mut plan: Vec<u8>) -> Vec<u8> {
        let mut m = Vec::with_capacity(PLAN_DOMAIN.len() + robot_id.len() + 1 + plan.len());
        signed_message(&mut m, robot_id, &plan);
        let sig = self.pair.sign(&m);
        plan.reserve(TRAILER_LEN);
        plan.push(SIGNATURE_TAG);
        plan.push(SIGNATURE_LEN as u8);
        plan.extend_from_slice(sig.as_ref());
        plan
    }
}

/// Whether `bytes` end in a signature trailer's shape (its tag and length, then 64 bytes): what
/// every signed plan does, checked without a key or a hash, so junk can be refused unverified.
pub fn has_signature_trailer(bytes: &[u8]) -> bool {
    let n = bytes.len();
    n >= TRAILER_LEN
        && bytes[n - TRAILER_LEN] == SIGNATURE_TAG
        && bytes[n - TRAILER_LEN + 1] == SIGNATURE_LEN as u8
}

/// A plan's header (`None`: it has none), read without decoding its knots: prost skips the
/// other fields. What the bridge checks for replays before it pays for a verification. An error:
/// the bytes are not a protobuf message, or their header does not decode.
pub fn peek_plan_header(bytes: &[u8]) -> Result<Option<Header>, prost::DecodeError> {
    /// `JointPlan` seen through its field 1 alone.
    #[derive(Clone, PartialEq, prost::Message)]
    struct HeaderOnly {
        #[prost(message, optional, tag = "1")]
        header: Option<Header>,
    }
    Ok(HeaderOnly::decode(bytes)?.header)
}

/// Plan bytes, as received, whose signature verified ([`PlanVerifier::admit`]): only a
/// verifier makes one, so the proof travels with the bytes and nothing downstream verifies
/// again.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Verified(Vec<u8>);

impl Verified {
    /// The bytes as received (the trailer included).
    pub fn bytes(&self) -> &[u8] {
        &self.0
    }
    pub fn into_bytes(self) -> Vec<u8> {
        self.0
    }
}

/// The bridge's check: plans for `robot_id` signed by one of the trusted keys.
#[derive(Clone, Debug)]
pub struct PlanVerifier {
    keys: Vec<PlanKey>,
    robot_id: String,
    /// Reused for `m`, so a verification allocates only while plans grow.
    scratch: Vec<u8>,
}

impl PlanVerifier {
    /// Trusts `keys` (more than one during a key rotation) for plans to `robot_id`.
    pub fn new(keys: Vec<PlanKey>, robot_id: &str) -> Self {
        Self {
            keys,
            robot_id: robot_id.to_owned(),
            scratch: Vec::new(),
        }
    }

    pub fn keys(&self) -> &[PlanKey] {
        &self.keys
    }

    /// Checks the trailer of `bytes` as received; the signed plan bytes `P` on success.
    pub fn verify<'a>(&mut self, bytes: &'a [u8]) -> Result<&'a [u8], SignatureError> {
        if !has_signature_trailer(bytes) {
            return Err(SignatureError::Missing);
        }
        let n = bytes.len();
        let (plan, trailer) = bytes.split_at(n - TRAILER_LEN);
        signed_message(&mut self.scratch, &self.robot_id, plan);
        let sig = &trailer[2..];
        let ok = self.keys.iter().any(|k| {
            UnparsedPublicKey::new(&signature::ED25519, &k.0)
                .verify(&self.scratch, sig)
                .is_ok()
        });
        if ok {
            Ok(plan)
        } else {
            Err(SignatureError::Invalid)
        }
    }

    /// [`verify`](Self::verify), keeping the bytes with their proof.
    pub fn admit(&mut self, bytes: Vec<u8>) -> Result<Verified, SignatureError> {
        self.verify(&bytes)?;
        Ok(Verified(bytes))
    }
}

fn read(path: &Path) -> Result<String, KeyError> {
    std::fs::read_to_string(path)
        .map_err(|e| KeyError(format!("cannot read {}: {e}", path.display())))
}

/// Writes a new key pair into `dir`: `plan-signing-key.pem` (private, mode 0600, for the
/// service) and `plan-signing.pub.pem` (public, for the bridges); refuses to overwrite.
pub fn write_key_pair(dir: &Path) -> Result<(PathBuf, PathBuf, PlanKey), KeyError> {
    let io = |what: &Path, e: std::io::Error| KeyError(format!("{}: {e}", what.display()));
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let (signer, private_pem) = PlanSigner::generate()?;
    let private = dir.join("plan-signing-key.pem");
    let public = dir.join("plan-signing.pub.pem");
    write_new(&private, &private_pem, 0o600).map_err(|e| io(&private, e))?;
    let key = signer.public_key();
    write_new(&public, &key.to_pem(), 0o644).map_err(|e| io(&public, e))?;
    Ok((private, public, key))
}

/// Creates `path` with `text`; fails if it exists.
fn write_new(path: &Path, text: &str, mode: u32) -> std::io::Result<()> {
    use std::io::Write;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, mode);
    #[cfg(not(unix))]
    let _ = mode;
    options.open(path)?.write_all(text.as_bytes())
}

/// The per-user development key: `$SKILLCTL_DEV_KEY`, else
/// `$XDG_STATE_HOME/skillctl/dev-plan-key.pem`, else `~/.local/state/skillctl/...`.
pub fn dev_key_path() -> PathBuf {
    if let Some(p) = std::env::var_os("SKILLCTL_DEV_KEY") {
        return PathBuf::from(p);
    }
    let state = std::env::var_os("XDG_STATE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local/state")))
        .unwrap_or_else(std::env::temp_dir);
    state.join("skillctl").join("dev-plan-key.pem")
}

/// The development key, made on first use. Two processes starting at once agree: the key is
/// written to a temporary file and linked into place, which fails for the second one, who then
/// reads the first one's.
pub fn dev_signer() -> Result<PlanSigner, KeyError> {
    let path = dev_key_path();
    if path.exists() {
        return PlanSigner::from_pem_file(&path);
    }
    let io = |e: std::io::Error| KeyError(format!("{}: {e}", path.display()));
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(io)?;
    let (_, pem_text) = PlanSigner::generate()?;
    let tmp = dir.join(format!(".dev-plan-key.{}.tmp", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    write_new(&tmp, &pem_text, 0o600).map_err(io)?;
    let linked = std::fs::hard_link(&tmp, &path);
    let _ = std::fs::remove_file(&tmp);
    match linked {
        Ok(()) => PlanSigner::from_pem(&pem_text),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => PlanSigner::from_pem_file(&path),
        Err(e) => Err(io(e)),
    }
}

/// The development key's public half (what a loopback bridge trusts by default).
pub fn dev_key() -> Result<PlanKey, KeyError> {
    dev_signer().map(|s| s.public_key())
}

/// Which key a node uses (see the module docs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum KeyChoice {
    /// The configured file.
    File(PathBuf),
    /// The development key (loopback only).
    Dev(PathBuf),
}

impl std::fmt::Display for KeyChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::File(p) => write!(f, "{}", p.display()),
            Self::Dev(p) => write!(f, "development key {} (loopback only)", p.display()),
        }
    }
}

/// The one rule: a configured key always; the development key only on loopback; otherwise
/// an error that says how to make and give one (`flag` names the setting, e.g. `--plan-key`).
pub fn choose_key(
    configured: Option<&Path>,
    net: &ResolvedNet,
    flag: &str,
) -> Result<KeyChoice, KeyError> {
    match configured {
        Some(p) => Ok(KeyChoice::File(p.to_owned())),
        None if net.loopback_only => Ok(KeyChoice::Dev(dev_key_path())),
        None => Err(KeyError(format!(
            "this node is deployed (a zenoh file, or endpoints beyond loopback: {}), so plans \
             must be signed with a key of yours: give {flag} (make a pair with `service keygen \
             DIR` or deploy/make-certs.sh)",
            net.summary()
        ))),
    }
}

/// The service's signer for `choice`.
pub fn load_signer(choice: &KeyChoice) -> Result<PlanSigner, KeyError> {
    match choice {
        KeyChoice::File(p) => PlanSigner::from_pem_file(p),
        KeyChoice::Dev(_) => dev_signer(),
    }
}

/// The bridge's trusted key for `choice`: a public key file (the bridge never holds the
/// service's private key), or the development key's public half.
pub fn load_key(choice: &KeyChoice) -> Result<PlanKey, KeyError> {
    match choice {
        KeyChoice::File(p) => PlanKey::from_pem_file(p),
        KeyChoice::Dev(_) => dev_signer().map(|s| s.public_key()),
    }
}

#[cfg(test)]
mod tests;

//! `service keygen`, `service doctor` and the cost of plan signing.
//!
//! - [`keygen`] writes a plan key pair (`proto::signing::write_key_pair`): the private key for
//!   the service's `security.plan_signing_key`, the public one for `robot-bridge --plan-key`.
//! - [`doctor`] prints what `service run --config FILE` would do, one fact a line: the zenoh
//!   session as `proto::net` resolves it (mode, listeners, connections and where each came
//!   from, TLS, client certificates, access control, overrides of the zenoh file), the plan
//!   signing key, and warnings for what leaves a deployment open (`ResolvedNet::warnings`).
//!   It exits 0 if the service would start, 2 if not. `robot-bridge --check` does the same for
//!   a bridge.
//! - [`signing_cost`] times signing and verifying a plan of the standard size, for `bench`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use proto::net::{ResolvedNet, SERVICE_DEFAULTS};
use proto::signing::{choose_key, load_signer, write_key_pair, PlanSigner, PlanVerifier};
use proto::v1;
use proto::Message;

use crate::config::ServiceConfig;

/// `service keygen DIR`.
pub fn keygen(dir: &Path) -> ExitCode {
    match write_key_pair(dir) {
        Ok((private, public, key)) => {
            println!("private key {} (the service's security.plan_signing_key; keep it on the control site only)", private.display());
            println!(
                "public key  {} (every bridge's --plan-key)",
                public.display()
            );
            println!("fingerprint {}", key.fingerprint());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

/// `service doctor [--config FILE]`.
pub fn doctor(cfg: Result<ServiceConfig, String>) -> ExitCode {
    let cfg = match cfg {
        Ok(c) => c,
        Err(e) => return ResolvedNet::refused("config", e),
    };
    let resolved = match cfg.net.check(&SERVICE_DEFAULTS) {
        Ok(r) => r,
        Err(code) => return code,
    };
    // The configuration was validated as it loaded (`ServiceConfig::from_toml`); what is left
    // is whether the key file itself loads.
    let key = cfg.security.plan_signing_key.as_deref().map(Path::new);
    let ok = match choose_key(key, &resolved, "security.plan_signing_key")
        .and_then(|c| load_signer(&c).map(|s| (c, s)))
    {
        Ok((choice, signer)) => {
            println!(
                "plan signing  on: key {} ({choice})",
                signer.public_key().fingerprint()
            );
            true
        }
        Err(e) => {
            println!("plan signing  REFUSED: {e}");
            false
        }
    };
    ResolvedNet::verdict(ok)
}

/// Per-plan cost of signing and verifying (µs, p50 and p99 over `n` plans).
#[derive(Clone, Debug, serde::Serialize)]
pub struct SigningCost {
    pub plan_bytes: usize,
    pub sign_us_p50: f64,
    pub sign_us_p99: f64,
    pub verify_us_p50: f64,
    pub verify_us_p99: f64,
}

/// A plan of `points` knots as the service sends them (seven joints, velocities, board point).
fn standard_plan(points: usize, seq: u64) -> Vec<u8> {
    v1::JointPlan {
        header: Some(v1::Header {
            stamp_s: 1.7e9 + seq as f64 * 0.02,
            seq,
            sender: "service".into(),
        }),
        points: (0..points)
            .map(|k| v1::JointPoint {
                t_s: 1.7e9 + 0.04 * k as f64,
                q: (0..7).map(|j| 0.1 * j as f64 + 1e-3 * k as f64).collect(),
                qd: vec![0.01; 7],
                board: Some(v1::Vec2 { x: 0.1, y: -0.05 }),
            })
            .collect(),
        robot_clock_offset_s: 0.001,
        skill: "wave".into(),
        ..v1::JointPlan::default()
    }
    .encode_to_vec()
}

/// Times `n` signatures and verifications of 26-knot plans (the default horizon's).
pub fn signing_cost(n: usize) -> Result<SigningCost, String> {
    let (signer, _) = PlanSigner::generate().map_err(|e| e.to_string())?;
    let mut verifier = PlanVerifier::new(vec![signer.public_key()], "lwr");
    let plans: Vec<Vec<u8>> = (0..n.max(1) as u64).map(|i| standard_plan(26, i)).collect();
    let (mut sign, mut verify) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for plan in &plans {
        let t = Instant::now();
        let wire = signer.sign("lwr", plan.clone());
        sign.push(t.elapsed().as_secs_f64() * 1e6);
        let t = Instant::now();
        let ok = verifier.verify(&wire).is_ok();
        verify.push(t.elapsed().as_secs_f64() * 1e6);
        if !ok {
            return Err("a signed plan did not verify".into());
        }
    }
    let q = |v: &mut Vec<f64>, p: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * p).round() as usize]
    };
    Ok(SigningCost {
        plan_bytes: plans[0].len(),
        sign_us_p50: q(&mut sign, 0.5),
        sign_us_p99: q(&mut sign, 0.99),
        verify_us_p50: q(&mut verify, 0.5),
        verify_us_p99: q(&mut verify, 0.99),
    })
}

/// Default directory of `service keygen`.
pub fn default_key_dir() -> PathBuf {
    PathBuf::from("/etc/skillctl/keys")
}

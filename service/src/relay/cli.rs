//! `service relay`: the link relay as a command, for tests and experiments that run the real
//! binaries (e.g. between network namespaces). SIGUSR1 cuts the link, SIGUSR2 restores it,
//! SIGTERM or Ctrl-C stops the relay.

use std::process::ExitCode;
use std::time::Duration;

use super::{LinkProfile, LinkRelay};

/// Arguments of `service relay`.
#[derive(Clone, Debug, clap::Args)]
pub struct RelayArgs {
    /// Endpoint to listen on, e.g. tcp/127.0.0.1:7448.
    #[arg(long)]
    pub listen: String,
    /// Upstream endpoint every connection is relayed to, e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    pub connect: String,
    /// One-way delay (ms), each direction.
    #[arg(long, default_value_t = 0.0)]
    pub delay_ms: f64,
    /// Extra delay per chunk, uniform in [0, jitter] (ms).
    #[arg(long, default_value_t = 0.0)]
    pub jitter_ms: f64,
    /// Share of chunks lost once and retransmitted after --rto-ms, in [0, 1).
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// Retransmission timeout of a lost chunk (ms).
    #[arg(long, default_value_t = 200.0)]
    pub rto_ms: f64,
    /// Seed of the jitter and loss draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

fn millis(what: &str, ms: f64) -> Result<Duration, String> {
    if ms.is_finite() && (0.0..=60_000.0).contains(&ms) {
        Ok(Duration::from_secs_f64(ms / 1000.0))
    } else {
        Err(format!("{what} must be in [0, 60000] ms, got {ms}"))
    }
}

fn profile(args: &RelayArgs) -> Result<LinkProfile, String> {
    let profile = LinkProfile {
        delay: millis("--delay-ms", args.delay_ms)?,
        jitter: millis("--jitter-ms", args.jitter_ms)?,
        loss: args.loss,
        rto: millis("--rto-ms", args.rto_ms)?,
        seed: args.seed,
    };
    profile.validate()?;
    Ok(profile)
}

/// Runs the relay until SIGTERM or Ctrl-C.
pub fn main(args: RelayArgs) -> ExitCode {
    let profile = match profile(&args) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let relay = match LinkRelay::start_with(&args.listen, &args.connect, profile) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: relay {} -> {}: {e}", args.listen, args.connect);
            return ExitCode::from(1);
        }
    };
    eprintln!(
        "relay {} -> {}: delay {} ms, jitter {} ms, loss {}, rto {} ms (SIGUSR1 cuts, SIGUSR2 restores)",
        args.listen, args.connect, args.delay_ms, args.jitter_ms, args.loss, args.rto_ms
    );
    let runtime = match crate::async_runtime(false) {
        Ok(rt) => rt,
        Err(code) => return code,
    };
    runtime.block_on(async {
        use tokio::signal::unix::{signal, SignalKind};
        let (Ok(mut cut), Ok(mut restore)) = (
            signal(SignalKind::user_defined1()),
            signal(SignalKind::user_defined2()),
        ) else {
            eprintln!("error: cannot install signal handlers");
            return ExitCode::from(1);
        };
        let shutdown = crate::node::shutdown_signal();
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                _ = &mut shutdown => break,
                _ = cut.recv() => { relay.cut(); eprintln!("relay: cut"); }
                _ = restore.recv() => { relay.restore(); eprintln!("relay: restored"); }
            }
        }
        ExitCode::SUCCESS
    })
}

//! `service router`: a zenoh router for a site (the stand-in for `zenohd` where it is not
//! installed): a router-mode session with the project's session settings (`proto::net`), its
//! endpoints and optional zenoh JSON5 file (TLS, access control), running until SIGTERM or Ctrl-C ([`crate::node::shutdown_signal`]).

use std::process::ExitCode;

use proto::net::{NetArgs, NetConfig, ROUTER_DEFAULTS};

/// Arguments of `service router`: the zenoh flags of every binary. Endpoints come from the
/// zenoh file, or from `--listen`/`--connect` (which override the file's, and say so); the
/// mode is `router`.
#[derive(Clone, Debug, clap::Args)]
pub struct RouterArgs {
    #[command(flatten)]
    pub net: NetArgs,
}

/// Runs the router until SIGTERM or Ctrl-C.
pub fn main(args: RouterArgs) -> ExitCode {
    let net = NetConfig {
        mode: Some("router".into()),
        ..args.net.net_config()
    };
    let (config, resolved) = match net.resolve(&ROUTER_DEFAULTS) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if resolved.listen.is_empty() {
        eprintln!("error: the router listens nowhere: give --listen ENDPOINT or listen.endpoints in the zenoh file");
        return ExitCode::from(2);
    }
    tracing::info!("router session: {}", resolved.summary());
    for o in &resolved.overrides {
        tracing::warn!("zenoh file overridden: {o}");
    }
    let runtime = match crate::async_runtime(true) {
        Ok(rt) => rt,
        Err(code) => return code,
    };
    runtime.block_on(async {
        let session = match zenoh::open(config).await {
            Ok(s) => s,
            Err(e) => {
                eprintln!("error: cannot open the router session: {e}");
                return ExitCode::from(1);
            }
        };
        eprintln!(
            "router {} listening on {:?}, connecting to {:?}",
            session.zid(),
            resolved.listen,
            resolved.connect
        );
        crate::node::shutdown_signal().await;
        let _ = session.close().await;
        ExitCode::SUCCESS
    })
}

//! `service router`: a zenoh router for a site (the stand-in for `zenohd` where it is not
//! installed): a router-mode session with the project's session settings (`proto::net`), its
//! endpoints and optional zenoh JSON5 file (TLS, access control), running until SIGTERM or Ctrl-C ([`crate::node::shutdown_signal`]).

use std::process::ExitCode;

use proto::net::NetConfig;

/// Arguments of `service router`.
#[derive(Clone, Debug, clap::Args)]
pub struct RouterArgs {
    /// Endpoints to listen on (repeatable), e.g. tcp/0.0.0.0:7447.
    #[arg(long, required = true)]
    pub listen: Vec<String>,
    /// Routers of other sites to connect to (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// zenoh JSON5 configuration file (TLS, access control), applied first.
    #[arg(long)]
    pub zenoh_config: Option<String>,
}

/// Runs the router until SIGTERM or Ctrl-C.
pub fn main(args: RouterArgs) -> ExitCode {
    let net = NetConfig {
        mode: "router".into(),
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        multicast_scouting: false,
        zenoh_config_file: args.zenoh_config.clone(),
    };
    let config = match net.zenoh_config() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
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
            args.listen,
            args.connect
        );
        crate::node::shutdown_signal().await;
        let _ = session.close().await;
        ExitCode::SUCCESS
    })
}

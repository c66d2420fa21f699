//! The `service` command: `bench` now; `run`, `demo` and `eval` as they land.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "service",
    version,
    about = "Skill-based shared-control service"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Time the full control cycle on synthetic operator data (estimation, identification,
    /// optimisation with a boundary and a moving edge, IK of the horizon).
    Bench {
        /// Print the figures as one JSON object on the last line.
        #[arg(long)]
        json: bool,
        /// Control cycles to run.
        #[arg(long, default_value_t = 3000)]
        cycles: usize,
        /// Loop rate (Hz).
        #[arg(long, default_value_t = 50.0)]
        rate: f64,
        /// Simulated operator seed.
        #[arg(long, default_value_t = 7)]
        seed: u64,
    },
    /// Reproduce the paper's experiments (IV-B to IV-E) and a latency sweep in simulation.
    Eval(service::eval::EvalArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Eval(args) => service::eval::main(args),
        Command::Bench {
            json,
            cycles,
            rate,
            seed,
        } => {
            if cycles == 0 || !(rate.is_finite() && rate > 0.0 && rate <= 10_000.0) {
                eprintln!("error: --cycles must be positive and --rate in (0, 10000] Hz");
                return ExitCode::from(2);
            }
            let settings = service::bench::BenchSettings {
                cycles,
                rate_hz: rate,
                seed,
            };
            match service::bench::run(&settings) {
                Ok(report) => {
                    println!("{}", service::bench::describe(&report));
                    if json {
                        match serde_json::to_string(&report) {
                            Ok(line) => println!("{line}"),
                            Err(e) => {
                                eprintln!("error: {e}");
                                return ExitCode::FAILURE;
                            }
                        }
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

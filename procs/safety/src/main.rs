//! `perch-safety`: the safety supervisor process (see the library docs).

use clap::Parser;
use perch_common::{process_main, ProcessArgs};
use perch_safety::{run, SafetyConfig};
use std::process::ExitCode;

/// The safety supervisor: gates every guidance setpoint, publishes the verdict and the command
/// the link may send, and holds the vehicles itself when guidance, mocap or the cone say so.
#[derive(Debug, Parser)]
#[command(
    name = "perch-safety",
    version,
    after_help = "Example:\n  perch-safety --config pipeline.toml --log-level debug\n\n\
                  Reads the [safety] section of the launch file; PERCH_NS overrides the \
                  pipeline's namespace."
)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    process_main("perch-safety", &args.process, SafetyConfig::load, run)
}

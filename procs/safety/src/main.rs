//! `perch-safety`: the safety supervisor process (see the library docs).

use clap::Parser;
use perch_common::{init_logging, PipelineFile, Shutdown};
use perch_safety::{run, SafetyConfig};
use std::path::PathBuf;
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
    /// The launch file (pipeline.toml).
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Log level (error, warn, info, debug, trace); RUST_LOG wins when set.
    #[arg(long, value_name = "LEVEL")]
    log_level: Option<String>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    init_logging(args.log_level.as_deref());
    let file = match PipelineFile::load(&args.config) {
        Ok(f) => f,
        Err(e) => return fail(2, &e),
    };
    let cfg = match SafetyConfig::load(&file) {
        Ok(c) => c,
        Err(e) => return fail(2, &e),
    };
    let ns = match file.namespace() {
        Ok(ns) => ns,
        Err(e) => return fail(2, &format!("{}: {e}", file.path.display())),
    };
    let shutdown = Shutdown::install();
    match run(&cfg, &ns, &shutdown) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => fail(1, &e),
    }
}

fn fail(code: u8, e: &dyn std::fmt::Display) -> ExitCode {
    eprintln!("perch-safety: {e}");
    ExitCode::from(code)
}

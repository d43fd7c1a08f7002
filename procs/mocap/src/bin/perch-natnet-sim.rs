//! `perch-natnet-sim`: a NatNet 3.0 sender of two moving rigid bodies (the arena's stand-in).
//! All logic is in the library (`perch_mocap::run_sim`).

use clap::Parser;
use perch_common::{init_logging, ProcessArgs, Shutdown};
use perch_mocap::{run_sim, SimConfig};
use std::process::ExitCode;

/// Streams NatNet 3.0 FRAMEOFDATA of a hovering, swaying target and a follower above it, in
/// Motive's Y-up frame, to the `[natnet_sim]` dest of the launch file; with `command_listen`
/// set it also answers CONNECT, REQUEST_MODELDEF, ECHOREQUEST and KEEPALIVE there.
#[derive(Debug, Parser)]
#[command(
    name = "perch-natnet-sim",
    version,
    after_help = "Example:\n  perch-natnet-sim --config pipeline.toml\n\nReads the [natnet_sim] section of the launch file."
)]
struct Cli {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.process.log_level());
    let cfg = match SimConfig::load(&cli.process.config) {
        Ok(c) => c,
        Err(e) => return fail(&e.to_string()),
    };
    if perch_common::check_only() {
        return ExitCode::SUCCESS;
    }
    cfg.rt.apply("natnet-sim");
    let shutdown = Shutdown::install();
    match run_sim(&cfg, &shutdown, None) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => fail(&e.to_string()),
    }
}

fn fail(msg: &str) -> ExitCode {
    eprintln!("perch-natnet-sim: {msg}");
    ExitCode::FAILURE
}

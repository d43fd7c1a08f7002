//! `perch-view`: the pipeline live in Foxglove (see the library docs).

use clap::Parser;
use perch_common::{process_main, ProcessArgs};
use perch_view::{init_logging, run, ViewConfig};
use std::process::ExitCode;

/// The live view: serves the pipeline's services over the Foxglove WebSocket protocol (the
/// perch channels and Foxglove's well-known transforms, scene, paths and log). Prints
/// `view ws://ADDR` once it listens. Open Foxglove, "Open connection", "Foxglove WebSocket",
/// that address; docs/foxglove-layout.json is the layout.
#[derive(Debug, Parser)]
#[command(
    name = "perch-view",
    version,
    after_help = "Example:\n  perch-view --config pipeline.toml\n  \
                  PERCH_NS=lab perch-view --config pipeline.toml --log-level debug\n\n\
                  Reads the [view] section of the launch file (enabled, bind, backlog, buffer, \
                  poll_ms, scene_hz, path_hz, path_s, target_size_m, follower_size_m, nice, operator, \
                  operator_remote) and \
                  the cone from [safety]; PERCH_NS overrides the pipeline's namespace."
)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    // before process_main's: the server's complaints about clients are counted, not logged
    init_logging(args.process.log_level());
    process_main("perch-view", &args.process, ViewConfig::load, run)
}

//! `perch-bridge`: the pipeline's services over Zenoh for other hosts (see the library docs).

use clap::Parser;
use perch_bridge::{run, BridgeConfig};
use perch_common::{process_main, ProcessArgs};
use std::process::ExitCode;

/// The bridge: publishes the services of `[bridge] topics` on Zenoh (keys
/// perch/v1/<namespace>/<service>, CBOR) and answers remote operator requests on
/// perch/v1/<namespace>/operator (refused unless `[bridge] operator = true`). Prints
/// `bridge listen ENDPOINTS` once its session is open.
#[derive(Debug, Parser)]
#[command(
    name = "perch-bridge",
    version,
    after_help = "Example:\n  perch-bridge --config pipeline.toml\n  \
                  PERCH_NS=lab perch-bridge --config pipeline.toml --log-level debug\n\n\
                  Reads the [bridge] section of the launch file (mode, listen, connect, topics, \
                  credentials, operator, queue, buffer, poll_ms, nice); PERCH_NS overrides the \
                  pipeline's namespace. On the laptop: perch status --remote tcp/STATION:7447"
)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    process_main("perch-bridge", &args.process, BridgeConfig::load, run)
}

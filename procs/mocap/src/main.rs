//! `perch-mocap`: NatNet (Motive) frames in, `mocap/frame` out. All logic is in the library.

use clap::Parser;
use perch_common::{process_main, ProcessArgs};
use perch_mocap::{run, MocapConfig};
use std::process::ExitCode;

/// perch's mocap process: receives OptiTrack Motive (NatNet 2.5-4.1) frames over UDP or
/// replays a pcap/pcapng capture, and publishes both rigid bodies in NED on mocap/frame.
#[derive(Debug, Parser)]
#[command(
    name = "perch-mocap",
    version,
    after_help = "Example:\n  perch-mocap --config pipeline.toml --log-level debug\n\nReads the [mocap] section of the launch file; PERCH_NS overrides [pipeline] namespace."
)]
struct Cli {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    process_main(
        "perch-mocap",
        &cli.process,
        MocapConfig::from_file,
        |cfg, ns, shutdown| {
            cfg.rt.apply("mocap");
            run(cfg, ns, shutdown)
        },
    )
}

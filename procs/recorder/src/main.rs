//! `perch-recorder`: records every service of the pipeline to MCAP (see the library docs).

use clap::Parser;
use perch_common::{process_main, ProcessArgs};
use perch_recorder::{run, RecorderConfig};
use std::process::ExitCode;

/// The recorder: subscribes to every service of the pipeline with its own buffers and writes
/// every sample to MCAP files (JSON messages with a JSON schema per channel: Foxglove opens
/// them). Prints `recording PATH` for each file, `closed PATH ...` when one is finished and a
/// `summary ...` line (messages, sequence gaps) at exit.
#[derive(Debug, Parser)]
#[command(
    name = "perch-recorder",
    version,
    after_help = "Example:\n  perch-recorder --config pipeline.toml\n  \
                  PERCH_NS=lab perch-recorder --config pipeline.toml --log-level debug\n\n\
                  Reads the [recorder] section of the launch file (output_dir, rotate_mb, \
                  rotate_per_landing, compression, interval_ms, rt); PERCH_NS overrides the \
                  pipeline's namespace. Stop it with Ctrl-C or SIGTERM: the open file is \
                  finished properly."
)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    process_main("perch-recorder", &args.process, RecorderConfig::load, run)
}

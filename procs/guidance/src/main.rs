//! `perch-guidance --config FILE`: the guidance process (see the library's docs).

use clap::Parser;
use perch_common::{process_main, ProcessArgs};
use perch_guidance::GuidanceConfig;
use std::process::ExitCode;

/// The guidance of perch: the paper's time-optimal landing reference at 100 Hz, setpoints at
/// 50 Hz on perch/v1/<ns>/guidance/setpoint.
#[derive(Debug, Parser)]
#[command(
    name = "perch-guidance",
    version,
    after_help = "Example:\n  perch-guidance --config pipeline.toml\n  \
                  PERCH_NS=bench1 perch-guidance --config pipeline.toml --log-level debug\n\n\
                  Reads the [guidance] section of the launch file; PERCH_NS overrides \
                  [pipeline] namespace."
)]
struct Cli {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    process_main(
        "perch-guidance",
        &cli.process,
        GuidanceConfig::from_file,
        |cfg, ns, shutdown| perch_guidance::run(cfg, ns, shutdown, None),
    )
}

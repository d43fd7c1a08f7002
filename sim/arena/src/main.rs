//! `perch-arena --config FILE`: the virtual flying arena as a process.

use clap::Parser;
use perch_arena::{run, ArenaConfig};
use perch_common::{process_main, PipelineFile, ProcessArgs};
use std::process::ExitCode;

/// The virtual flying arena: two PX4-like vehicles behind MAVLink 2 (UDP, one endpoint each)
/// and a NatNet server streaming their poses, paced in real time.
///
/// Example: perch-arena --config pipeline.toml --log-level info
#[derive(Debug, Parser)]
#[command(version, about, long_about = None, after_help = "Example:\n  perch-arena --config pipeline.toml\n  (reads [arena]; PERCH_NS overrides [pipeline] namespace)")]
struct Cli {
    #[command(flatten)]
    process: ProcessArgs,
    /// Stop after this many simulated seconds (tests).
    #[arg(long)]
    max_sim_s: Option<f64>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let config = cli.process.config.clone();
    let load = |file: &PipelineFile| -> Result<ArenaConfig, String> {
        let cfg: ArenaConfig = file
            .section_or_default("arena")
            .map_err(|e| e.to_string())?;
        cfg.validate()
            .map_err(|e| format!("{}: {e}", config.display()))?;
        Ok(cfg)
    };
    process_main("perch-arena", &cli.process, load, |cfg, ns, shutdown| {
        run(cfg, ns, shutdown, cli.max_sim_s)
    })
}

//! `perch-arena --config FILE`: the virtual flying arena as a process.

use clap::Parser;
use perch_arena::{run, ArenaConfig};
use perch_common::{init_logging, PipelineFile, Shutdown};
use std::path::PathBuf;
use std::process::ExitCode;

/// The virtual flying arena: two PX4-like vehicles behind MAVLink 2 (UDP, one endpoint each)
/// and a NatNet server streaming their poses, paced in real time.
///
/// Example: perch-arena --config pipeline.toml --log-level info
#[derive(Debug, Parser)]
#[command(version, about, long_about = None, after_help = "Example:\n  perch-arena --config pipeline.toml\n  (reads [arena]; PERCH_NS overrides [pipeline] namespace)")]
struct Cli {
    /// The launch file (its [arena] section).
    #[arg(long)]
    config: PathBuf,
    /// Log level (error, warn, info, debug, trace); RUST_LOG wins.
    #[arg(long)]
    log_level: Option<String>,
    /// Stop after this many simulated seconds (tests).
    #[arg(long)]
    max_sim_s: Option<f64>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.log_level.as_deref());
    let file = match PipelineFile::load(&cli.config) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("perch-arena: {e}");
            return ExitCode::from(2);
        }
    };
    let cfg: ArenaConfig = match file.section_or_default("arena") {
        Ok(c) => c,
        Err(e) => {
            eprintln!("perch-arena: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = cfg.validate() {
        eprintln!("perch-arena: {}: {e}", cli.config.display());
        return ExitCode::from(2);
    }
    let ns = match file.namespace() {
        Ok(n) => n,
        Err(e) => {
            eprintln!("perch-arena: {}: {e}", cli.config.display());
            return ExitCode::from(2);
        }
    };
    let shutdown = Shutdown::install();
    match run(&cfg, &ns, &shutdown, cli.max_sim_s) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("perch-arena: {e}");
            ExitCode::FAILURE
        }
    }
}

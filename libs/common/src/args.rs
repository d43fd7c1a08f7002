//! The command-line flags every perch process takes.

use std::path::PathBuf;

/// The flags of a perch process: the launch file and the log level. Each binary flattens
/// these into its own `clap` parser (`#[command(flatten)]`), beside its own flags.
///
/// ```
/// use clap::Parser;
/// use perch_common::ProcessArgs;
/// #[derive(Debug, Parser)]
/// struct Cli {
///     #[command(flatten)]
///     process: ProcessArgs,
/// }
/// let cli = Cli::parse_from(["perch-x", "--config", "pipeline.toml", "--log-level", "debug"]);
/// assert_eq!(cli.process.config.to_str(), Some("pipeline.toml"));
/// assert_eq!(cli.process.log_level(), Some("debug"));
/// ```
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// The launch file (pipeline.toml).
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Log level (error, warn, info, debug, trace); RUST_LOG wins when set.
    #[arg(long, value_name = "LEVEL")]
    pub log_level: Option<String>,
}

impl ProcessArgs {
    /// The log level given, if any.
    pub fn log_level(&self) -> Option<&str> {
        self.log_level.as_deref()
    }
}

//! `perch-link`: the MAVLink link process (see the library docs).

use clap::Parser;
use perch_common::{init_logging, ProcessArgs, Shutdown};
use perch_link::{run, LinkSettings};
use std::process::ExitCode;

/// perch's MAVLink 2 link to the two PX4 vehicles: streams the approved setpoints
/// (SET_POSITION_TARGET_LOCAL_NED, 50 Hz) and the mocap poses (VISION_POSITION_ESTIMATE or
/// ODOMETRY; frames signed when the link has a MAVLink 2 key), sends
/// the ground-station heartbeat, holds the last approved position when commands stop, and
/// publishes the vehicles' status.
#[derive(Debug, Parser)]
#[command(
    name = "perch-link",
    version,
    after_help = "Example:\n  perch-link --config pipeline.toml --log-level debug\n\n\
Reads the [link] section (gcs_system_id, gcs_component_id, command_timeout_ms,\n\
heartbeat_timeout_ms, vision_max_age_ms, command_retries, command_retry_ms,\n\
stream_before_offboard_ms, timesync_period_ms, message_interval_hz, vision_message,\n\
vision_every, odometry_velocity, vision_sigma_floor_m, vision_sigma_floor_rad, vision_lever_m, rt,\n\
[[link.vehicle]] name/url/system_id/component_id/signing_key_file/\n\
signing_key_format/signing_link_id/require_signed).\n\
Operator Start/Stop (perch/v1/<ns>/operator/request) run the PX4 offboard protocol.\n\
The namespace comes from PERCH_NS, else [pipeline] namespace."
)]
struct Cli {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.process.log_level());
    let settings = match LinkSettings::load(&cli.process.config) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("perch-link: {e}");
            return ExitCode::from(2);
        }
    };
    if perch_common::check_only() {
        return ExitCode::SUCCESS;
    }
    // one link per namespace: a second is refused, naming the holder's pid
    let _lock = match perch_common::RoleLock::acquire(&settings.namespace, "link") {
        Ok(l) => l,
        Err(e) => {
            eprintln!("perch-link: {e}");
            return ExitCode::FAILURE;
        }
    };
    // its warnings and errors on perch/v1/<ns>/link/log, as process_main does for the others
    let _log = perch_common::start_log_service("link", &settings.namespace);
    let shutdown = Shutdown::install();
    match run(settings, &shutdown) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("perch-link: {e}");
            ExitCode::FAILURE
        }
    }
}

//! The `perch` binary: a thin shell over perch-supervisor.

use clap::{Parser, Subcommand};
use perch_common::{init_logging, Shutdown};
use perch_ipc::ControlOp;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "perch",
    version,
    about = "perch: ground station for the air-to-air landing of multirotors"
)]
#[command(
    after_help = "Examples:\n  perch up                      run pipeline.toml in the foreground\n  perch status --json           what runs, its loop figures, safety, vehicles\n  perch echo setpoint --count 5 --json\n  perch swap guidance -- perch-guidance --config other.toml\n  perch restart safety\n  perch bench --seconds 30\n  perch status --remote tcp/192.168.1.10:7447   another host, through its perch-bridge"
)]
struct Cli {
    /// The launch file.
    #[arg(long, global = true, default_value = "pipeline.toml")]
    config: PathBuf,
    /// The pipeline namespace (default: PERCH_NS, else the launch file's [pipeline] namespace).
    #[arg(long, global = true)]
    ns: Option<String>,
    /// Log level (RUST_LOG wins when set): error, warn, info, debug, trace.
    #[arg(long, global = true)]
    log_level: Option<String>,
    /// A station's perch-bridge, tcp/HOST:PORT[#NAMESPACE] (the namespace defaults to --ns):
    /// status, echo, top, land and the operator's commands read and ask it over Zenoh instead
    /// of this machine's services. status and top take it more than once (several stations).
    #[arg(long, global = true, value_name = "ENDPOINT")]
    remote: Vec<String>,
    /// With --remote: a file whose first `user:password` line authenticates to the bridge
    /// (to each of them).
    #[arg(long, global = true, value_name = "FILE", requires = "remote")]
    credentials: Option<PathBuf>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Start the pipeline of the launch file and supervise it (foreground; Ctrl-C stops it).
    #[command(after_help = "Example:\n  perch up\n  perch up --config lab.toml --log-level debug")]
    Up,
    /// Show every process, its loop figures, the safety state and the vehicles.
    #[command(
        after_help = "Example:\n  perch status\n  perch status --json | jq .safety\n  perch status --remote tcp/192.168.1.10:7447 --credentials ops.users"
    )]
    Status {
        /// One JSON object instead of tables.
        #[arg(long)]
        json: bool,
    },
    /// Print the messages of a topic: frame, setpoint, verdict, command, vehicles, operator,
    /// supervisor, stats:<process>, log:<process> (its warnings and errors).
    #[command(
        after_help = "Example:\n  perch echo setpoint --count 5 --json\n  perch echo stats:guidance\n  perch echo log:mocap"
    )]
    Echo {
        /// The topic.
        topic: String,
        /// Stop after N messages.
        #[arg(long)]
        count: Option<u64>,
        /// One JSON object a line.
        #[arg(long)]
        json: bool,
    },
    /// Replace one process while the rest run on (default: its configured command again).
    #[command(
        after_help = "Example:\n  perch swap guidance -- perch-guidance --config other-law.toml\n  perch swap safety"
    )]
    Swap {
        /// The process's name in the launch file.
        name: String,
        /// The new command line (after `--`).
        #[arg(last = true)]
        cmd: Vec<String>,
    },
    /// Restart one process with its configured command.
    #[command(after_help = "Example:\n  perch restart link")]
    Restart {
        /// The process's name in the launch file.
        name: String,
    },
    /// Stop a running `perch up` from another shell.
    #[command(after_help = "Example:\n  perch down")]
    Down,
    /// Measure the machine's bare timer and iceoryx2 hop, then the pipeline, then the bare hop
    /// again (half as long, 2-10 s), in one run.
    #[command(
        after_help = "Example:\n  perch bench --seconds 30\n  perch bench --seconds 60 --json > bench.json\n  perch bench --seconds 20 --load cpu\n  perch bench --seconds 20 --pairs 4\n  perch bench --seconds 20 --bridge\n  \
                      perch bench --view --view-client '.venv/bin/python tests/py/foxglove_client.py --url {url} --duration 60'"
    )]
    Bench {
        /// Seconds for each part (the bare hop after the pipeline: half, 2-10 s).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Run the live view (perch-view) beside the pipeline.
        #[arg(long)]
        view: bool,
        /// With --view: a Foxglove client to connect while the pipeline runs, a shell command
        /// in which `{url}` is the view's ws:// address.
        #[arg(long, value_name = "CMD", requires = "view")]
        view_client: Option<String>,
        /// Print the report as one JSON object.
        #[arg(long)]
        json: bool,
        /// Run it all beside a load (stress-ng): cpu, a hog on every core; net, a UDP flood on
        /// the loopback to an unrelated port.
        #[arg(long, value_enum)]
        load: Option<perch_supervisor::Load>,
        /// Run perch-bridge beside the (first) pipeline, with a Zenoh client in the bench as
        /// the remote host: how late the set-points and frames reach it, and how many never do.
        #[arg(long)]
        bridge: bool,
        /// Landing pairs side by side: each its own isolated pipeline (namespace, UDP ports,
        /// NatNet sender, vehicle endpoints) on this station.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
        pairs: u16,
    },
    /// Start a flight: the link arms both vehicles in OFFBOARD, guidance takes off and positions.
    #[command(after_help = "Example:\n  perch start && perch land --law jerk-limited --wait")]
    Start,
    /// Land from `ready` with a law (refused with the reason when not ready).
    #[command(
        after_help = "Example:\n  perch land --law bang-zero-bang --wait --json\n  perch land --law jerk-limited --wait --remote tcp/192.168.1.10:7447 --credentials ops.users"
    )]
    Land {
        /// bang-bang (paper eq. 11), bang-zero-bang (eqs. 13-16) or jerk-limited.
        #[arg(long, default_value = "bang-zero-bang")]
        law: perch_ipc::Law,
        /// The set-points: on (type_mask 2048, velocity and acceleration feed-forward), off
        /// (2552, position only, as the paper flew) or default (the launch file's for the law).
        #[arg(long, default_value = "default")]
        feed_forward: perch_ipc::FeedForward,
        /// Block until landed or aborted and print the report.
        #[arg(long)]
        wait: bool,
        /// The report as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Abort the landing: the follower climbs to a safe separation above the carrier and holds.
    #[command(after_help = "Example:\n  perch abort")]
    Abort,
    /// Hold: the reference comes to rest and z_r^o is held.
    #[command(after_help = "Example:\n  perch hold; perch resume")]
    Hold,
    /// Resume after an operator hold (an abort is cleared only by a new start or land).
    #[command(after_help = "Example:\n  perch resume")]
    Resume,
    /// Inject a fault into the running simulated arena, now, for --ms: dropout (no mocap frames),
    /// tracking-lost, nan (NaN position), frozen (the same pose repeated), gust (a force on a
    /// body), link-cut (MAVLink dropped both ways).
    #[command(
        after_help = "Example:\n  perch fault dropout --ms 500\n  perch fault tracking-lost --body follower --ms 300\n  perch fault gust --force 0,4,0 --ms 1500        (N,E,D newtons on the follower)\n  perch fault link-cut --body follower --ms 4000"
    )]
    Fault {
        /// dropout, tracking-lost, nan, frozen, gust or link-cut.
        kind: perch_ipc::FaultKind,
        /// target, follower or all (default: follower for a gust, all otherwise).
        #[arg(long)]
        body: Option<String>,
        /// Duration in milliseconds (1 to 60000).
        #[arg(long, default_value_t = 500)]
        ms: u32,
        /// A gust's force N,E,D in newtons (at most 50 per axis).
        #[arg(long, allow_hyphen_values = true)]
        force: Option<String>,
    },
    /// End the flight: both vehicles land where they are and disarm.
    #[command(after_help = "Example:\n  perch stop")]
    Stop,
    /// The main job: a complete simulated landing with each law, reported beside the paper.
    #[command(
        after_help = "Example:\n  perch demo\n  perch demo --law jerk-limited --json --out out/"
    )]
    Demo {
        /// A law, or `all` (bang-bang and bang-zero-bang each without and with feed-forward,
        /// then jerk-limited).
        #[arg(long, default_value = "all")]
        law: String,
        /// on, off or default; without it `all` flies both variants of the paper's laws and
        /// one law flies the launch file's.
        #[arg(long)]
        feed_forward: Option<perch_ipc::FeedForward>,
        /// One JSON object per law.
        #[arg(long)]
        json: bool,
        /// Keep the launch file, logs and reports in this directory.
        #[arg(long)]
        out: Option<PathBuf>,
        /// The carrier's path while the follower lands (`[guidance.carrier] path` of the
        /// demo's copy of the launch file): hover, line or circle.
        #[arg(long, value_parser = ["hover", "line", "circle"])]
        carrier_path: Option<String>,
        /// Its speed along the path, m/s (0 to 2; `[guidance.carrier] speed_mps`).
        #[arg(long, value_parser = parse_carrier_speed)]
        carrier_speed: Option<f64>,
    },
    /// N seeded landings per law through the simulated arena, faster than real time, reported
    /// as distributions (runs the `perch-trials` binary beside this one; `perch trials --help`).
    #[command(
        disable_help_flag = true,
        after_help = "Example:\n  perch trials --law all --runs 200\n  perch trials --law jerk-limited --json --out out/trials"
    )]
    Trials {
        /// perch-trials' arguments: --law L|all, --feed-forward on|off, --runs N, --seed S,
        /// --preset P, --json, --out DIR.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
        args: Vec<String>,
    },
    /// The live view: processes, loops, phase and law, z_r against its reference, the cone, the
    /// verdict, the vehicles. q or Ctrl-C quits.
    #[command(
        after_help = "Example:\n  perch top\n  perch top --remote tcp/192.168.1.10:7447 --credentials ops.users\n  perch top --remote tcp/192.168.1.10:7447#bay1 --remote tcp/192.168.1.11:7447#bay2   two stations"
    )]
    Top {
        /// Stop after N refreshes (0: until q).
        #[arg(long, default_value_t = 0)]
        frames: u64,
    },
    /// The landing report of a recording (perch-recorder's MCAP), from the recording alone.
    #[command(
        after_help = "Example:\n  perch report out/recordings/perch-demo1-20261214-101500-002.mcap --json"
    )]
    Report {
        /// The recording.
        file: PathBuf,
        /// One JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// The paper's figures of a recording as PNG: cone (Fig. 2), reference (Figs. 5/8),
    /// relative measured against set (Figs. 6/9), absolute set-points (Figs. 7/10).
    #[command(
        after_help = "Example:\n  perch plot out/recordings/perch-demo1-20261214-101500-002.mcap --out plots/"
    )]
    Plot {
        /// The recording.
        file: PathBuf,
        /// Where the PNGs go.
        #[arg(long, default_value = "plots")]
        out: PathBuf,
    },
    /// The pre-flight check (pipeline up, vehicles disarmed on the floor): Motive (server,
    /// model definitions, tracking, marker error, up axis), each vehicle (heartbeat, PX4,
    /// disarmed, TIMESYNC, the PX4 parameters perch needs), vision fused, and the optional
    /// geometry step. Exit 0 only when nothing fails.
    #[command(
        after_help = "Example:\n  perch up &\n  perch preflight\n  perch preflight --config lab.toml --json | jq '.items[] | select(.status != \"pass\")'"
    )]
    Preflight {
        /// One JSON object (the same items) instead of the checklist.
        #[arg(long)]
        json: bool,
    },
    /// (internal) the sending half of bench's bare hop.
    #[command(name = "__hop-sender", hide = true)]
    HopSender {
        #[arg(long)]
        seconds: f64,
    },
}

/// A command failed: its own error, said on stderr as `perch: ...` (exit status 2).
#[derive(Debug, thiserror::Error)]
enum CliError {
    /// The namespace (`--ns`, PERCH_NS or the launch file's) is not valid: the contract's reason.
    #[error("{0}")]
    Namespace(String),
    /// An argument is not valid: the parser's reason.
    #[error("{0}")]
    Args(String),
    /// The launch file.
    #[error(transparent)]
    Launch(#[from] perch_supervisor::LaunchError),
    /// `perch up`.
    #[error(transparent)]
    Up(#[from] perch_supervisor::UpError),
    /// A command that talks to the pipeline.
    #[error(transparent)]
    Client(#[from] perch_supervisor::ClientError),
    /// `perch bench`.
    #[error(transparent)]
    Bench(#[from] perch_supervisor::BenchError),
    /// `perch demo`.
    #[error(transparent)]
    Demo(#[from] perch_supervisor::DemoError),
    /// `perch plot`.
    #[error(transparent)]
    Plot(#[from] perch_mcap::PlotError),
    /// `perch preflight`.
    #[error(transparent)]
    Preflight(#[from] perch_supervisor::PreflightError),
    /// `perch trials`.
    #[error(transparent)]
    Trials(#[from] TrialsError),
}

/// `perch trials` could not hand over to `perch-trials`.
#[derive(Debug, thiserror::Error)]
enum TrialsError {
    /// Where this executable is.
    #[error("trials: where is perch? {0}")]
    Exe(std::io::Error),
    /// This executable's path has no directory.
    #[error("trials: {} has no directory", .0.display())]
    NoDirectory(std::path::PathBuf),
    /// `perch-trials` was not built.
    #[error("trials: {} is missing: build it with `cargo build --release -p perch-flight` (the ./perch script builds every binary)", .0.display())]
    Missing(std::path::PathBuf),
    /// It could not be run.
    #[error("trials: cannot run {}: {cause}", bin.display())]
    Exec {
        /// The binary.
        bin: std::path::PathBuf,
        /// The OS's reason.
        cause: std::io::Error,
    },
}

fn namespace(cli: &Cli) -> Result<String, CliError> {
    if let Some(ns) = &cli.ns {
        perch_ipc::validate_namespace(ns).map_err(CliError::Namespace)?;
        return Ok(ns.clone());
    }
    if std::env::var(perch_ipc::NAMESPACE_ENV).is_ok() {
        return perch_ipc::namespace_from_env().map_err(CliError::Namespace);
    }
    match perch_common::PipelineFile::load(&cli.config) {
        Ok(f) => f.namespace().map_err(CliError::Namespace),
        Err(_) => Ok(perch_ipc::DEFAULT_NAMESPACE.to_string()),
    }
}

/// `perch trials`: replaces this process with the `perch-trials` binary in this executable's
/// directory (the `./perch` script builds every workspace binary), its arguments passed through.
/// The supervisor does not link the simulation crates (the design's layering).
fn trials(args: &[String]) -> Result<i32, TrialsError> {
    use std::os::unix::process::CommandExt;
    let exe = std::env::current_exe().map_err(TrialsError::Exe)?;
    let dir = exe
        .parent()
        .ok_or_else(|| TrialsError::NoDirectory(exe.clone()))?;
    let bin = dir.join("perch-trials");
    if !bin.is_file() {
        return Err(TrialsError::Missing(bin));
    }
    let cause = std::process::Command::new(&bin).args(args).exec();
    Err(TrialsError::Exec { bin, cause })
}

fn run(cli: Cli) -> Result<i32, CliError> {
    if let Cmd::Trials { args } = &cli.cmd {
        return Ok(trials(args)?);
    }
    let shutdown = Shutdown::install();
    if !cli.remote.is_empty() {
        return remote(&cli, &shutdown);
    }
    let code = match &cli.cmd {
        Cmd::Up => {
            let mut launch = perch_supervisor::LaunchFile::load(&cli.config)?;
            if let Some(ns) = &cli.ns {
                perch_ipc::validate_namespace(ns).map_err(CliError::Namespace)?;
                launch.namespace = ns.clone();
            }
            perch_supervisor::up(launch, &shutdown)?
        }
        Cmd::Status { json } => perch_supervisor::status(&namespace(&cli)?, *json)?,
        Cmd::Echo { topic, count, json } => {
            perch_supervisor::echo(&namespace(&cli)?, topic, *count, *json, &shutdown)?
        }
        Cmd::Swap { name, cmd } => {
            perch_supervisor::control(&namespace(&cli)?, ControlOp::Swap, name, cmd)?
        }
        Cmd::Restart { name } => {
            perch_supervisor::control(&namespace(&cli)?, ControlOp::Restart, name, &[])?
        }
        Cmd::Down => perch_supervisor::control(&namespace(&cli)?, ControlOp::Down, "", &[])?,
        Cmd::Bench {
            seconds,
            json,
            view,
            view_client,
            load,
            pairs,
            bridge,
        } => {
            let v = view.then(|| perch_supervisor::BenchView {
                client: view_client.clone(),
            });
            let r = perch_supervisor::bench(
                &cli.config,
                *seconds,
                usize::from(*pairs),
                v.as_ref(),
                *bridge,
                *load,
                &shutdown,
            )?;
            // the table always (on stderr with --json, so stdout stays one JSON object)
            perch_supervisor::print_bench_table(&r, *json);
            if *json {
                println!("{r}");
            }
            0
        }
        Cmd::Start => perch_supervisor::operator(&namespace(&cli)?, perch_ipc::OperatorOp::Start)?,
        Cmd::Abort => perch_supervisor::operator(&namespace(&cli)?, perch_ipc::OperatorOp::Abort)?,
        Cmd::Hold => perch_supervisor::operator(&namespace(&cli)?, perch_ipc::OperatorOp::Hold)?,
        Cmd::Resume => {
            perch_supervisor::operator(&namespace(&cli)?, perch_ipc::OperatorOp::Resume)?
        }
        Cmd::Stop => perch_supervisor::operator(&namespace(&cli)?, perch_ipc::OperatorOp::Stop)?,
        Cmd::Fault {
            kind,
            body,
            ms,
            force,
        } => {
            let spec = perch_supervisor::fault_spec(*kind, body.as_deref(), *ms, force.as_deref())
                .map_err(CliError::Args)?;
            perch_supervisor::fault(&namespace(&cli)?, spec)?
        }
        Cmd::Land {
            law,
            feed_forward,
            wait,
            json,
        } => perch_supervisor::land(&namespace(&cli)?, *law, *feed_forward, *wait, *json)?,
        Cmd::Demo {
            law,
            feed_forward,
            json,
            out,
            carrier_path,
            carrier_speed,
        } => {
            let laws =
                perch_supervisor::demo_landings(law, *feed_forward).map_err(CliError::Args)?;
            let opts = perch_supervisor::DemoOptions {
                config: cli.config.clone(),
                laws,
                out: out.clone(),
                json: *json,
                carrier_path: carrier_path.clone(),
                carrier_speed: *carrier_speed,
            };
            perch_supervisor::demo(&opts, &shutdown)?
        }
        Cmd::Top { frames } => perch_supervisor::top(&namespace(&cli)?, &shutdown, *frames)?,
        Cmd::Report { file, json } => perch_supervisor::report_file(file, *json)?,
        Cmd::Plot { file, out } => {
            let opts = perch_supervisor::plot_options(&cli.config);
            let s = perch_mcap::plot_with(file, out, &opts)?;
            for f in &s.figures {
                println!("{}", f.path.display());
            }
            0
        }
        Cmd::Preflight { json } => {
            perch_supervisor::preflight(&cli.config, &namespace(&cli)?, *json, &shutdown)?
        }
        Cmd::Trials { args } => trials(args)?,
        Cmd::HopSender { seconds } => perch_supervisor::hop_sender(&namespace(&cli)?, *seconds)?,
    };
    Ok(code)
}

/// A `--remote` value, `tcp/HOST:PORT[#NAMESPACE]`: the endpoint, and the station's
/// namespace (`ns` when it names none).
fn station(value: &str, ns: &str) -> Result<(String, String), CliError> {
    let (endpoint, station_ns) = match value.split_once('#') {
        Some((e, n)) => {
            perch_ipc::validate_namespace(n).map_err(|why| {
                CliError::Args(format!("--remote `{value}`: the station's {why}"))
            })?;
            (e, n)
        }
        None => (value, ns),
    };
    perch_remote::SessionSpec::client(endpoint, None)
        .check()
        .map_err(|e| CliError::Args(format!("--remote `{value}`: {e}")))?;
    Ok((endpoint.to_string(), station_ns.to_string()))
}

/// The commands that go to a station's bridge with `--remote` (status and top: to each of
/// several).
fn remote(cli: &Cli, shutdown: &Shutdown) -> Result<i32, CliError> {
    use perch_ipc::{FeedForward, Law, OperatorOp as Op};
    let ns = namespace(cli)?;
    let stations: Vec<(perch_supervisor::Remote, String)> = cli
        .remote
        .iter()
        .map(|v| {
            let (endpoint, ns) = station(v, &ns)?;
            let r = perch_supervisor::Remote {
                endpoint,
                credentials: cli.credentials.clone(),
            };
            Ok((r, ns))
        })
        .collect::<Result<_, CliError>>()?;
    match &cli.cmd {
        Cmd::Status { json } => {
            let mut code = 0;
            for (i, (r, ns)) in stations.iter().enumerate() {
                if i > 0 && !json {
                    println!();
                }
                code = code.max(perch_supervisor::status_remote(r, ns, *json)?);
            }
            return Ok(code);
        }
        Cmd::Top { frames } => {
            return Ok(perch_supervisor::top_remote(&stations, shutdown, *frames)?)
        }
        _ => {}
    }
    let [(r, ns)] = stations.as_slice() else {
        return Err(CliError::Args(format!(
            "--remote is given {} times: only status and top read several stations, every \
             other command goes to one",
            stations.len()
        )));
    };
    let op = |op: Op| {
        perch_supervisor::operator_remote(r, ns, op, Law::BangZeroBang, FeedForward::Default)
    };
    Ok(match &cli.cmd {
        Cmd::Echo { topic, count, json } => {
            perch_supervisor::echo_remote(r, ns, topic, *count, *json, shutdown)?
        }
        Cmd::Start => op(Op::Start)?,
        Cmd::Abort => op(Op::Abort)?,
        Cmd::Hold => op(Op::Hold)?,
        Cmd::Resume => op(Op::Resume)?,
        Cmd::Stop => op(Op::Stop)?,
        Cmd::Land {
            law,
            feed_forward,
            wait: false,
            ..
        } => perch_supervisor::operator_remote(r, ns, Op::Land, *law, *feed_forward)?,
        Cmd::Land {
            law,
            feed_forward,
            wait: true,
            json,
        } => perch_supervisor::land_wait_remote(r, ns, *law, *feed_forward, *json)?,
        _ => {
            return Err(CliError::Args(
                "--remote works with status, echo, top, start, land, hold, resume, abort and \
                 stop"
                    .into(),
            ))
        }
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // across hosts Zenoh's own lines (its session id, each try to connect) repeat what the
    // command says when it fails
    let level = match &cli.log_level {
        None if !cli.remote.is_empty() => Some("info,zenoh=error,zenoh_transport=error"),
        l => l.as_deref(),
    };
    init_logging(level);
    match run(cli) {
        Ok(code) => ExitCode::from(code.clamp(0, 255) as u8),
        Err(e) => {
            eprintln!("perch: {e}");
            ExitCode::from(2)
        }
    }
}

/// `--carrier-speed`: 0 to 2 m/s.
fn parse_carrier_speed(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=2.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}`: expected a speed from 0 to 2 m/s")),
    }
}

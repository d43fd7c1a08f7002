//! # perch-supervisor: the `perch` command line
//!
//! `perch up` runs the pipeline that a launch file (`pipeline.toml`) describes: it starts the
//! processes in order, reaps and restarts them by policy, and stops them in reverse order on
//! Ctrl-C, SIGTERM or `perch down`. The other commands talk to a running pipeline over its
//! iceoryx2 services: `status`, `echo`, `swap`, `restart`, `down`; `bench` measures the machine's
//! limits and the pipeline's timing in one run; `preflight` checks Motive's and PX4's set-up
//! before a flight (see [`preflight`](crate::preflight())).
//!
//! ```
//! use perch_supervisor::{LaunchFile, RestartPolicy};
//! use perch_common::PipelineFile;
//! let text = r#"
//! [pipeline]
//! namespace = "doc"
//! [[process]]
//! name = "guidance"
//! cmd = ["perch-guidance", "--config", "{config}"]
//! restart = "on-failure"
//! "#;
//! let file = PipelineFile::parse("pipeline.toml".into(), text).unwrap();
//! let launch = LaunchFile::from_file(file).unwrap();
//! assert_eq!(launch.namespace, "doc");
//! assert_eq!(launch.processes[0].restart, RestartPolicy::OnFailure);
//! ```

mod bench;
mod client;
mod demo;
mod fault;
mod launch;
mod load;
mod operator;
mod preflight;
mod remote;
mod top;
mod up;

pub use bench::{
    hop_sender, mavlink2_ids, print_table as print_bench_table, run as bench, BenchError, BenchView,
};
pub use client::{
    control, echo, print_status, stats_json, status, status_json, wait_latest, ClientError,
    StatusSamples, ECHO_TOPICS,
};
pub use demo::{demo_landings, run as demo, DemoError, DemoOptions};
pub use fault::{parse_body, parse_force, run as fault, spec_of as fault_spec, Injector};
pub use launch::{
    free_tcp_port, free_udp_ports, isolate, resolve_command, write_isolated, IsolateError,
    IsolatedPorts, LaunchError, LaunchFile, ProcessSpec, RestartPolicy, KNOWN_SECTIONS,
};
pub use load::{parse_figures as parse_load_figures, Load, LoadError, LoadRun};
pub use operator::{
    land, land_once, paper_row, plot_options, print_reports, recorded_law, recording_from_mcap,
    report, report_file, simple as operator, Operator, Recording, Watch,
};
pub use preflight::{
    check_param, evaluate, mocap_expected, observe, probe_server, render as render_preflight,
    run as preflight, Expected, FactError, Item, MocapExpected, ObserveError, Observed,
    PreflightConfig, PreflightConfigError, PreflightError, ProbeError, ServerSeen, Status,
};
pub use remote::run_remote as top_remote;
pub use remote::{
    echo as echo_remote, land_wait as land_wait_remote, operator as operator_remote,
    status as status_remote, Remote, RemoteError,
};
pub use top::run as top;
pub use up::{run as up, UpError, STOP_GRACE};

//! The body every process's `main` shares.

use crate::{init_logging, PipelineFile, ProcessArgs, Shutdown};
use std::fmt::Display;
use std::process::ExitCode;

/// Starts logging at `args`' level, reads `args`' launch file, the process's section (`load`) and the namespace,
/// takes the process's lock in the namespace ([`crate::RoleLock`]: a second one is refused
/// with the holder's pid), starts publishing its warnings and errors on `<role>/log`
/// ([`crate::start_log_service`]), installs the shutdown handler and runs the process (`run(config, namespace, shutdown)`).
/// Errors are printed as `NAME: ...`; the exit status is 2 for a config error, 1 when the run
/// fails, 0 otherwise.
pub fn process_main<C, T, E1: Display, E2: Display>(
    name: &'static str,
    args: &ProcessArgs,
    load: impl FnOnce(&PipelineFile) -> Result<C, E1>,
    run: impl FnOnce(&C, &str, &Shutdown) -> Result<T, E2>,
) -> ExitCode {
    init_logging(args.log_level());
    let fail = |code: u8, msg: String| {
        eprintln!("{name}: {msg}");
        ExitCode::from(code)
    };
    let file = match PipelineFile::load(&args.config) {
        Ok(f) => f,
        Err(e) => return fail(2, e.to_string()),
    };
    let cfg = match load(&file) {
        Ok(c) => c,
        Err(e) => return fail(2, e.to_string()),
    };
    let ns = match file.namespace() {
        Ok(ns) => ns,
        Err(e) => return fail(2, format!("{}: {e}", file.path.display())),
    };
    // `perch up` checks every process's section before it starts any
    if check_only() {
        return ExitCode::SUCCESS;
    }
    // one of each per namespace: a second guidance (or mocap, ...) is refused here, naming
    // the holder's pid; the role is the binary's name without `perch-`
    let role = name.strip_prefix("perch-").unwrap_or(name);
    let _lock = match crate::RoleLock::acquire(&ns, role) {
        Ok(l) => l,
        Err(e) => return fail(1, e.to_string()),
    };
    let _log = crate::start_log_service(role, &ns);
    let shutdown = Shutdown::install();
    match run(&cfg, &ns, &shutdown) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => fail(1, e.to_string()),
    }
}

/// The environment variable under which a perch binary only loads and checks its config
/// (exit 0, or the config error and exit 2) and runs nothing: `perch up` validates every
/// process section this way before it starts anything.
pub const CHECK_CONFIG_ENV: &str = "PERCH_CHECK_CONFIG";

/// True when [`CHECK_CONFIG_ENV`] is `1`.
pub fn check_only() -> bool {
    std::env::var_os(CHECK_CONFIG_ENV).is_some_and(|v| v == "1")
}

//! Background load for `perch bench --load`: the same figures with the machine busy.
//!
//! - `cpu`: a CPU hog on every core (`stress-ng --cpu N`, N = the cores this process may use),
//!   at the pipeline's own nice value, so the scheduler shares the cores between the hog and
//!   the pipeline as it would with any other program of the ground station.
//! - `net`: a UDP flood on the loopback to a port nobody in the pipeline uses (`stress-ng --udp
//!   1 --udp-port P`, P free at the start), so the kernel's network path is busy while mocap
//!   and the link receive their own datagrams.
//!
//! The load runs from before the first baseline to after the last one, so the pipeline's
//! figures are bracketed by a bare timer loop and a bare iceoryx2 hop under the same load. The
//! report says what ran and what the load got: stress-ng's own share of the available CPU time
//! and its operations per second (`--times --metrics-brief`, read from its output on stderr at the end).
//! stress-ng is the field's standard load generator (Debian's `stress-ng`, installed by the
//! test set-up); without it `--load` is refused with how to install it.

use serde_json::{json, Value};
use std::io::Read;
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// What `perch bench --load` runs beside the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Load {
    /// A CPU hog on every core.
    Cpu,
    /// A UDP flood on the loopback, to an unrelated port.
    Net,
}

impl Load {
    /// The name in the report: `cpu` or `net`.
    pub fn as_str(self) -> &'static str {
        match self {
            Load::Cpu => "cpu",
            Load::Net => "net",
        }
    }
}

/// Why the load could not be started or did not run through the bench.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// stress-ng is not installed or could not start.
    #[error(
        "cannot start `{command}` for --load (install it: apt-get install stress-ng): {source}"
    )]
    Start {
        /// The command line.
        command: String,
        /// Why.
        source: std::io::Error,
    },
    /// No free port for the flood.
    #[error("no free UDP port on 127.0.0.1 for the --load net flood: {0}")]
    Port(std::io::Error),
    /// The load ended before the bench did.
    #[error("the --load {load} generator (`{command}`) exited early ({status}): the figures were not taken under load")]
    Died {
        /// cpu or net.
        load: &'static str,
        /// The command line.
        command: String,
        /// Its exit status.
        status: std::process::ExitStatus,
    },
}

/// A running load; [`LoadRun::finish`] stops it and says what it did.
#[derive(Debug)]
pub struct LoadRun {
    load: Load,
    command: String,
    child: Child,
}

/// The cores this process may run on.
fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Starts `load`; it runs until [`LoadRun::finish`].
pub fn start(load: Load) -> Result<LoadRun, LoadError> {
    let mut args: Vec<String> = match load {
        Load::Cpu => vec!["--cpu".into(), cores().to_string()],
        Load::Net => {
            let port = std::net::UdpSocket::bind("127.0.0.1:0")
                .and_then(|s| s.local_addr())
                .map_err(LoadError::Port)?
                .port();
            vec![
                "--udp".into(),
                "1".into(),
                "--udp-port".into(),
                port.to_string(),
            ]
        }
    };
    args.extend(["--times".into(), "--metrics-brief".into()]);
    let command = format!("stress-ng {}", args.join(" "));
    let child = Command::new("stress-ng")
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .map_err(|source| LoadError::Start {
            command: command.clone(),
            source,
        })?;
    eprintln!("bench: load `{command}` running");
    Ok(LoadRun {
        load,
        command,
        child,
    })
}

impl Drop for LoadRun {
    /// A bench that failed half-way leaves no hog behind.
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            // SAFETY: kill(2) on our own unreaped child's process group.
            unsafe { libc::kill(-(self.child.id() as libc::pid_t), libc::SIGKILL) };
            let _ = self.child.wait();
        }
    }
}

impl LoadRun {
    /// Fails when the load has already ended (it must run through the whole bench).
    pub fn check(&mut self) -> Result<(), LoadError> {
        match self.child.try_wait() {
            Ok(Some(status)) => Err(LoadError::Died {
                load: self.load.as_str(),
                command: self.command.clone(),
                status,
            }),
            _ => Ok(()),
        }
    }

    /// Stops the load (SIGINT: stress-ng stops its workers and prints its figures) and
    /// returns `{kind, command, cpu_percent, ops_per_s}` for the report.
    pub fn finish(mut self) -> Result<Value, LoadError> {
        self.check()?;
        // SAFETY: kill(2) on our own unreaped child's process group.
        unsafe { libc::kill(-(self.child.id() as libc::pid_t), libc::SIGINT) };
        let until = perch_common::now_ns() + 5_000_000_000;
        while matches!(self.child.try_wait(), Ok(None)) && perch_common::now_ns() < until {
            std::thread::sleep(Duration::from_millis(10));
        }
        if matches!(self.child.try_wait(), Ok(None)) {
            // SAFETY: as above.
            unsafe { libc::kill(-(self.child.id() as libc::pid_t), libc::SIGKILL) };
        }
        let _ = self.child.wait();
        let mut out = String::new();
        if let Some(mut s) = self.child.stderr.take() {
            let _ = s.read_to_string(&mut out);
        }
        let (cpu, ops) = parse_figures(&out);
        Ok(json!({
            "kind": self.load.as_str(),
            "command": self.command,
            "cpu_percent": cpu,
            "ops_per_s": ops,
        }))
    }
}

/// stress-ng's share of the available CPU time (`total time (P%)`) and its bogo operations per
/// second of real time (the `metrc` line of its stressor), from its `--times --metrics-brief`
/// output; None for a figure it did not print.
pub fn parse_figures(out: &str) -> (Option<f64>, Option<f64>) {
    let cpu = out
        .lines()
        .find(|l| l.contains("total time"))
        .and_then(|l| {
            let inner = l.rsplit('(').next()?.trim_end().trim_end_matches(')');
            inner.trim().trim_end_matches('%').trim().parse().ok()
        });
    let ops = out
        .lines()
        .filter(|l| l.contains("metrc:"))
        .filter_map(|l| {
            // `metrc: [pid] NAME ops real usr sys ops/s(real) ops/s(cpu)`
            let f: Vec<&str> = l.split_whitespace().collect();
            (f.len() >= 9).then(|| f[f.len() - 2].parse::<f64>().ok())?
        })
        .next();
    (cpu, ops)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stress_ng_figures_parse() {
        let out = "stress-ng: metrc: [13555] stressor       bogo ops real time  usr time  sys time   bogo ops/s     bogo ops/s\n\
                   stress-ng: metrc: [13555]                           (secs)    (secs)    (secs)   (real time) (usr+sys time)\n\
                   stress-ng: metrc: [13555] cpu                2630      1.99      1.34      0.00      1319.37        1958.37\n\
                   stress-ng: info:  [13555]       1.33s total time  ( 33.22%)\n";
        assert_eq!(parse_figures(out), (Some(33.22), Some(1319.37)));
        assert_eq!(parse_figures(""), (None, None));
    }
}

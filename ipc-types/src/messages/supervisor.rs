//! What the supervisor (`perch up`) publishes and takes: the processes it runs
//! (`supervisor/status`), the control requests of the other `perch` commands
//! (`supervisor/control`), and bench's bare hop.

use super::Name;
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// The number of processes the supervisor's status can carry.
pub const MAX_PROCESSES: usize = 12;

/// One supervised process.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct ProcessEntry {
    /// Its name in the launch file.
    pub name: Name,
    /// When it was last started, CLOCK_MONOTONIC ns.
    pub started_ns: u64,
    /// Its pid (0 when not running).
    pub pid: u32,
    /// How many times it was restarted (by policy, restart or swap).
    pub restarts: u32,
    /// Its last exit status (-1: none; 128+N: killed by signal N).
    pub last_exit: i32,
    /// 1 while running.
    pub running: u8,
    /// 1 once the supervisor gave up on it (`give_up_after` failures in a row).
    pub failed: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 2],
}

/// `perch/v1/<ns>/supervisor/status`: what `perch up` runs, at 1 Hz and on every change.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.SupervisorStatus")]
#[repr(C)]
pub struct SupervisorStatus {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// The `id` of the last control request handled.
    pub last_control_id: u64,
    /// 0 when the last control request succeeded, else an error code (1: unknown process, 2: bad request).
    pub last_control_result: u32,
    /// Processes in use in `processes`.
    pub n_processes: u32,
    /// The supervisor's pid.
    pub pid: u32,
    /// Explicit padding, always 0.
    pub _pad: u32,
    /// The supervised processes, in start order.
    pub processes: [ProcessEntry; MAX_PROCESSES],
}

impl SupervisorStatus {
    /// The processes in use.
    pub fn processes(&self) -> &[ProcessEntry] {
        &self.processes[..(self.n_processes as usize).min(MAX_PROCESSES)]
    }
}

wire_enum!(
    /// What a [`SupervisorControl`] asks of `perch up`.
    ControlOp {
        /// Stop and start one process again with its configured command.
        Restart = 0 => "restart",
        /// Stop one process and start another command in its place.
        Swap = 1 => "swap",
        /// Stop everything and exit.
        Down = 2 => "down",
    }
);

/// Bytes of the NUL-separated argument vector of a swap.
pub const CONTROL_ARGV_BYTES: usize = 1024;

/// `perch/v1/<ns>/supervisor/control`: a request to `perch up` from another shell.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("perch.v1.SupervisorControl")]
#[repr(C)]
pub struct SupervisorControl {
    /// A request id, echoed in [`SupervisorStatus::last_control_id`].
    pub id: u64,
    /// [`ControlOp`] as u8.
    pub op: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 7],
    /// The process the request is about.
    pub process: Name,
    /// For a swap: the new command line, arguments separated by NUL bytes (empty: the configured one).
    pub argv: [u8; CONTROL_ARGV_BYTES],
}

impl SupervisorControl {
    /// A request; fails when the arguments do not fit in [`CONTROL_ARGV_BYTES`].
    pub fn new(id: u64, op: ControlOp, process: &str, argv: &[String]) -> Result<Self, String> {
        let mut buf = [0u8; CONTROL_ARGV_BYTES];
        let mut at = 0;
        for a in argv {
            if a.as_bytes().contains(&0) {
                return Err(format!("argument `{a}` contains a NUL byte"));
            }
            let end = at + a.len() + 1;
            if end > CONTROL_ARGV_BYTES {
                return Err(format!(
                    "the command line is longer than {CONTROL_ARGV_BYTES} bytes"
                ));
            }
            buf[at..at + a.len()].copy_from_slice(a.as_bytes());
            at = end;
        }
        Ok(Self {
            id,
            op: op as u8,
            _pad: [0; 7],
            process: Name::new(process),
            argv: buf,
        })
    }
    /// The swap's argument vector (empty when none was given).
    pub fn args(&self) -> Vec<String> {
        let used = self
            .argv
            .windows(2)
            .position(|w| w == [0, 0])
            .map_or(CONTROL_ARGV_BYTES, |p| p + 1);
        self.argv[..used]
            .split(|&b| b == 0)
            .filter(|s| !s.is_empty())
            .map(|s| String::from_utf8_lossy(s).into_owned())
            .collect()
    }
}

/// `perch/v1/<ns>/bench/hop`: the payload of the bare one-hop baseline of `perch bench`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.BenchHop")]
#[repr(C)]
pub struct BenchHop {
    /// Sequence number.
    pub seq: u64,
    /// When it was sent, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// Padding to the size of a frame, so the hop moves as many bytes as the pipeline's first hop.
    pub payload: [u64; 32],
}

impl Default for SupervisorControl {
    fn default() -> Self {
        Self {
            id: 0,
            op: 0,
            _pad: [0; 7],
            process: Name::default(),
            argv: [0; CONTROL_ARGV_BYTES],
        }
    }
}

//! Watching the pipeline's topics through a landing.

use crate::OperatorError;
use perch_common::{now_ns, Inlet, PerchNode};
use perch_ipc::{ArenaTruth, Command, MocapFrame, Phase, Setpoint, Topic, VehicleStatus, Verdict};
use std::time::Duration;

/// Everything a landing report is computed from, as it streams.
#[derive(Debug)]
pub struct Watch {
    frames: Inlet<MocapFrame>,
    setpoints: Inlet<Setpoint>,
    verdicts: Inlet<Verdict>,
    commands: Inlet<Command>,
    truth: Inlet<ArenaTruth>,
    /// The newest setpoint seen.
    pub last_setpoint: Option<Setpoint>,
    /// The newest vehicle status seen.
    pub vehicles: Option<VehicleStatus>,
    vehicles_in: Inlet<VehicleStatus>,
    rec: Recording,
}

/// The samples of one landing.
#[derive(Debug, Default, Clone)]
pub struct Recording {
    /// Frames (receive order).
    pub frames: Vec<MocapFrame>,
    /// Setpoints.
    pub setpoints: Vec<Setpoint>,
    /// Verdicts.
    pub verdicts: Vec<Verdict>,
    /// Commands.
    pub commands: Vec<Command>,
    /// Ground truth (arena only).
    pub truth: Vec<ArenaTruth>,
}

impl Watch {
    /// Subscribes to every topic a report needs (buffered: every sample is kept).
    pub fn new(node: &PerchNode) -> Result<Self, OperatorError> {
        Ok(Self {
            frames: node.inlet_buffered(Topic::Frame, 256)?,
            setpoints: node.inlet_buffered(Topic::Setpoint, 256)?,
            verdicts: node.inlet_buffered(Topic::Verdict, 256)?,
            commands: node.inlet_buffered(Topic::Command, 256)?,
            truth: node.inlet_buffered(Topic::Truth, 256)?,
            vehicles_in: node.inlet(Topic::Vehicles)?,
            last_setpoint: None,
            vehicles: None,
            rec: Recording::default(),
        })
    }
    /// Drains every subscriber; records when `record` is true.
    pub fn poll(&mut self, record: bool) {
        while let Some(s) = self.setpoints.next() {
            self.last_setpoint = Some(s);
            if record {
                self.rec.setpoints.push(s);
            }
        }
        macro_rules! drain {
            ($i:ident, $v:ident) => {
                while let Some(x) = self.$i.next() {
                    if record {
                        self.rec.$v.push(x);
                    }
                }
            };
        }
        drain!(frames, frames);
        drain!(verdicts, verdicts);
        drain!(commands, commands);
        drain!(truth, truth);
        self.vehicles = self.vehicles_in.latest().or(self.vehicles);
    }
    /// The current phase (from the newest setpoint).
    pub fn phase(&self) -> Option<Phase> {
        self.last_setpoint
            .and_then(|s| Phase::try_from(s.phase).ok())
    }
    /// Polls every 5 ms until `done` or `timeout`; returns true when `done` held.
    pub fn wait(
        &mut self,
        timeout: Duration,
        record: bool,
        mut done: impl FnMut(&Watch) -> bool,
    ) -> bool {
        let until = now_ns() + timeout.as_nanos() as u64;
        while now_ns() < until {
            self.poll(record);
            if done(self) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }
    /// Takes the recording so far, leaving it empty.
    pub fn take(&mut self) -> Recording {
        std::mem::take(&mut self.rec)
    }
}

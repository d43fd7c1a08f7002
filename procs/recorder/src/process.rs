//! The recorder process: every service's buffered subscriber, drained on events and on an
//! interval, into the [`Sink`].

use crate::RecorderConfig;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use perch_channels::Recordable;
use perch_common::{
    now_ns, waitset, Figures, Inlet, Ipc, IpcError, PerchNode, Shutdown, StatsOutlet, WaitSetError,
};
use perch_ipc::{
    ArenaFault, ArenaTruth, Command, LogLine, MocapFrame, OpenError, OperatorRequest, ProcessStats,
    Setpoint, SupervisorStatus, Topic, VehicleStatus, Verdict,
};
use perch_mcap::{FileEvent, Sink, SinkError, SinkTotals};
use std::time::Duration;

/// The subscriber buffer of every recorded service (the most the services allow).
pub const RECORDER_BUFFER: usize = 256;

/// Running the recorder failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Its node, a service or the WaitSet.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The first file could not be created.
    #[error(transparent)]
    Sink(#[from] SinkError),
}
perch_common::wraps_ipc_error!(RunError::Ipc);

/// One recorded service: its buffered inlet, type-erased.
trait Source {
    fn topic(&self) -> Topic;
    fn listener(&self) -> &Listener<Ipc>;
    fn drain_events(&self);
    /// Moves every buffered sample into the sink; returns how many, and records each one's lag
    /// (receive - publish).
    fn drain(&self, sink: &mut Sink, now: u64, lag: &mut Figures) -> usize;
}

struct InletSource<T: Recordable> {
    topic: Topic,
    inlet: Inlet<T>,
}

impl<T: Recordable> Source for InletSource<T> {
    fn topic(&self) -> Topic {
        self.topic
    }
    fn listener(&self) -> &Listener<Ipc> {
        &self.inlet.listener
    }
    fn drain_events(&self) {
        self.inlet.drain_events()
    }
    fn drain(&self, sink: &mut Sink, now: u64, lag: &mut Figures) -> usize {
        let mut n = 0;
        while let Some(msg) = self.inlet.next() {
            n += 1;
            let p = msg.publish_ns();
            if p != 0 {
                lag.record(now.saturating_sub(p));
            }
            // errors are logged and counted by the sink
            let _ = sink.record(self.topic, &msg, now);
        }
        n
    }
}

fn source<T: Recordable>(node: &PerchNode, topic: Topic) -> Result<Box<dyn Source>, OpenError> {
    Ok(Box::new(InletSource::<T> {
        topic,
        inlet: node.inlet_buffered::<T>(topic, RECORDER_BUFFER)?,
    }))
}

fn open_sources(node: &PerchNode, sink: &Sink) -> Result<Vec<Box<dyn Source>>, OpenError> {
    sink.channels()
        .iter()
        .map(|c| match c.topic {
            Topic::Frame => source::<MocapFrame>(node, c.topic),
            Topic::Setpoint => source::<Setpoint>(node, c.topic),
            Topic::Verdict => source::<Verdict>(node, c.topic),
            Topic::Command => source::<Command>(node, c.topic),
            Topic::Vehicles => source::<VehicleStatus>(node, c.topic),
            Topic::Operator => source::<OperatorRequest>(node, c.topic),
            Topic::Truth => source::<ArenaTruth>(node, c.topic),
            Topic::SupervisorStatus => source::<SupervisorStatus>(node, c.topic),
            Topic::Fault => source::<ArenaFault>(node, c.topic),
            Topic::Log(_) => source::<LogLine>(node, c.topic),
            // the channel list holds nothing else (see perch_channels::recorded_channels)
            _ => source::<ProcessStats>(node, c.topic),
        })
        .collect()
}

/// Prints the file events on stdout (`recording PATH`, `closed PATH messages=N gaps=G
/// reason=R`): the supervisor's log and the tests read them.
fn print_events(sink: &mut Sink) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    for ev in sink.take_events() {
        let _ = match ev {
            FileEvent::Opened(p) => writeln!(out, "recording {}", p.display()),
            FileEvent::Closed {
                path,
                messages,
                missing,
                reason,
            } => writeln!(
                out,
                "closed {} messages={messages} gaps={missing} reason={reason:?}",
                path.display()
            ),
        };
    }
    let _ = out.flush();
}

/// Runs the recorder until `shutdown` and returns the totals after the
/// last file is closed. The summary line `summary messages=...` is printed on stdout.
pub fn run(cfg: &RecorderConfig, ns: &str, shutdown: &Shutdown) -> Result<SinkTotals, RunError> {
    let node = PerchNode::new("recorder", ns)?;
    let mut sink = Sink::create(&cfg.sink_config(), ns)?;
    let sources = open_sources(&node, &sink)?;
    let mut stats = StatsOutlet::new(&node, "recorder")?;
    let mut lag = Figures::new("lag", 0);
    let mut wake = Figures::new("drain", 0);

    let ws = waitset()?;
    let mut guards = Vec::with_capacity(sources.len());
    for s in &sources {
        let g = ws.attach_notification(s.listener()).map_err(|e| {
            WaitSetError::new(
                format!("cannot attach the {} listener", s.topic().service_name(ns)),
                e,
            )
        })?;
        guards.push(g);
    }
    let interval = Duration::from_millis(cfg.interval_ms);
    let _tick = ws
        .attach_interval(interval)
        .map_err(|e| WaitSetError::new("cannot attach the interval", e))?;
    cfg.rt.apply("recorder");
    tracing::info!(
        ns,
        dir = %cfg.output_dir.display(),
        rotate_mb = cfg.rotate_mb,
        rotate_per_landing = cfg.rotate_per_landing,
        channels = sources.len(),
        "recorder running"
    );
    // everything that was buffered before the first wait (the history of running publishers:
    // old samples, so their age is not the recorder's lag)
    let now = now_ns();
    let mut history_age = Figures::new("history", 0);
    for s in &sources {
        s.drain(&mut sink, now, &mut history_age);
    }
    print_events(&mut sink);

    let mut triggered = vec![false; sources.len()];
    let mut next_second = now_ns() + 1_000_000_000;
    while !shutdown.requested() {
        triggered.iter_mut().for_each(|t| *t = false);
        ws.wait_and_process_once(|id| {
            for (i, g) in guards.iter().enumerate() {
                if id.has_event_from(g) {
                    triggered[i] = true;
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| WaitSetError::new("waiting", e))?;
        let t0 = now_ns();
        for (s, t) in sources.iter().zip(&triggered) {
            if *t {
                s.drain_events();
            }
        }
        // drain every inlet: a wake-up for one topic often finds others' samples too
        let mut n = 0;
        for s in &sources {
            n += s.drain(&mut sink, t0, &mut lag);
        }
        let now = now_ns();
        if n > 0 {
            wake.record(now - t0);
        }
        print_events(&mut sink);
        if now >= next_second {
            next_second = now + 1_000_000_000;
            // a failure is reported by the sink, once per episode (a full disk is not
            // logged every second)
            let _ = sink.flush();
            print_events(&mut sink);
            let t = sink.totals();
            stats.maybe_publish(
                &mut [&mut lag, &mut wake],
                &[
                    ("messages", t.messages),
                    ("gaps", t.missing),
                    ("restarts", t.restarts),
                    ("dropped", t.dropped),
                    ("files", t.files.len() as u64),
                    ("well-known", sink.derived_messages()),
                    ("write-failing", u64::from(sink.failing())),
                ],
            );
        }
    }
    // the last samples, then the last file
    let now = now_ns();
    for s in &sources {
        s.drain(&mut sink, now, &mut lag);
    }
    drop(guards);
    sink.close_current();
    print_events(&mut sink);
    let totals = sink.totals();
    tracing::info!(
        lag_p99_ms = lag.quantile(0.99) as f64 / 1e6,
        lag_max_ms = lag.quantile(1.0) as f64 / 1e6,
        "recorder stopped: {totals}"
    );
    println!("summary {totals}");
    Ok(totals)
}

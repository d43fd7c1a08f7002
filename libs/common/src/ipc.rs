//! The iceoryx2 ports every process uses: a node, publish+notify, subscribe+listen.

use crate::error::{NodeError, WaitSetError};
use crate::now_ns;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use perch_ipc::{OpenError, Topic};
use std::fmt::Debug;

/// The iceoryx2 service flavour perch uses between processes.
pub type Ipc = ipc::Service;

/// A process's iceoryx2 node plus its pipeline namespace.
#[derive(Debug)]
pub struct PerchNode {
    /// The node.
    pub node: Node<Ipc>,
    /// The namespace (service-name prefix) of this pipeline instance.
    pub ns: String,
}

impl PerchNode {
    /// Creates the node `perch-<process>` in namespace `ns`, with iceoryx2's signal handling
    /// off (perch installs its own, see [`crate::Shutdown`]).
    pub fn new(process: &str, ns: &str) -> Result<Self, NodeError> {
        // iceoryx2's own log: errors only unless IOX2_LOG_LEVEL says otherwise (its warning
        // that no config file was loaded is expected: perch uses iceoryx2's defaults)
        iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
        let name = format!("perch-{ns}-{process}");
        let err = |cause: String| NodeError {
            name: name.clone(),
            cause,
        };
        let node_name = NodeName::new(&name).map_err(|e| err(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| err(format!("{e:?}")))?;
        Ok(Self {
            node,
            ns: ns.to_string(),
        })
    }
    /// A publisher and notifier on `topic`.
    pub fn outlet<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
    ) -> Result<Outlet<T>, OpenError> {
        Outlet::open(self, topic)
    }
    /// A latest-value subscriber and listener on `topic`.
    pub fn inlet<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
    ) -> Result<Inlet<T>, OpenError> {
        Inlet::open(self, topic, topic.qos().latest_buffer)
    }
    /// A subscriber that buffers up to `buffer` samples (to see every sample).
    pub fn inlet_buffered<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
        buffer: usize,
    ) -> Result<Inlet<T>, OpenError> {
        Inlet::open(self, topic, buffer)
    }
    /// A latest-value subscriber on `topic` without a listener (see [`Reader`]).
    pub fn reader<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
    ) -> Result<Reader<T>, OpenError> {
        Reader::open(self, topic, topic.qos().latest_buffer)
    }
    /// A subscriber without a listener that buffers up to `buffer` samples.
    pub fn reader_buffered<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
        buffer: usize,
    ) -> Result<Reader<T>, OpenError> {
        Reader::open(self, topic, buffer)
    }
}

fn port_err(topic: Topic, ns: &str, what: &'static str, e: impl Debug) -> OpenError {
    OpenError {
        service: topic.service_name(ns),
        what,
        cause: format!("{e:?}"),
    }
}

/// Publishing failed.
#[derive(Debug, thiserror::Error)]
#[error("cannot publish on `{service}`: {cause}")]
pub struct PublishError {
    /// The service.
    pub service: String,
    /// iceoryx2's reason.
    pub cause: String,
}

/// A sample of an [`Outlet`] loaned ahead of its publication ([`Outlet::loan`]).
pub struct Loan<T: Debug + ZeroCopySend + Copy + 'static>(
    iceoryx2::sample_mut_uninit::SampleMutUninit<Ipc, std::mem::MaybeUninit<T>, ()>,
);

impl<T: Debug + ZeroCopySend + Copy + 'static> Debug for Loan<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Loan")
    }
}

/// A publisher plus the notifier of the paired event service: `publish` sends then notifies.
#[derive(Debug)]
pub struct Outlet<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
    service: String,
    seq: u64,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Outlet<T> {
    /// Opens the topic's services and creates the ports.
    pub fn open(node: &PerchNode, topic: Topic) -> Result<Self, OpenError> {
        let ps = topic.pubsub::<T, Ipc>(&node.node, &node.ns)?;
        let ev = topic.event::<Ipc>(&node.node, &node.ns)?;
        let publisher = ps
            .publisher_builder()
            .create()
            .map_err(|e| port_err(topic, &node.ns, "publisher", e))?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(|e| port_err(topic, &node.ns, "notifier", e))?;
        Ok(Self {
            publisher,
            notifier,
            service: topic.service_name(&node.ns),
            seq: 0,
        })
    }
    /// Builds the message with `make(seq, publish_ns)`, sends it and notifies the listeners.
    /// Returns the sequence number used.
    pub fn publish(&mut self, make: impl FnOnce(u64, u64) -> T) -> Result<u64, PublishError> {
        self.publish_loaned(None, make)
    }
    /// Loans a sample now, to publish it later with [`publish_loaned`](Self::publish_loaned):
    /// the loan's cost (reclaiming the samples subscribers gave back, taking a chunk of shared
    /// memory; ~10 us on a slow VM) is then paid off the path, e.g. in a timer's lead. A loan
    /// that is dropped unpublished goes back to the pool.
    pub fn loan(&self) -> Result<Loan<T>, PublishError> {
        self.publisher
            .loan_uninit()
            .map(Loan)
            .map_err(|e| self.error(e))
    }
    fn error(&self, cause: impl Debug) -> PublishError {
        PublishError {
            service: self.service.clone(),
            cause: format!("{cause:?}"),
        }
    }
    /// [`publish`](Self::publish) into a sample loaned earlier ([`loan`](Self::loan)), or into
    /// a new one when `loan` is none (so a failed early loan costs only its time).
    pub fn publish_loaned(
        &mut self,
        loan: Option<Loan<T>>,
        make: impl FnOnce(u64, u64) -> T,
    ) -> Result<u64, PublishError> {
        // every attempt is numbered (a failed one leaves a gap that subscribers see as a loss;
        // safety relies on it to name the verdict a command goes with)
        self.seq += 1;
        let sample = match loan {
            Some(l) => l,
            None => self.loan()?,
        };
        let sample = sample.0.write_payload(make(self.seq, now_ns()));
        sample.send().map_err(|e| self.error(e))?;
        self.notifier.notify().map_err(|e| self.error(e))?;
        Ok(self.seq)
    }
    /// The last sequence number published.
    pub fn seq(&self) -> u64 {
        self.seq
    }
}

/// A subscriber alone, for a process that reads its inputs on its own clock and never waits
/// for them (guidance): no listener, so publishers send it no notifications and it reads no
/// event sockets.
#[derive(Debug)]
pub struct Reader<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<Ipc, T, ()>,
    errors: std::cell::Cell<u64>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Reader<T> {
    /// Opens the topic's publish-subscribe service and creates the subscriber.
    pub fn open(node: &PerchNode, topic: Topic, buffer: usize) -> Result<Self, OpenError> {
        let ps = topic.pubsub::<T, Ipc>(&node.node, &node.ns)?;
        let subscriber = ps
            .subscriber_builder()
            .buffer_size(buffer.max(1))
            .create()
            .map_err(|e| port_err(topic, &node.ns, "subscriber", e))?;
        Ok(Self {
            subscriber,
            errors: std::cell::Cell::new(0),
        })
    }
    /// The next buffered sample, if any (errors are counted and logged, and read as none).
    /// Takes `&self`, so it can be called while a WaitSet guard borrows the listener.
    pub fn next(&self) -> Option<T> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Some(*s.payload()),
            Ok(None) => None,
            Err(e) => {
                let n = self.errors.get() + 1;
                self.errors.set(n);
                if n.is_power_of_two() {
                    tracing::warn!("receive failed ({n} times so far): {e:?}");
                }
                None
            }
        }
    }
    /// The newest sample, draining older ones.
    pub fn latest(&self) -> Option<T> {
        let mut last = None;
        while let Some(s) = self.next() {
            last = Some(s);
        }
        last
    }
    /// Whether a sample is waiting (a shared-memory check, no system call; errors read as
    /// yes, so the caller reads and counts them).
    pub fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(true)
    }
    /// Receive errors counted so far.
    pub fn errors(&self) -> u64 {
        self.errors.get()
    }
}

/// A subscriber plus the listener of the paired event service. Reads as its [`Reader`]
/// (`next`, `latest`, `has_samples`, `errors`).
#[derive(Debug)]
pub struct Inlet<T: Debug + ZeroCopySend + Copy + 'static> {
    reader: Reader<T>,
    /// The listener, to attach to a WaitSet or wait on.
    pub listener: Listener<Ipc>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> std::ops::Deref for Inlet<T> {
    type Target = Reader<T>;
    fn deref(&self) -> &Reader<T> {
        &self.reader
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Inlet<T> {
    /// Opens the topic's services and creates the ports.
    pub fn open(node: &PerchNode, topic: Topic, buffer: usize) -> Result<Self, OpenError> {
        let reader = Reader::open(node, topic, buffer)?;
        let ev = topic.event::<Ipc>(&node.node, &node.ns)?;
        let listener = ev
            .listener_builder()
            .create()
            .map_err(|e| port_err(topic, &node.ns, "listener", e))?;
        Ok(Self { reader, listener })
    }
    /// Consumes pending notifications without blocking.
    pub fn drain_events(&self) {
        let _ = self.listener.try_wait(|_| {});
    }
    /// Blocks up to `timeout` for a notification (then drains them all).
    pub fn wait_event(&self, timeout: std::time::Duration) -> bool {
        matches!(self.listener.timed_wait(|_| {}, timeout), Ok(n) if n > 0)
    }
    /// Blocks until `ready()` holds or CLOCK_MONOTONIC passes `deadline_ns`, woken by the
    /// topic's notifications; true if `ready()` held. The wait is a `ppoll` on the listener's
    /// socket with a nanosecond timeout (the listener's own timed wait sets `SO_RCVTIMEO`,
    /// which the kernel rounds up to its tick, milliseconds), so the deadline is kept to the
    /// timer's precision. Call [`drain_events`](Self::drain_events) first if older
    /// notifications must not end the wait early.
    pub fn wait_until(&self, deadline_ns: u64, ready: impl Fn() -> bool) -> bool {
        // SAFETY: the descriptor belongs to the listener, which outlives this call; it is
        // only polled, never closed or read here
        let fd = unsafe { self.listener.file_descriptor().native_handle() };
        loop {
            if ready() {
                return true;
            }
            let now = crate::now_ns();
            if now >= deadline_ns {
                return false;
            }
            let left = deadline_ns - now;
            let ts = libc::timespec {
                tv_sec: (left / 1_000_000_000) as libc::time_t,
                tv_nsec: (left % 1_000_000_000) as libc::c_long,
            };
            let mut pfd = libc::pollfd {
                fd,
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd and a valid timespec, no signal mask
            let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
            // woken: the input is checked first, the notifications drained only if it is
            // not there (the caller drains before its next wait); 0: the deadline passed;
            // < 0: a signal (EINTR); the loop checks all three
            if r > 0 && !ready() {
                self.drain_events();
            }
        }
    }
}

/// A WaitSet with iceoryx2's signal handling off.
pub fn waitset() -> Result<WaitSet<Ipc>, WaitSetError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| WaitSetError::new("cannot create it", e))
}

/// The names of the iceoryx2 nodes alive on this machine (for `perch status`).
pub fn alive_nodes() -> Vec<(String, u32)> {
    let mut out = Vec::new();
    let _ = Node::<Ipc>::list(Config::global_config(), |state| {
        if let NodeState::Alive(view) = state {
            if let Some(d) = view.details() {
                out.push((d.name().to_string(), d.process_id().value() as u32));
            }
        }
        CallbackProgression::Continue
    });
    out
}

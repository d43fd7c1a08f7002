//! A subscriber + listener pair whose receive takes `&self`.
//!
//! `perch_common::Inlet::next` takes `&mut self` (for its error counter), which cannot be called
//! while a WaitSet guard borrows the inlet's `listener` field for the whole loop. This is the
//! same pair with the counter in a `Cell`, so the listener can stay attached.

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use perch_common::{Ipc, PerchNode};
use perch_ipc::{OpenError, Topic};
use std::cell::Cell;
use std::fmt::Debug;

/// A subscriber plus the listener of the paired event service.
#[derive(Debug)]
pub(crate) struct Input<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<Ipc, T, ()>,
    pub(crate) listener: Listener<Ipc>,
    errors: Cell<u64>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Input<T> {
    /// Opens `topic` with a subscriber buffer of `buffer` samples.
    pub(crate) fn open(node: &PerchNode, topic: Topic, buffer: usize) -> Result<Self, OpenError> {
        let ps = topic.pubsub::<T, Ipc>(&node.node, &node.ns)?;
        let ev = topic.event::<Ipc>(&node.node, &node.ns)?;
        let err = |what: &'static str, e: String| OpenError {
            service: topic.service_name(&node.ns),
            what,
            cause: e,
        };
        let subscriber = ps
            .subscriber_builder()
            .buffer_size(buffer.max(1))
            .create()
            .map_err(|e| err("subscriber", format!("{e:?}")))?;
        let listener = ev
            .listener_builder()
            .create()
            .map_err(|e| err("listener", format!("{e:?}")))?;
        Ok(Self {
            subscriber,
            listener,
            errors: Cell::new(0),
        })
    }

    /// The next buffered sample (a receive error is counted, logged and reads as none).
    pub(crate) fn next(&self) -> Option<T> {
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

    /// The newest sample, dropping older ones.
    pub(crate) fn latest(&self) -> Option<T> {
        let mut last = None;
        while let Some(s) = self.next() {
            last = Some(s);
        }
        last
    }

    /// Consumes the pending notifications (so the WaitSet does not wake again for them).
    pub(crate) fn drain_events(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    /// Receive errors so far.
    pub(crate) fn errors(&self) -> u64 {
        self.errors.get()
    }
}

//! The bounded queue between the iceoryx2 side and the Zenoh publisher thread: `push` never
//! waits; a full queue drops its oldest sample and counts it.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::Duration;

/// An encoded sample on its way out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outgoing {
    /// Index of its publisher (the position of its topic in the bridge's list).
    pub topic: usize,
    /// The CBOR bytes.
    pub bytes: Vec<u8>,
    /// When the bridge read it from its service, CLOCK_MONOTONIC ns.
    pub read_ns: u64,
}

/// A bounded multi-producer queue with drop-oldest.
#[derive(Debug)]
pub struct DropOldest {
    items: Mutex<State>,
    ready: Condvar,
    capacity: usize,
    dropped: AtomicU64,
}

#[derive(Debug, Default)]
struct State {
    q: VecDeque<Outgoing>,
    closed: bool,
}

impl DropOldest {
    /// A queue of `capacity` samples (at least 1).
    pub fn new(capacity: usize) -> Self {
        Self {
            items: Mutex::new(State::default()),
            ready: Condvar::new(),
            capacity: capacity.max(1),
            dropped: AtomicU64::new(0),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        // a holder that panicked left a consistent VecDeque: go on with it
        self.items.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Queues `item`; when full, the oldest is dropped first (returns true then).
    pub fn push(&self, item: Outgoing) -> bool {
        let mut s = self.lock();
        let full = s.q.len() >= self.capacity;
        if full {
            s.q.pop_front();
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        s.q.push_back(item);
        drop(s);
        self.ready.notify_one();
        full
    }

    /// The oldest sample, waiting up to `timeout`; None on timeout or once closed and empty.
    pub fn pop(&self, timeout: Duration) -> Option<Outgoing> {
        let mut s = self.lock();
        if s.q.is_empty() && !s.closed {
            s = self
                .ready
                .wait_timeout_while(s, timeout, |s| s.q.is_empty() && !s.closed)
                .map(|(g, _)| g)
                .unwrap_or_else(|p| p.into_inner().0);
        }
        s.q.pop_front()
    }

    /// Wakes the consumer for good: `pop` returns what is left, then None.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    /// True once closed.
    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// Samples dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Samples waiting.
    pub fn len(&self) -> usize {
        self.lock().q.len()
    }

    /// True when nothing waits.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn item(n: u8) -> Outgoing {
        Outgoing {
            topic: 0,
            bytes: vec![n],
            read_ns: 0,
        }
    }

    #[test]
    fn a_full_queue_drops_the_oldest_and_counts_it() {
        let q = DropOldest::new(3);
        for n in 0..5 {
            q.push(item(n));
        }
        assert_eq!(q.dropped(), 2);
        let got: Vec<u8> = (0..3)
            .map(|_| q.pop(Duration::ZERO).unwrap().bytes[0])
            .collect();
        assert_eq!(got, [2, 3, 4]);
        assert!(q.pop(Duration::from_millis(1)).is_none());
    }

    #[test]
    fn pop_wakes_on_push_and_on_close() {
        let q = std::sync::Arc::new(DropOldest::new(4));
        let q2 = q.clone();
        let t = std::thread::spawn(move || q2.pop(Duration::from_secs(10)));
        std::thread::sleep(Duration::from_millis(20));
        q.push(item(9));
        assert_eq!(t.join().unwrap().unwrap().bytes, [9]);
        let q3 = q.clone();
        let t = std::thread::spawn(move || q3.pop(Duration::from_secs(10)));
        q.close();
        assert!(t.join().unwrap().is_none());
        assert!(q.is_closed());
    }
}

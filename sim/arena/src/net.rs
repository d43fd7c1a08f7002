//! A seeded delay line: per-datagram latency, jitter (UDP may reorder) and loss.

use crate::config::LinkImpairment;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

#[derive(Debug)]
struct Entry<T> {
    due: u64,
    seq: u64,
    item: T,
}
impl<T> PartialEq for Entry<T> {
    fn eq(&self, o: &Self) -> bool {
        (self.due, self.seq) == (o.due, o.seq)
    }
}
impl<T> Eq for Entry<T> {}
impl<T> PartialOrd for Entry<T> {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl<T> Ord for Entry<T> {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (self.due, self.seq).cmp(&(o.due, o.seq))
    }
}

/// Items delayed by `latency + |N(0, jitter)|`, each lost with probability `loss`.
#[derive(Debug)]
pub struct DelayLine<T> {
    imp: LinkImpairment,
    heap: BinaryHeap<Reverse<Entry<T>>>,
    seq: u64,
    /// Items lost on purpose.
    pub lost: u64,
}

impl<T> DelayLine<T> {
    /// A delay line with these impairments.
    pub fn new(imp: LinkImpairment) -> Self {
        Self {
            imp,
            heap: BinaryHeap::new(),
            seq: 0,
            lost: 0,
        }
    }
    /// Sends `item` at `now_ns`; false if it was lost.
    pub fn push(&mut self, now_ns: u64, item: T, rng: &mut ChaCha8Rng) -> bool {
        if self.imp.loss > 0.0 && rng.random::<f64>() < self.imp.loss {
            self.lost += 1;
            return false;
        }
        let j: f64 = if self.imp.jitter_ms > 0.0 {
            let n: f64 = StandardNormal.sample(rng);
            n.abs() * self.imp.jitter_ms
        } else {
            0.0
        };
        // (the config bounds latency and jitter to seconds; a hand-built one saturates)
        let due = now_ns.saturating_add(((self.imp.latency_ms + j) * 1e6) as u64);
        self.seq += 1;
        self.heap.push(Reverse(Entry {
            due,
            seq: self.seq,
            item,
        }));
        true
    }
    /// The next item due at `now_ns`, if any.
    pub fn pop_due(&mut self, now_ns: u64) -> Option<T> {
        if self.heap.peek().is_some_and(|e| e.0.due <= now_ns) {
            self.heap.pop().map(|e| e.0.item)
        } else {
            None
        }
    }
    /// Items in flight.
    pub fn len(&self) -> usize {
        self.heap.len()
    }
    /// True when nothing is in flight.
    pub fn is_empty(&self) -> bool {
        self.heap.is_empty()
    }
}

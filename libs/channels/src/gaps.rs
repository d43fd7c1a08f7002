//! Gap counting on the publishers' sequence numbers (pure).

/// What one sequence number says about the samples before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// The first sample seen on the channel (samples before the recorder joined are not gaps).
    First,
    /// The next one.
    InOrder,
    /// `missing` samples between `after` and this one were never received.
    Gap {
        /// The last sequence number received before the gap.
        after: u64,
        /// How many are missing.
        missing: u64,
    },
    /// The sequence went back: the publisher restarted (its counter starts at 1 again) or a
    /// second one overlaps it (a swap). The restarted publisher's samples before this one
    /// (`seq - 1` of them) count as missing.
    Restart {
        /// The last sequence number before the restart.
        from: u64,
        /// The sequence number received.
        to: u64,
    },
    /// The same sequence number again.
    Duplicate,
}

/// Per-channel sequence bookkeeping.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SeqTracker {
    last: Option<u64>,
    /// Samples observed.
    pub received: u64,
    /// Samples missing (sum of the gaps).
    pub missing: u64,
    /// Gaps (runs of missing samples).
    pub gaps: u64,
    /// Restarts (the sequence went back).
    pub restarts: u64,
    /// Duplicates.
    pub duplicates: u64,
}

impl SeqTracker {
    /// Observes one sequence number.
    pub fn observe(&mut self, seq: u64) -> SeqEvent {
        self.received += 1;
        let ev = match self.last {
            None => SeqEvent::First,
            Some(last) if seq == last + 1 => SeqEvent::InOrder,
            Some(last) if seq > last + 1 => SeqEvent::Gap {
                after: last,
                missing: seq - last - 1,
            },
            Some(last) if seq == last => SeqEvent::Duplicate,
            Some(last) => SeqEvent::Restart {
                from: last,
                to: seq,
            },
        };
        match ev {
            SeqEvent::Gap { missing, .. } => {
                self.gaps += 1;
                self.missing += missing;
            }
            SeqEvent::Restart { to, .. } => {
                self.restarts += 1;
                if to > 1 {
                    self.gaps += 1;
                    self.missing += to - 1;
                }
            }
            SeqEvent::Duplicate => self.duplicates += 1,
            _ => {}
        }
        if ev != SeqEvent::Duplicate {
            self.last = Some(seq);
        }
        ev
    }
    /// The last sequence number seen.
    pub fn last(&self) -> Option<u64> {
        self.last
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn in_order_has_no_gap_and_a_late_start_is_not_a_gap() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe(40), SeqEvent::First);
        for s in 41..100 {
            assert_eq!(t.observe(s), SeqEvent::InOrder);
        }
        assert_eq!((t.received, t.missing, t.gaps), (60, 0, 0));
    }

    #[test]
    fn gaps_are_counted_in_samples_and_runs() {
        let mut t = SeqTracker::default();
        for s in [1, 2, 5, 6, 10] {
            t.observe(s);
        }
        assert_eq!((t.missing, t.gaps), (5, 2));
        assert_eq!(t.last(), Some(10));
    }

    #[test]
    fn restart_and_duplicates() {
        let mut t = SeqTracker::default();
        for s in [1, 2, 3, 3, 1, 2] {
            t.observe(s);
        }
        assert_eq!((t.duplicates, t.restarts, t.missing), (1, 1, 0));
        // a restart first seen at 4 lost 1..3 of the new publisher
        assert_eq!(
            t.observe(4),
            SeqEvent::Gap {
                after: 2,
                missing: 1
            }
        );
        assert_eq!(t.observe(2), SeqEvent::Restart { from: 4, to: 2 });
        assert_eq!((t.restarts, t.missing), (2, 2));
    }
}

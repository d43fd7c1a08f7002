//! The link's counters and figures, and their publication on `link/stats`.

use super::{Link, TICK_NS};
use perch_common::Figures;

/// The link's counters (published in its stats).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// SET_POSITION_TARGET_LOCAL_NED written (commands and holds).
    pub setpoints: u64,
    /// VISION_POSITION_ESTIMATE written.
    pub vision: u64,
    /// Autopilot HEARTBEATs received, all vehicles.
    pub heartbeats_in: u64,
    /// Messages from unexpected system ids, dropped.
    pub rejected: u64,
    /// Frames that did not decode, dropped.
    pub undecodable: u64,
    /// Damaged stretches of received bytes (garbage, truncated, bad CRC), dropped.
    pub damaged: u64,
    /// MAVLink 1 frames, refused.
    pub mavlink1: u64,
    /// Unsigned frames refused on links with `require_signed`.
    pub unsigned: u64,
    /// Signed frames whose signature did not verify, refused.
    pub bad_signature: u64,
    /// Datagrams from another address than a vehicle's (configured or pinned), dropped.
    pub foreign: u64,
    /// Times a learnt (udpin, udpbcast) vehicle address was pinned or moved.
    pub peer_changes: u64,
    /// Writes that failed (counted by each connection).
    pub send_errors: u64,
    /// Link-hold episodes (commands stopped).
    pub link_holds: u64,
    /// Inputs not forwarded: stale commands, refused setpoints, stale or unusable poses.
    pub dropped_inputs: u64,
}

/// The link's figures.
#[derive(Debug)]
pub struct LinkFigures {
    /// Datagram written minus the command's origin (the guidance tick deadline).
    pub setpoint_latency: Figures,
    /// Datagram written minus the setpoint's publish time in guidance: the setpoint's two
    /// hops (guidance to safety to the link) and the write, without the tick's own wake-up
    /// and integration (guidance setpoints only, not safety's holds).
    pub setpoint_hops: Figures,
    /// Datagram written minus the command's publish time in safety: the last hop and the
    /// write (every command, holds included).
    pub command_hop: Figures,
    /// Datagram written minus the frame's receive time.
    pub vision_latency: Figures,
    /// Between consecutive setpoint writes to the follower (period 20 ms; an interval over 30 ms
    /// misses `round(interval / 20 ms) - 1`).
    pub setpoint_interval: Figures,
    /// TIMESYNC round trips, both vehicles.
    pub timesync_rtt: Figures,
}

impl Default for LinkFigures {
    fn default() -> Self {
        Self {
            setpoint_latency: Figures::new("setpoint-latency", 0),
            setpoint_hops: Figures::new("setpoint-hops", 0),
            command_hop: Figures::new("command-hop", 0),
            vision_latency: Figures::new("vision-latency", 0),
            setpoint_interval: Figures::new("setpoint-interval", TICK_NS),
            timesync_rtt: Figures::new("timesync-rtt", 0),
        }
    }
}

/// Missed periods of one setpoint interval: 0 up to 30 ms, else `round(interval / 20 ms) - 1`.
pub fn missed_periods(interval_ns: u64) -> u64 {
    if interval_ns <= 30_000_000 {
        0
    } else {
        ((interval_ns + TICK_NS / 2) / TICK_NS).saturating_sub(1)
    }
}

impl Link {
    pub(super) fn counter_list(&self) -> [(&'static str, u64); 14] {
        let c = &self.counters;
        [
            ("setpoints", c.setpoints),
            ("vision", c.vision),
            ("heartbeats-in", c.heartbeats_in),
            ("rejected", c.rejected),
            ("send-errors", c.send_errors),
            ("link-holds", c.link_holds),
            ("undecodable", c.undecodable),
            ("dropped-inputs", c.dropped_inputs),
            ("damaged", c.damaged),
            ("mavlink1", c.mavlink1),
            ("unsigned", c.unsigned),
            ("bad-signature", c.bad_signature),
            ("foreign", c.foreign),
            ("peer-changes", c.peer_changes),
        ]
    }

    pub(super) fn publish_stats_maybe(&mut self) {
        let counters = self.counter_list();
        let f = &mut self.figures;
        self.stats.maybe_publish(
            &mut [
                &mut f.setpoint_latency,
                &mut f.setpoint_hops,
                &mut f.command_hop,
                &mut f.vision_latency,
                &mut f.setpoint_interval,
                &mut f.timesync_rtt,
            ],
            &counters,
        );
    }

    pub(super) fn publish_stats(&mut self) {
        let counters = self.counter_list();
        let f = &self.figures;
        self.stats.publish(
            &[
                &f.setpoint_latency,
                &f.setpoint_hops,
                &f.command_hop,
                &f.vision_latency,
                &f.setpoint_interval,
                &f.timesync_rtt,
            ],
            &counters,
        );
    }
}

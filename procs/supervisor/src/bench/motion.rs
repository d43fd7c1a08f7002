//! From the camera's datagram to the vehicle: `motion_to_setpoint` and `motion_to_vision`.
//!
//! Both start at the NatNet datagram's kernel receive time at mocap (`MocapFrame::receive_ns`)
//! and end at the MAVLink datagram's kernel receive time at the vehicle stand-in
//! ([`super::tap`]), so they hold every stage of the path: mocap's wake-up, decode and publish,
//! guidance's wait for its tick, the tick, safety, the link and both UDP writes.
//!
//! The association, from what the bench reads of the pipeline's own services while it runs
//! ([`Published`]: every `mocap/frame`, `guidance/setpoint` and `safety/command`):
//! - a set-point datagram belongs to the last command published before its kernel stamp, when
//!   that command was published less than [`MATCH_WINDOW_NS`] before it and carries the same
//!   position for that vehicle (as f32, the datagram's type); the command names its setpoint
//!   (`setpoint_seq`), the setpoint its frame (`frame_seq`), the frame its receive time. The
//!   position alone cannot tell commands apart (a vehicle held in place gets the same position
//!   50 times a second); the time alone could pair a datagram of a link hold with an older
//!   command. A command of guidance (not safety's own hold) in the window whose datagram never
//!   came is `missed`;
//! - a vision datagram carries its frame's capture time (`usec`/`time_usec`, µs), which names
//!   the frame. A frame the link should have forwarded (its body tracked, its `seq` chosen by
//!   `vision_every`) with no datagram is `missed`.

use perch_common::Figures;
use perch_ipc::{Command, CommandSource, MocapFrame, Setpoint, VEHICLES};
use serde_json::{json, Value};
use std::collections::HashMap;

use super::tap::{Carried, Tapped};

/// How long after its command a set-point datagram may come and still be that command's (a
/// set-point period is 20 ms: half of it).
pub const MATCH_WINDOW_NS: u64 = 10_000_000;

/// A frame as mocap published it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FrameSeen {
    seq: u64,
    receive_ns: u64,
    publish_ns: u64,
    valid: [bool; VEHICLES],
}

/// A command as safety published it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct CommandSeen {
    publish_ns: u64,
    setpoint_seq: u64,
    from_guidance: bool,
    positions: [Option<[f32; 3]>; VEHICLES],
}

/// What the bench read of the pipeline's services.
#[derive(Debug, Default)]
pub struct Published {
    frames: Vec<FrameSeen>,
    frame_by_capture_us: HashMap<u64, usize>,
    frame_by_seq: HashMap<u64, usize>,
    /// Each setpoint's frame `seq` and publish time.
    setpoint_frame: HashMap<u64, (u64, u64)>,
    commands: Vec<CommandSeen>,
}

impl Published {
    /// A `mocap/frame` sample.
    pub fn frame(&mut self, f: &MocapFrame) {
        let i = self.frames.len();
        self.frames.push(FrameSeen {
            seq: f.seq,
            receive_ns: f.receive_ns,
            publish_ns: f.publish_ns,
            valid: f.bodies.map(|b| b.is_valid()),
        });
        self.frame_by_capture_us.insert(f.capture_ns / 1000, i);
        self.frame_by_seq.insert(f.seq, i);
    }

    /// A `guidance/setpoint` sample.
    pub fn setpoint(&mut self, s: &Setpoint) {
        if s.frame_seq != 0 {
            self.setpoint_frame
                .insert(s.seq, (s.frame_seq, s.publish_ns));
        }
    }

    /// A `safety/command` sample.
    pub fn command(&mut self, c: &Command) {
        self.commands.push(CommandSeen {
            publish_ns: c.publish_ns,
            setpoint_seq: c.setpoint_seq,
            from_guidance: c.source == CommandSource::Guidance as u8 && c.setpoint_seq != 0,
            positions: c
                .vehicles
                .map(|v| (v.valid != 0).then(|| v.position.map(|p| p as f32))),
        });
    }

    /// A setpoint's frame and the setpoint's publish time.
    fn frame_of_setpoint(&self, setpoint_seq: u64) -> Option<(&FrameSeen, u64)> {
        let (f, publish_ns) = self.setpoint_frame.get(&setpoint_seq)?;
        Some((self.frames.get(*self.frame_by_seq.get(f)?)?, *publish_ns))
    }
}

/// The measured window: samples published in `[from_ns, to_ns - MATCH_WINDOW_NS)` are counted
/// (their datagrams reach the tap before it stops at `to_ns`).
#[derive(Debug, Clone, Copy)]
pub struct Window {
    /// Start, CLOCK_MONOTONIC ns.
    pub from_ns: u64,
    /// End, CLOCK_MONOTONIC ns.
    pub to_ns: u64,
}

impl Window {
    fn holds(&self, t_ns: u64) -> bool {
        t_ns >= self.from_ns && t_ns + MATCH_WINDOW_NS < self.to_ns
    }
}

/// A path's figures: datagram times less frame receive times, the misses, the datagrams
/// whose frame the bench did not read (its readers fell behind), and for the set-point where
/// the time went ([`STAGES`]) and how many came from a frame a period old.
#[derive(Debug)]
pub struct Motion {
    /// The latencies and the misses.
    pub figures: Figures,
    /// Matched datagrams whose frame or setpoint was not among those read.
    pub unresolved: u64,
    /// The set-point's path stage by stage (empty for vision).
    pub stages: Vec<Figures>,
    /// Set-points published [`OLD_FRAME_NS`] or more after their frame: their tick ran before
    /// the next frame came (at its deadline, the frame late) and used the frame before.
    pub from_old_frame: u64,
}

/// The stages of `motion_to_setpoint`: mocap (the datagram's kernel receive -> the frame
/// published), guidance (frame published -> the setpoint computed from it published: the wait
/// for the tick and the tick), safety (setpoint -> command published), the link (command
/// published -> the datagram's kernel receive at the vehicle).
pub const STAGES: [&str; 4] = ["mocap", "guidance", "safety", "link"];

/// Half a frame period: a setpoint this long after its frame was computed from the frame
/// before the one due at its tick.
pub const OLD_FRAME_NS: u64 = 5_000_000;

fn us(f: &Figures, q: f64) -> f64 {
    f.quantile(q) as f64 / 1e3
}

impl Motion {
    fn new(name: &'static str) -> Self {
        Self {
            figures: Figures::new(name, 0),
            unresolved: 0,
            stages: Vec::new(),
            from_old_frame: 0,
        }
    }

    /// `{count, p50_us, p99_us, p999_us, max_us, missed, unresolved}`, and `stages` (each
    /// stage's p50 and p99, us) and `from_old_frame` when measured.
    pub fn json(&self) -> Value {
        let f = &self.figures;
        let mut j = json!({"count": f.count(), "missed": f.missed(), "unresolved": self.unresolved,
            "p50_us": us(f, 0.5), "p99_us": us(f, 0.99), "p999_us": us(f, 0.999), "max_us": us(f, 1.0)});
        if !self.stages.is_empty() {
            j["stages"] = STAGES
                .iter()
                .zip(&self.stages)
                .map(|(n, s)| {
                    (
                        n.to_string(),
                        json!({"p50_us": us(s, 0.5), "p99_us": us(s, 0.99)}),
                    )
                })
                .collect::<serde_json::Map<_, _>>()
                .into();
            j["from_old_frame"] = json!(self.from_old_frame);
        }
        j
    }
}

/// `motion_to_setpoint` over every vehicle: `taps[k]` is what vehicle endpoint `k` received and
/// `index[k]` that vehicle's index in the commands (`[[link.vehicle]]`'s name).
pub fn motion_to_setpoint(p: &Published, taps: &[&[Tapped]], index: &[usize], w: Window) -> Motion {
    let mut m = Motion::new("motion-to-setpoint");
    m.stages = STAGES.iter().map(|n| Figures::new(n, 0)).collect();
    for (tapped, &v) in taps.iter().zip(index) {
        // this vehicle's commands, in publish order, and the datagram each got
        let cmds: Vec<(&CommandSeen, [f32; 3])> = p
            .commands
            .iter()
            .filter_map(|c| Some((c, c.positions.get(v).copied().flatten()?)))
            .collect();
        let mut got: Vec<Option<u64>> = vec![None; cmds.len()];
        for t in tapped.iter() {
            let Carried::Setpoint(pos) = t.carried else {
                continue;
            };
            let after = cmds.partition_point(|(c, _)| c.publish_ns <= t.stamp_ns);
            let Some(i) = after.checked_sub(1) else {
                continue;
            };
            let (c, sent) = cmds[i];
            if got[i].is_none()
                && t.stamp_ns - c.publish_ns < MATCH_WINDOW_NS
                && sent.map(f32::to_bits) == pos.map(f32::to_bits)
            {
                got[i] = Some(t.stamp_ns);
            }
        }
        for ((c, _), g) in cmds.iter().zip(&got) {
            if !c.from_guidance || !w.holds(c.publish_ns) {
                continue;
            }
            match (g, p.frame_of_setpoint(c.setpoint_seq)) {
                (None, _) => m.figures.miss(1),
                (Some(t), Some((f, sp_ns))) if f.receive_ns <= *t => {
                    m.figures.record(t - f.receive_ns);
                    let marks = [f.receive_ns, f.publish_ns, sp_ns, c.publish_ns, *t];
                    for (s, w) in m.stages.iter_mut().zip(marks.windows(2)) {
                        s.record(w[1].saturating_sub(w[0]));
                    }
                    if sp_ns.saturating_sub(f.publish_ns) >= OLD_FRAME_NS {
                        m.from_old_frame += 1;
                    }
                }
                (Some(_), _) => m.unresolved += 1,
            }
        }
    }
    m
}

/// `motion_to_vision` over every vehicle (as [`motion_to_setpoint`]); `vision_every` is the
/// link's decimation.
pub fn motion_to_vision(
    p: &Published,
    taps: &[&[Tapped]],
    index: &[usize],
    vision_every: u64,
    w: Window,
) -> Motion {
    let mut m = Motion::new("motion-to-vision");
    let every = vision_every.max(1);
    for (tapped, &v) in taps.iter().zip(index) {
        let mut seen = vec![false; p.frames.len()];
        for t in tapped.iter() {
            let Carried::Vision(usec) = t.carried else {
                continue;
            };
            match p.frame_by_capture_us.get(&usec) {
                Some(&i) if !seen[i] && p.frames[i].receive_ns <= t.stamp_ns => {
                    seen[i] = true;
                    if w.holds(p.frames[i].publish_ns) {
                        m.figures.record(t.stamp_ns - p.frames[i].receive_ns);
                    }
                }
                Some(_) => {}
                None => m.unresolved += 1,
            }
        }
        let missed = p
            .frames
            .iter()
            .zip(&seen)
            .filter(|(f, s)| {
                !**s && f.valid[v]
                    && (f.seq.saturating_sub(1)).is_multiple_of(every)
                    && w.holds(f.publish_ns)
            })
            .count();
        m.figures.miss(missed as u64);
    }
    m
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use perch_ipc::{BodyPose, VehicleSetpoint};

    const MS: u64 = 1_000_000;

    fn frame(seq: u64, receive_ns: u64) -> MocapFrame {
        let body = BodyPose {
            valid: 1,
            ..Default::default()
        };
        MocapFrame {
            seq,
            capture_ns: receive_ns - 3 * MS,
            receive_ns,
            publish_ns: receive_ns + 50_000,
            bodies: [body; VEHICLES],
            ..Default::default()
        }
    }

    fn command(setpoint_seq: u64, publish_ns: u64, z: f64) -> Command {
        let v = VehicleSetpoint {
            position: [1.0, 2.0, z],
            valid: 1,
            ..Default::default()
        };
        Command {
            setpoint_seq,
            publish_ns,
            vehicles: [v; VEHICLES],
            source: CommandSource::Guidance as u8,
            ..Default::default()
        }
    }

    fn sp(stamp_ns: u64, z: f32) -> Tapped {
        Tapped {
            stamp_ns,
            carried: Carried::Setpoint([1.0, 2.0, z]),
        }
    }

    /// frames every 10 ms from 1 s; a setpoint every 20 ms from frame 2k+1, its command 300 us
    /// after the frame's receive, all at the same position (a vehicle held in place)
    fn pipeline(n: u64) -> Published {
        let mut p = Published::default();
        for k in 0..n {
            let f = frame(k + 1, 1_000 * MS + k * 10 * MS);
            p.frame(&f);
            if k % 2 == 0 {
                let s = Setpoint {
                    seq: k / 2 + 1,
                    frame_seq: f.seq,
                    publish_ns: f.receive_ns + 200_000,
                    ..Default::default()
                };
                p.setpoint(&s);
                p.command(&command(s.seq, f.receive_ns + 300_000, -1.5));
            }
        }
        p
    }

    fn window() -> Window {
        Window {
            from_ns: 1_000 * MS,
            to_ns: 2_000 * MS,
        }
    }

    #[test]
    fn each_set_point_is_matched_to_its_own_command_though_all_positions_are_equal() {
        let p = pipeline(40);
        // the datagram 80 us after each command, but the 5th never came
        let tapped: Vec<Tapped> = p
            .commands
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != 4)
            .map(|(_, c)| sp(c.publish_ns + 80_000, -1.5))
            .collect();
        let m = motion_to_setpoint(&p, &[&tapped], &[0], window());
        assert_eq!(m.figures.count(), 19);
        assert_eq!(
            m.figures.missed(),
            1,
            "the lost datagram is not paired with the next command"
        );
        assert_eq!(m.unresolved, 0);
        // receive -> command 300 us, command -> datagram 80 us
        assert!(
            m.figures.quantile(0.5).abs_diff(380_000) < 400,
            "{}",
            m.figures.quantile(0.5)
        );
        assert!(m.figures.quantile(1.0).abs_diff(380_000) < 400);
        // mocap 50 us (receive -> publish), guidance 150 us, safety 100 us, the link 80 us
        let p50 = |k: usize| m.stages[k].quantile(0.5);
        for (k, want) in [50_000, 150_000, 100_000, 80_000].into_iter().enumerate() {
            assert!(p50(k).abs_diff(want) < 200, "stage {k}: {}", p50(k));
        }
        assert_eq!(
            m.json()["stages"]["link"]["p50_us"]
                .as_f64()
                .map(f64::round),
            Some(80.0)
        );
        assert_eq!(m.from_old_frame, 0);
        // the same datagrams at the other vehicle: both counted
        let m = motion_to_setpoint(&p, &[&tapped, &tapped], &[0, 1], window());
        assert_eq!((m.figures.count(), m.figures.missed()), (38, 2));
    }

    #[test]
    fn a_set_point_from_the_frame_before_is_counted() {
        let mut p = pipeline(4);
        // setpoint 2 (frame 3) published 10 ms after its frame: its tick ran before frame 4
        let f = p.frames[2];
        p.setpoint_frame.insert(2, (f.seq, f.publish_ns + 10 * MS));
        let c = p.commands[1].publish_ns;
        let tapped = [
            sp(p.commands[0].publish_ns + 80_000, -1.5),
            sp(c + 80_000, -1.5),
        ];
        let m = motion_to_setpoint(&p, &[&tapped], &[0], window());
        assert_eq!((m.figures.count(), m.from_old_frame), (2, 1));
        assert_eq!(m.json()["from_old_frame"], 1);
    }

    #[test]
    fn a_late_or_different_datagram_is_not_its_command() {
        let p = pipeline(4);
        let c = p.commands[0].publish_ns;
        // a link hold 30 ms after the last command, the same position: not that command's
        let m = motion_to_setpoint(&p, &[&[sp(c + 30 * MS, -1.5)]], &[0], window());
        assert_eq!((m.figures.count(), m.figures.missed()), (0, 2));
        // another position: not this command's
        let m = motion_to_setpoint(&p, &[&[sp(c + 100_000, -1.25)]], &[0], window());
        assert_eq!((m.figures.count(), m.figures.missed()), (0, 2));
        // a datagram stamped before any command
        let m = motion_to_setpoint(&p, &[&[sp(c - 1, -1.5)]], &[0], window());
        assert_eq!(m.figures.count(), 0);
        // two datagrams for one command: the first counts
        let m = motion_to_setpoint(
            &p,
            &[&[sp(c + 100_000, -1.5), sp(c + 200_000, -1.5)]],
            &[0],
            window(),
        );
        assert_eq!((m.figures.count(), m.figures.missed()), (1, 1));
        assert!(m.figures.quantile(1.0).abs_diff(400_000) < 400);
    }

    #[test]
    fn safety_holds_and_commands_outside_the_window_are_not_counted() {
        let mut p = pipeline(4);
        let c = p.commands[1].publish_ns;
        let mut hold = command(0, c + 5 * MS, -1.5);
        hold.source = CommandSource::SafetyHold as u8;
        p.command(&hold);
        let m = motion_to_setpoint(&p, &[&[sp(c + 5 * MS + 90_000, -1.5)]], &[0], window());
        // the hold's datagram matched the hold (not command 1), which counts nothing
        assert_eq!((m.figures.count(), m.figures.missed()), (0, 2));
        let late = Window {
            from_ns: c,
            to_ns: 2_000 * MS,
        };
        let m = motion_to_setpoint(&p, &[&[]], &[0], late);
        assert_eq!(
            m.figures.missed(),
            1,
            "only the command at or after the window's start"
        );
        // a setpoint whose frame the bench never read
        p.setpoint_frame.insert(2, (999, 0));
        let m = motion_to_setpoint(&p, &[&[sp(c + 70_000, -1.5)]], &[0], window());
        assert_eq!((m.figures.count(), m.unresolved), (0, 1));
    }

    #[test]
    fn vision_is_matched_by_the_frame_time_it_carries() {
        let p = pipeline(10);
        let vision = |k: usize, after: u64| Tapped {
            stamp_ns: p.frames[k].receive_ns + after,
            carried: Carried::Vision((p.frames[k].receive_ns - 3 * MS) / 1000),
        };
        // every frame but the 4th, 120 us after its receive
        let tapped: Vec<Tapped> = (0..10)
            .filter(|k| *k != 3)
            .map(|k| vision(k, 120_000))
            .collect();
        let m = motion_to_vision(&p, &[&tapped], &[1], 1, window());
        assert_eq!((m.figures.count(), m.figures.missed()), (9, 1));
        assert!(m.figures.quantile(0.5).abs_diff(120_000) < 200);
        // every 2nd frame (seq 1, 3, 5, ...) is all the link owes with vision_every = 2
        let odd: Vec<Tapped> = (0..10).step_by(2).map(|k| vision(k, 100_000)).collect();
        let m = motion_to_vision(&p, &[&odd], &[1], 2, window());
        assert_eq!((m.figures.count(), m.figures.missed()), (5, 0));
        // an untracked body is owed nothing; an unknown frame time is unresolved
        let mut q = Published::default();
        let mut f = frame(1, 1_000 * MS);
        f.bodies[1].valid = 0;
        q.frame(&f);
        let stray = Tapped {
            stamp_ns: 1_001 * MS,
            carried: Carried::Vision(42),
        };
        let m = motion_to_vision(&q, &[&[stray]], &[1], 1, window());
        assert_eq!(
            (m.figures.count(), m.figures.missed(), m.unresolved),
            (0, 0, 1)
        );
    }
}

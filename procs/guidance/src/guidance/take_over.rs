//! What a guidance that starts while the vehicles may be flying takes over from the previous
//! one (a landing, or the positioning), from safety's verdict and the measured state.

use super::Guidance;
use crate::laws::Law;
use perch_ipc::{
    BadWireValue, Law as WireLaw, Phase, SafetyState, Verdict, BODY_FOLLOWER, BODY_TARGET,
};

/// What a guidance that starts while the vehicles may be flying does first
/// ([`Guidance::take_over`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TakeOver {
    /// The landing the previous guidance was flying resumes with `law`, the reference starting
    /// from the measured gap and its rate (eqs. 20-21).
    Landing {
        /// The law flown (the interrupted landing's, when this guidance has it).
        law: WireLaw,
        /// `z_r(t_0)` measured, m.
        z_r: f64,
        /// `dz_r(t_0)` measured, m/s.
        dz_r: f64,
    },
    /// The previous guidance was positioning (or ready): this one positions again, and waits
    /// in Ready for the operator's Land.
    Positioning,
    /// Nothing taken over: guidance starts idle.
    Idle(NoTakeOver),
}

/// Why a starting guidance took nothing over (it starts idle).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum NoTakeOver {
    /// `autostart` lands from the measured state by itself.
    #[error("autostart: the landing starts from the measured state by itself")]
    Autostart,
    /// An operator request moved guidance out of Idle first.
    #[error("already in phase {0}")]
    NotIdle(Phase),
    /// No verdict came (safety is not running).
    #[error("no verdict from safety")]
    NoVerdict,
    /// Safety has seen no setpoint from any guidance.
    #[error("safety has seen no guidance setpoint")]
    NoSetpointSeen,
    /// The verdict's state or phase byte is not one of ours.
    #[error("the verdict is not understood: {0}")]
    BadVerdict(BadWireValue),
    /// Safety aborted: a new landing needs the operator.
    #[error("safety aborted the landing: a new one needs the operator")]
    Aborted,
    /// Safety was not missing guidance: another guidance may be publishing.
    #[error("safety is not missing guidance setpoints (another guidance publishing?)")]
    GuidanceNotSilent,
    /// The previous guidance was in a phase with nothing to take over.
    #[error("the previous guidance was in phase {0}")]
    NothingToTakeOver(Phase),
    /// The vehicles are not both armed and flying in OFFBOARD.
    #[error("the vehicles are not both flying in OFFBOARD")]
    NotFlying,
    /// No frame with both bodies tracked.
    #[error("no mocap frame with both bodies tracked")]
    NoFrame,
    /// The follower is measured below the platform (eq. 2).
    #[error("the follower is {0:.3} m above the platform (paper eq. 2: it must be above)")]
    BelowTarget(f64),
}

/// The measured gap a take-over may start from: marker noise around contact, m.
pub(super) const TAKE_OVER_Z_R_MIN: f64 = -0.02;

impl Guidance {
    /// Takes over what a previous guidance process was flying, once, when this one starts (a
    /// restart after a crash or a swap): `verdict` is safety's latest (it carries the phase and
    /// law of the last setpoint it saw). From Idle, without `autostart`, when safety holds
    /// because guidance went silent (not an abort, not with another guidance publishing) and
    /// both vehicles fly in OFFBOARD:
    /// - the previous guidance was in Landing, Hold or Touchdown: the landing resumes with its
    ///   law (this guidance's `law` if it has not that one) from the measured `z_r`, `dz_r`
    ///   (eqs. 20-21, as an autostart), held until safety's verdict is Safe again (it is once
    ///   this guidance's setpoints flow and nothing else is wrong);
    /// - it was in Positioning or Ready: positioning starts again (a Land then comes from the
    ///   operator, as before the crash);
    /// - anything else: Idle, and why ([`NoTakeOver`]).
    ///
    /// Call it after at least one tick has fed a frame and the vehicles' status, before the first
    /// setpoint is published (safety's verdict still describes the previous guidance then).
    pub fn take_over(&mut self, verdict: Option<&Verdict>, tick: u64) -> TakeOver {
        match self.take_over_inner(verdict, tick) {
            Ok(t) => t,
            Err(e) => TakeOver::Idle(e),
        }
    }

    pub(super) fn take_over_inner(
        &mut self,
        verdict: Option<&Verdict>,
        tick: u64,
    ) -> Result<TakeOver, NoTakeOver> {
        if self.cfg.autostart {
            return Err(NoTakeOver::Autostart);
        }
        if self.phase != Phase::Idle {
            return Err(NoTakeOver::NotIdle(self.phase));
        }
        let v = verdict.ok_or(NoTakeOver::NoVerdict)?;
        if v.setpoint_age_ns == u64::MAX {
            return Err(NoTakeOver::NoSetpointSeen);
        }
        let state = SafetyState::try_from(v.state).map_err(NoTakeOver::BadVerdict)?;
        let was = Phase::try_from(v.guidance_phase).map_err(NoTakeOver::BadVerdict)?;
        if state == SafetyState::Abort {
            return Err(NoTakeOver::Aborted);
        }
        if v.reasons & perch_ipc::reason::GUIDANCE_SILENT == 0 {
            return Err(NoTakeOver::GuidanceNotSilent);
        }
        if !matches!(
            was,
            Phase::Positioning | Phase::Ready | Phase::Landing | Phase::Hold | Phase::Touchdown
        ) {
            return Err(NoTakeOver::NothingToTakeOver(was));
        }
        if !(self.flying(BODY_TARGET) && self.flying(BODY_FOLLOWER)) {
            return Err(NoTakeOver::NotFlying);
        }
        let (z_r, dz_r) = self.measured_filtered().ok_or(NoTakeOver::NoFrame)?;
        self.safety = state;
        if matches!(was, Phase::Positioning | Phase::Ready) {
            // (positioning climbs beside the target: the follower may be below it)
            self.start_requested = true;
            return Ok(TakeOver::Positioning);
        }
        if !(z_r >= TAKE_OVER_Z_R_MIN) {
            return Err(NoTakeOver::BelowTarget(z_r));
        }
        let (law, l) = match WireLaw::try_from(v.guidance_law)
            .ok()
            .map(|w| (w, self.cfg.law_for(w)))
        {
            Some(x) => x,
            None => (self.law.kind(), self.law),
        };
        self.begin_landing(l, self.cfg.landing_type_mask(law), z_r, dz_r, tick);
        Ok(TakeOver::Landing { law, z_r, dz_r })
    }
}

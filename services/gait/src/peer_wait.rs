//! How long the gait waits for a peer's answer (the contact detector's to a
//! state, the leveller's to a request, the operator's promised walk
//! command). In real time a late answer misses
//! its tick, so the waits are short. A lockstep simulator's time stands
//! still while the gait waits (it says so in every `ServoState::clock`), so
//! there the gait waits as long as the peer takes, up to
//! [`LOCKSTEP_PEER_WAIT`]: a trial's outcome then does not depend on how
//! busy the machine is. A bus master always says real time, so the long
//! wait can never happen on a real robot.

use hexapod_ipc::messages::ServoClock;
use std::time::{Duration, Instant};

/// Longest wait for a peer in lockstep: the contact detector and the
/// leveller answer in a millisecond or two, the trial's operator has its
/// command ready before the tick it promised it for. A peer that misses it once is waited for only as in
/// real time until it answers again, so a dead or hung peer costs one
/// second, not one a tick (which the trial's stall check, 30 s without
/// progress, would never see).
pub const LOCKSTEP_PEER_WAIT: Duration = Duration::from_secs(1);

/// A change in a peer's answering that is worth a log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerChange {
    /// It missed the lockstep wait: from now on waited for as in real time.
    Silent,
    /// It answered again after being silent.
    AnswersAgain,
}

/// One peer's wait: its real-time wait, or in lockstep the long one while
/// the peer keeps answering.
pub struct PeerWait {
    real_time: Duration,
    answering: bool,
}

impl PeerWait {
    pub fn new(real_time: Duration) -> Self {
        Self {
            real_time,
            answering: true,
        }
    }

    /// How long to wait for this tick's answer under the servo side's clock.
    pub fn wait(&self, clock: Option<ServoClock>) -> Duration {
        if clock == Some(ServoClock::Lockstep) && self.answering {
            LOCKSTEP_PEER_WAIT
        } else {
            self.real_time
        }
    }

    /// When to stop waiting for this tick's answer.
    pub fn deadline(&self, clock: Option<ServoClock>) -> Instant {
        Instant::now() + self.wait(clock)
    }

    /// Whether the peer answered in time; a change to log, in lockstep (in
    /// real time a missed answer is an ordinary late tick).
    pub fn answered(&mut self, answered: bool, clock: Option<ServoClock>) -> Option<PeerChange> {
        let was = std::mem::replace(&mut self.answering, answered);
        match (clock == Some(ServoClock::Lockstep), was, answered) {
            (true, true, false) => Some(PeerChange::Silent),
            (true, false, true) => Some(PeerChange::AnswersAgain),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHORT: Duration = Duration::from_millis(20);

    #[test]
    fn a_bus_master_or_a_real_time_simulator_gets_the_short_wait() {
        let w = PeerWait::new(SHORT);
        assert_eq!(w.wait(Some(ServoClock::RealTime)), SHORT);
        // A state whose clock byte is unknown is no licence to wait.
        assert_eq!(w.wait(None), SHORT);
    }

    #[test]
    fn a_lockstep_simulator_gets_the_long_wait_until_the_peer_misses_it() {
        let lockstep = Some(ServoClock::Lockstep);
        let mut w = PeerWait::new(SHORT);
        assert_eq!(w.wait(lockstep), LOCKSTEP_PEER_WAIT);
        assert_eq!(w.answered(true, lockstep), None);
        assert_eq!(w.answered(false, lockstep), Some(PeerChange::Silent));
        // Silent: waited for as in real time, and no second log line.
        assert_eq!(w.wait(lockstep), SHORT);
        assert_eq!(w.answered(false, lockstep), None);
        assert_eq!(w.answered(true, lockstep), Some(PeerChange::AnswersAgain));
        assert_eq!(w.wait(lockstep), LOCKSTEP_PEER_WAIT);
    }

    #[test]
    fn in_real_time_a_missed_answer_is_no_change_to_log() {
        let real_time = Some(ServoClock::RealTime);
        let mut w = PeerWait::new(SHORT);
        assert_eq!(w.answered(false, real_time), None);
        assert_eq!(w.answered(true, real_time), None);
    }
}

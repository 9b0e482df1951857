//! The walk commands received, held until the tick they are stamped for
//! (`WalkCommand::at_tick`), and the tick the sender promised its next
//! one for. An unstamped command (a person's teleop) is due at once.
//!
//! Why: the trial's operator answers the truth of a tick, and in a lockstep
//! simulator the gait may already be ticks further when the answer comes,
//! more of them the busier the machine. Stamped, a command takes effect at
//! its tick; promised, it is waited for (`main`, with a `PeerWait`), so a
//! course with waypoints gives the same trial however busy the machine is.

use hexapod_ipc::messages::{NEVER, WalkCommand};
use std::collections::VecDeque;

/// Most commands held for later ticks. The operator is at most one ahead;
/// a sender that floods future stamps loses its oldest.
const MAX_HELD: usize = 16;

/// A command stamped further ahead than this (3 s) was stamped on another
/// count of ticks: one sent just before the servo side restarted and read
/// after, or a sender whose ticks are not the servo side's.
pub const MAX_AHEAD_TICKS: u64 = 90;

/// What became of a command received.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received {
    Held,
    /// Held, and the oldest held command dropped to make room.
    Displaced(WalkCommand),
    /// Refused: stamped more than [`MAX_AHEAD_TICKS`] ahead.
    TooFarAhead,
}

#[derive(Debug, Default)]
pub struct WalkInbox {
    /// Stamped commands for ticks still to come, in arrival order.
    held: VecDeque<WalkCommand>,
    /// The tick the last command promised the next one for.
    promised_tick: Option<u64>,
}

impl WalkInbox {
    /// A checked command arrived while the servo side is at `now_tick`.
    pub fn receive(&mut self, command: WalkCommand, now_tick: u64) -> Received {
        if command.at_tick != NEVER && command.at_tick > now_tick.saturating_add(MAX_AHEAD_TICKS) {
            return Received::TooFarAhead;
        }
        self.promised_tick = (command.next_at_tick != NEVER).then_some(command.next_at_tick);
        self.held.push_back(command);
        if self.held.len() > MAX_HELD {
            let dropped = self.held.pop_front().expect("more than MAX_HELD held");
            Received::Displaced(dropped)
        } else {
            Received::Held
        }
    }

    /// Whether a command promised for `tick` or earlier has not come yet.
    pub fn awaits(&self, tick: u64) -> bool {
        self.promised_tick.is_some_and(|p| p <= tick)
    }

    /// Gives up on a promise (the sender did not keep it in time).
    pub fn forget_promise(&mut self) {
        self.promised_tick = None;
    }

    /// The commands due at `tick`, in arrival order: unstamped ones and
    /// those stamped for it or earlier (a late one is due at once).
    pub fn due(&mut self, tick: u64) -> Vec<WalkCommand> {
        let (due, later) = self
            .held
            .drain(..)
            .partition(|c| c.at_tick == NEVER || c.at_tick <= tick);
        self.held = later;
        due.into()
    }

    /// The servo side restarted: its ticks count afresh, so stamps and
    /// promises made on the old count mean nothing.
    pub fn restart(&mut self) {
        *self = Self::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_ipc::messages::WalkMode;

    fn walk(seq: u64) -> WalkCommand {
        WalkCommand::walk(seq, 0.01, 0.0, 0.0).unwrap()
    }

    fn seqs(commands: &[WalkCommand]) -> Vec<u64> {
        commands.iter().map(|c| c.seq).collect()
    }

    #[test]
    fn an_unstamped_command_is_due_at_once_and_promises_nothing() {
        let mut inbox = WalkInbox::default();
        inbox.receive(WalkCommand::mode_only(1, WalkMode::Stop), 0);
        assert!(!inbox.awaits(1_000));
        assert_eq!(seqs(&inbox.due(0)), [1]);
        assert!(inbox.due(0).is_empty());
    }

    #[test]
    fn a_stamped_command_waits_for_its_tick_and_a_late_one_is_due_at_once() {
        let mut inbox = WalkInbox::default();
        inbox.receive(walk(1).stamped(16, 31), 0);
        assert!(inbox.due(15).is_empty());
        assert_eq!(seqs(&inbox.due(16)), [1]);
        // Stamped for 31 but read at 40 (a real-time sender running late).
        inbox.receive(walk(2).stamped(31, 46), 0);
        assert_eq!(seqs(&inbox.due(40)), [2]);
    }

    #[test]
    fn a_promise_is_awaited_from_its_tick_until_a_command_comes() {
        let mut inbox = WalkInbox::default();
        inbox.receive(walk(1).stamped(1, 16), 0);
        assert!(!inbox.awaits(15));
        assert!(inbox.awaits(16));
        assert!(inbox.awaits(17));
        inbox.receive(walk(2).stamped(16, 31), 0);
        assert!(!inbox.awaits(16));
        assert!(!inbox.awaits(30) && inbox.awaits(31));
        // The last command of a sender that stops promises nothing more.
        inbox.receive(walk(3).stamped(31, NEVER), 0);
        assert!(!inbox.awaits(u64::MAX - 1));
    }

    #[test]
    fn a_forgotten_promise_is_not_awaited_and_a_restart_drops_everything() {
        let mut inbox = WalkInbox::default();
        inbox.receive(walk(1).stamped(100, 115), 0);
        inbox.forget_promise();
        assert!(!inbox.awaits(200));
        inbox.receive(walk(2).stamped(115, 130), 0);
        inbox.restart();
        assert!(!inbox.awaits(200));
        assert!(inbox.due(200).is_empty());
    }

    #[test]
    fn a_stamp_from_another_count_of_ticks_is_refused() {
        let mut inbox = WalkInbox::default();
        // Sent for tick 4001 just before the simulator restarted at tick 0.
        let old = walk(1).stamped(4_001, 4_016);
        assert_eq!(inbox.receive(old, 3), Received::TooFarAhead);
        assert!(!inbox.awaits(4_016));
        assert!(inbox.due(u64::MAX - 1).is_empty());
        // Within reach of the count it is held.
        let near = walk(2).stamped(3 + MAX_AHEAD_TICKS, NEVER);
        assert_eq!(inbox.receive(near, 3), Received::Held);
    }

    #[test]
    fn a_flood_of_future_stamps_keeps_the_newest() {
        let mut inbox = WalkInbox::default();
        for seq in 0..MAX_HELD as u64 {
            let stamped = walk(seq).stamped(1_000 + seq, NEVER);
            assert_eq!(inbox.receive(stamped, 990), Received::Held);
        }
        let dropped = inbox.receive(walk(99).stamped(1_050, NEVER), 990);
        assert!(matches!(dropped, Received::Displaced(c) if c.seq == 0));
        assert_eq!(inbox.due(5_000).len(), MAX_HELD);
    }
}

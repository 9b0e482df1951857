//! Which gait command a servo tick applies: the bus master's and the
//! simulator's (which stands in for it, and so must lag as it does).
//!
//! The controllers answer each servo state with a command (contact
//! detector, then gait planner: well under a millisecond when the machine
//! is quiet). At a 16 ms adapter latency the tick's two reads end about
//! 0.2 ms before the next tick's goal write, so the answer to the state
//! just published sometimes makes it in time and mostly does not; and a
//! tick with only one read publishes at 16.7 ms and its answer always
//! does. Applying whatever has arrived then makes the goal step irregular:
//! a tick with no new goal (the femur catches up, its lag shrinks) and
//! then one that lands on a lagging leg. The contact detector reads the
//! lag as a tactile signal, so each such hiccup can declare a foot down in
//! the air. A fixed pipeline delay turns the race into a constant: with
//! `lag_ticks` = 1 a tick applies the answer to the state before the last
//! one, whichever answers have arrived.

//!
//! Generic over the command: it is the pipeline of the servo side, which
//! knows only each command's answered tick (this crate has no IPC types).

use crate::bus_timing::BusTiming;

/// Time the controllers need between a state and their answer for it to
/// count on making the next tick (with margin for a loaded machine).
pub const CONTROLLER_BUDGET_S: f64 = 0.003;

/// Commands kept waiting for their turn: more than the pipeline delay can
/// ever need.
const WAITING_CAPACITY: usize = 8;

/// The pipeline delay of a servo side that makes `reads` reads of `length`
/// bytes a tick (at most as many as fit, one a servo): 1 tick when they
/// end within the controllers' budget of the next tick, else 0.
pub fn lag_ticks_for(
    timing: &BusTiming,
    length: u8,
    servos: usize,
    reads: usize,
    tick_s: f64,
) -> u64 {
    let busy = timing.busy_with_reads_s(tick_s, servos, length, reads);
    u64::from(busy > tick_s - CONTROLLER_BUDGET_S)
}

/// Commands in arrival order with the tick of the state each answers, and
/// how old the ones applied were.
#[derive(Debug)]
pub struct CommandPipeline<C> {
    lag_ticks: u64,
    /// (answered tick, due at once, command), in arrival order.
    waiting: Vec<(u64, bool, C)>,
    /// Who sent the last command offered (a process id).
    last_source: Option<u32>,
    /// Ticks in which the command in force answered a state this many
    /// ticks old (index 0: the last published state; the last bucket: that
    /// old or older); a regular pipeline puts every tick in one bucket.
    pub age_counts: [u64; 4],
    in_force_tick: Option<u64>,
}

impl<C: Copy> CommandPipeline<C> {
    pub fn new(lag_ticks: u64) -> Self {
        Self {
            lag_ticks,
            waiting: Vec::with_capacity(WAITING_CAPACITY),
            last_source: None,
            age_counts: [0; 4],
            in_force_tick: None,
        }
    }

    pub fn lag_ticks(&self) -> u64 {
        self.lag_ticks
    }

    /// A command answering the state of `tick` has arrived from `source`.
    /// The first command of a new source (a gait planner restarted after
    /// the last one died) drops the old one's commands still waiting and is
    /// due at once: it holds the goals in force, and applying a dead
    /// planner's step after it was taken over would move the legs one
    /// tick on and then back (0.15 rad measured on a swinging coxa).
    pub fn offer(&mut self, tick: u64, source: u32, command: C) {
        let taken_over = self.last_source.is_some_and(|s| s != source);
        self.last_source = Some(source);
        if taken_over {
            self.waiting.clear();
        }
        if self.waiting.len() == WAITING_CAPACITY {
            self.waiting.remove(0);
        }
        self.waiting.push((tick, taken_over, command));
    }

    /// The command the next tick applies, given the tick of the last state
    /// published: the newest waiting command that answers a state at least
    /// `lag_ticks` older, or None to keep the goals in force. A command
    /// answering a state newer than the last published one comes from a
    /// world before a restart of this process: it is due at once, so a
    /// restarted servo side never waits on a planner's old numbering.
    pub fn take(&mut self, last_state_tick: u64) -> Option<C> {
        let due = |&(tick, at_once, _): &(u64, bool, C)| {
            at_once || tick > last_state_tick || tick + self.lag_ticks <= last_state_tick
        };
        let chosen = self.waiting.iter().rposition(due);
        let taken = chosen.map(|at| {
            let taken = self.waiting[at];
            self.waiting.drain(..=at);
            taken
        });
        if let Some((tick, _, _)) = taken {
            self.in_force_tick = Some(tick.min(last_state_tick));
        }
        if let Some(answered) = self.in_force_tick {
            let age = (last_state_tick - answered).min(self.age_counts.len() as u64 - 1);
            self.age_counts[age as usize] += 1;
        }
        taken.map(|(_, _, c)| c)
    }

    /// The age counts as one line for the log.
    pub fn summary(&self) -> String {
        let total: u64 = self.age_counts.iter().sum::<u64>().max(1);
        let pct = |n: u64| 100.0 * n as f64 / total as f64;
        format!(
            "command in force answered the last state in {:.1}% of ticks, the one before in {:.1}%, \
             2 before in {:.1}%, older in {:.1}% (pipeline delay {} tick)",
            pct(self.age_counts[0]),
            pct(self.age_counts[1]),
            pct(self.age_counts[2]),
            pct(self.age_counts[3]),
            self.lag_ticks
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SERVOS: usize = 18;
    const TICK_S: f64 = 0.033;

    /// A command answering `tick`, which says which it is.
    fn answer(p: &mut CommandPipeline<u64>, tick: u64) {
        p.offer(tick, 1, tick);
    }

    #[test]
    fn with_no_delay_the_newest_answer_is_applied() {
        let mut p = CommandPipeline::new(0);
        answer(&mut p, 4);
        answer(&mut p, 5);
        assert_eq!(p.take(5), Some(5));
        assert_eq!(p.take(6), None);
        assert_eq!(p.age_counts, [1, 1, 0, 0]);
    }

    #[test]
    fn with_one_tick_delay_an_early_answer_waits_its_turn() {
        let mut p = CommandPipeline::new(1);
        // State 5 published; the answers to 4 and (in a won race) 5 are in.
        answer(&mut p, 4);
        answer(&mut p, 5);
        assert_eq!(p.take(5), Some(4));
        // Next tick: the answer to 5 is due whether or not 6's has come.
        answer(&mut p, 6);
        assert_eq!(p.take(6), Some(5));
        assert_eq!(p.take(7), Some(6));
        assert_eq!(p.age_counts, [0, 3, 0, 0]);
    }

    #[test]
    fn a_late_answer_keeps_the_goals_and_counts_as_old() {
        let mut p = CommandPipeline::new(1);
        answer(&mut p, 9);
        assert_eq!(p.take(10), Some(9));
        // The answer to 10 did not come in time for tick 12.
        assert_eq!(p.take(11), None);
        assert_eq!(p.age_counts, [0, 1, 1, 0]);
    }

    #[test]
    fn a_new_planner_takes_over_at_once_and_the_dead_ones_step_is_dropped() {
        let mut p = CommandPipeline::new(1);
        answer(&mut p, 4);
        answer(&mut p, 5);
        assert_eq!(p.take(5), Some(4));
        // Planner 1 died after answering 5; planner 2 answers 6 (holding
        // the goals in force): applied next, 5's step never.
        p.offer(6, 2, 600);
        assert_eq!(p.take(6), Some(600));
        p.offer(7, 2, 700);
        assert_eq!(p.take(7), None);
        assert_eq!(p.take(8), Some(700));
    }

    #[test]
    fn an_answer_from_before_a_restart_is_due_at_once() {
        let mut p = CommandPipeline::new(1);
        answer(&mut p, 5_000);
        assert_eq!(p.take(3), Some(5_000));
    }

    #[test]
    fn the_delay_follows_the_bus_timing() {
        let at = |latency_timer_ms: f64| BusTiming {
            baud: 1_000_000,
            return_delay_us: 0,
            latency_timer_ms,
        };
        // 16 ms: two reads end ~32.8 ms into the 33 ms tick.
        assert_eq!(lag_ticks_for(&at(16.0), 8, SERVOS, SERVOS, TICK_S), 1);
        // One read a tick ends 16.7 ms in: the answer makes the next tick.
        assert_eq!(lag_ticks_for(&at(16.0), 8, SERVOS, 1, TICK_S), 0);
        // 1 ms: 18 reads of ~1 ms end ~20 ms in, 13 ms to spare.
        assert_eq!(lag_ticks_for(&at(1.0), 8, SERVOS, SERVOS, TICK_S), 0);
    }
}

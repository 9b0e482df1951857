//! Paces the physics of the virtual chain on the wall clock, as real servos
//! move: a real robot's world never waits for a CPU. When the host stalls
//! the simulator (a busy machine, a hypervisor taking the CPU for tens of
//! milliseconds), the steps it missed run back to back until the physics
//! is back on the wall clock. Before, the schedule restarted from the late
//! step: each stall slowed the world against the bus master's 33 ms ticks,
//! so the gait moved faster than its servos could follow, and a flat
//! walk through the bus lost support in a quarter of its ticks (a
//! stall injector freezing the simulator 60 ms in every 300 ms).
//!
//! A stall longer than `max_backlog` is not made up beyond it: running
//! seconds of physics in a burst would only trade one distortion for
//! another. The time given up is counted, and the real-time factor shows it.

use std::time::{Duration, Instant};

/// The wall-clock schedule of physics steps, and what falling behind cost.
#[derive(Debug)]
pub struct StepPacer {
    next: Instant,
    step: Duration,
    max_backlog: Duration,
    on_time: bool,
    /// Stretches of steps that started a step or more late.
    pub stalls: u64,
    /// The furthest behind the physics fell.
    pub worst_behind: Duration,
    /// Wall time beyond `max_backlog` that the physics never made up.
    pub given_up: Duration,
}

impl StepPacer {
    /// Steps of `step` from `start` on; at most `max_backlog` behind is made up.
    pub fn new(start: Instant, step: Duration, max_backlog: Duration) -> Self {
        Self {
            next: start,
            step,
            max_backlog,
            on_time: true,
            stalls: 0,
            worst_behind: Duration::ZERO,
            given_up: Duration::ZERO,
        }
    }

    /// Called after each step, at `now`: how long to wait before the next
    /// one. Zero while the physics is behind the wall clock.
    pub fn after_step(&mut self, now: Instant) -> Duration {
        self.next += self.step;
        if self.next >= now {
            self.on_time = true;
            return self.next - now;
        }
        let behind = now - self.next;
        // A step or more behind is a stall; less is a sleep's overshoot.
        if behind >= self.step && self.on_time {
            self.stalls += 1;
            self.on_time = false;
        }
        self.worst_behind = self.worst_behind.max(behind);
        if behind > self.max_backlog {
            self.given_up += behind - self.max_backlog;
            self.next = now - self.max_backlog;
        }
        Duration::ZERO
    }

    /// One line for the simulator's log.
    pub fn summary(&self) -> String {
        format!(
            "physics fell behind the wall clock {} times, at most {:.1} ms, and made it up \
             but {:.1} ms",
            self.stalls,
            self.worst_behind.as_secs_f64() * 1e3,
            self.given_up.as_secs_f64() * 1e3
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STEP: Duration = Duration::from_millis(11);

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn on_time_steps_wait_for_their_slot() {
        let t0 = Instant::now();
        let mut pacer = StepPacer::new(t0, STEP, ms(330));
        // The first step took 3 ms: 8 ms to its slot's end.
        assert_eq!(pacer.after_step(t0 + ms(3)), ms(8));
        assert_eq!(pacer.after_step(t0 + ms(12)), ms(10));
        assert_eq!(pacer.stalls, 0);
        // Half a millisecond late (a sleep's overshoot) is made up, and
        // no stall.
        assert_eq!(
            pacer.after_step(t0 + ms(33) + Duration::from_micros(500)),
            Duration::ZERO
        );
        assert_eq!(pacer.stalls, 0);
        assert_eq!(pacer.worst_behind, Duration::from_micros(500));
    }

    #[test]
    fn a_stall_is_made_up_by_steps_back_to_back() {
        let t0 = Instant::now();
        let mut pacer = StepPacer::new(t0, STEP, ms(330));
        // A 50 ms stall in the first step: due at 11, done at 50.
        assert_eq!(pacer.after_step(t0 + ms(50)), Duration::ZERO);
        // Each catching-up step takes 1 ms: the steps of the slots ending
        // at 22, 33 and 44 ms run at once; the one ending at 55 waits.
        assert_eq!(pacer.after_step(t0 + ms(51)), Duration::ZERO);
        assert_eq!(pacer.after_step(t0 + ms(52)), Duration::ZERO);
        assert_eq!(pacer.after_step(t0 + ms(53)), Duration::ZERO);
        assert_eq!(pacer.after_step(t0 + ms(54)), ms(1));
        assert_eq!(pacer.after_step(t0 + ms(56)), ms(10));
        assert_eq!(pacer.stalls, 1);
        assert_eq!(pacer.worst_behind, ms(39));
        assert_eq!(pacer.given_up, Duration::ZERO);
    }

    #[test]
    fn a_stall_past_the_backlog_is_given_up_beyond_it() {
        let t0 = Instant::now();
        let mut pacer = StepPacer::new(t0, STEP, ms(33));
        // Due at 11 ms, done at 111: 100 ms behind, 67 of them given up.
        assert_eq!(pacer.after_step(t0 + ms(111)), Duration::ZERO);
        assert_eq!(pacer.given_up, ms(67));
        // The schedule now lies 33 ms back: three instant steps make it up.
        assert_eq!(pacer.after_step(t0 + ms(111)), Duration::ZERO);
        assert_eq!(pacer.after_step(t0 + ms(111)), Duration::ZERO);
        assert_eq!(pacer.after_step(t0 + ms(111)), Duration::ZERO);
        assert_eq!(pacer.after_step(t0 + ms(112)), ms(10));
        assert_eq!(pacer.stalls, 1);
        // A second stall is counted as a second stretch.
        assert_eq!(pacer.after_step(t0 + ms(150)), Duration::ZERO);
        assert_eq!(pacer.stalls, 2);
    }
}

//! Support as the judge counts it: the feet down in each physics step, a
//! foot counting as down until the terrain has not pushed on it for
//! `LET_GO_S`. A foot that lets go inside a tick is seen (the tick's last
//! step alone missed it, and took a foot the solver left unpushed for that
//! one step for a let-go).

use hexapod_model::TICK_S;
use hexapod_model::legs::NUM_LEGS;

/// A foot has let go once nothing has pushed on it for this long (5 of
/// the default 11 physics steps a tick). In 15 ms a body corner without
/// its foot falls at most g t^2 / 2 = 1.1 mm, less than a standing femur's
/// compliance sag. Shorter gaps are mostly the solver's: at 1 solver
/// iteration a lightly loaded foot misses single steps (counted step by
/// step the flat walk stood below five feet in 9.6 % of its ticks, 1.6 % at
/// 4 iterations), and at a 9 ms span a tripod's front foot carrying 3 N
/// over the tick still showed gaps, three feet counted as two, where 2 or
/// 4 iterations or 22 steps a tick showed none. With 15 ms, 1 and 4
/// iterations agree: flat 1.6 and 1.1 %, blocks 6.5 and 7.1 %.
pub const LET_GO_S: f64 = 0.015;

/// Physics steps since each foot was last pushed on, and the fewest feet
/// down in the tick so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupportCount {
    let_go_steps: u32,
    steps_unpushed: [u32; NUM_LEGS],
    fewest_in_tick: usize,
}

impl SupportCount {
    /// For `substeps` physics steps a tick; every foot down at the start.
    pub fn new(substeps: usize) -> Self {
        Self {
            // Less a rounding hair: 15 ms is exactly 5 steps of 3 ms, which
            // the division leaves a hair above 5.
            let_go_steps: ((LET_GO_S / (TICK_S / substeps.max(1) as f64) - 1e-9).ceil() as u32)
                .max(1),
            steps_unpushed: [0; NUM_LEGS],
            fewest_in_tick: NUM_LEGS,
        }
    }

    /// One physics step: which feet the terrain pushed on.
    pub fn step(&mut self, pushed: &[bool; NUM_LEGS]) {
        for (unpushed, &p) in self.steps_unpushed.iter_mut().zip(pushed) {
            *unpushed = if p { 0 } else { unpushed.saturating_add(1) };
        }
        let down = self
            .steps_unpushed
            .iter()
            .filter(|&&n| n < self.let_go_steps)
            .count();
        self.fewest_in_tick = self.fewest_in_tick.min(down);
    }

    /// The fewest feet down in any step since the last call; the next tick
    /// starts counting afresh (a foot's gap runs on across ticks).
    pub fn end_tick(&mut self) -> usize {
        std::mem::replace(&mut self.fewest_in_tick, NUM_LEGS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pushed_except(off: &[usize]) -> [bool; NUM_LEGS] {
        std::array::from_fn(|leg| !off.contains(&leg))
    }

    #[test]
    fn a_foot_lets_go_after_fifteen_milliseconds_without_a_push() {
        // 11 steps a tick, 3 ms each: 5 steps.
        let mut count = SupportCount::new(11);
        // Four steps without a push, then pushed again: still six.
        for off in [&[2][..], &[2], &[2], &[2], &[], &[]] {
            count.step(&pushed_except(off));
        }
        assert_eq!(count.end_tick(), 6);
        // Five in a row: five at the fifth, whatever the tick's end says.
        for off in [&[2][..], &[2], &[2], &[2], &[2], &[], &[]] {
            count.step(&pushed_except(off));
        }
        assert_eq!(count.end_tick(), 5);
        // Two feet gone together, four steps at the end of one tick and
        // one more in the next: the gap runs on across the tick.
        for _ in 0..4 {
            count.step(&pushed_except(&[0, 4]));
        }
        assert_eq!(count.end_tick(), 6);
        count.step(&pushed_except(&[0, 4]));
        assert_eq!(count.end_tick(), 4, "the gap runs on across the tick");
    }

    #[test]
    fn the_span_is_fifteen_milliseconds_at_any_physics_step() {
        // 22 steps (1.5 ms): 10; 6 steps (5.5 ms): 3; 1 step (33 ms): 1.
        for (substeps, span) in [(22, 10), (11, 5), (6, 3), (1, 1)] {
            let mut count = SupportCount::new(substeps);
            for _ in 0..span - 1 {
                count.step(&pushed_except(&[1]));
            }
            assert_eq!(count.end_tick(), 6, "{substeps} steps");
            count.step(&pushed_except(&[1]));
            assert_eq!(count.end_tick(), 5, "{substeps} steps");
        }
    }
}

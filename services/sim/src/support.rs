//! Support as the judge counts it: the feet down in each physics step, a
//! foot counting as down until the terrain has not pushed on it for a
//! quarter of a tick. A foot that lets go inside a tick is seen (the tick's
//! last step alone missed it); a gap of a step or two, which the solver
//! leaves under a lightly loaded foot, is not a let-go.

use hexapod_model::legs::NUM_LEGS;

/// A foot has let go once nothing has pushed on it for this share of a
/// tick (3 of the default 11 physics steps, 9 ms). Shorter gaps are the
/// solver's: at 1 solver iteration a lightly loaded foot (0.7 N median)
/// misses single steps, and counted step by step the flat walk stood below
/// five feet in 9.6 % of its ticks against 1.6 % at 4 iterations; with
/// this span 3.1 and 1.4 %, the blocks 8.9 and 8.4 % (at each tick's end
/// alone: 5.8 and 6.7 %, the let-gos inside a tick unseen).
pub const LET_GO_TICK_FRACTION: f64 = 0.25;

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
            let_go_steps: ((substeps as f64 * LET_GO_TICK_FRACTION).ceil() as u32).max(1),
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
    fn a_foot_lets_go_after_a_quarter_tick_without_a_push() {
        // 11 steps a tick: 2.75 -> 3 steps.
        let mut count = SupportCount::new(11);
        // Two steps without a push, then pushed again: still six.
        for off in [&[2][..], &[2], &[], &[], &[]] {
            count.step(&pushed_except(off));
        }
        assert_eq!(count.end_tick(), 6);
        // Three in a row: five at the third, whatever the tick's end says.
        for off in [&[2][..], &[2], &[2], &[], &[]] {
            count.step(&pushed_except(off));
        }
        assert_eq!(count.end_tick(), 5);
        // Two feet gone together, and one of them since the last tick.
        for off in [&[0, 4][..], &[0, 4]] {
            count.step(&pushed_except(off));
        }
        assert_eq!(count.end_tick(), 6);
        count.step(&pushed_except(&[0, 4]));
        assert_eq!(count.end_tick(), 4, "the gap runs on across the tick");
    }

    #[test]
    fn the_span_is_a_quarter_of_the_tick_at_any_physics_step() {
        // 22 steps: 5.5 -> 6; 6 steps: 1.5 -> 2; 1 step: 1.
        for (substeps, span) in [(22, 6), (6, 2), (1, 1)] {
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

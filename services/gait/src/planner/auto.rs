//! What `auto` chooses from, and its choice: as many legs swing together as
//! the servo side's reads can feel for, and fewer where the ground has
//! proven rough.
//!
//! - Reads: a swinging leg wants its femur read every tick (its tactile
//!   sense) and one read more to spare, as the paper's pentapod had with two
//!   reads for one leg: a group of `reads / 2` legs at most, the smallest
//!   read count of the last walking ticks counting (a bus that drops reads
//!   now and then gets the smaller group).
//! - Roughness: how far each landing was from the ground the standing feet
//!   made it expect (the plane through them at the foot): a contact well
//!   above it is early, one well below late. Past `RIPPLE_SURPRISE_M` in
//!   the last landings the tripod gives way to the ripple, past
//!   `PENTAPOD_SURPRISE_M` to the pentapod.

use super::Pattern;
use std::collections::VecDeque;

/// Walking ticks whose read counts are remembered.
const READ_WINDOW: usize = 30;
/// Landings whose surprise is remembered: one cycle of any pattern.
const LANDING_WINDOW: usize = 6;
/// A landing this far from the expected ground makes the tripod a ripple.
pub const RIPPLE_SURPRISE_M: f64 = 0.02;
/// And this far, the pentapod.
pub const PENTAPOD_SURPRISE_M: f64 = 0.035;

#[derive(Debug, Clone, Default)]
pub struct Chooser {
    reads: VecDeque<u8>,
    surprises: VecDeque<f64>,
}

impl Chooser {
    /// Reads the servo side delivered in a walking tick.
    pub fn observe_reads(&mut self, reads: u8) {
        if self.reads.len() == READ_WINDOW {
            self.reads.pop_front();
        }
        self.reads.push_back(reads);
    }

    /// How far a landing was from the ground the standing feet expected.
    pub fn observe_landing(&mut self, surprise_m: f64) {
        if self.surprises.len() == LANDING_WINDOW {
            self.surprises.pop_front();
        }
        self.surprises.push_back(surprise_m.abs());
    }

    /// The fewest reads of the remembered ticks (0 before any).
    pub fn reads_per_tick(&self) -> u16 {
        self.reads.iter().copied().min().map_or(0, u16::from)
    }

    /// The largest surprise of the remembered landings (0 before any).
    pub fn surprise_m(&self) -> f64 {
        self.surprises.iter().copied().fold(0.0, f64::max)
    }

    pub fn choose(&self) -> Pattern {
        let by_reads = match self.reads_per_tick() / 2 {
            0..=1 => Pattern::Pentapod,
            2 => Pattern::Ripple,
            _ => Pattern::Tripod,
        };
        let surprise = self.surprise_m();
        let by_ground = if surprise > PENTAPOD_SURPRISE_M {
            Pattern::Pentapod
        } else if surprise > RIPPLE_SURPRISE_M {
            Pattern::Ripple
        } else {
            Pattern::Tripod
        };
        // The fewer legs in the air of the two.
        if by_reads.min_support() >= by_ground.min_support() {
            by_reads
        } else {
            by_ground
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chooser(reads: u8, surprises: &[f64]) -> Chooser {
        let mut c = Chooser::default();
        for _ in 0..READ_WINDOW {
            c.observe_reads(reads);
        }
        for &s in surprises {
            c.observe_landing(s);
        }
        c
    }

    #[test]
    fn two_reads_a_tick_keep_the_pentapod_whatever_the_ground() {
        assert_eq!(chooser(2, &[0.0]).choose(), Pattern::Pentapod);
        assert_eq!(chooser(3, &[0.0]).choose(), Pattern::Pentapod);
        assert_eq!(Chooser::default().choose(), Pattern::Pentapod);
    }

    #[test]
    fn more_reads_allow_more_legs_in_the_air() {
        assert_eq!(chooser(4, &[0.001]).choose(), Pattern::Ripple);
        assert_eq!(chooser(6, &[0.001]).choose(), Pattern::Tripod);
        assert_eq!(chooser(18, &[0.001]).choose(), Pattern::Tripod);
    }

    #[test]
    fn rough_ground_takes_legs_out_of_the_air() {
        assert_eq!(chooser(18, &[0.001, 0.025]).choose(), Pattern::Ripple);
        // An early contact (negative: above) counts as much as a late one.
        assert_eq!(chooser(18, &[-0.04]).choose(), Pattern::Pentapod);
        // Ripple reads, rough ground: the pentapod's five feet.
        assert_eq!(chooser(4, &[0.04]).choose(), Pattern::Pentapod);
    }

    #[test]
    fn only_the_last_landings_and_the_fewest_reads_count() {
        let mut c = chooser(18, &[0.04]);
        for _ in 0..LANDING_WINDOW {
            c.observe_landing(0.002);
        }
        assert_eq!(c.choose(), Pattern::Tripod);
        // One tick with two reads in the window: the pentapod.
        c.observe_reads(2);
        assert_eq!(c.reads_per_tick(), 2);
        assert_eq!(c.choose(), Pattern::Pentapod);
    }
}

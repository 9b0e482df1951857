//! How many servos each tick read, for the bus master's exit line. At 16 ms
//! adapter latency a tick's second read fits with a few hundred
//! microseconds to spare, and a read whose worst case would overrun the
//! tick is not started: the ticks that read one servo are the standing
//! femurs the gait asked for and did not get.

use hexapod_model::legs::NUM_JOINTS;

/// Ticks counted by the number of servos they read.
#[derive(Debug, Clone, Default)]
pub struct ReadsTally {
    ticks_by_reads: [u64; NUM_JOINTS + 1],
}

impl ReadsTally {
    pub fn count(&mut self, reads: usize) {
        self.ticks_by_reads[reads.min(NUM_JOINTS)] += 1;
    }

    /// "reads a tick: 2 in 97.3 %, 1 in 2.7 %": the counts that occurred,
    /// most reads first.
    pub fn summary(&self) -> String {
        let total: u64 = self.ticks_by_reads.iter().sum();
        if total == 0 {
            return "no tick read".to_string();
        }
        let shares: Vec<String> = (0..=NUM_JOINTS)
            .rev()
            .filter(|&n| self.ticks_by_reads[n] > 0)
            .map(|n| {
                let pct = 100.0 * self.ticks_by_reads[n] as f64 / total as f64;
                format!("{n} in {pct:.1} %")
            })
            .collect();
        format!("reads a tick: {}", shares.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_gives_each_count_that_occurred_most_reads_first() {
        let mut tally = ReadsTally::default();
        assert_eq!(tally.summary(), "no tick read");
        for reads in [2, 2, 2, 1, 2, 2, 2, 0] {
            tally.count(reads);
        }
        assert_eq!(
            tally.summary(),
            "reads a tick: 2 in 75.0 %, 1 in 12.5 %, 0 in 12.5 %"
        );
        // More than there are servos counts as all of them.
        let mut tally = ReadsTally::default();
        tally.count(NUM_JOINTS + 3);
        assert_eq!(tally.summary(), "reads a tick: 18 in 100.0 %");
    }
}

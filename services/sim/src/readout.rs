//! What the controller gets to know of the servos: the read limit of the
//! real bus, and its timing. Each tick only the servos named first in the
//! last command's read list (at most `reads_per_tick`) are read; the others
//! keep their last present position and load, and age. The reads happen
//! where the bus would do them: after the goals' SYNC_WRITE, one read's
//! cost apart (`read_moments_s`).

use hexapod_dynamixel::bus_timing::{BusTiming, READ_REQUEST_BYTES};
use hexapod_ipc::messages::{ServoClock, ServoReading, ServoSource, ServoState};
use hexapod_model::legs::NUM_JOINTS;

/// Reads a tick of a bus with this timing: as many as fit after the goals'
/// SYNC_WRITE (2 at the FTDI default 16 ms, the paper's measured limit; 18
/// at 1 ms), as the bus master plans them.
pub fn reads_per_tick_of(timing: &BusTiming) -> usize {
    timing
        .reads_per_tick(hexapod_model::TICK_S, NUM_JOINTS, READ_LENGTH)
        .min(NUM_JOINTS)
}

pub use hexapod_dynamixel::bus_timing::SERVO_READ_LENGTH as READ_LENGTH;

/// What one read of a servo returns, and when it was taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Sample {
    pub present_units: u16,
    pub load_raw: u16,
    pub voltage_dv: u8,
    pub temperature_c: u8,
    pub status_error_bits: u8,
    pub sampled_after_goal_us: u32,
}

/// When, after the start of the tick's goal write, the bus samples each of
/// `reads` servos: the SYNC_WRITE of 18 goals, then read after read, each
/// sampled as its request has arrived (the servo answers with the registers
/// of that moment; the reply then waits for the adapter's latency timer).
pub fn read_moments_s(timing: &BusTiming, reads: usize) -> Vec<f64> {
    let first = timing.sync_write_cost_s(NUM_JOINTS, 2) + timing.wire_s(READ_REQUEST_BYTES);
    let each = timing.read_cost_s(READ_LENGTH);
    (0..reads).map(|k| first + k as f64 * each).collect()
}

pub struct Readout {
    readings: [ServoReading; NUM_JOINTS],
    reads_per_tick: usize,
    reads_this_tick: usize,
    /// Fault injection: every Nth tick reads one servo fewer than the
    /// limit (see `with_short_read_every`).
    short_read_every: Option<u64>,
    ticks_begun: u64,
    /// The simulator's clock, told to the controllers in every state.
    clock: ServoClock,
}

impl Readout {
    pub fn new(reads_per_tick: usize, clock: ServoClock) -> Self {
        Self {
            readings: [ServoReading::unread(); NUM_JOINTS],
            reads_per_tick,
            reads_this_tick: 0,
            short_read_every: None,
            ticks_begun: 0,
            clock,
        }
    }

    /// Every `n`th tick reads one servo fewer than the limit: the tick
    /// whose last read did not fit before its deadline. A bus master skips
    /// a read whose worst case would overrun the tick, and at 16 ms
    /// latency the second read fits with a few hundred microseconds to
    /// spare, so host jitter costs it now and then (the virtual chain on
    /// this machine: a quarter of the ticks read one servo at 2 % steal
    /// time, over half under heavy steal). The direct simulator otherwise
    /// always delivers its limit.
    pub fn with_short_read_every(mut self, n: Option<u64>) -> Self {
        self.short_read_every = n.filter(|&n| n > 0);
        self
    }

    /// Starts a tick: nothing is fresh yet.
    pub fn begin_tick(&mut self) {
        for r in &mut self.readings {
            r.fresh = false.into();
        }
        self.reads_this_tick = 0;
        self.ticks_begun += 1;
    }

    /// This tick's read limit.
    fn limit(&self) -> usize {
        match self.short_read_every {
            Some(n) if self.ticks_begun.is_multiple_of(n) => self.reads_per_tick.saturating_sub(1),
            _ => self.reads_per_tick,
        }
    }

    /// The servos of `read_list` this tick reads, in order: repeats and bad
    /// indices skipped, up to the per-tick limit.
    pub fn planned(&self, read_list: &[u8]) -> Vec<usize> {
        let mut done = [false; NUM_JOINTS];
        let mut planned = Vec::new();
        for &joint in read_list {
            let joint = usize::from(joint);
            if planned.len() >= self.limit() {
                break;
            }
            if joint >= NUM_JOINTS || done[joint] {
                continue;
            }
            done[joint] = true;
            planned.push(joint);
        }
        planned
    }

    /// Reads every servo, as the bus master does once at start-up.
    pub fn read_all(&mut self, tick: u64, mut sample: impl FnMut(usize) -> Sample) {
        for joint in 0..NUM_JOINTS {
            self.read(tick, joint, sample(joint));
        }
    }

    /// One read of this tick.
    pub fn read(&mut self, tick: u64, joint: usize, sample: Sample) {
        let r = &mut self.readings[joint];
        r.present_units = sample.present_units;
        r.load_raw = sample.load_raw;
        r.voltage_dv = sample.voltage_dv;
        r.temperature_c = sample.temperature_c;
        r.status_error_bits = sample.status_error_bits;
        r.sampled_after_goal_us = sample.sampled_after_goal_us;
        r.last_read_tick = tick;
        r.fresh = true.into();
        self.reads_this_tick += 1;
    }

    /// The error bits of each servo's last read (what a bus master knows).
    pub fn last_error_bits(&self, joint: usize) -> u8 {
        self.readings[joint].status_error_bits
    }

    /// The state message for this tick, with the goals and torque in force.
    pub fn state(
        &self,
        tick: u64,
        time_s: f64,
        command_tick: u64,
        goals_units: &[u16; NUM_JOINTS],
        torque_enabled: &[bool; NUM_JOINTS],
    ) -> ServoState {
        let mut servos = self.readings;
        for (j, s) in servos.iter_mut().enumerate() {
            s.goal_units = goals_units[j];
            s.torque_enabled = torque_enabled[j].into();
        }
        ServoState {
            tick,
            time_s,
            command_tick,
            source: ServoSource::Simulator.into(),
            clock: self.clock.into(),
            reads_this_tick: self.reads_this_tick as u8,
            servos,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_ipc::messages::NEVER;

    #[test]
    fn the_reads_a_tick_follow_the_latency_timer() {
        let at = |latency_timer_ms: f64| BusTiming {
            baud: 1_000_000,
            return_delay_us: 0,
            latency_timer_ms,
        };
        // 16 ms a read: two fit in 33 ms after the SYNC_WRITE; 1 ms: all 18.
        assert_eq!(reads_per_tick_of(&at(16.0)), 2);
        assert_eq!(reads_per_tick_of(&at(1.0)), 18);
    }

    fn sample(present_units: u16, load_raw: u16) -> Sample {
        Sample {
            present_units,
            load_raw,
            voltage_dv: 120,
            temperature_c: 30,
            ..Sample::default()
        }
    }

    #[test]
    fn only_the_first_listed_servos_are_read() {
        let mut readout = Readout::new(2, ServoClock::Lockstep);
        readout.read_all(0, |j| sample(500 + j as u16, 0));
        readout.begin_tick();
        // 4 repeated, 30 invalid, then 9 and 12: only 4 and 9 fit the budget.
        let planned = readout.planned(&[4, 4, 30, 9, 12]);
        assert_eq!(planned, [4, 9]);
        for j in planned {
            readout.read(1, j, sample(600 + j as u16, 7));
        }
        let state = readout.state(1, 0.033, 0, &[512; NUM_JOINTS], &[true; NUM_JOINTS]);
        assert_eq!(state.reads_this_tick, 2);
        assert_eq!(
            state.clock,
            ServoClock::Lockstep,
            "the controllers may wait"
        );
        let fresh: Vec<usize> = (0..NUM_JOINTS)
            .filter(|&j| state.servos[j].fresh.get())
            .collect();
        assert_eq!(fresh, [4, 9]);
        assert_eq!(state.servos[4].present_units, 604);
        assert_eq!(
            state.servos[12].present_units, 512,
            "12 keeps its start-up value"
        );
        assert_eq!(state.servos[12].age_ticks(1), Some(1));
        assert_eq!(state.servos[9].load_raw, 7);
        assert_eq!(
            (state.servos[9].voltage_dv, state.servos[9].temperature_c),
            (120, 30)
        );
    }

    #[test]
    fn every_nth_tick_of_a_short_read_fault_reads_one_servo_fewer() {
        let mut readout = Readout::new(2, ServoClock::Lockstep).with_short_read_every(Some(3));
        let planned: Vec<usize> = (1..=6)
            .map(|_| {
                readout.begin_tick();
                readout.planned(&[4, 9, 12]).len()
            })
            .collect();
        assert_eq!(planned, [2, 2, 1, 2, 2, 1]);
        // No fault (or 0): the limit every tick.
        for n in [None, Some(0)] {
            let mut readout = Readout::new(2, ServoClock::Lockstep).with_short_read_every(n);
            for _ in 0..4 {
                readout.begin_tick();
                assert_eq!(readout.planned(&[4, 9, 12]), [4, 9]);
            }
        }
    }

    #[test]
    fn never_read_servos_say_so() {
        let readout = Readout::new(2, ServoClock::RealTime);
        let state = readout.state(5, 0.0, NEVER, &[512; NUM_JOINTS], &[true; NUM_JOINTS]);
        assert_eq!(state.servos[0].age_ticks(5), None);
        assert_eq!(state.clock, ServoClock::RealTime);
    }

    #[test]
    fn reads_are_sampled_where_the_bus_takes_them() {
        // 1 Mbaud, no return delay, 16 ms latency timer. SYNC_WRITE of 18
        // goals: 4 + 18 * 3 + 4 = 62 bytes... as the codec frames it:
        // FF FF FE LEN 83 1E 02 + 18 * (id, lo, hi) + CHK = 62 bytes, 620 us.
        // A READ request: 8 bytes, 80 us. One read: 80 us of request, then
        // max(0 + 14 bytes (140 us), 16 ms - 80 us) = 15.92 ms: 16 ms a read.
        let timing = BusTiming {
            baud: 1_000_000,
            return_delay_us: 0,
            latency_timer_ms: 16.0,
        };
        let moments = read_moments_s(&timing, 2);
        assert!((moments[0] - 700e-6).abs() < 1e-9, "{moments:?}");
        assert!((moments[1] - (700e-6 + 16e-3)).abs() < 1e-9, "{moments:?}");
        // Without the latency timer a read is its bytes: 80 + 140 us.
        let fast = BusTiming {
            latency_timer_ms: 0.0,
            ..timing
        };
        let moments = read_moments_s(&fast, 2);
        assert!(
            (moments[1] - moments[0] - 220e-6).abs() < 1e-9,
            "{moments:?}"
        );
    }
}

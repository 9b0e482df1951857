//! What a transaction on the half-duplex servo bus costs, in one place: the
//! bus master plans its reads with it and the virtual servo chain delays its
//! replies with it.
//!
//! Bytes take 10 bit times (8N1). A servo waits its return delay before
//! answering. A USB adapter with an FTDI chip holds a short reply until its
//! latency timer fires; the timer runs from the adapter's last flush, which is
//! the previous reply, so back-to-back reads cost one latency period each (16 ms
//! by default, hence the paper's two reads per 33 ms tick), or the wire time
//! plus the return delay when that is longer.

use crate::protocol::{Instruction, StatusError, StatusPacket, encode_instruction, encode_status};

/// Timing of one bus set-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusTiming {
    pub baud: u32,
    pub return_delay_us: u32,
    pub latency_timer_ms: f64,
}

/// Guard kept free at the end of a tick for scheduling jitter.
pub const TICK_MARGIN_S: f64 = 0.0002;
/// Bytes the bus master reads from each servo per tick, in one READ:
/// present position, speed, load, voltage and temperature (addresses
/// 36..=43); the health costs two bytes of wire time.
pub const SERVO_READ_LENGTH: u8 = 8;
/// Bytes of a READ instruction packet (FF FF ID LEN INST ADDR N CHK).
pub const READ_REQUEST_BYTES: usize = 8;

impl BusTiming {
    /// Time on the wire of `bytes` bytes.
    pub fn wire_s(&self, bytes: usize) -> f64 {
        bytes as f64 * 10.0 / f64::from(self.baud)
    }

    /// From the end of a request to its reply being readable by the host.
    pub fn reply_delay_s(&self, request_bytes: usize, reply_bytes: usize) -> f64 {
        let on_wire = f64::from(self.return_delay_us) * 1e-6 + self.wire_s(reply_bytes);
        on_wire.max(self.latency_timer_ms * 1e-3 - self.wire_s(request_bytes))
    }

    /// A whole read transaction of `length` bytes: request, wait, reply.
    pub fn read_cost_s(&self, length: u8) -> f64 {
        let reply = encode_status(&StatusPacket {
            id: 1,
            error: StatusError::default(),
            params: vec![0; usize::from(length)],
        })
        .len();
        self.wire_s(READ_REQUEST_BYTES) + self.reply_delay_s(READ_REQUEST_BYTES, reply)
    }

    /// A SYNC_WRITE of `servos` entries of `length` bytes (no reply).
    pub fn sync_write_cost_s(&self, servos: usize, length: u8) -> f64 {
        let entries = (0..servos)
            .map(|i| (i as u8, vec![0; usize::from(length)]))
            .collect();
        let packet = encode_instruction(
            crate::protocol::BROADCAST_ID,
            &Instruction::SyncWrite {
                address: 30,
                length,
                entries,
            },
        );
        self.wire_s(packet.len())
    }

    /// Reads of `length` bytes that fit in a tick after the goals' SYNC_WRITE.
    pub fn reads_per_tick(&self, tick_s: f64, servos: usize, length: u8) -> usize {
        let free = tick_s - TICK_MARGIN_S - self.sync_write_cost_s(servos, 2);
        if free <= 0.0 {
            return 0;
        }
        (free / self.read_cost_s(length)).floor() as usize
    }

    /// How long the bus is busy in a tick: the goals' SYNC_WRITE, then as
    /// many reads of `length` bytes as fit (never more than one a servo).
    pub fn busy_s(&self, tick_s: f64, servos: usize, length: u8) -> f64 {
        self.busy_with_reads_s(tick_s, servos, length, servos)
    }

    /// As `busy_s`, for a servo side that makes at most `reads` reads.
    pub fn busy_with_reads_s(&self, tick_s: f64, servos: usize, length: u8, reads: usize) -> f64 {
        let fit = self.reads_per_tick(tick_s, servos, length).min(servos);
        self.sync_write_cost_s(servos, 2) + reads.min(fit) as f64 * self.read_cost_s(length)
    }
}

/// Sleeps until `due`, spinning the last 200 us: a plain sleep overshoots by
/// up to a scheduler tick, which would eat into the next tick's reads.
pub fn sleep_until(due: std::time::Instant) {
    use std::time::{Duration, Instant};
    loop {
        let now = Instant::now();
        if now >= due {
            return;
        }
        let left = due - now;
        if left > Duration::from_micros(300) {
            std::thread::sleep(left - Duration::from_micros(200));
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Asks the kernel to run the calling thread (and the threads it starts
/// later) under SCHED_FIFO at `priority` (1..=99), so that a busy machine
/// does not delay the bus's 33 ms ticks or a servo's replies by whole
/// scheduler time slices. Needs CAP_SYS_NICE (or an rtprio limit); the
/// error says why it was refused.
pub fn request_realtime_priority(priority: i32) -> Result<(), String> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads the one sched_param we pass; pid 0
    // is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(format!(
            "real-time priority {priority} refused: {}",
            std::io::Error::last_os_error()
        ))
    }
}

/// Baud rates an AX-12A can run at: 2 000 000 / (value + 1) for a Baud Rate
/// register value of 1 to 254.
pub const AX12_BAUD_RANGE: std::ops::RangeInclusive<u32> = 7_843..=1_000_000;
/// Latency timers an FTDI adapter accepts (0: an adapter without one).
pub const LATENCY_TIMER_RANGE_MS: std::ops::RangeInclusive<f64> = 0.0..=255.0;
/// Longest return delay the register holds: 254 x 2 us.
pub const MAX_RETURN_DELAY_US: u32 = 508;

/// Checks a bus set-up given by a user; the error names the option.
pub fn validate(baud: u32, latency_timer_ms: f64, return_delay_us: u32) -> Result<(), String> {
    if !AX12_BAUD_RANGE.contains(&baud) {
        return Err(format!(
            "--baud must be {} to {} (an AX-12A runs at 2000000 / (value + 1)), got {baud}",
            AX12_BAUD_RANGE.start(),
            AX12_BAUD_RANGE.end()
        ));
    }
    if !(latency_timer_ms.is_finite() && LATENCY_TIMER_RANGE_MS.contains(&latency_timer_ms)) {
        return Err(format!(
            "--latency-timer-ms must be 0 to 255 (an FTDI adapter's range; 0 for none), got {latency_timer_ms}"
        ));
    }
    if return_delay_us > MAX_RETURN_DELAY_US {
        return Err(format!(
            "--return-delay-us must be at most {MAX_RETURN_DELAY_US} (254 x 2 us), got {return_delay_us}"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sync_write_of_18_goals_is_62_bytes() {
        let t = BusTiming {
            baud: 1_000_000,
            return_delay_us: 500,
            latency_timer_ms: 16.0,
        };
        // 4 + 18 * 3 + 4 = 62 bytes at 10 us each.
        assert!((t.sync_write_cost_s(18, 2) - 62e-6 * 10.0).abs() < 1e-12);
    }

    #[test]
    fn the_papers_two_reads_per_tick() {
        // 16 ms latency timer: each read costs 16 ms; two fit in 33 ms.
        let t = BusTiming {
            baud: 1_000_000,
            return_delay_us: 500,
            latency_timer_ms: 16.0,
        };
        assert!((t.read_cost_s(2) - 16e-3).abs() < 1e-9);
        assert_eq!(t.reads_per_tick(0.033, 18, 2), 2);
        // Busy: the 0.62 ms SYNC_WRITE and two 16 ms reads.
        assert!((t.busy_s(0.033, 18, 2) - (0.62e-3 + 32e-3)).abs() < 1e-9);
    }

    #[test]
    fn a_low_latency_adapter_reads_many() {
        // 1 ms timer, 0 return delay: 1 ms a read; (33 - 0.2 - 0.62) / 1 = 32.
        let t = BusTiming {
            baud: 1_000_000,
            return_delay_us: 0,
            latency_timer_ms: 1.0,
        };
        assert_eq!(t.reads_per_tick(0.033, 18, 2), 32);
        // 32 fit, but each of the 18 servos is read once: 0.62 + 18 ms.
        assert!((t.busy_s(0.033, 18, 2) - (0.62e-3 + 18e-3)).abs() < 1e-9);
        // No adapter latency at all: the wire (80 us + 500 us delay + 80 us reply).
        let t = BusTiming {
            baud: 1_000_000,
            return_delay_us: 500,
            latency_timer_ms: 0.0,
        };
        assert!((t.read_cost_s(2) - 660e-6).abs() < 1e-9);
        // The bus master's READ of 36..=43 (with voltage and temperature)
        // against 36..=41: two more reply bytes, 20 us at 1 Mbaud.
        assert!((t.read_cost_s(8) - t.read_cost_s(6) - 20e-6).abs() < 1e-9);
    }

    #[test]
    fn bad_set_ups_are_named() {
        assert!(validate(1_000_000, 16.0, 500).is_ok());
        assert!(validate(0, 16.0, 0).unwrap_err().contains("--baud"));
        assert!(validate(2_000_000, 16.0, 0).unwrap_err().contains("--baud"));
        for ms in [-1.0, 256.0, 1e300, f64::NAN, f64::INFINITY] {
            let err = validate(1_000_000, ms, 0).unwrap_err();
            assert!(err.contains("--latency-timer-ms"), "{ms}: {err}");
        }
        assert!(
            validate(1_000_000, 1.0, 509)
                .unwrap_err()
                .contains("--return-delay-us")
        );
    }
}

//! Precise waiting: a plain sleep overshoots by up to a scheduler tick,
//! which would distort both the 33 ms tick and sub-millisecond bus timing.

use std::time::{Duration, Instant};

/// Sleeps until `due`, spinning the last 200 us.
pub fn precise_sleep_until(due: Instant) {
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

//! One-off questions to servos for the bring-up commands (scan, check,
//! calibrate): no tick budget, a lost reply is asked again.

use crate::link::{Link, LinkError};
use hexapod_dynamixel::control_table::Register;
use hexapod_dynamixel::protocol::{Instruction, StatusError, StatusPacket};
use std::time::Duration;

/// How long to wait for a reply: the adapter's latency timer, the longest
/// return delay a servo may have, the bytes of a 50-byte table read at the
/// slowest baud, and slack for the operating system.
pub fn reply_timeout(latency_timer_ms: f64, baud: u32) -> Duration {
    let wire_s = 60.0 * 10.0 / f64::from(baud.max(1));
    Duration::from_secs_f64(latency_timer_ms * 1e-3 + 508e-6 + wire_s + 0.003)
}

/// A transaction with a servo that should be there (one the robot file
/// lists): three tries, and three more after `LISTED_RETRY_PAUSE`. A read's
/// reply of the wrong length (a late reply to an earlier request of the
/// same servo: Protocol 1.0 has no sequence numbers) counts as a failed
/// try. For the bring-up commands and the bus master's start, which have no
/// tick budget.
pub fn transact_patiently(
    link: &mut Link,
    id: u8,
    instruction: &Instruction,
    timeout: Duration,
) -> Result<StatusPacket, LinkError> {
    let expected_len = match instruction {
        Instruction::Read { length, .. } => Some(usize::from(*length)),
        _ => None,
    };
    let mut last = LinkError::Timeout;
    for round in 0..2 {
        if round > 0 {
            std::thread::sleep(LISTED_RETRY_PAUSE);
        }
        for _ in 0..3 {
            match link.transact(id, instruction, timeout) {
                Ok(status) if expected_len.is_none_or(|n| status.params.len() == n) => {
                    return Ok(status);
                }
                Ok(status) => {
                    last = LinkError::WrongLength {
                        expected: expected_len.unwrap_or(0),
                        got: status.params.len(),
                    }
                }
                Err(e) => last = e,
            }
        }
    }
    Err(last)
}

/// A read of `length` bytes from `address` (`transact_patiently`).
pub fn read_bytes(
    link: &mut Link,
    id: u8,
    address: u8,
    length: u8,
    timeout: Duration,
) -> Result<(Vec<u8>, StatusError), LinkError> {
    let status = transact_patiently(link, id, &Instruction::Read { address, length }, timeout)?;
    Ok((status.params, status.error))
}

/// One register's value (little-endian for 2-byte registers).
pub fn read_register(
    link: &mut Link,
    id: u8,
    register: Register,
    timeout: Duration,
) -> Result<(u16, StatusError), LinkError> {
    let (bytes, error) = read_bytes(link, id, register.address, register.size, timeout)?;
    Ok((word(&bytes, 0), error))
}

/// The little-endian value at `at` (one byte if only one is left).
pub fn word(bytes: &[u8], at: usize) -> u16 {
    let low = bytes.get(at).copied().map_or(0, u16::from);
    let high = bytes.get(at + 1).copied().map_or(0, u16::from);
    low | high << 8
}

/// A pause before a servo that should be there is asked again
/// (`transact_patiently`): a host that stalled for longer than a few
/// replies' timeouts (a busy machine, a rescheduled USB transfer) has
/// usually recovered by then. CI on a slow virtual machine lost a
/// calibration ("no answer from LM coxa") and ten bus-master start-ups so,
/// on a chain that answered every request on the rerun.
pub const LISTED_RETRY_PAUSE: Duration = Duration::from_millis(50);

/// Whether a servo the robot file lists answers a ping
/// (`transact_patiently`), so that neither one late reply nor a moment's
/// stall of the host makes it "missing". An ID not listed gets one `ping`
/// (a scan asks 254 of them).
pub fn ping_listed(link: &mut Link, id: u8, timeout: Duration) -> bool {
    transact_patiently(link, id, &Instruction::Ping, timeout).is_ok()
}

/// Whether a servo answers a ping with this ID (twice if a reply was corrupt).
pub fn ping(link: &mut Link, id: u8, timeout: Duration) -> bool {
    for _ in 0..2 {
        match link.transact(id, &Instruction::Ping, timeout) {
            Ok(_) => return true,
            Err(LinkError::Timeout) => return false,
            Err(_) => {}
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_dynamixel::protocol::encode_status;
    use serialport::{SerialPort, TTYPort};
    use std::io::{Read, Write};
    use std::time::Instant;

    /// A link on a real pseudo-terminal, and servo 3 on the other end: it
    /// stays silent for `silent_for`, then answers each request with the
    /// next of `replies` (their parameters). The servo's thread hands its
    /// end back: a closed end would hang up the line before a reply is read.
    fn servo(
        silent_for: Duration,
        replies: Vec<Vec<u8>>,
    ) -> (Link, std::thread::JoinHandle<TTYPort>) {
        let (mut bus, device) = TTYPort::pair().expect("pty pair");
        bus.set_timeout(Duration::from_millis(2)).unwrap();
        let link = crate::link::open(&device.name().expect("pty name"), 1_000_000).unwrap();
        let servo = std::thread::spawn(move || {
            let started = Instant::now();
            let mut buf = [0u8; 64];
            let mut replies = replies.into_iter();
            while started.elapsed() < Duration::from_secs(2) {
                if let Ok(n) = bus.read(&mut buf)
                    && n > 0
                    && started.elapsed() > silent_for
                {
                    let Some(params) = replies.next() else { break };
                    let reply = encode_status(&StatusPacket {
                        id: 3,
                        error: StatusError::default(),
                        params,
                    });
                    bus.write_all(&reply).unwrap();
                    bus.flush().unwrap();
                }
            }
            bus
        });
        (link, servo)
    }

    #[test]
    fn a_listed_servo_silent_through_a_moments_stall_is_not_missing() {
        // Three pings at 5 ms go unanswered (15 ms, less than the 40 ms
        // stall); the three after the pause are answered.
        let timeout = Duration::from_millis(5);
        let (mut link, servo) = servo(Duration::from_millis(40), vec![vec![]]);
        assert!(ping_listed(&mut link, 3, timeout));
        servo.join().unwrap();
    }

    #[test]
    fn a_late_reply_of_the_wrong_length_is_not_taken_for_a_read() {
        // The servo answers the first read with an empty reply (as a late
        // answer to an earlier ping would be), the next with its 2 bytes.
        let (mut link, servo) = servo(Duration::ZERO, vec![vec![], vec![0x34, 0x12]]);
        let read = read_bytes(&mut link, 3, 36, 2, Duration::from_millis(20));
        assert_eq!(read.map(|(bytes, _)| bytes), Ok(vec![0x34, 0x12]));
        servo.join().unwrap();
    }

    #[test]
    fn a_listed_servo_that_never_answers_is_missing_after_the_pause() {
        let timeout = Duration::from_millis(5);
        let (mut link, servo) = servo(Duration::from_secs(10), vec![vec![]]);
        let started = Instant::now();
        assert!(!ping_listed(&mut link, 3, timeout));
        assert!(started.elapsed() >= LISTED_RETRY_PAUSE);
        servo.join().unwrap();
    }
}

//! One serial port, one transaction at a time: the half-duplex servo bus.
//! Every wait has its own deadline (a trickle of bytes must not stretch a
//! read past it, which serialport's per-call timeout alone would allow).

use hexapod_dynamixel::protocol::{
    DecodeError, Decoder, Instruction, StatusPacket, encode_instruction,
};
use serialport::{SerialPort, TTYPort};
use std::fmt;
use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Longest a transaction spends dropping stale bytes before its request
/// goes out: stale replies are a few bytes, so more than this is a babbling
/// line, and the decoder resynchronises on the reply anyway.
const DRAIN_BUDGET: Duration = Duration::from_millis(1);
/// Bounds of one wait for bytes: short enough to see the shutdown flag and
/// the deadline, long enough not to spin.
const MIN_POLL: Duration = Duration::from_micros(100);
const MAX_POLL: Duration = Duration::from_millis(1);

#[derive(Debug, Clone, PartialEq)]
pub enum LinkError {
    /// No (complete) reply before the deadline.
    Timeout,
    /// A reply that failed to decode (bad checksum, impossible length...).
    Corrupt(DecodeError),
    /// A well-formed reply from another servo.
    WrongId { expected: u8, got: u8 },
    /// A well-formed reply with the wrong number of parameters: a late
    /// reply to an earlier request of the same servo (Protocol 1.0 replies
    /// carry no sequence number) or a servo of another model.
    WrongLength { expected: usize, got: usize },
    /// The port itself failed.
    Io(String),
}

impl fmt::Display for LinkError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinkError::Timeout => write!(f, "no reply in time"),
            LinkError::Corrupt(e) => write!(f, "corrupt reply: {e}"),
            LinkError::WrongId { expected, got } => {
                write!(f, "reply from ID {got} instead of {expected}")
            }
            LinkError::WrongLength { expected, got } => {
                write!(f, "a reply of {got} bytes instead of {expected}")
            }
            LinkError::Io(e) => write!(f, "serial port error: {e}"),
        }
    }
}

pub struct Link {
    port: TTYPort,
    decoder: Decoder,
    device: String,
    shutdown: Option<Arc<AtomicBool>>,
}

/// Opens `device` with a clear error naming it.
pub fn open(device: &str, baud: u32) -> Result<Link, String> {
    let port = serialport::new(device, baud)
        .timeout(Duration::from_millis(1))
        .open_native()
        .map_err(|e| match e.kind() {
            // serialport reports a port another process holds (TIOCEXCL) as
            // NoDevice; its description tells them apart.
            _ if e.description.contains("exclusive lock")
                || e.description.contains("busy")
                || e.description.contains("Resource busy") =>
            {
                format!("serial device {device} is busy: another program has it open")
            }
            serialport::ErrorKind::NoDevice => format!(
                "serial device {device} does not exist or is not connected: {}",
                e.description
            ),
            serialport::ErrorKind::Io(std::io::ErrorKind::NotFound) => {
                format!("serial device {device} does not exist")
            }
            serialport::ErrorKind::Io(std::io::ErrorKind::PermissionDenied) => {
                format!("no permission to open {device} (add yourself to the dialout group)")
            }
            _ => format!("cannot open serial device {device}: {}", e.description),
        })?;
    Ok(Link {
        port,
        decoder: Decoder::new(),
        device: device.to_string(),
        shutdown: None,
    })
}

impl Link {
    pub fn device(&self) -> &str {
        &self.device
    }

    /// Stops waits early: drains and replies are given up when it is set.
    pub fn set_shutdown(&mut self, flag: Arc<AtomicBool>) {
        self.shutdown = Some(flag);
    }

    fn shutting_down(&self) -> bool {
        self.shutdown
            .as_ref()
            .is_some_and(|f| f.load(Ordering::Relaxed))
    }

    /// Drops whatever is waiting on the line (late replies of an earlier
    /// transaction must not be taken for this one's), until the line is quiet
    /// or `until` has passed: a babbling line must not hold the bus master.
    fn drain(&mut self, until: Instant) {
        let mut buf = [0u8; 256];
        while Instant::now() < until && !self.shutting_down() {
            match self.port.bytes_to_read() {
                Ok(0) | Err(_) => break,
                Ok(_) => {
                    if self.port.read(&mut buf).is_err() {
                        break;
                    }
                }
            }
        }
        self.decoder.clear();
    }

    /// Sends an instruction that gets no reply (broadcast, SYNC_WRITE).
    pub fn send(&mut self, id: u8, instruction: &Instruction) -> Result<(), LinkError> {
        let bytes = encode_instruction(id, instruction);
        self.port
            .write_all(&bytes)
            .map_err(|e| LinkError::Io(e.to_string()))?;
        self.port.flush().map_err(|e| LinkError::Io(e.to_string()))
    }

    /// Sends an instruction and waits for the addressed servo's status
    /// packet until `timeout` has passed. Noise, corrupt frames and other
    /// servos' replies on the way are skipped: the reply may still follow
    /// before the deadline. Only when none came is the last problem seen
    /// (or `Timeout`) returned.
    pub fn transact(
        &mut self,
        id: u8,
        instruction: &Instruction,
        timeout: Duration,
    ) -> Result<StatusPacket, LinkError> {
        let deadline = Instant::now() + timeout;
        self.drain(deadline.min(Instant::now() + DRAIN_BUDGET));
        self.send(id, instruction)?;
        let mut buf = [0u8; 256];
        let mut problem = LinkError::Timeout;
        loop {
            while let Some(frame) = self.decoder.next_frame() {
                match frame {
                    Ok(frame) if frame.id == id => return Ok(frame.into_status()),
                    Ok(frame) => {
                        problem = LinkError::WrongId {
                            expected: id,
                            got: frame.id,
                        }
                    }
                    Err(e) => problem = LinkError::Corrupt(e),
                }
            }
            let now = Instant::now();
            if now >= deadline || self.shutting_down() {
                return Err(problem);
            }
            // Wait no longer than the deadline (serialport's timeout is per call).
            let _ = self
                .port
                .set_timeout((deadline - now).clamp(MIN_POLL, MAX_POLL));
            match self.port.read(&mut buf) {
                Ok(n) => self.decoder.push(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(LinkError::Io(e.to_string())),
            }
        }
    }
}

/// Asks an FTDI adapter for a 1 ms latency timer (best effort). Returns the
/// timer in force if the device has one, and a warning otherwise.
pub fn request_low_latency(device: &str) -> Result<f64, String> {
    let real = std::fs::canonicalize(device).map_err(|e| format!("{device}: {e}"))?;
    let name = real
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| format!("{device} has no device name"))?;
    let sysfs = format!("/sys/bus/usb-serial/devices/{name}/latency_timer");
    if std::fs::metadata(&sysfs).is_err() {
        return Err(format!(
            "{device} ({}) has no FTDI latency timer at {sysfs}: not a USB serial adapter, or another chip",
            real.display()
        ));
    }
    if let Err(e) = std::fs::write(&sysfs, "1") {
        let now = std::fs::read_to_string(&sysfs).unwrap_or_default();
        return Err(format!(
            "cannot set {sysfs} to 1 ms ({e}); it is {} ms: run as root once or add a udev rule",
            now.trim()
        ));
    }
    let now = std::fs::read_to_string(&sysfs).map_err(|e| e.to_string())?;
    now.trim()
        .parse::<f64>()
        .map_err(|e| format!("{sysfs}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_dynamixel::protocol::{StatusError, encode_status};
    use std::sync::mpsc;

    /// A real pseudo-terminal pair: the link on one end, the test's "bus"
    /// on the other.
    fn pty_link() -> (Link, TTYPort) {
        let (mut other_end, device) = TTYPort::pair().expect("pty pair");
        other_end.set_timeout(Duration::from_millis(2)).unwrap();
        let name = device.name().expect("pty name");
        let link = open(&name, 1_000_000).expect("open the pty");
        (link, other_end)
    }

    fn ping_reply(id: u8) -> Vec<u8> {
        encode_status(&StatusPacket {
            id,
            error: StatusError::default(),
            params: vec![],
        })
    }

    /// A ping reply whose checksum is wrong: a frame the link must refuse.
    fn corrupt_ping_reply(id: u8) -> Vec<u8> {
        let mut corrupt = ping_reply(id);
        let last = corrupt.len() - 1;
        corrupt[last] ^= 0x55;
        corrupt
    }

    /// The servo's side: waits (up to 2 s) until the link's request arrives.
    fn wait_for_request(bus: &mut TTYPort) {
        let mut buf = [0u8; 64];
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline {
            if let Ok(n) = bus.read(&mut buf)
                && n > 0
            {
                return;
            }
        }
    }

    #[test]
    fn a_good_reply_after_a_noise_fragment_is_taken() {
        let (mut link, mut bus) = pty_link();
        let servo = std::thread::spawn(move || {
            // Wait for the request, then answer noise + a corrupt frame + the reply.
            wait_for_request(&mut bus);
            let mut bytes = vec![0x00, 0x13, 0xFF];
            bytes.extend(corrupt_ping_reply(3));
            bus.write_all(&bytes).unwrap();
            bus.flush().unwrap();
            std::thread::sleep(Duration::from_millis(2));
            bus.write_all(&ping_reply(3)).unwrap();
            bus.flush().unwrap();
            bus
        });
        let reply = link.transact(3, &Instruction::Ping, Duration::from_millis(200));
        servo.join().unwrap();
        assert_eq!(reply.map(|s| s.id), Ok(3));
    }

    #[test]
    fn a_corrupt_frame_alone_is_reported_as_corrupt() {
        let (mut link, mut bus) = pty_link();
        let servo = std::thread::spawn(move || {
            wait_for_request(&mut bus);
            bus.write_all(&corrupt_ping_reply(3)).unwrap();
            bus.flush().unwrap();
            bus
        });
        let started = Instant::now();
        let reply = link.transact(3, &Instruction::Ping, Duration::from_millis(30));
        servo.join().unwrap();
        assert!(matches!(reply, Err(LinkError::Corrupt(_))), "{reply:?}");
        // It waited for a good reply until the deadline, and no longer.
        let waited = started.elapsed();
        assert!(waited >= Duration::from_millis(30) && waited < Duration::from_millis(200));
    }

    #[test]
    fn a_babbling_line_does_not_hold_the_link() {
        let (mut link, bus) = pty_link();
        let stop = Arc::new(AtomicBool::new(false));
        let babbler_stop = stop.clone();
        // Non-blocking writes: a blocking one of 4096 bytes waits for room
        // for all of them, and once the link stops reading it would wait
        // forever (this test hung CI so). Each write fills what room there
        // is, so the line's buffer stays full while the link reads.
        use std::os::fd::AsRawFd;
        let fd = bus.as_raw_fd();
        // SAFETY: fcntl on a descriptor this test owns, flags only.
        unsafe {
            let flags = libc::fcntl(fd, libc::F_GETFL);
            assert!(flags >= 0 && libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) == 0);
        }
        let babbler = std::thread::spawn(move || {
            // Bytes that never form a frame, without pause.
            let noise = [0x00u8; 4096];
            while !babbler_stop.load(Ordering::Relaxed) {
                // SAFETY: writes from a live buffer to the fd `bus` owns.
                let written =
                    unsafe { libc::write(bus.as_raw_fd(), noise.as_ptr().cast(), noise.len()) };
                if written < 0 {
                    std::thread::yield_now();
                }
            }
        });
        std::thread::sleep(Duration::from_millis(20));
        let (done, finished) = mpsc::channel();
        let worker = std::thread::spawn(move || {
            let started = Instant::now();
            let reply = link.transact(1, &Instruction::Ping, Duration::from_millis(20));
            let _ = done.send((reply, started.elapsed()));
        });
        let outcome = finished.recv_timeout(Duration::from_secs(3));
        stop.store(true, Ordering::Relaxed);
        babbler.join().unwrap();
        let (reply, took) = outcome.expect("transact returned while the line babbled");
        worker.join().unwrap();
        assert_eq!(reply, Err(LinkError::Timeout));
        assert!(took < Duration::from_millis(200), "took {took:?}");
    }

    #[test]
    fn shutdown_ends_a_wait() {
        let (mut link, _bus) = pty_link();
        let flag = Arc::new(AtomicBool::new(true));
        link.set_shutdown(flag);
        let started = Instant::now();
        let reply = link.transact(1, &Instruction::Ping, Duration::from_secs(5));
        assert_eq!(reply, Err(LinkError::Timeout));
        assert!(started.elapsed() < Duration::from_millis(100));
    }
}

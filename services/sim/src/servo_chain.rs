//! A chain of virtual AX-12As on a pseudo-terminal: the simulated robot seen
//! through real Protocol 1.0 bytes. Each servo has its own register file
//! (`hexapod_dynamixel::virtual_servo`); replies are delayed as the real bus
//! would deliver them (`hexapod_dynamixel::bus_timing`: bytes at the baud rate,
//! return delay, the USB adapter's latency timer); faults can be injected.
//!
//! A pty has no baud timing of its own, so every delay is modelled here. The
//! half-duplex bus is modelled too: a request that reaches the chain while a
//! servo's reply is on the wire garbles both (neither is understood), and a
//! servo answers only at the baud rate of its Baud Rate register.

use hexapod_dynamixel::bus_timing::BusTiming;
use hexapod_dynamixel::control_table;
use hexapod_dynamixel::protocol::{Decoder, encode_status};
use hexapod_dynamixel::virtual_servo::VirtualServo;
use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Faults to inject, for tests and for trying the bus master's handling.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    /// Drop every Nth reply (counted over all replies).
    pub drop_every: Option<u32>,
    /// Corrupt the checksum of every Nth reply.
    pub corrupt_every: Option<u32>,
    /// Servo IDs that never answer (absent from the chain).
    pub missing_ids: Vec<u8>,
    /// (ID, seconds): the servo stops answering after this much wall time.
    pub vanish: Vec<(u8, f64)>,
    /// (ID, bits): error bits this servo sets in every status packet.
    pub error_bits: Vec<(u8, u8)>,
    /// Before every Nth reply, a burst of line noise ending in a corrupt
    /// frame (counted over all replies).
    pub noise_every: Option<u32>,
    /// Lose every Nth request on the line (counted over all decoded
    /// requests, broadcasts and SYNC_WRITEs too): the servo it was for
    /// ignores it, as a real servo ignores a packet noise corrupted.
    pub lose_request_every: Option<u32>,
    /// Supply voltage the servos see instead of the nominal 12 V (a flat
    /// battery, a sagging supply).
    pub supply_voltage_v: Option<f64>,
    /// (seconds, volts): after this much simulated time the supply sags to
    /// this voltage (a battery giving out under load).
    pub supply_sag: Option<(f64, f64)>,
}

/// SCHED_FIFO priority of the chain's serial thread: above the bus master's
/// default (20), as the servos answer whatever the host does.
const CHAIN_PRIORITY: i32 = 30;

/// The noise burst of `Faults::noise_every`: stray bytes, then a frame with a
/// bad checksum, as a glitch on the line would leave.
const NOISE_BURST: [u8; 9] = [0x00, 0x3C, 0xFF, 0xFF, 0xFF, 0x07, 0x02, 0x00, 0x00];

/// The baud rate an AX-12A runs at for its Baud Rate register (e-manual).
pub fn servo_baud(register: u16) -> f64 {
    2_000_000.0 / (f64::from(register) + 1.0)
}

/// Whether a servo at `servo_baud` understands a line at `line_baud`: the
/// AX-12A tolerates 3 % of baud error.
fn baud_matches(servo_baud: f64, line_baud: u32) -> bool {
    (f64::from(line_baud) - servo_baud).abs() <= 0.03 * servo_baud
}

/// The servos of the chain, shared between the serial thread and physics.
pub struct Chain {
    pub servos: Vec<VirtualServo>,
}

impl Chain {
    pub fn servo_mut(&mut self, id: u8) -> Option<&mut VirtualServo> {
        self.servos.iter_mut().find(|s| s.id() == id)
    }
}

/// The pty the chain serves, and its serial thread.
pub struct PtyChain {
    pub link: PathBuf,
    thread: Option<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
}

impl Drop for PtyChain {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        // Our own symlink, not an iceoryx2 file.
        let _ = std::fs::remove_file(&self.link);
    }
}

/// Opens a pty pair, links `link` to the device end a bus master opens, and
/// serves the chain on the other end until dropped.
pub fn serve(
    link: &Path,
    chain: Arc<Mutex<Chain>>,
    timing: BusTiming,
    faults: Faults,
) -> Result<PtyChain, String> {
    let (mut master, slave) =
        TTYPort::pair().map_err(|e| format!("cannot open a pseudo-terminal pair: {e}"))?;
    let device = slave
        .name()
        .ok_or_else(|| "the pseudo-terminal has no device name".to_string())?;
    if link.symlink_metadata().is_ok() {
        std::fs::remove_file(link)
            .map_err(|e| format!("{} exists and cannot be replaced: {e}", link.display()))?;
    }
    std::os::unix::fs::symlink(&device, link)
        .map_err(|e| format!("cannot link {} to {device}: {e}", link.display()))?;
    master
        .set_timeout(Duration::from_millis(2))
        .map_err(|e| format!("pty timeout: {e}"))?;
    let stop = Arc::new(AtomicBool::new(false));
    let thread_stop = stop.clone();
    let thread = std::thread::Builder::new()
        .name("servo-chain".into())
        .spawn(move || {
            // The slave end stays open here so that the pty survives a bus
            // master closing and reopening the device.
            let _keep_open = slave;
            // The chain stands for hardware, which no scheduler delays:
            // best effort, the replies are only as punctual as this thread.
            if let Err(e) = hexapod_dynamixel::bus_timing::request_realtime_priority(CHAIN_PRIORITY)
            {
                eprintln!("hexapod-sim: warning: virtual chain: {e}");
            }
            run_chain(&mut master, &chain, timing, &faults, &thread_stop);
        })
        .map_err(|e| e.to_string())?;
    Ok(PtyChain {
        link: link.to_path_buf(),
        thread: Some(thread),
        stop,
    })
}

fn run_chain(
    port: &mut TTYPort,
    chain: &Mutex<Chain>,
    timing: BusTiming,
    faults: &Faults,
    stop: &AtomicBool,
) {
    let started = Instant::now();
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 512];
    let mut replies: u32 = 0;
    let mut requests: u32 = 0;
    {
        let mut c = chain.lock().expect("chain lock");
        for &(id, bits) in &faults.error_bits {
            if let Some(s) = c.servo_mut(id) {
                s.set_fault_bits(hexapod_dynamixel::protocol::StatusError(bits));
            }
        }
    }
    // A request that arrived while a servo was answering garbled both:
    // the next frame decoded is that request, and no servo understood it.
    let mut garbled_next = false;
    while !stop.load(Ordering::Relaxed) {
        let n = match port.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(_) => {
                // The other end is closed (no bus master yet): wait.
                std::thread::sleep(Duration::from_millis(5));
                continue;
            }
        };
        let received_at = Instant::now();
        decoder.push(&buf[..n]);
        // The line's baud as the bus master set it (a pty keeps the
        // setting of its device end); None if it cannot be read.
        let line_baud = port.baud_rate().ok();
        while let Some(frame) = decoder.next_frame() {
            // A real servo ignores a packet it cannot decode.
            let Ok(frame) = frame else { continue };
            if std::mem::take(&mut garbled_next) {
                continue;
            }
            requests += 1;
            if faults
                .lose_request_every
                .is_some_and(|n| n > 0 && requests.is_multiple_of(n))
            {
                continue;
            }
            let request_len = frame.params.len() + 6;
            let Ok(instruction) = frame.instruction() else {
                continue;
            };
            let elapsed_s = started.elapsed().as_secs_f64();
            let reply = {
                let mut c = chain.lock().expect("chain lock");
                let mut reply = None;
                for servo in c.servos.iter_mut() {
                    let id = servo.id();
                    if faults.missing_ids.contains(&id)
                        || faults
                            .vanish
                            .iter()
                            .any(|&(v, at)| v == id && elapsed_s >= at)
                    {
                        continue;
                    }
                    let baud = servo_baud(servo.get(control_table::BAUD_RATE));
                    if line_baud.is_some_and(|line| !baud_matches(baud, line)) {
                        continue;
                    }
                    if let Some(status) = servo.handle(frame.id, &instruction) {
                        reply = Some((status, servo.return_delay_us()));
                    }
                }
                reply
            };
            let Some((status, return_delay_us)) = reply else {
                continue;
            };
            let mut bytes = encode_status(&status);
            replies += 1;
            let servo_timing = BusTiming {
                return_delay_us,
                ..timing
            };
            // The reply is on the wire from the end of the return delay to
            // its last byte. Bytes the master sent before then met it.
            let on_wire_end = received_at
                + Duration::from_secs_f64(
                    f64::from(return_delay_us) * 1e-6 + servo_timing.wire_s(bytes.len()),
                );
            crate::clock::precise_sleep_until(on_wire_end);
            if decoder.buffered_len() > 0 || port.bytes_to_read().is_ok_and(|n| n > 0) {
                garbled_next = true;
                continue;
            }
            if faults
                .drop_every
                .is_some_and(|n| n > 0 && replies.is_multiple_of(n))
            {
                continue;
            }
            if faults
                .corrupt_every
                .is_some_and(|n| n > 0 && replies.is_multiple_of(n))
            {
                let last = bytes.len() - 1;
                bytes[last] ^= 0x5A;
            }
            if faults
                .noise_every
                .is_some_and(|n| n > 0 && replies.is_multiple_of(n))
            {
                let mut noisy = NOISE_BURST.to_vec();
                noisy.extend(bytes);
                bytes = noisy;
            }
            let due = received_at
                + Duration::from_secs_f64(servo_timing.reply_delay_s(request_len, bytes.len()));
            crate::clock::precise_sleep_until(due);
            let _ = port.write_all(&bytes);
            let _ = port.flush();
        }
    }
}

/// A chain of factory-fresh servos with the robot's IDs, torque on and
/// goals at the given raw positions (the robot is standing when it starts).
pub fn standing_chain(ids_and_goals: &[(u8, u16)]) -> Chain {
    let servos = ids_and_goals
        .iter()
        .map(|&(id, goal)| {
            let mut s = VirtualServo::new(id);
            s.set(control_table::GOAL_POSITION, goal);
            s.set(control_table::PRESENT_POSITION, goal);
            s.set(control_table::TORQUE_ENABLE, 1);
            s
        })
        .collect();
    Chain { servos }
}

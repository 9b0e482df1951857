//! The bus master: start-up checks and configuration of the servos, then
//! every 33 ms one SYNC_WRITE of the goals and as many reads as fit.

use crate::link::{Link, LinkError};
use hexapod_dynamixel::bus_timing::BusTiming;
use hexapod_dynamixel::control_table::{self as reg, AX12A_MODEL_NUMBER};
use hexapod_dynamixel::protocol::{BROADCAST_ID, Instruction, StatusError};
use hexapod_dynamixel::torque_limit;
use hexapod_ipc::messages::{
    JointCommand, NEVER, ServoClock, ServoReading, ServoSource, ServoState,
};
use hexapod_ipc::wire::Flag;
use hexapod_model::TICK_S;
use hexapod_model::ax12;
use hexapod_model::legs::{NUM_JOINTS, joint_of_index};
use hexapod_model::robot::RobotModel;
use std::time::{Duration, Instant};

/// A servo whose reads fail in this many ticks in a row in which it was
/// tried is reported gone (a single lost reply is line noise, not news; a
/// tick in which it was not tried says nothing).
const GONE_AFTER_FAILED_TICKS: u32 = 5;
/// The lateness margin is the 90th percentile of the last reads' lateness:
/// a read later than that fails at the deadline (its wait is bounded), so the
/// margin only keeps the master from starting reads that would mostly fail.
const LATENESS_WINDOW: usize = 32;
const LATENESS_QUANTILE: f64 = 0.9;
/// The measured margin never grows past this (one descheduling of the
/// process must not stop the reads for long).
const MAX_LATE_MARGIN_S: f64 = 0.010;
/// Tries of a start-up setting before a servo is declared to refuse it
/// (`BusMaster::write_until_taken`).
const SETTING_TRIES: usize = 3;

pub use hexapod_dynamixel::bus_timing::SERVO_READ_LENGTH as READ_LENGTH;

/// A setting a servo does not hold: the register, the value written, the
/// value read back.
type Mismatch = (reg::Register, u16, u16);

/// A WRITE of one register's value (little-endian, the register's size).
fn write_of(register: reg::Register, value: u16) -> Instruction {
    Instruction::Write {
        address: register.address,
        data: value.to_le_bytes()[..usize::from(register.size)].to_vec(),
    }
}

#[derive(Debug, Clone)]
pub struct MasterConfig {
    pub allow_missing: bool,
    /// Return delay written to every servo.
    pub return_delay_us: u32,
    pub baud: u32,
    /// The adapter's latency timer as far as it is known (sysfs or the user).
    pub latency_timer_ms: f64,
}

/// What one tick did.
#[derive(Debug, Clone, Copy, Default)]
pub struct TickReport {
    /// Servos read in this tick.
    pub reads: usize,
    /// Read transactions started (successful or not).
    pub read_attempts: usize,
    pub failed_reads: usize,
    pub rejected_goals: usize,
}

pub struct BusMaster {
    link: Link,
    robot: RobotModel,
    timing: BusTiming,
    /// Reads that fit in a tick by the timing model and the start-up
    /// measurement (the plan; each tick reads while time allows).
    reads_per_tick: usize,
    /// What a read costs by the timing model (the latency timer, or the
    /// wire and the return delay).
    read_cost_s: f64,
    /// How much later than `read_cost_s` reads have ended lately (a high
    /// quantile of `lateness_s`): the scheduling margin a read must fit in.
    late_margin_s: f64,
    /// The last reads' lateness, oldest first.
    lateness_s: std::collections::VecDeque<f64>,
    read_timeout: Duration,
    /// The read list of the last command: kept until a new command comes
    /// (the gait's answer may miss a tick's start).
    read_list: Vec<usize>,
    readings: [ServoReading; NUM_JOINTS],
    /// Goals in force, joint frame.
    goals_units: [u16; NUM_JOINTS],
    present: [bool; NUM_JOINTS],
    relax_mask: u32,
    /// Torque limits in force (the robot file's after configuration; 0 if
    /// unknown after a failed write): a command's new limits are written
    /// when they differ.
    torque_limit_units: [u16; NUM_JOINTS],
    last_error_bits: [u8; NUM_JOINTS],
    /// Consecutive ticks in which a servo was tried and did not answer
    /// (from `GONE_AFTER_FAILED_TICKS` on it is reported gone: `gone`).
    failed_ticks: [u32; NUM_JOINTS],
    pub tick: u64,
    command_tick: u64,
    started: Instant,
    /// When this tick's SYNC_WRITE of goals began: reads are stamped with
    /// their sampling moment after it.
    goals_written_at: Instant,
}

impl BusMaster {
    /// Pings, checks and configures every servo of the robot and reads the
    /// posture, writing no goal yet.
    pub fn start(
        link: Link,
        robot: RobotModel,
        config: &MasterConfig,
    ) -> Result<BusMaster, String> {
        let timing = BusTiming {
            baud: config.baud,
            return_delay_us: config.return_delay_us,
            latency_timer_ms: config.latency_timer_ms,
        };
        let unread = ServoReading {
            goal_units: ax12::CENTRE_UNITS,
            present_units: ax12::CENTRE_UNITS,
            torque_enabled: Flag::FALSE,
            unresponsive: Flag::TRUE,
            ..ServoReading::unread()
        };
        let configured_limit_units = robot.servo.torque_limit_units;
        let mut master = BusMaster {
            link,
            robot,
            timing,
            reads_per_tick: 1,
            read_cost_s: timing.read_cost_s(READ_LENGTH),
            late_margin_s: 0.0,
            lateness_s: std::collections::VecDeque::with_capacity(LATENESS_WINDOW),
            read_list: Vec::new(),
            // Until configured, a servo may still use the factory 500 us delay.
            read_timeout: Duration::from_secs_f64(
                timing.latency_timer_ms.max(1.0) * 1e-3 * 3.0 + 0.005,
            ),
            readings: [unread; NUM_JOINTS],
            goals_units: [ax12::CENTRE_UNITS; NUM_JOINTS],
            present: [false; NUM_JOINTS],
            relax_mask: 0,
            torque_limit_units: [configured_limit_units; NUM_JOINTS],
            last_error_bits: [0; NUM_JOINTS],
            failed_ticks: [0; NUM_JOINTS],
            tick: 0,
            command_tick: NEVER,
            started: Instant::now(),
            goals_written_at: Instant::now(),
        };
        master.ping_all(config.allow_missing)?;
        master.check_models()?;
        master.configure(config)?;
        master.read_posture()?;
        Ok(master)
    }

    fn joint_name(&self, joint: usize) -> String {
        let (leg, kind) = joint_of_index(joint).expect("joint index");
        format!("{leg} {} (ID {})", kind.name(), self.robot.servo_id(joint))
    }

    fn ping_all(&mut self, allow_missing: bool) -> Result<(), String> {
        let mut missing = Vec::new();
        for joint in 0..NUM_JOINTS {
            let id = self.robot.servo_id(joint);
            let answered = crate::query::ping_listed(&mut self.link, id, self.read_timeout);
            self.present[joint] = answered;
            if !answered {
                missing.push(self.joint_name(joint));
            }
        }
        if missing.is_empty() {
            return Ok(());
        }
        let list = missing.join(", ");
        if allow_missing {
            eprintln!(
                "hexapod-bus: warning: no answer from {list}; going on without them (--allow-missing)"
            );
            Ok(())
        } else {
            Err(format!(
                "no answer on {} from {} of 18 servos: {list}",
                self.link.device(),
                missing.len()
            ))
        }
    }

    fn check_models(&mut self) -> Result<(), String> {
        let present = self.present;
        for joint in (0..NUM_JOINTS).filter(|&j| present[j]) {
            let model = self.read_register(joint, reg::MODEL_NUMBER)?;
            if model != AX12A_MODEL_NUMBER {
                return Err(format!(
                    "{} is model {model}, not an AX-12A ({AX12A_MODEL_NUMBER})",
                    self.joint_name(joint)
                ));
            }
        }
        Ok(())
    }

    /// Writes the return delay (EEPROM, only where it differs) and the drive
    /// settings of the robot file (RAM, broadcast), then reads every one of
    /// them back.
    fn configure(&mut self, config: &MasterConfig) -> Result<(), String> {
        let servo = self.robot.servo.clone();
        let delay_units = (config.return_delay_us / 2).min(254) as u8;
        let present = self.present;
        // EEPROM has limited write cycles: each servo's return delay is read
        // and written only when it differs. A unicast WRITE waits for its
        // reply, so no two replies meet on the bus.
        for joint in (0..NUM_JOINTS).filter(|&j| present[j]) {
            let delay = self.read_register(joint, reg::RETURN_DELAY_TIME)?;
            if delay != u16::from(delay_units) {
                self.write_until_taken(joint, &[(reg::RETURN_DELAY_TIME, delay_units.into())])?;
            }
        }
        let writes: [(reg::Register, u16); 6] = [
            (reg::CW_COMPLIANCE_MARGIN, servo.compliance_margin_units),
            (reg::CCW_COMPLIANCE_MARGIN, servo.compliance_margin_units),
            (reg::CW_COMPLIANCE_SLOPE, servo.compliance_slope_units),
            (reg::CCW_COMPLIANCE_SLOPE, servo.compliance_slope_units),
            (reg::TORQUE_LIMIT, servo.torque_limit_units),
            (reg::PUNCH, servo.punch_units),
        ];
        // The same settings for every servo: broadcast (no replies, one
        // packet each instead of 18 round trips), then read back; a servo
        // that missed one gets it again by unicast.
        for (register, value) in writes {
            self.link
                .send(BROADCAST_ID, &write_of(register, value))
                .map_err(|e| format!("configuring {}: {e}", register.name))?;
        }
        for joint in (0..NUM_JOINTS).filter(|&j| present[j]) {
            let wrong = self.settings_not_taken(joint, &writes)?;
            if !wrong.is_empty() {
                let retry: Vec<_> = wrong.iter().map(|&(r, want, _)| (r, want)).collect();
                self.write_until_taken(joint, &retry)?;
            }
        }
        Ok(())
    }

    /// Writes `writes` to a joint's servo by unicast and reads them back,
    /// up to `SETTING_TRIES` times. A try is repeated because a WRITE that
    /// noise corrupted is ignored by the servo, and because Protocol 1.0 has
    /// no sequence numbers: a reply late past its deadline is taken for the
    /// next request's, so one read-back may show the value from before the
    /// write (CI on a slow host: "did not take its return delay: wrote 0,
    /// reads 250" once, on a chain that had taken it). The pause before a
    /// new try lets such late replies arrive and be drained. A servo that
    /// refuses (its Lock is set, say) still fails start-up, naming what it
    /// holds.
    fn write_until_taken(
        &mut self,
        joint: usize,
        writes: &[(reg::Register, u16)],
    ) -> Result<(), String> {
        let id = self.robot.servo_id(joint);
        let mut pending = writes.to_vec();
        let mut wrong = Vec::new();
        for attempt in 0..SETTING_TRIES {
            if attempt > 0 {
                std::thread::sleep(crate::query::LISTED_RETRY_PAUSE);
            }
            for &(register, value) in &pending {
                // A servo with status return level 0 or 1 does not answer a
                // WRITE: the read-back is what counts.
                let _ = self
                    .link
                    .transact(id, &write_of(register, value), self.read_timeout);
            }
            wrong = self.settings_not_taken(joint, writes)?;
            if wrong.is_empty() {
                return Ok(());
            }
            pending = wrong
                .iter()
                .map(|&(register, want, _)| (register, want))
                .collect();
        }
        let list: Vec<String> = wrong
            .iter()
            .map(|(register, want, now)| format!("{} wrote {want}, reads {now}", register.name))
            .collect();
        Err(format!(
            "{} did not take its settings after {SETTING_TRIES} tries: {}",
            self.joint_name(joint),
            list.join("; ")
        ))
    }

    /// The settings of `writes` a joint's servo does not hold, read back in
    /// one READ over their span.
    fn settings_not_taken(
        &mut self,
        joint: usize,
        writes: &[(reg::Register, u16)],
    ) -> Result<Vec<Mismatch>, String> {
        let id = self.robot.servo_id(joint);
        let first = writes.iter().map(|(r, _)| r.address).min().unwrap_or(0);
        let end = writes
            .iter()
            .map(|(r, _)| r.address + r.size)
            .max()
            .unwrap_or(0);
        let (params, _) =
            crate::query::read_bytes(&mut self.link, id, first, end - first, self.read_timeout)
                .map_err(|e| {
                    format!(
                        "reading back the settings of {}: {e}",
                        self.joint_name(joint)
                    )
                })?;
        let value = |register: reg::Register| {
            let at = usize::from(register.address - first);
            if register.size == 2 {
                crate::query::word(&params, at)
            } else {
                u16::from(params[at])
            }
        };
        Ok(writes
            .iter()
            .map(|&(register, want)| (register, want, value(register)))
            .filter(|&(_, want, now)| now != want)
            .collect())
    }

    /// One register of a joint's servo, at start-up
    /// (`query::transact_patiently`).
    fn read_register(&mut self, joint: usize, register: reg::Register) -> Result<u16, String> {
        let id = self.robot.servo_id(joint);
        crate::query::read_register(&mut self.link, id, register, self.read_timeout)
            .map(|(value, _)| value)
            .map_err(|e| {
                format!(
                    "reading the {} of {}: {e}",
                    register.name,
                    self.joint_name(joint)
                )
            })
    }

    /// Reads every present position (the posture the gait starts from) and
    /// measures the real cost of a read to plan the ticks.
    fn read_posture(&mut self) -> Result<(), String> {
        let mut durations = Vec::new();
        let present = self.present;
        for joint in (0..NUM_JOINTS).filter(|&j| present[j]) {
            let started = Instant::now();
            let timeout = self.read_timeout;
            let ok = (0..3).any(|_| self.read_servo(joint, 0, timeout));
            durations.push(started.elapsed());
            if !ok {
                return Err(format!(
                    "cannot read the present position of {}",
                    self.joint_name(joint)
                ));
            }
            // Hold the posture: the goal is where the servo is.
            self.goals_units[joint] = self.readings[joint].present_units;
        }
        durations.sort();
        let median = durations
            .get(durations.len() / 2)
            .copied()
            .unwrap_or_default();
        let modelled = self.timing.read_cost_s(READ_LENGTH);
        let cost = modelled.max(median.as_secs_f64());
        self.reads_per_tick = self
            .timing
            .reads_per_tick(TICK_S, NUM_JOINTS, READ_LENGTH)
            .min(NUM_JOINTS);
        // The plan starts from the model; what the reads take beyond it is
        // the measured margin, from the start-up reads on.
        self.read_cost_s = modelled;
        self.lateness_s.clear();
        for took in durations {
            self.learn_read_time(took);
        }
        // A reply later than this is not coming (or not in time to matter).
        self.read_timeout = Duration::from_secs_f64(cost + 0.002);
        eprintln!(
            "hexapod-bus: a read costs {:.2} ms (model {:.2} ms, median measured {:.2} ms); the model plans {} reads per tick",
            cost * 1e3,
            modelled * 1e3,
            median.as_secs_f64() * 1e3,
            self.reads_per_tick
        );
        Ok(())
    }

    pub fn reads_per_tick(&self) -> usize {
        self.reads_per_tick
    }

    /// The bus timing the master runs by.
    pub fn timing(&self) -> &BusTiming {
        &self.timing
    }

    /// Reads position, speed, load, voltage and temperature of one servo;
    /// false if it failed.
    fn read_servo(&mut self, joint: usize, tick: u64, timeout: Duration) -> bool {
        let id = self.robot.servo_id(joint);
        let sampled_after_goal_us = self.sampling_moment_us(Instant::now());
        let read = Instruction::Read {
            address: reg::PRESENT_POSITION.address,
            length: READ_LENGTH,
        };
        match self.link.transact(id, &read, timeout) {
            Ok(status) if status.params.len() == usize::from(READ_LENGTH) => {
                let word =
                    |i: usize| u16::from(status.params[i]) | (u16::from(status.params[i + 1]) << 8);
                let r = &mut self.readings[joint];
                r.present_units = self.robot.raw_to_joint_units(joint, word(0));
                r.load_raw = self.robot.raw_to_joint_load(joint, word(4));
                r.voltage_dv = status.params[6];
                r.temperature_c = status.params[7];
                r.last_read_tick = tick;
                r.sampled_after_goal_us = sampled_after_goal_us;
                r.fresh = true.into();
                r.unresponsive = false.into();
                r.status_error_bits = status.error.0;
                true
            }
            Ok(_)
            | Err(LinkError::Corrupt(_))
            | Err(LinkError::Timeout)
            | Err(LinkError::WrongId { .. })
            | Err(LinkError::WrongLength { .. }) => false,
            Err(LinkError::Io(e)) => {
                eprintln!("hexapod-bus: {e}");
                false
            }
        }
    }

    /// When a read sent at `request_sent` samples present position, in
    /// microseconds after this tick's goal write began: the servo answers
    /// as soon as the request's last byte is in, and the adapter's latency
    /// timer delays only the reply on its way back, not the sampling. At
    /// least 1, because 0 means "unknown" to the detector.
    fn sampling_moment_us(&self, request_sent: Instant) -> u32 {
        let request_wire_s = self
            .timing
            .wire_s(hexapod_dynamixel::bus_timing::READ_REQUEST_BYTES);
        let after_goal_s = request_sent
            .saturating_duration_since(self.goals_written_at)
            .as_secs_f64()
            + request_wire_s;
        ((after_goal_s * 1e6).round() as u32).max(1)
    }

    /// The first goals: hold the posture just read, then torque on.
    pub fn hold_posture(&mut self) -> Result<(), String> {
        self.write_goals().map_err(|e| e.to_string())?;
        let on = Instruction::Write {
            address: reg::TORQUE_ENABLE.address,
            data: vec![1],
        };
        self.link
            .send(BROADCAST_ID, &on)
            .map_err(|e| e.to_string())?;
        for r in &mut self.readings {
            r.torque_enabled = true.into();
        }
        Ok(())
    }

    /// Torque off on every servo (broadcast).
    pub fn relax(&mut self) -> Result<(), String> {
        let off = Instruction::Write {
            address: reg::TORQUE_ENABLE.address,
            data: vec![0],
        };
        self.link
            .send(BROADCAST_ID, &off)
            .map_err(|e| e.to_string())
    }

    fn write_goals(&mut self) -> Result<(), LinkError> {
        let entries = (0..NUM_JOINTS)
            .filter(|&j| self.present[j])
            .map(|j| {
                let raw = self.robot.joint_to_raw_units(j, self.goals_units[j]);
                (self.robot.servo_id(j), raw.to_le_bytes().to_vec())
            })
            .collect();
        let sync = Instruction::SyncWrite {
            address: reg::GOAL_POSITION.address,
            length: 2,
            entries,
        };
        self.link.send(BROADCAST_ID, &sync)
    }

    /// Applies a command's goals: clamped to the joint limits; NaN or
    /// infinite goals are refused and the previous goal kept. Returns the
    /// refused joints.
    fn apply_command(&mut self, command: &JointCommand) -> Vec<usize> {
        let mut refused = Vec::new();
        for (j, &goal) in command.goal_rad.iter().enumerate() {
            if !goal.is_finite() {
                refused.push(j);
                continue;
            }
            let (leg, kind) = joint_of_index(j).expect("joint index");
            let [min, max] = self.robot.leg_geometry(leg).limits_rad[kind as usize];
            self.goals_units[j] = ax12::rad_to_units(f64::from(goal).clamp(min, max));
        }
        self.command_tick = command.tick;
        refused
    }

    /// The order of this tick's reads: the read list (each servo once),
    /// then the others, least recently read first.
    fn read_order(&self) -> Vec<usize> {
        let mut listed = [false; NUM_JOINTS];
        let mut order = Vec::with_capacity(NUM_JOINTS);
        for &j in &self.read_list {
            if j < NUM_JOINTS && !listed[j] {
                listed[j] = true;
                order.push(j);
            }
        }
        let mut rest: Vec<usize> = (0..NUM_JOINTS).filter(|&j| !listed[j]).collect();
        rest.sort_by_key(|&j| match self.readings[j].last_read_tick {
            NEVER => 0,
            t => t + 1,
        });
        order.extend(rest);
        order.retain(|&j| self.present[j]);
        order
    }

    /// The latest a read started now may end: its cost plus the lateness
    /// measured lately.
    fn read_worst_case(&self) -> Duration {
        Duration::from_secs_f64(self.read_cost_s + self.late_margin_s)
    }

    /// Learns from a read that took `took`.
    fn learn_read_time(&mut self, took: Duration) {
        let late = (took.as_secs_f64() - self.read_cost_s).max(0.0);
        if self.lateness_s.len() == LATENESS_WINDOW {
            self.lateness_s.pop_front();
        }
        self.lateness_s.push_back(late);
        let mut sorted: Vec<f64> = self.lateness_s.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        let at = ((sorted.len() as f64 * LATENESS_QUANTILE) as usize).min(sorted.len() - 1);
        self.late_margin_s = sorted[at].min(MAX_LATE_MARGIN_S);
    }

    /// One tick: goals out, then reads (the read list first, then the
    /// oldest). No read starts unless its worst case ends before the tick's
    /// deadline, and every read's wait ends by then.
    pub fn tick(
        &mut self,
        command: Option<&JointCommand>,
        deadline: Instant,
    ) -> (ServoState, TickReport) {
        let tick_started = self.started.elapsed().as_secs_f64();
        self.tick += 1;
        let tick = self.tick;
        let mut report = TickReport::default();
        for r in &mut self.readings {
            r.fresh = false.into();
        }
        if let Some(c) = command {
            report.rejected_goals = self.apply_command(c).len();
            let torque_was_on = self.torque_on();
            if c.relax_mask != self.relax_mask {
                self.set_torque_mask(c.relax_mask);
            }
            self.set_torque_limits(c, &torque_was_on);
            self.read_list = c.reads().iter().map(|&j| usize::from(j)).collect();
        }
        self.goals_written_at = Instant::now();
        if let Err(e) = self.write_goals() {
            eprintln!("hexapod-bus: SYNC_WRITE failed: {e}");
        }
        let margin = Duration::from_secs_f64(hexapod_dynamixel::bus_timing::TICK_MARGIN_S);
        let mut tried = [false; NUM_JOINTS];
        'reads: for joint in self.read_order() {
            // A failed read is retried once on the same terms, unless the
            // servo is already reported gone: each try costs it a whole
            // reply timeout, and at 16 ms latency two would eat the tick
            // every other servo is read in. One try a tick still sees it
            // come back.
            let tries = if self.gone(joint) { 1 } else { 2 };
            for _attempt in 0..tries {
                let started = Instant::now();
                if started + self.read_worst_case() + margin > deadline {
                    break 'reads;
                }
                let timeout = self
                    .read_timeout
                    .min(deadline.saturating_duration_since(started + margin));
                tried[joint] = true;
                report.read_attempts += 1;
                if self.read_servo(joint, tick, timeout) {
                    self.learn_read_time(started.elapsed());
                    break;
                }
                report.failed_reads += 1;
            }
        }
        report.reads = self.readings.iter().filter(|r| r.fresh.get()).count();
        self.log_changes(&tried);
        let mut servos = self.readings;
        for (j, s) in servos.iter_mut().enumerate() {
            s.goal_units = self.goals_units[j];
            s.torque_enabled = (self.relax_mask & (1 << j) == 0 && self.present[j]).into();
        }
        let state = ServoState {
            tick,
            // When the tick started (its goals went out): a fixed cadence,
            // whatever the number of reads that followed.
            time_s: tick_started,
            command_tick: self.command_tick,
            source: ServoSource::BusMaster.into(),
            clock: ServoClock::RealTime.into(),
            reads_this_tick: report.reads as u8,
            servos,
        };
        (state, report)
    }

    /// The state after start-up: every servo just read, no goal written.
    pub fn initial_state(&self) -> ServoState {
        let mut servos = self.readings;
        for (j, s) in servos.iter_mut().enumerate() {
            s.goal_units = self.goals_units[j];
        }
        ServoState {
            tick: 0,
            time_s: 0.0,
            command_tick: NEVER,
            source: ServoSource::BusMaster.into(),
            clock: ServoClock::RealTime.into(),
            reads_this_tick: servos.iter().filter(|s| s.fresh.get()).count() as u8,
            servos,
        }
    }

    /// Torque on or off per the mask, for the servos whose state changes:
    /// one SYNC_WRITE, which no servo answers (unicast WRITEs back to back
    /// would have every servo answer at once on the half-duplex bus). The
    /// torque limits follow (`set_torque_limits`).
    fn set_torque_mask(&mut self, mask: u32) {
        let entries: Vec<(u8, Vec<u8>)> = (0..NUM_JOINTS)
            .filter(|&j| self.present[j] && (self.relax_mask ^ mask) & (1 << j) != 0)
            .map(|j| (self.robot.servo_id(j), vec![u8::from(mask & (1 << j) == 0)]))
            .collect();
        if !entries.is_empty() {
            let sync = Instruction::SyncWrite {
                address: reg::TORQUE_ENABLE.address,
                length: 1,
                entries,
            };
            if let Err(e) = self.link.send(BROADCAST_ID, &sync) {
                eprintln!("hexapod-bus: torque SYNC_WRITE failed: {e}");
                return;
            }
        }
        self.relax_mask = mask;
    }

    /// Per joint: a present servo whose torque is on.
    fn torque_on(&self) -> [bool; NUM_JOINTS] {
        std::array::from_fn(|j| self.present[j] && self.relax_mask & (1 << j) == 0)
    }

    /// The command's torque limits, by `torque_limit::limit_to_write`: for
    /// the servos whose torque came back on (which ends an Alarm Shutdown,
    /// the limit left at 0) and those with torque on whose limit changed (a
    /// gait caps a femur while its foot feels for the ground) unless their
    /// last read showed a shutdown. One SYNC_WRITE, which no servo answers;
    /// if it could not be sent, their limits in force are unknown (0, which
    /// the rule never keeps), so the next command writes them.
    fn set_torque_limits(&mut self, command: &JointCommand, torque_was_on: &[bool; NUM_JOINTS]) {
        let torque_on = self.torque_on();
        let writes: Vec<(usize, u16)> = (0..NUM_JOINTS)
            .filter_map(|j| {
                let known = torque_limit::ServoTorque {
                    in_force_units: self.torque_limit_units[j],
                    torque_was_on: torque_was_on[j],
                    torque_on: torque_on[j],
                    error_bits: self.readings[j].status_error_bits,
                };
                let ceiling = self.robot.servo.torque_limit_units;
                torque_limit::limit_to_write(command.torque_limit_units[j], ceiling, known)
                    .map(|limit| (j, limit))
            })
            .collect();
        if writes.is_empty() {
            return;
        }
        let sync = Instruction::SyncWrite {
            address: reg::TORQUE_LIMIT.address,
            length: 2,
            entries: writes
                .iter()
                .map(|&(j, limit)| (self.robot.servo_id(j), limit.to_le_bytes().to_vec()))
                .collect(),
        };
        let sent = self.link.send(BROADCAST_ID, &sync);
        if let Err(e) = &sent {
            eprintln!("hexapod-bus: torque limit SYNC_WRITE failed: {e}");
        }
        for (j, limit) in writes {
            self.torque_limit_units[j] = if sent.is_ok() { limit } else { 0 };
        }
    }

    /// Whether a servo has been reported gone: tried in
    /// `GONE_AFTER_FAILED_TICKS` ticks in a row without a good reply.
    fn gone(&self, joint: usize) -> bool {
        self.failed_ticks[joint] >= GONE_AFTER_FAILED_TICKS
    }

    /// Error bits and unresponsive servos, logged once per change.
    fn log_changes(&mut self, tried: &[bool; NUM_JOINTS]) {
        for (j, &tried) in tried.iter().enumerate() {
            let bits = self.readings[j].status_error_bits;
            if bits != self.last_error_bits[j] {
                eprintln!(
                    "hexapod-bus: {} status: {}",
                    self.joint_name(j),
                    StatusError(bits)
                );
                self.last_error_bits[j] = bits;
            }
            if self.readings[j].fresh.get() {
                if self.gone(j) {
                    eprintln!("hexapod-bus: {} answers again", self.joint_name(j));
                }
                self.failed_ticks[j] = 0;
            } else if tried {
                self.failed_ticks[j] += 1;
                if self.failed_ticks[j] == GONE_AFTER_FAILED_TICKS {
                    eprintln!(
                        "hexapod-bus: {} stopped answering (no reply in {GONE_AFTER_FAILED_TICKS} ticks in a row that read it); the others go on",
                        self.joint_name(j)
                    );
                    self.readings[j].unresponsive = true.into();
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    //! The master against the virtual AX-12A chain on a real pty (no
    //! physics behind it: the servos hold their registers).
    use super::*;
    use hexapod_dynamixel::protocol::StatusError;
    use hexapod_sim::servo_chain::{self, Chain, Faults, PtyChain};
    use std::sync::{Arc, Mutex};

    struct Rig {
        chain: Arc<Mutex<Chain>>,
        // Dropped last: the chain's serial thread outlives the master.
        _pty: PtyChain,
        link: std::path::PathBuf,
    }

    fn rig(name: &str, faults: Faults, setup: impl FnOnce(&mut Chain)) -> Rig {
        let robot = RobotModel::default();
        let ids_and_goals: Vec<(u8, u16)> = (0..NUM_JOINTS)
            .map(|j| (robot.servo_id(j), robot.joint_to_raw_units(j, 512)))
            .collect();
        let mut chain = servo_chain::standing_chain(&ids_and_goals);
        setup(&mut chain);
        let chain = Arc::new(Mutex::new(chain));
        let dir = std::env::temp_dir().join(format!("bus-master-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("servo-bus");
        let timing = BusTiming {
            baud: 1_000_000,
            return_delay_us: 0,
            latency_timer_ms: 1.0,
        };
        let pty = servo_chain::serve(&link, chain.clone(), timing, faults).unwrap();
        Rig {
            chain,
            _pty: pty,
            link,
        }
    }

    fn config() -> MasterConfig {
        MasterConfig {
            allow_missing: false,
            return_delay_us: 0,
            baud: 1_000_000,
            latency_timer_ms: 1.0,
        }
    }

    fn start(rig: &Rig) -> Result<BusMaster, String> {
        let link = crate::link::open(rig.link.to_str().unwrap(), 1_000_000)?;
        BusMaster::start(link, RobotModel::default(), &config())
    }

    fn hold(master: &BusMaster, reads: &[u8]) -> JointCommand {
        let goals = std::array::from_fn(|j| ax12::units_to_rad(master.goals_units[j]) as f32);
        JointCommand::new(1, goals, reads)
    }

    fn within(ms: u64) -> Instant {
        Instant::now() + Duration::from_millis(ms)
    }

    #[test]
    fn the_read_list_is_kept_when_no_command_came() {
        let rig = rig("keep", Faults::default(), |_| {});
        let mut master = start(&rig).unwrap();
        // Joint 16 (RR femur) listed once; then ticks without a new command.
        let command = hold(&master, &[16]);
        let (state, _) = master.tick(Some(&command), within(15));
        assert!(state.servos[16].fresh.get());
        for _ in 0..4 {
            // 15 ms fit far fewer than 18 reads of 1 ms: oldest-first alone
            // would not come back to joint 16 so soon.
            let (state, report) = master.tick(None, within(15));
            assert!(report.reads < NUM_JOINTS, "{report:?}");
            assert!(state.servos[16].fresh.get(), "joint 16 unread: {report:?}");
        }
    }

    #[test]
    fn each_reading_is_stamped_with_its_time_after_the_goal_write() {
        let rig = rig("stamp", Faults::default(), |_| {});
        let mut master = start(&rig).unwrap();
        let listed = [1u8, 4, 7];
        // Three reads of 1 ms fit a 20 ms tick many times over; a host that
        // stalls for the whole tick gets two more.
        let command = hold(&master, &listed);
        let (state, _) = (0..3)
            .map(|_| master.tick(Some(&command), within(20)))
            .find(|(_, report)| report.reads >= listed.len() && report.failed_reads == 0)
            .expect("three ticks of 20 ms without three reads");
        let stamps: Vec<u32> = listed
            .iter()
            .map(|&j| state.servos[usize::from(j)].sampled_after_goal_us)
            .collect();
        // Read in list order, each after the one before; the first after
        // at least its own request's wire time (80 us at 1 Mbps), all
        // inside the tick's 20 ms.
        assert!(stamps[0] >= 80, "{stamps:?}");
        assert!(stamps.windows(2).all(|w| w[0] < w[1]), "{stamps:?}");
        assert!(stamps.iter().all(|&us| us < 20_000), "{stamps:?}");
        // A servo not read this tick keeps the stamp of its last read.
        let (next, _) = master.tick(None, within(1));
        assert!(!next.servos[1].fresh.get());
        assert_eq!(next.servos[1].sampled_after_goal_us, stamps[0]);
    }

    #[test]
    fn a_servo_listed_twice_is_read_once() {
        let rig = rig("dedup", Faults::default(), |_| {});
        let mut master = start(&rig).unwrap();
        let command = hold(&master, &[1, 4, 1, 4, 1, 4, 1, 4]);
        for _ in 0..3 {
            // Room for more reads than the two listed, on a slow host too.
            let (_, report) = master.tick(Some(&command), within(30));
            assert!(report.read_attempts >= 3, "{report:?}");
            assert_eq!(
                report.reads,
                report.read_attempts - report.failed_reads,
                "every read slot went to a different servo: {report:?}"
            );
        }
    }

    #[test]
    fn a_servo_is_gone_after_five_tried_ticks_then_tried_once_a_tick() {
        let robot = RobotModel::default();
        let id = robot.servo_id(17);
        let rig = rig("gone", Faults::default(), |_| {});
        let mut master = start(&rig).unwrap();
        // RR tibia stops answering reads (status return level 0: pings only).
        rig.chain
            .lock()
            .unwrap()
            .servo_mut(id)
            .unwrap()
            .set(reg::STATUS_RETURN_LEVEL, 0);
        // One tick reads it (both tries fail): no news yet.
        let (state, _) = master.tick(Some(&hold(&master, &[17])), within(40));
        assert!(!state.servos[17].fresh.get());
        assert!(!state.servos[17].unresponsive.get());
        // ...then ticks too short to reach it: no news about it.
        let others = hold(&master, &[0, 1, 2]);
        for _ in 0..GONE_AFTER_FAILED_TICKS + 2 {
            master.tick(Some(&others), within(3));
        }
        assert!(!master.gone(17), "reported gone after 1 failed tick");
        // Five ticks in a row that tried it and got no reply: gone.
        let it = hold(&master, &[17]);
        for tried in 2..=GONE_AFTER_FAILED_TICKS {
            let (state, _) = master.tick(Some(&it), within(40));
            // The state says so with the log line, not before.
            assert_eq!(
                state.servos[17].unresponsive.get(),
                tried == GONE_AFTER_FAILED_TICKS
            );
        }
        assert!(master.gone(17));
        // Once gone it is tried once a tick, not twice, and a reply that
        // comes back is taken.
        // (A host stall can fail other reads of a tick at their deadline:
        // one of three ticks with exactly one failure among several reads
        // shows it, as a servo tried twice fails twice in every tick.)
        let reports: Vec<TickReport> = (0..3)
            .map(|_| master.tick(Some(&it), within(40)).1)
            .collect();
        assert!(
            reports.iter().all(|r| r.failed_reads >= 1)
                && reports
                    .iter()
                    .any(|r| r.read_attempts >= 2 && r.failed_reads == 1),
            "{reports:?}"
        );
        rig.chain
            .lock()
            .unwrap()
            .servo_mut(id)
            .unwrap()
            .set(reg::STATUS_RETURN_LEVEL, 2);
        let (state, _) = master.tick(Some(&it), within(40));
        assert!(state.servos[17].fresh.get());
        assert!(!state.servos[17].unresponsive.get());
        assert!(!master.gone(17));
    }

    #[test]
    fn torque_mask_changes_reach_every_servo() {
        let robot = RobotModel::default();
        let rig = rig("torque", Faults::default(), |_| {});
        let mut master = start(&rig).unwrap();
        master.hold_posture().unwrap();
        // Relax the left legs (joints 0..9) at once: nine servos change.
        let mut command = hold(&master, &[]);
        command.relax_mask = 0x1FF;
        let (state, _) = master.tick(Some(&command), within(30));
        let chain = rig.chain.lock().unwrap();
        for j in 0..NUM_JOINTS {
            let servo = chain.servos.iter().find(|s| s.id() == robot.servo_id(j));
            let enabled = servo.unwrap().get(reg::TORQUE_ENABLE);
            assert_eq!(enabled, u16::from(j >= 9), "joint {j}");
            assert_eq!(state.servos[j].torque_enabled.get(), j >= 9);
        }
    }

    #[test]
    fn commanded_torque_limits_reach_their_servos_and_a_relaxed_one_gets_it_back_on() {
        // A robot file that allows 800 of 1023.
        let mut robot = RobotModel::default();
        robot.servo.torque_limit_units = 800;
        let full = robot.servo.torque_limit_units;
        let rig = rig("limits", Faults::default(), |_| {});
        let link = crate::link::open(rig.link.to_str().unwrap(), 1_000_000).unwrap();
        let mut master = BusMaster::start(link, robot.clone(), &config()).unwrap();
        master.hold_posture().unwrap();
        let limit_of = |j: usize| {
            let chain = rig.chain.lock().unwrap();
            let id = robot.servo_id(j);
            chain
                .servos
                .iter()
                .find(|s| s.id() == id)
                .unwrap()
                .get(reg::TORQUE_LIMIT)
        };
        // Femur 1 capped at half drive; the others asked for full drive,
        // more than the robot file allows (kept at its limit); femur 7
        // sent 0 (refused).
        let mut command = hold(&master, &[]);
        command.torque_limit_units[1] = 512;
        command.torque_limit_units[7] = 0;
        master.tick(Some(&command), within(30));
        for j in 0..NUM_JOINTS {
            assert_eq!(limit_of(j), if j == 1 { 512 } else { full }, "joint {j}");
        }
        // Relaxed while its cap changes: written only with the torque back on.
        command.relax_mask = 1 << 1;
        command.torque_limit_units[1] = 300;
        master.tick(Some(&command), within(30));
        assert_eq!(limit_of(1), 512);
        command.relax_mask = 0;
        master.tick(Some(&command), within(30));
        assert_eq!(limit_of(1), 300);
        // Full drive again: the robot file's limit.
        command.torque_limit_units[1] = 1023;
        master.tick(Some(&command), within(30));
        assert_eq!(limit_of(1), full);
    }

    #[test]
    fn a_new_torque_limit_does_not_end_an_alarm_shutdown_the_gait_has_not_cycled() {
        let robot = RobotModel::default();
        let id = robot.servo_id(1);
        let rig = rig("shutdown", Faults::default(), |_| {});
        let mut master = start(&rig).unwrap();
        master.hold_posture().unwrap();
        let limit = || {
            rig.chain
                .lock()
                .unwrap()
                .servo_mut(id)
                .unwrap()
                .get(reg::TORQUE_LIMIT)
        };
        // Femur 1 overloads: Alarm Shutdown leaves its Torque Limit at 0.
        {
            let mut chain = rig.chain.lock().unwrap();
            chain.servo_mut(id).unwrap().set_condition(120, 40, true);
            chain.servo_mut(id).unwrap().set_condition(120, 40, false);
        }
        assert_eq!(limit(), 0);
        // Read with its overload bit, then capped: nothing written.
        let mut command = hold(&master, &[1]);
        let (state, _) = master.tick(Some(&command), within(30));
        assert_ne!(state.servos[1].status_error_bits & StatusError::OVERLOAD, 0);
        command.torque_limit_units[1] = 512;
        master.tick(Some(&command), within(30));
        assert_eq!(limit(), 0);
        // The gait's relief cycles the torque: the cap goes on with it.
        command.relax_mask = 1 << 1;
        master.tick(Some(&command), within(30));
        command.relax_mask = 0;
        master.tick(Some(&command), within(30));
        assert_eq!(limit(), 512);
    }

    #[test]
    fn a_noise_burst_before_every_reply_loses_nothing() {
        let faults = Faults {
            noise_every: Some(1),
            ..Faults::default()
        };
        let rig = rig("noise", faults, |_| {});
        let mut master = start(&rig).expect("start-up through the noise");
        // Were a burst to cost its reply, every read would fail. A host
        // that stalls may still lose one to its deadline (CI: 1 of 5 in a
        // 30 ms tick, reads costing 1.5x the model), so over three ticks
        // nearly all succeed, not each.
        let (mut reads, mut attempts, mut failed) = (0, 0, 0);
        for _ in 0..3 {
            let (_, report) = master.tick(None, within(30));
            reads += report.reads;
            attempts += report.read_attempts;
            failed += report.failed_reads;
        }
        assert!(
            failed * 4 <= attempts,
            "{failed} of {attempts} reads failed"
        );
        assert!(reads > 5, "{reads} reads in three ticks");
    }

    #[test]
    fn settings_lost_on_the_line_are_written_again_until_taken() {
        let robot = RobotModel::default();
        // Every 5th request lost: some return-delay WRITEs and some of the
        // six broadcast settings never reach their servos.
        let faults = Faults {
            lose_request_every: Some(5),
            ..Faults::default()
        };
        let rig = rig("lost", faults, |_| {});
        drop(start(&rig).expect("start-up through lost requests"));
        let chain = rig.chain.lock().unwrap();
        let servo = &robot.servo;
        for j in 0..NUM_JOINTS {
            let s = chain.servos.iter().find(|s| s.id() == robot.servo_id(j));
            let s = s.unwrap();
            assert_eq!(s.get(reg::RETURN_DELAY_TIME), 0, "joint {j}");
            assert_eq!(
                s.get(reg::CW_COMPLIANCE_MARGIN),
                servo.compliance_margin_units,
                "joint {j}"
            );
            assert_eq!(
                s.get(reg::CCW_COMPLIANCE_SLOPE),
                servo.compliance_slope_units,
                "joint {j}"
            );
            assert_eq!(
                s.get(reg::TORQUE_LIMIT),
                servo.torque_limit_units,
                "joint {j}"
            );
            assert_eq!(s.get(reg::PUNCH), servo.punch_units, "joint {j}");
        }
    }

    #[test]
    fn the_return_delay_is_written_only_where_it_differs() {
        let robot = RobotModel::default();
        let ids: Vec<u8> = (0..NUM_JOINTS).map(|j| robot.servo_id(j)).collect();
        // One servo already has the wanted delay.
        let rig = rig("eeprom", Faults::default(), |c| {
            c.servo_mut(ids[0]).unwrap().set(reg::RETURN_DELAY_TIME, 0);
        });
        drop(start(&rig).unwrap());
        drop(start(&rig).unwrap());
        let chain = rig.chain.lock().unwrap();
        for (j, &id) in ids.iter().enumerate() {
            let servo = chain.servos.iter().find(|s| s.id() == id).unwrap();
            assert_eq!(servo.get(reg::RETURN_DELAY_TIME), 0, "joint {j}");
            let want = u32::from(j != 0);
            assert_eq!(servo.eeprom_writes(), want, "joint {j}");
        }
    }

    #[test]
    fn a_setting_a_servo_did_not_take_stops_start_up() {
        let robot = RobotModel::default();
        let id = robot.servo_id(5);
        // A locked servo refuses punch (address 48 is outside 24..=35).
        let rig = rig("lock", Faults::default(), |c| {
            let servo = c.servo_mut(id).unwrap();
            servo.set(reg::RETURN_DELAY_TIME, 0);
            servo.set(reg::LOCK, 1);
            servo.set(reg::PUNCH, 100);
        });
        let err = start(&rig).err().expect("start-up must fail");
        assert!(
            err.contains("LF tibia") || err.contains(&format!("(ID {id})")),
            "{err}"
        );
        assert!(err.contains("punch wrote 32, reads 100"), "{err}");
    }

    #[test]
    fn error_bits_are_reported() {
        let robot = RobotModel::default();
        let id = robot.servo_id(2);
        let faults = Faults {
            error_bits: vec![(id, StatusError::OVERHEATING)],
            ..Faults::default()
        };
        let rig = rig("bits", faults, |_| {});
        let mut master = start(&rig).unwrap();
        let (state, _) = master.tick(Some(&hold(&master, &[2])), within(30));
        assert_eq!(state.servos[2].status_error_bits, StatusError::OVERHEATING);
    }

    #[test]
    fn voltage_and_temperature_come_in_the_same_read() {
        let robot = RobotModel::default();
        let id = robot.servo_id(2);
        let rig = rig("health", Faults::default(), |chain| {
            for servo in chain.servos.iter_mut() {
                servo.set_condition(121, 30, false);
            }
            chain.servo_mut(id).unwrap().set_condition(74, 52, false);
        });
        let mut master = start(&rig).unwrap();
        // The chain keeps the conditions set above (nothing updates them).
        let (state, _) = master.tick(Some(&hold(&master, &[2, 1])), within(30));
        assert!(state.servos[2].fresh.get() && state.servos[1].fresh.get());
        assert_eq!(
            (state.servos[2].voltage_dv, state.servos[2].temperature_c),
            (74, 52)
        );
        assert_eq!(
            (state.servos[1].voltage_dv, state.servos[1].temperature_c),
            (121, 30)
        );
    }

    #[test]
    fn relax_turns_every_torque_off() {
        let rig = rig("relax", Faults::default(), |_| {});
        let mut master = start(&rig).unwrap();
        master.hold_posture().unwrap();
        assert!(
            rig.chain
                .lock()
                .unwrap()
                .servos
                .iter()
                .all(|s| s.get(reg::TORQUE_ENABLE) == 1)
        );
        master.relax().unwrap();
        std::thread::sleep(Duration::from_millis(20));
        assert!(
            rig.chain
                .lock()
                .unwrap()
                .servos
                .iter()
                .all(|s| s.get(reg::TORQUE_ENABLE) == 0)
        );
    }
}

//! The simulator as the servo side of the system: it offers exactly the
//! iceoryx2 interface of the bus master (servo state out, joint commands in)
//! plus the ground truth, in one of two clocks.
//!
//! - Real time: a tick every 33 ms of wall time, applying the latest command.
//! - Lockstep: publish the state of tick k, wait for the command of tick k,
//!   then advance, as fast as the CPU allows. Without a command, simulated
//!   time stands still with the last goals held, so a controller that dies
//!   and restarts finds the robot as it left it.

use crate::clock::{RealTimeClock, RealTimeTiming};
use crate::readout::{self, Readout, Sample};
use crate::servo_chain::{self, Chain};
use crate::servo_registers;
use crate::world::{TickInProgress, TickTruth, World};
use hexapod_dynamixel::bus_timing::BusTiming;
use hexapod_dynamixel::command_pipeline::CommandPipeline;
use hexapod_dynamixel::control_table as reg;
use hexapod_dynamixel::protocol::Instruction;
use hexapod_dynamixel::torque_limit;
use hexapod_ipc::messages::{JointCommand, NEVER, ServoClock, ServoState, SimTruth};
use hexapod_ipc::node::{Input, Ipc, IpcError, Output, StatsReporter, Woken};
use hexapod_ipc::topics::{JOINT_COMMAND, Process, SERVO_STATE, SIM_TRUTH};
use hexapod_model::legs::NUM_JOINTS;
use hexapod_model::{TICK_S, ax12};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy)]
pub struct ServerOptions {
    /// Lockstep or real time; each state says which (`ServoState::clock`).
    pub clock: ServoClock,
    pub reads_per_tick: usize,
    /// The bus whose read timing the direct simulator imitates: reads
    /// sample the servos where this bus would, after the goal write.
    pub bus_timing: BusTiming,
    /// The bus master's pipeline delay at this timing (see
    /// `hexapod_dynamixel::command_pipeline`): a tick applies the answer to
    /// the state this many ticks before the last one.
    pub command_lag_ticks: u64,
    /// Fault injection: (ID, units), that servo's Torque Limit register
    /// at start-up instead of the robot file's (until a master rewrites it,
    /// as a torque-on after an Alarm Shutdown does).
    pub torque_limit_fault: Option<(u8, u16)>,
    /// Fault injection: every Nth tick reads one servo fewer
    /// (`Readout::with_short_read_every`).
    pub short_read_every: Option<u64>,
    /// Stop after this many ticks (tests and benchmarks); run forever if None.
    pub max_ticks: Option<u64>,
}

/// The bus the bus master drives by default: 1 Mbaud, return delay 0 (the
/// master writes it), an FTDI adapter's 16 ms latency timer.
pub const DEFAULT_BUS_TIMING: BusTiming = BusTiming {
    baud: 1_000_000,
    return_delay_us: 0,
    latency_timer_ms: 16.0,
};

/// How often a lockstep wait wakes up to look for a shutdown request and to
/// hand the latest state to subscribers that joined meanwhile.
const WAIT_SLICE: Duration = Duration::from_millis(20);
/// The event wait's timeout can overshoot by a scheduler tick (4 ms seen
/// here): in real time it is only used while this much is left before the
/// deadline; the rest is slept (and spun) precisely.
const COARSE_WAIT_MARGIN: Duration = Duration::from_millis(5);

/// Why the server stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stopped {
    Shutdown,
    MaxTicks,
}

/// Counts what `serve` did, for the caller's report.
#[derive(Debug, Clone, Copy, Default)]
pub struct ServeSummary {
    pub ticks: u64,
    pub rejected_goals: u64,
    pub late_ticks: u64,
    /// Lockstep: wall time spent simulating ticks (physics, servo model,
    /// reads, publishing) and waiting for the controllers' answers.
    pub stepping: Duration,
    pub waiting: Duration,
}

/// The simulated robot as the servo side: the world, what its servos
/// last reported, and the ports it talks through.
struct ServoSide<'w> {
    world: &'w mut World,
    /// The servos' register files: the same firmware model the virtual
    /// chain runs (Alarm Shutdown, error bits, present values).
    chain: Chain,
    supply_dv: u8,
    /// Joints the last command relaxed: a joint leaving the mask gets its
    /// torque back (Torque Enable and the torque limit written, as the
    /// bus master does).
    relax_mask: u32,
    /// The torque limit last written to each servo from a command (the
    /// robot file's at start): a new one is written when it changes.
    torque_limit_units: [u16; NUM_JOINTS],
    bus_timing: BusTiming,
    readout: Readout,
    states: Output<ServoState>,
    truths: Output<SimTruth>,
    commands: Input<JointCommand>,
    pipeline: CommandPipeline<JointCommand>,
    stats: StatsReporter,
    tick: u64,
    command_tick: u64,
    read_list: Vec<u8>,
    truth: TickTruth,
    summary: ServeSummary,
}

impl<'w> ServoSide<'w> {
    fn open(world: &'w mut World, ipc: &Ipc, options: &ServerOptions) -> Result<Self, IpcError> {
        let (reads_per_tick, bus_timing) = (options.reads_per_tick, options.bus_timing);
        let robot = world.robot().clone();
        let supply_dv = ax12::voltage_dv(robot.servo.supply_voltage_v);
        let ids_and_goals: Vec<(u8, u16)> = (0..NUM_JOINTS)
            .map(|j| {
                (
                    robot.servo_id(j),
                    robot.joint_to_raw_units(j, world.goal_units(j)),
                )
            })
            .collect();
        let mut chain = servo_chain::standing_chain(&ids_and_goals);
        for (j, servo) in chain.servos.iter_mut().enumerate() {
            // The robot file's drive settings, as the bus master configures them.
            let p = &robot.servo;
            for (register, value) in [
                (reg::CW_COMPLIANCE_MARGIN, p.compliance_margin_units),
                (reg::CCW_COMPLIANCE_MARGIN, p.compliance_margin_units),
                (reg::CW_COMPLIANCE_SLOPE, p.compliance_slope_units),
                (reg::CCW_COMPLIANCE_SLOPE, p.compliance_slope_units),
                (reg::TORQUE_LIMIT, p.torque_limit_units),
                (reg::PUNCH, p.punch_units),
            ] {
                servo.set(register, value);
            }
            let present = world.read_position_units(j);
            servo.set(reg::PRESENT_POSITION, robot.joint_to_raw_units(j, present));
            servo.set_condition(supply_dv, world.temperature_c(j), false);
            if let Some((id, units)) = options.torque_limit_fault
                && servo.id() == id
            {
                servo.set(reg::TORQUE_LIMIT, units);
            }
        }
        let mut side = Self {
            world,
            chain,
            supply_dv,
            relax_mask: 0,
            // What a master believes it configured: an injected
            // `torque_limit_fault` is unknown to it (and gone at its next
            // write to that servo).
            torque_limit_units: [robot.servo.torque_limit_units; NUM_JOINTS],
            bus_timing,
            readout: Readout::new(reads_per_tick, options.clock)
                .with_short_read_every(options.short_read_every),
            states: ipc.output(&SERVO_STATE)?,
            truths: ipc.output(&SIM_TRUTH)?,
            commands: ipc.input(&JOINT_COMMAND)?,
            pipeline: CommandPipeline::new(options.command_lag_ticks),
            stats: StatsReporter::of(ipc, Process::Sim)?,
            tick: 0,
            command_tick: NEVER,
            read_list: Vec::new(),
            truth: TickTruth::default(),
            summary: ServeSummary::default(),
        };
        // Start-up: every servo read once, as the bus master does before any goal.
        let (world, chain) = (&*side.world, &side.chain);
        side.readout
            .read_all(side.tick, |j| sample(world, chain, j, 0));
        side.publish()?;
        Ok(side)
    }

    fn publish(&self) -> Result<(), IpcError> {
        let goals: [u16; NUM_JOINTS] = std::array::from_fn(|j| self.world.goal_units(j));
        let torque: [bool; NUM_JOINTS] = std::array::from_fn(|j| self.world.torque_enabled(j));
        // The truth first: whoever wakes on the state finds the truth of
        // the same tick already there.
        self.truths
            .send(sim_truth(self.world, self.tick, &self.truth))?;
        self.states.send(self.readout.state(
            self.tick,
            self.world.time_s(),
            self.command_tick,
            &goals,
            &torque,
        ))
    }

    /// One tick: the command's goals (if any), then the physics step by
    /// step through the servos' registers, the reads of its read list each
    /// at the physics step where the bus would take it, the state published.
    fn step(&mut self, command: Option<JointCommand>) -> Result<(), IpcError> {
        if let Some(command) = command {
            self.summary.rejected_goals += self.apply_command(&command);
            self.command_tick = command.tick;
            self.read_list.clear();
            self.read_list.extend_from_slice(command.reads());
        }
        self.readout.begin_tick();
        let planned = self.readout.planned(&self.read_list);
        let substeps = self.world.settings().substeps;
        let step_s = TICK_S / substeps as f64;
        // Each read at the physics step boundary nearest its moment.
        let moments_s = readout::read_moments_s(&self.bus_timing, planned.len());
        let at_step: Vec<usize> = moments_s
            .iter()
            .map(|&t| ((t / step_s).round() as usize).min(substeps))
            .collect();
        let mut in_progress = TickInProgress::default();
        let mut next_read = 0;
        for step in 0..=substeps {
            while next_read < planned.len() && at_step[next_read] == step {
                let joint = planned[next_read];
                // Stamped with the bus's moment (what a bus master would
                // stamp), not the physics step it is rounded to.
                let after_us = (moments_s[next_read] * 1e6).round() as u32;
                let reading = sample(self.world, &self.chain, joint, after_us);
                self.readout.read(self.tick + 1, joint, reading);
                next_read += 1;
            }
            if step == substeps {
                break;
            }
            servo_registers::apply_registers(self.world, &mut self.chain);
            self.world.step_physics(&mut in_progress);
            servo_registers::update_registers(
                self.world,
                &mut self.chain,
                &in_progress,
                self.supply_dv,
            );
        }
        self.truth = self.world.finish_tick(in_progress);
        self.tick += 1;
        self.publish()?;
        self.summary.ticks = self.tick;
        Ok(())
    }

    /// A command's goals and torque mask into the servos' registers, as the
    /// bus master writes them. Returns how many goals were refused (NaN or
    /// infinite: the previous goal is kept, as the bus master does).
    fn apply_command(&mut self, command: &JointCommand) -> u64 {
        let mut rejected = 0;
        let robot = self.world.robot().clone();
        for (j, &goal) in command.goal_rad.iter().enumerate() {
            let relaxed = command.relax_mask & (1 << j) != 0;
            let was_relaxed = self.relax_mask & (1 << j) != 0;
            if goal.is_finite() {
                // Clamped to the joint's limits as the angle-limit registers would.
                self.world
                    .set_goal_units(j, ax12::rad_to_units(f64::from(goal)));
            } else {
                rejected += 1;
            }
            let goal_raw = robot.joint_to_raw_units(j, self.world.goal_units(j));
            let Some(servo) = self.chain.servo_mut(robot.servo_id(j)) else {
                continue;
            };
            servo.set(reg::GOAL_POSITION, goal_raw);
            servo.set(reg::TORQUE_ENABLE, u16::from(!relaxed));
            // Written as the bus master writes it (`torque_limit` has the rule).
            let known = torque_limit::ServoTorque {
                in_force_units: self.torque_limit_units[j],
                torque_was_on: !was_relaxed,
                torque_on: !relaxed,
                error_bits: self.readout.last_error_bits(j),
            };
            if let Some(limit) = torque_limit::limit_to_write(
                command.torque_limit_units[j],
                robot.servo.torque_limit_units,
                known,
            ) {
                servo.handle(
                    robot.servo_id(j),
                    &Instruction::Write {
                        address: reg::TORQUE_LIMIT.address,
                        data: limit.to_le_bytes().to_vec(),
                    },
                );
                self.torque_limit_units[j] = limit;
            }
        }
        self.relax_mask = command.relax_mask;
        rejected
    }

    fn done(&self, options: &ServerOptions, shutdown: &AtomicBool) -> Option<Stopped> {
        if shutdown.load(Ordering::Relaxed) {
            Some(Stopped::Shutdown)
        } else if options.max_ticks.is_some_and(|max| self.tick >= max) {
            Some(Stopped::MaxTicks)
        } else {
            None
        }
    }

    /// Waits for the command answering the current tick; `None` on
    /// shutdown. Commands for other ticks are stale (a controller catching
    /// up) and are skipped.
    fn wait_for_answer(&self, shutdown: &AtomicBool) -> Result<Option<JointCommand>, IpcError> {
        let tick = self.tick;
        loop {
            if let Some(c) = self
                .commands
                .wait_for(Instant::now() + WAIT_SLICE, |c| c.tick == tick)?
            {
                return Ok(Some(c));
            }
            if shutdown.load(Ordering::Relaxed) {
                return Ok(None);
            }
            // A subscriber that joined while we wait gets the latest state now.
            self.states.update_connections()?;
            self.truths.update_connections()?;
        }
    }
}

/// Runs the servo side until shutdown (or `max_ticks`).
pub fn serve(
    world: &mut World,
    ipc: &Ipc,
    options: ServerOptions,
    shutdown: &AtomicBool,
) -> Result<(Stopped, ServeSummary), IpcError> {
    let mut side = ServoSide::open(world, ipc, &options)?;
    let stopped = match options.clock {
        ServoClock::Lockstep => serve_lockstep(&mut side, &options, shutdown)?,
        ServoClock::RealTime => serve_realtime(&mut side, &options, shutdown)?,
    };
    eprintln!("hexapod-sim: {}", side.pipeline.summary());
    Ok((stopped, side.summary))
}

/// Publish tick k, wait for the command answering it, step: as fast as the
/// controllers answer. Without a command simulated time stands still.
fn serve_lockstep(
    side: &mut ServoSide,
    options: &ServerOptions,
    shutdown: &AtomicBool,
) -> Result<Stopped, IpcError> {
    loop {
        if let Some(stopped) = side.done(options, shutdown) {
            return Ok(stopped);
        }
        let waited = Instant::now();
        let answer = side.wait_for_answer(shutdown)?;
        side.summary.waiting += waited.elapsed();
        let Some(answer) = answer else {
            return Ok(Stopped::Shutdown);
        };
        side.pipeline.offer(answer.tick, answer.sender_pid, answer);
        let command = side.pipeline.take(side.tick);
        let started = Instant::now();
        side.step(command)?;
        let cycle = started.elapsed();
        side.summary.stepping += cycle;
        side.stats.report(side.tick, cycle)?;
    }
}

/// A tick every 33 ms of wall time with the newest command; measures the
/// period, its jitter and the state-to-command latency.
fn serve_realtime(
    side: &mut ServoSide,
    options: &ServerOptions,
    shutdown: &AtomicBool,
) -> Result<Stopped, IpcError> {
    let mut clock = RealTimeClock::start();
    let mut timing = RealTimeTiming::default();
    let stopped = loop {
        if let Some(stopped) = side.done(options, shutdown) {
            break stopped;
        }
        while let Some(c) = side.commands.next()? {
            side.pipeline.offer(c.tick, c.sender_pid, c);
        }
        let command = side.pipeline.take(side.tick);
        let started = clock.tick_started(&mut timing);
        side.step(command)?;
        let published = Instant::now();
        let cycle = started.elapsed();
        if clock.missed_deadline() {
            side.summary.late_ticks += 1;
            side.stats.count_late();
        } else {
            // Wait for the command answering this tick (its latency is
            // measured), keep the newest for the next tick.
            let mut answered = false;
            while !answered {
                let Some(left) = clock.time_left().checked_sub(COARSE_WAIT_MARGIN) else {
                    break;
                };
                if side.commands.wait(left)? == Woken::Interrupted {
                    break;
                }
                while let Some(c) = side.commands.next()? {
                    if c.tick == side.tick && !answered {
                        answered = true;
                        timing.latencies_s.push(published.elapsed().as_secs_f64());
                    }
                    side.pipeline.offer(c.tick, c.sender_pid, c);
                }
            }
            clock.sleep_to_deadline();
        }
        side.stats.report(side.tick, cycle)?;
    };
    timing.report();
    Ok(stopped)
}

/// One read of a joint from its register file, as the bus master decodes it.
fn sample(world: &World, chain: &Chain, joint: usize, sampled_after_goal_us: u32) -> Sample {
    let robot = world.robot();
    let id = robot.servo_id(joint);
    let servo = chain
        .servos
        .iter()
        .find(|s| s.id() == id)
        .expect("every joint has its servo");
    Sample {
        present_units: robot.raw_to_joint_units(joint, servo.get(reg::PRESENT_POSITION)),
        load_raw: robot.raw_to_joint_load(joint, servo.get(reg::PRESENT_LOAD)),
        voltage_dv: servo.get(reg::PRESENT_VOLTAGE) as u8,
        temperature_c: servo.get(reg::PRESENT_TEMPERATURE) as u8,
        status_error_bits: servo.status_error_bits(),
        sampled_after_goal_us,
    }
}

/// The ground-truth message of a tick.
pub fn sim_truth(world: &World, tick: u64, truth: &TickTruth) -> SimTruth {
    let (position, orientation) = world.body_pose();
    let v = world.body_velocity_m_s();
    let q = orientation.quaternion();
    SimTruth {
        tick,
        time_s: world.time_s(),
        body_position_m: [position.x, position.y, position.z],
        body_orientation_xyzw: [q.i, q.j, q.k, q.w],
        body_velocity_m_s: [v.x as f32, v.y as f32, v.z as f32],
        foot_force_n: truth.foot_force_n,
        servo_torque_nm: truth.servo_torque_nm,
        joint_angle_rad: std::array::from_fn(|j| world.joint_angle_rad(j) as f32),
        foot_contact: truth.foot_contact.map(Into::into),
        body_contact: truth.body_contact.into(),
        shin_contact: truth.shin_contact.into(),
        foot_slip_m: truth.foot_slip_m,
        foot_position_m: truth.foot_position_m,
        fewest_feet_down: truth.fewest_feet_down as u8,
    }
}

//! The simulator behind a virtual AX-12A chain on a pty
//! (`hexapod-sim --serve-pty PATH`): a bus master drives the simulated robot
//! through real Protocol 1.0 bytes. Real-time clock only, as a real bus is.
//! The servo state is the bus master's to publish; the sim publishes ground
//! truth only.

use crate::server::sim_truth;
use crate::servo_chain::{self, Faults};
use crate::servo_registers;
use crate::step_pacer::StepPacer;
use crate::world::{TickInProgress, TickTruth, World};
use hexapod_dynamixel::bus_timing::BusTiming;
use hexapod_ipc::node::Ipc;
use hexapod_ipc::topics::SIM_TRUTH;
use hexapod_model::TICK_S;
use hexapod_model::ax12;
use hexapod_model::legs::NUM_JOINTS;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// SCHED_FIFO priority of the physics loop: below the bus master's (20),
/// so that a physics step never delays a read and costs the tick its
/// second one at 16 ms latency (seen at 25: one read a tick), and below
/// the chain thread's (30), which must answer reads mid-step; above every
/// process at normal priority.
const PHYSICS_PRIORITY: i32 = 15;

/// How far behind the wall clock the physics still makes up after a stall:
/// ten ticks. Beyond it the stall is given up (`StepPacer`).
const MAX_BACKLOG: Duration = Duration::from_millis(330);

pub fn serve_pty(
    world: &mut World,
    ipc: &Ipc,
    link: &Path,
    timing: BusTiming,
    faults: Faults,
    shutdown: &AtomicBool,
    max_ticks: Option<u64>,
) -> Result<u64, String> {
    let robot = world.robot().clone();
    let ids_and_goals: Vec<(u8, u16)> = (0..NUM_JOINTS)
        .map(|j| {
            (
                robot.servo_id(j),
                robot.joint_to_raw_units(j, world.goal_units(j)),
            )
        })
        .collect();
    let chain = Arc::new(Mutex::new(servo_chain::standing_chain(&ids_and_goals)));
    let supply_dv = ax12::voltage_dv(
        faults
            .supply_voltage_v
            .unwrap_or(robot.servo.supply_voltage_v),
    );
    let sag = faults
        .supply_sag
        .map(|(at_s, v)| (at_s, ax12::voltage_dv(v)));
    let ambient_c = robot.servo.ambient_temperature_c;
    // The servos see the supply from power-on, before the first physics step.
    {
        let mut c = chain.lock().map_err(|_| "chain lock poisoned")?;
        for servo in c.servos.iter_mut() {
            servo.set_condition(supply_dv, ambient_c, false);
        }
    }
    let _pty = servo_chain::serve(link, chain.clone(), timing, faults)?;
    eprintln!("hexapod-sim: virtual AX-12A chain on {}", link.display());
    let truths = ipc.output(&SIM_TRUTH).map_err(|e| e.to_string())?;
    let mut tick = 0u64;
    // Tick 0 is the world as it starts, as in lockstep: a judge counts the
    // ticks from 0 and took a missing tick 0 for a lost sample (every
    // via-bus trial reported `missed_ticks` 1).
    truths
        .send(sim_truth(world, tick, &TickTruth::default()))
        .map_err(|e| e.to_string())?;
    // A real servo's present position changes continuously: the physics
    // runs step by step on the wall clock and the registers follow every
    // step, so a read sees the servo as it was at most one step ago.
    let substeps = world.settings().substeps;
    let step_wall = Duration::from_secs_f64(TICK_S / substeps as f64);
    // A physics step that runs late lets the simulated servos fall behind
    // the wall clock the bus master reads them by: on a busy machine they
    // look slower than they are, and their lag reads as contacts. Real
    // servos never wait for a CPU, so the physics asks for real-time
    // scheduling too, below the bus master and the chain thread.
    if let Err(e) = hexapod_dynamixel::bus_timing::request_realtime_priority(PHYSICS_PRIORITY) {
        eprintln!(
            "hexapod-sim: warning: physics: {e}; on a busy machine it may fall behind real time"
        );
    }
    let mut pacer = StepPacer::new(Instant::now(), step_wall, MAX_BACKLOG);
    while !shutdown.load(Ordering::Relaxed) && max_ticks.is_none_or(|m| tick < m) {
        let mut in_progress = TickInProgress::default();
        for _ in 0..substeps {
            {
                let mut c = chain.lock().map_err(|_| "chain lock poisoned")?;
                servo_registers::apply_registers(world, &mut c);
            }
            world.step_physics(&mut in_progress);
            {
                let mut c = chain.lock().map_err(|_| "chain lock poisoned")?;
                let supply_now_dv = match sag {
                    Some((at_s, sagged_dv)) if world.time_s() >= at_s => sagged_dv,
                    _ => supply_dv,
                };
                servo_registers::update_registers(world, &mut c, &in_progress, supply_now_dv);
            }
            let wait = pacer.after_step(Instant::now());
            if !wait.is_zero() {
                std::thread::sleep(wait);
            }
        }
        let truth = world.finish_tick(in_progress);
        tick += 1;
        truths
            .send(sim_truth(world, tick, &truth))
            .map_err(|e| e.to_string())?;
    }
    eprintln!("hexapod-sim: {}", pacer.summary());
    Ok(tick)
}

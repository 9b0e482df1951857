//! `hexapod-sim`: the physics simulator process.

use clap::{Parser, ValueEnum};
use hexapod_ipc::messages::ServoClock;
use hexapod_ipc::node::Ipc;
use hexapod_ipc::service::{BoxError, main_of};
use hexapod_ipc::topics::ServiceNames;
use hexapod_model::robot::RobotModel;
use hexapod_model::scenario::Scenario;
use hexapod_sim::server::{self, ServerOptions, Stopped};
use hexapod_sim::stand;
use hexapod_sim::world::{PhysicsSettings, World};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ClockArg {
    /// A tick every 33 ms of wall time; the latest command applies.
    Realtime,
    /// Advance only with the command of the current tick, as fast as possible.
    Lockstep,
}

/// The PhantomX physics simulator. It stands in for the servo bus: the same
/// iceoryx2 services as `hexapod-bus`, plus ground truth for judges.
#[derive(Debug, Parser)]
#[command(name = "hexapod-sim", version)]
struct Args {
    /// Terrain: a built-in name (flat, incline, stairs, blocks, rough) or a scenario file.
    #[arg(long, default_value = "flat")]
    scenario: String,
    /// Robot file whose keys override the PhantomX defaults.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Stand check: hold the default stance for this many simulated seconds,
    /// print a JSON report as the last line and exit (no other process needed).
    #[arg(long, value_name = "SECONDS")]
    stand: Option<f64>,
    /// Clock mode when serving.
    #[arg(long, value_enum, default_value = "realtime")]
    clock: ClockArg,
    /// Servos whose present position is refreshed per tick (the bus's read
    /// limit). Default: as many as the latency timer fits (2 at 16 ms, 18
    /// at 1 ms), as the bus master would read.
    #[arg(long)]
    reads_per_tick: Option<usize>,
    /// Physics steps per 33 ms tick.
    #[arg(long, default_value_t = PhysicsSettings::default().substeps)]
    substeps: usize,
    /// Solver iterations per physics step.
    #[arg(long, default_value_t = PhysicsSettings::default().solver_iterations)]
    solver_iterations: usize,
    /// Gauss-Seidel passes in each solver iteration.
    #[arg(long, default_value_t = PhysicsSettings::default().pgs_iterations)]
    pgs_iterations: usize,
    /// Stop after this many ticks.
    #[arg(long)]
    max_ticks: Option<u64>,
    /// Serve a virtual AX-12A chain on a pseudo-terminal linked at PATH
    /// instead of the iceoryx2 servo interface: `hexapod-bus --port PATH`
    /// then drives the simulated robot (real-time clock).
    #[arg(long, value_name = "PATH")]
    serve_pty: Option<PathBuf>,
    /// Baud rate the virtual chain's timing models (and the direct
    /// simulator's read moments).
    #[arg(long, default_value_t = 1_000_000)]
    baud: u32,
    /// USB adapter latency timer the virtual chain models, and after which
    /// the direct simulator's reads sample the servos (FTDI default 16 ms).
    #[arg(long, default_value_t = 16.0)]
    latency_timer_ms: f64,
    /// Ticks between a state and the tick that applies its answer, 0 or 1.
    /// Default: the lag a bus master has at this baud, latency and read
    /// count (`hexapod_dynamixel::command_pipeline::lag_ticks_for`): 1 at
    /// 16 ms with two reads, whose reads fill the tick. So the direct and
    /// the bus paths see the same delay. `0` is the kinder simulator of
    /// before, each answer applied at the next tick.
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=1))]
    command_lag_ticks: Option<u64>,
    /// Fault injection: drop every Nth reply of the virtual chain.
    #[arg(long, value_name = "N")]
    fault_drop_every: Option<u32>,
    /// Fault injection: corrupt the checksum of every Nth reply.
    #[arg(long, value_name = "N")]
    fault_corrupt_every: Option<u32>,
    /// Fault injection: servo IDs absent from the chain (comma separated).
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    fault_missing: Vec<u8>,
    /// Fault injection: ID@SECONDS, the servo stops answering after that long.
    #[arg(long, value_name = "ID@S", value_parser = parse_vanish)]
    fault_vanish: Vec<(u8, f64)>,
    /// Fault injection: a burst of line noise with a corrupt frame before
    /// every Nth reply.
    #[arg(long, value_name = "N")]
    fault_noise_every: Option<u32>,
    /// Fault injection: every Nth request is lost on the line (the servo
    /// ignores it, as it ignores a packet noise corrupted).
    #[arg(long, value_name = "N")]
    fault_lose_request_every: Option<u32>,
    /// Supply voltage the virtual chain's servos see (default 12 V).
    #[arg(long, value_name = "VOLTS")]
    supply_voltage_v: Option<f64>,
    /// Fault injection: ID:BITS, error bits (decimal) set in that servo's replies.
    #[arg(long, value_name = "ID:BITS", value_parser = parse_error_bits)]
    fault_error_bits: Vec<(u8, u8)>,
    /// Fault injection: S:VOLTS, after S simulated seconds the virtual
    /// chain's supply drops to VOLTS.
    #[arg(long, value_name = "S:VOLTS", value_parser = parse_supply_sag)]
    fault_supply_sag_at: Option<(f64, f64)>,
    /// Fault injection: ID:FRACTION, that servo's stall torque is FRACTION
    /// (0 to 1) of the robot file's (a weak or worn servo; real physics, in
    /// the direct simulator and the virtual chain alike).
    #[arg(long, value_name = "ID:FRACTION", value_parser = parse_weak_servo)]
    fault_weak_servo: Vec<(u8, f64)>,
    /// Fault injection (direct simulator): ID:UNITS, that servo's Torque
    /// Limit register at start-up (a misconfigured servo), until a master
    /// writes a new one (a torque-on after Alarm Shutdown does).
    #[arg(long, value_name = "ID:UNITS", value_parser = parse_torque_limit)]
    fault_torque_limit: Option<(u8, u16)>,
    /// Fault injection (direct simulator): every Nth tick reads one servo
    /// fewer than `--reads-per-tick`, as a bus master does when a tick's
    /// last read would not fit before its deadline (host jitter at 16 ms).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    fault_short_read_every: Option<u64>,
    /// A randomised robot and world drawn from SEED (masses, centre of
    /// mass, friction, servo strength, gearbox friction, backlash,
    /// calibration errors, rough-terrain and encoder-noise seeds; ranges in
    /// `hexapod_model::randomize`). Only the simulated robot changes: the
    /// controllers keep the nominal robot file.
    #[arg(long, value_name = "SEED")]
    randomize: Option<u64>,
}

fn parse_torque_limit(text: &str) -> Result<(u8, u16), String> {
    let (id, units) = text.split_once(':').ok_or("expected ID:UNITS")?;
    let id: u8 = id.parse().map_err(|e| format!("ID: {e}"))?;
    let units: u16 = units.parse().map_err(|e| format!("units: {e}"))?;
    if units > 1023 {
        return Err(format!("units must be at most 1023, got {units}"));
    }
    Ok((id, units))
}

fn parse_weak_servo(text: &str) -> Result<(u8, f64), String> {
    let (id, fraction) = text.split_once(':').ok_or("expected ID:FRACTION")?;
    let id: u8 = id.parse().map_err(|e| format!("ID: {e}"))?;
    let fraction: f64 = fraction.parse().map_err(|e| format!("fraction: {e}"))?;
    if !(fraction.is_finite() && fraction > 0.0 && fraction <= 1.0) {
        return Err(format!(
            "fraction must be above 0 and at most 1, got {fraction}"
        ));
    }
    Ok((id, fraction))
}

fn parse_supply_sag(text: &str) -> Result<(f64, f64), String> {
    let (at, volts) = text.split_once(':').ok_or("expected SECONDS:VOLTS")?;
    let at: f64 = at.parse().map_err(|e| format!("seconds: {e}"))?;
    let volts: f64 = volts.parse().map_err(|e| format!("volts: {e}"))?;
    if !(at.is_finite() && at >= 0.0) {
        return Err(format!("seconds must be >= 0, got {at}"));
    }
    if !(volts.is_finite() && (0.0..=25.5).contains(&volts)) {
        return Err(format!(
            "volts must be 0 to 25.5 (the register holds 0.1 V steps up to 255), got {volts}"
        ));
    }
    Ok((at, volts))
}

fn parse_vanish(text: &str) -> Result<(u8, f64), String> {
    let (id, at) = text.split_once('@').ok_or("expected ID@SECONDS")?;
    Ok((
        id.parse().map_err(|e| format!("{e}"))?,
        at.parse().map_err(|e| format!("{e}"))?,
    ))
}

fn parse_error_bits(text: &str) -> Result<(u8, u8), String> {
    let (id, bits) = text.split_once(':').ok_or("expected ID:BITS")?;
    Ok((
        id.parse().map_err(|e| format!("{e}"))?,
        bits.parse().map_err(|e| format!("{e}"))?,
    ))
}

fn main() -> ExitCode {
    main_of("hexapod-sim", || run(&Args::parse()))
}

fn run(args: &Args) -> Result<(), BoxError> {
    let mut scenario = Scenario::resolve(&args.scenario)?;
    let mut robot = RobotModel::load_given(args.robot.as_deref())?;
    let variant = args.randomize.map(hexapod_model::randomize::Variant::draw);
    if let Some(variant) = &variant {
        variant.apply_to_robot(&mut robot);
        variant.apply_to_scenario(&mut scenario);
        eprintln!(
            "hexapod-sim: randomised variant {}",
            serde_json::to_string(variant)?
        );
    }
    if args.substeps == 0 || args.solver_iterations == 0 || args.pgs_iterations == 0 {
        return Err(
            "--substeps, --solver-iterations and --pgs-iterations must be at least 1".into(),
        );
    }
    if let Some(reads) = args.reads_per_tick
        && reads > hexapod_model::legs::NUM_JOINTS
    {
        return Err(format!("--reads-per-tick must be at most 18, got {reads}").into());
    }
    let settings = PhysicsSettings {
        substeps: args.substeps,
        solver_iterations: args.solver_iterations,
        pgs_iterations: args.pgs_iterations,
    };
    let mut world = World::new(&robot, &scenario, settings);
    for &(id, fraction) in &args.fault_weak_servo {
        let joint = (0..hexapod_model::legs::NUM_JOINTS)
            .find(|&j| robot.servo_id(j) == id)
            .ok_or_else(|| {
                format!("--fault-weak-servo: no servo with ID {id} in the robot file")
            })?;
        world.set_servo_strength(joint, fraction);
    }
    if let Some(variant) = &variant {
        for joint in 0..hexapod_model::legs::NUM_JOINTS {
            world.scale_servo_strength(joint, variant.stall_torque_scale[joint]);
            world.set_calibration_error_units(joint, variant.calibration_error_units[joint]);
        }
    }
    if !(args.latency_timer_ms.is_finite() && args.latency_timer_ms >= 0.0) || args.baud == 0 {
        return Err("--latency-timer-ms must be >= 0 and --baud > 0".into());
    }
    let bus_timing = hexapod_dynamixel::bus_timing::BusTiming {
        baud: args.baud,
        return_delay_us: 0,
        latency_timer_ms: args.latency_timer_ms,
    };
    let reads_per_tick = args
        .reads_per_tick
        .unwrap_or_else(|| hexapod_sim::readout::reads_per_tick_of(&bus_timing));

    if let Some(seconds) = args.stand {
        if !(seconds.is_finite() && seconds > 0.0) {
            return Err(
                format!("--stand must be a positive number of seconds, got {seconds}").into(),
            );
        }
        let report = stand::run(&mut world, seconds);
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }

    let shutdown = hexapod_ipc::node::shutdown_flag()?;
    let names = ServiceNames::from_env()?;
    let ipc = Ipc::open("sim", names)?;
    if let Some(link) = &args.serve_pty {
        if args.fault_torque_limit.is_some() {
            return Err("--fault-torque-limit is for the direct simulator: on the virtual chain the bus master configures the torque limit".into());
        }
        if args.fault_short_read_every.is_some() {
            return Err("--fault-short-read-every is for the direct simulator: on the virtual chain the bus master reads what its deadline allows".into());
        }
        if args
            .supply_voltage_v
            .is_some_and(|v| !(v.is_finite() && (0.0..=25.5).contains(&v)))
        {
            return Err(
                "--supply-voltage-v must be 0 to 25.5 V (the register holds 0.1 V steps up to 255)"
                    .into(),
            );
        }
        let timing = bus_timing;
        let faults = hexapod_sim::servo_chain::Faults {
            drop_every: args.fault_drop_every,
            corrupt_every: args.fault_corrupt_every,
            missing_ids: args.fault_missing.clone(),
            vanish: args.fault_vanish.clone(),
            error_bits: args.fault_error_bits.clone(),
            noise_every: args.fault_noise_every,
            lose_request_every: args.fault_lose_request_every,
            supply_voltage_v: args.supply_voltage_v,
            supply_sag: args.fault_supply_sag_at,
        };
        let ticks = hexapod_sim::pty_server::serve_pty(
            &mut world,
            &ipc,
            link,
            timing,
            faults,
            &shutdown,
            args.max_ticks,
        )?;
        eprintln!(
            "hexapod-sim: stopped after {ticks} ticks, {:.2} s simulated",
            world.time_s()
        );
        return Ok(());
    }
    let options = ServerOptions {
        clock: match args.clock {
            ClockArg::Realtime => ServoClock::RealTime,
            ClockArg::Lockstep => ServoClock::Lockstep,
        },
        reads_per_tick,
        bus_timing,
        command_lag_ticks: args.command_lag_ticks.unwrap_or_else(|| {
            hexapod_dynamixel::command_pipeline::lag_ticks_for(
                &bus_timing,
                hexapod_dynamixel::bus_timing::SERVO_READ_LENGTH,
                hexapod_model::legs::NUM_JOINTS,
                reads_per_tick,
                hexapod_model::TICK_S,
            )
        }),
        torque_limit_fault: args.fault_torque_limit,
        short_read_every: args.fault_short_read_every,
        max_ticks: args.max_ticks,
    };
    eprintln!(
        "hexapod-sim: scenario {}, {:?} clock, {} reads per tick, a tick applies the answer to the state {} tick(s) before the last one, namespace {}",
        scenario.name,
        args.clock,
        reads_per_tick,
        options.command_lag_ticks,
        ipc.names.namespace()
    );
    let (stopped, summary) = server::serve(&mut world, &ipc, options, &shutdown)?;
    eprintln!(
        "hexapod-sim: stopped ({}) after {} ticks, {:.2} s simulated, {} goals refused, {} late ticks",
        match stopped {
            Stopped::Shutdown => "shutdown",
            Stopped::MaxTicks => "tick limit",
        },
        summary.ticks,
        world.time_s(),
        summary.rejected_goals,
        summary.late_ticks
    );
    if args.clock == ClockArg::Lockstep && summary.ticks > 0 {
        // Where a lockstep tick's wall time went.
        let per_tick_ms = |d: std::time::Duration| d.as_secs_f64() * 1e3 / summary.ticks as f64;
        eprintln!(
            "hexapod-sim: lockstep wall time per tick: {:.3} ms simulating ({:.3} ms of it in rapier), {:.3} ms waiting for the controllers' answers",
            per_tick_ms(summary.stepping),
            per_tick_ms(world.rapier_time()),
            per_tick_ms(summary.waiting)
        );
    }
    Ok(())
}

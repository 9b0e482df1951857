//! `hexapod-bus`: the bus master. Owns the half-duplex AX-12A bus through a
//! serial port (Dynamixel Protocol 1.0) and offers the same iceoryx2 servo
//! interface as the simulator, so the controller cannot tell them apart.
//! Its subcommands bring up a real robot: `scan`, `calibrate`, `check`.

mod calibrate;
mod check;
mod link;
mod master;
mod query;
mod reads_tally;
mod scan;

use clap::{Args as ClapArgs, Parser, Subcommand, ValueEnum};
use hexapod_dynamixel::bus_timing;
use hexapod_dynamixel::command_pipeline::{self, CommandPipeline};
use hexapod_ipc::node::{Ipc, StatsReporter, shutdown_flag};
use hexapod_ipc::service::BoxError;
use hexapod_ipc::topics::{JOINT_COMMAND, Process, SERVO_STATE, ServiceNames};
use hexapod_model::TICK_S;
use hexapod_model::legs::joint_of_index;
use hexapod_model::robot::RobotModel;
use master::{BusMaster, MasterConfig, READ_LENGTH};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum OnExit {
    /// Keep the last goals with torque on: the robot keeps standing.
    Hold,
    /// Torque off on every servo.
    Relax,
}

#[derive(Debug, Parser)]
#[command(
    name = "hexapod-bus",
    version,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: Args,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Ping IDs 0-253 at each baud rate; report every servo found, the robot
    /// file's missing IDs and the unlisted ones, then a JSON summary line.
    /// Exits 1 if a servo of the robot file did not answer.
    Scan {
        #[arg(long)]
        port: String,
        /// Baud rates to scan (repeat the option); the common AX-12A rates
        /// by default.
        #[arg(long)]
        baud: Vec<u32>,
        #[command(flatten)]
        common: Common,
    },
    /// Guided, torque off: the kinematic-zero pose gives the offsets, a
    /// turn of each joint by hand its direction; writes a robot file.
    Calibrate {
        #[arg(long)]
        port: String,
        #[arg(long, default_value_t = 1_000_000)]
        baud: u32,
        /// Robot file to write.
        #[arg(long)]
        out: PathBuf,
        /// Take servo_directions from this robot file instead of asking.
        #[arg(long, value_name = "FILE")]
        directions_from: Option<PathBuf>,
        /// A joint turned by hand must move at least this many units.
        #[arg(long, default_value_t = 20)]
        min_move_units: u16,
        #[command(flatten)]
        common: Common,
    },
    /// Voltage, temperature and error bits of every servo: warns below
    /// 10 V and above 60 C, exits 1 on an error bit or a silent servo.
    Check {
        #[arg(long)]
        port: String,
        #[arg(long, default_value_t = 1_000_000)]
        baud: u32,
        #[command(flatten)]
        common: Common,
    },
}

/// Options every bring-up command takes.
#[derive(Debug, ClapArgs)]
struct Common {
    /// Robot file: servo IDs (and, for calibrate, everything else it keeps).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// The adapter's latency timer when it cannot be read from sysfs.
    #[arg(long, default_value_t = 16.0)]
    latency_timer_ms: f64,
}

#[derive(Debug, ClapArgs)]
struct Args {
    /// Serial device of the servo bus (e.g. /dev/ttyUSB0, or a pty link).
    #[arg(long, required = true)]
    port: Option<String>,
    #[arg(long, default_value_t = 1_000_000)]
    baud: u32,
    /// Robot file: servo IDs, offsets, directions, drive settings.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Go on when some servos do not answer the start-up ping.
    #[arg(long)]
    allow_missing: bool,
    /// What the servos do when the bus master stops.
    #[arg(long, value_enum, default_value = "hold")]
    on_exit: OnExit,
    /// Return delay written to every servo (0 = fastest; factory 500 us).
    #[arg(long, default_value_t = 0)]
    return_delay_us: u32,
    /// The adapter's latency timer when it cannot be read from sysfs.
    #[arg(long, default_value_t = 16.0)]
    latency_timer_ms: f64,
    /// SCHED_FIFO priority of the bus loop (1-99; 0: normal scheduling). A
    /// refusal is a warning.
    #[arg(long, default_value_t = 20)]
    realtime_priority: i32,
    /// Ticks between a state and the tick that applies its answer, 0 or 1;
    /// by default 1 when the reads fill the tick (16 ms latency), else 0.
    /// See `command_pipeline.rs` for why a fixed delay.
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=1))]
    command_lag_ticks: Option<u64>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match &cli.command {
        None => run(&cli.run).map(|()| true),
        Some(command) => bring_up(command),
    };
    match outcome {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(message) => {
            eprintln!("hexapod-bus: error: {message}");
            ExitCode::from(2)
        }
    }
}

/// "LF femur (ID 3)".
pub fn joint_name(robot: &RobotModel, joint: usize) -> String {
    let (leg, kind) = joint_of_index(joint).expect("joint index");
    format!("{leg} {} (ID {})", kind.name(), robot.servo_id(joint))
}

fn load_robot(path: Option<&Path>) -> Result<RobotModel, String> {
    RobotModel::load_given(path).map_err(|e| e.to_string())
}

/// The latency timer in force: set to 1 ms through sysfs where possible,
/// else the one the user gave.
fn latency_timer(port: &str, given_ms: f64) -> f64 {
    match link::request_low_latency(port) {
        Ok(ms) => ms,
        Err(warning) => {
            eprintln!("hexapod-bus: warning: {warning}; assuming a {given_ms} ms latency timer");
            given_ms
        }
    }
}

/// Ok(false): the command ran and found a problem (exit status 1).
fn bring_up(command: &Command) -> Result<bool, BoxError> {
    match command {
        Command::Scan { port, baud, common } => {
            let bauds = if baud.is_empty() {
                scan::COMMON_AX_BAUDS.to_vec()
            } else {
                baud.clone()
            };
            for &b in &bauds {
                bus_timing::validate(b, common.latency_timer_ms, 0)?;
            }
            let robot = load_robot(common.robot.as_deref())?;
            let latency = latency_timer(port, common.latency_timer_ms);
            Ok(scan::run(port, &bauds, &robot, latency)?)
        }
        Command::Calibrate {
            port,
            baud,
            out,
            directions_from,
            min_move_units,
            common,
        } => {
            bus_timing::validate(*baud, common.latency_timer_ms, 0)?;
            let robot = load_robot(common.robot.as_deref())?;
            let directions_from = directions_from
                .as_deref()
                .map(|p| load_robot(Some(p)))
                .transpose()?;
            let options = calibrate::Options {
                device: port,
                baud: *baud,
                latency_timer_ms: latency_timer(port, common.latency_timer_ms),
                out,
                directions_from,
                min_move_units: *min_move_units,
            };
            calibrate::run(&robot, &options, &mut std::io::stdin().lock())?;
            Ok(true)
        }
        Command::Check { port, baud, common } => {
            bus_timing::validate(*baud, common.latency_timer_ms, 0)?;
            let robot = load_robot(common.robot.as_deref())?;
            let latency = latency_timer(port, common.latency_timer_ms);
            Ok(check::run(port, *baud, &robot, latency)?.healthy)
        }
    }
}

fn run(args: &Args) -> Result<(), BoxError> {
    bus_timing::validate(args.baud, args.latency_timer_ms, args.return_delay_us)?;
    let port = args.port.as_deref().ok_or("--port is required")?;
    let robot = load_robot(args.robot.as_deref())?;
    if !(0..=99).contains(&args.realtime_priority) {
        return Err(format!(
            "--realtime-priority must be 0 to 99, got {}",
            args.realtime_priority
        )
        .into());
    }
    if args.realtime_priority > 0
        && let Err(e) = bus_timing::request_realtime_priority(args.realtime_priority)
    {
        eprintln!("hexapod-bus: warning: {e}; ticks may be late on a busy machine");
    }
    let shutdown = shutdown_flag()?;
    let mut link = link::open(port, args.baud)?;
    link.set_shutdown(shutdown.clone());
    let latency_timer_ms = latency_timer(port, args.latency_timer_ms);
    let config = MasterConfig {
        allow_missing: args.allow_missing,
        return_delay_us: args.return_delay_us,
        baud: args.baud,
        latency_timer_ms,
    };
    let mut master = BusMaster::start(link, robot, &config)?;

    let ipc = Ipc::open("bus", ServiceNames::from_env()?)?;
    let states = ipc.output(&SERVO_STATE)?;
    let commands = ipc.input(&JOINT_COMMAND)?;
    // The posture goes out before any goal is written.
    states.send(master.initial_state())?;
    master.hold_posture()?;
    eprintln!(
        "hexapod-bus: {port} ready, {} reads per tick, namespace {}",
        master.reads_per_tick(),
        ipc.names.namespace()
    );

    let mut pipeline = CommandPipeline::new(args.command_lag_ticks.unwrap_or_else(|| {
        let servos = hexapod_model::legs::NUM_JOINTS;
        // It reads as many as fit.
        command_pipeline::lag_ticks_for(master.timing(), READ_LENGTH, servos, servos, TICK_S)
    }));
    eprintln!(
        "hexapod-bus: a tick applies the answer to the state {} tick(s) before the last one",
        pipeline.lag_ticks()
    );
    let mut stats = StatsReporter::of(&ipc, Process::Bus)?;
    let period = Duration::from_secs_f64(TICK_S);
    let mut next = Instant::now() + period;
    let (mut overruns, mut refused) = (0u64, 0u64);
    let mut reads = reads_tally::ReadsTally::default();
    while !shutdown.load(Ordering::Relaxed) {
        let cycle_start = Instant::now();
        while let Some(c) = commands.next()? {
            pipeline.offer(c.tick, c.sender_pid, c);
        }
        let command = pipeline.take(master.tick);
        let (state, report) = master.tick(command.as_ref(), next);
        refused += report.rejected_goals as u64;
        reads.count(report.reads);
        if report.rejected_goals > 0 {
            eprintln!(
                "hexapod-bus: tick {}: {} goals were NaN or infinite; previous goals kept",
                state.tick, report.rejected_goals
            );
        }
        states.send(state)?;
        stats.report(state.tick, cycle_start.elapsed())?;
        let now = Instant::now();
        if now > next {
            overruns += 1;
            stats.count_late();
            next = now + period;
        } else {
            bus_timing::sleep_until(next);
            next += period;
        }
    }
    // The packet in flight was finished: the loop only stops between ticks.
    match args.on_exit {
        OnExit::Hold => eprintln!("hexapod-bus: stopping; servos hold their goals"),
        OnExit::Relax => {
            master.relax()?;
            eprintln!("hexapod-bus: stopping; servos relaxed");
        }
    }
    eprintln!(
        "hexapod-bus: {} ticks, {overruns} overran, {refused} goals refused; {}; {}",
        master.tick,
        pipeline.summary(),
        reads.summary()
    );
    Ok(())
}

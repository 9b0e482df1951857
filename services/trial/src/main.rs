//! `hexapod-trial`: runs a walking trial and judges it from the simulator's
//! ground truth only. It starts the processes of the system file's `sim`
//! mode (the simulator in lockstep and the three controllers; `via-bus`
//! with `--via-bus`) in their own namespace, supervises them by the
//! system's restart policy, watches `SimTruth` until the body centre
//! crosses the goal line or time runs out, stops everything and prints one
//! JSON line. `table` runs every built-in with both gaits.

mod judge;
mod operator;

use clap::{Parser, Subcommand};
use hexapod_ipc::messages::GaitKind;
use hexapod_ipc::node::{self as ipc, Ipc, Woken};
use hexapod_ipc::topics::{self, ServiceNames};
use hexapod_ipc::wire::WireEnum;
use hexapod_launch::{Event, Plan, Supervisor, System};
use hexapod_model::legs::NUM_JOINTS;
use hexapod_model::scenario::{BUILT_INS, Scenario};
use judge::{Judge, TrialReport};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, Parser)]
#[command(name = "hexapod-trial", version)]
struct Args {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// One trial; prints a JSON line last.
    Run(RunArgs),
    /// Every built-in scenario with both gaits; prints a Markdown table.
    Table {
        /// Override every scenario's time limit (simulated seconds).
        #[arg(long)]
        time_limit: Option<f64>,
        #[command(flatten)]
        bus: BusArgs,
    },
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    #[arg(long)]
    scenario: String,
    /// adaptive or regular.
    #[arg(long, default_value = "adaptive")]
    gait: GaitKind,
    /// Simulated seconds; default: the scenario's.
    #[arg(long)]
    time_limit: Option<f64>,
    /// Where the service logs go (default: a new directory under the temp dir).
    #[arg(long)]
    log_dir: Option<PathBuf>,
    /// Also write the ground truth of every tick to this CSV file.
    #[arg(long)]
    truth_csv: Option<PathBuf>,
    /// NAME@SECONDS: kill -9 that process (sim, bus, contact, gait,
    /// leveller) at that simulated time and restart it at once. Repeatable;
    /// a name that is not a process of this trial is refused before any
    /// process starts.
    #[arg(long, value_parser = parse_kill)]
    kill: Vec<(String, f64)>,
    #[command(flatten)]
    bus: BusArgs,
    /// The gait holds its heading from leg odometry (`hexapod-gait
    /// --heading-hold`).
    #[arg(long)]
    heading_hold: bool,
}

/// Which servo side a trial runs against.
#[derive(Debug, Clone, Copy, clap::Args)]
struct BusArgs {
    /// Through the bus master: the sim serves a virtual AX-12A chain on a
    /// pty (real time) and `hexapod-bus` drives it.
    #[arg(long)]
    via_bus: bool,
    /// The USB adapter latency timer the servo side models: the virtual
    /// bus with `--via-bus`, else the direct simulator's read moments and
    /// reads per tick. 16 ms is the FTDI default (two reads a tick), 1 ms
    /// the udev-tuned setting (every servo every tick).
    #[arg(long, default_value_t = 16.0, value_parser = parse_latency_timer_ms)]
    latency_timer_ms: f64,
}

fn parse_latency_timer_ms(text: &str) -> Result<f64, String> {
    let ms: f64 = text.parse().map_err(|e| format!("{e}"))?;
    let range = hexapod_dynamixel::bus_timing::LATENCY_TIMER_RANGE_MS;
    if !range.contains(&ms) {
        return Err(format!(
            "the latency timer must be {}-{} ms, got {ms}",
            range.start(),
            range.end()
        ));
    }
    Ok(ms)
}

/// No new simulated tick for this long: the system is stuck.
const STALL_TIMEOUT: Duration = Duration::from_secs(30);

fn main() -> ExitCode {
    let args = Args::parse();
    let shutdown = match ipc::shutdown_flag() {
        Ok(flag) => flag,
        Err(e) => {
            eprintln!("hexapod-trial: error: {e}");
            return ExitCode::from(2);
        }
    };
    let result = match args.command {
        Cmd::Run(run_args) => {
            run_one(&run_args, &shutdown, &|line| eprintln!("{line}")).map(|report| {
                println!(
                    "{}",
                    serde_json::to_string(&report).expect("report serialises")
                );
            })
        }
        Cmd::Table { time_limit, bus } => table(time_limit, bus, &shutdown),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("hexapod-trial: error: {message}");
            ExitCode::from(2)
        }
    }
}

fn parse_kill(text: &str) -> Result<(String, f64), String> {
    let (name, at) = text.split_once('@').ok_or("expected NAME@SECONDS")?;
    let at: f64 = at.parse().map_err(|e| format!("{e}"))?;
    if !(at.is_finite() && at >= 0.0) {
        return Err(format!("SECONDS must be >= 0, got {at}"));
    }
    Ok((name.to_string(), at))
}

/// The process whose ground truth the judge reads: its restart begins a
/// new simulated world, numbered from tick 0 again.
const TRUTH_SOURCE: &str = "sim";

/// The trial's processes, from the system file: the lockstep simulator, or
/// the simulator's virtual bus driven by the bus master; the controllers.
fn plan(args: &RunArgs, link: &Path) -> Result<Plan, String> {
    let system = System::builtin();
    let link = link.to_string_lossy();
    let latency_timer_ms = args.bus.latency_timer_ms.to_string();
    let plan = if args.bus.via_bus {
        system.plan(
            "via-bus",
            &[
                ("scenario", &args.scenario),
                ("gait", args.gait.label()),
                ("link", &link),
                ("latency_timer_ms", &latency_timer_ms),
            ],
        )?
    } else {
        let mut plan = system.plan(
            "sim",
            &[
                ("scenario", &args.scenario),
                ("gait", args.gait.label()),
                ("clock", "lockstep"),
            ],
        )?;
        // The direct simulator reads as the bus would at this latency: as
        // many servos a tick as the bus timing fits, at the bus's moments.
        let timing = hexapod_dynamixel::bus_timing::BusTiming {
            baud: 1_000_000,
            return_delay_us: 0,
            latency_timer_ms: args.bus.latency_timer_ms,
        };
        let reads = timing
            .reads_per_tick(
                hexapod_model::TICK_S,
                NUM_JOINTS,
                hexapod_dynamixel::bus_timing::SERVO_READ_LENGTH,
            )
            .min(NUM_JOINTS)
            .to_string();
        plan.add_args(
            TRUTH_SOURCE,
            &[
                "--latency-timer-ms",
                &latency_timer_ms,
                "--reads-per-tick",
                &reads,
            ],
        )?;
        plan
    };
    let mut plan = plan;
    if args.heading_hold {
        for service in plan.services.iter_mut().filter(|s| s.name == "gait") {
            service.args.push("--heading-hold".into());
        }
    }
    for (name, at) in &args.kill {
        if plan.service(name).is_none() {
            return Err(format!(
                "--kill {name}@{at}: no process {name} in this trial (it has {})",
                plan.names().join(", ")
            ));
        }
    }
    Ok(plan)
}

/// Where a trial's progress lines go: stderr, or above a progress bar.
type Log<'a> = &'a dyn Fn(String);

fn run_one(args: &RunArgs, shutdown: &AtomicBool, log: Log) -> Result<TrialReport, String> {
    // Every argument is checked before anything starts.
    let scenario = Scenario::resolve(&args.scenario).map_err(|e| e.to_string())?;
    let time_limit_s = args.time_limit.unwrap_or(scenario.time_limit_s);
    if !(time_limit_s.is_finite() && time_limit_s > 0.0) {
        return Err(format!("--time-limit must be > 0, got {time_limit_s}"));
    }
    static COUNTER: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let namespace = format!(
        "trial-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    );
    let log_dir = args
        .log_dir
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("hexapod-{namespace}")));
    let plan = plan(args, &log_dir.join("servo-bus"))?;
    std::fs::create_dir_all(&log_dir).map_err(|e| format!("{}: {e}", log_dir.display()))?;
    let mut csv = match &args.truth_csv {
        Some(path) => Some(judge::TruthCsv::create(path)?),
        None => None,
    };
    log(format!(
        "hexapod-trial: {} with the {} gait, logs in {}",
        scenario.name,
        args.gait,
        log_dir.display()
    ));

    let ipc = Ipc::open("judge", ServiceNames::new(&namespace)?).map_err(|e| e.to_string())?;
    // The truth topic's own (large) buffer: in lockstep no tick may be lost.
    let truths = ipc.input(&topics::SIM_TRUTH).map_err(|e| e.to_string())?;
    let commands = ipc
        .input(&topics::JOINT_COMMAND)
        .map_err(|e| e.to_string())?;
    // On a course with waypoints an operator steers; elsewhere the robot
    // walks straight ahead on its own and nothing is sent.
    let mut operator = operator::Operator::for_course(&scenario);
    let walk_commands = ipc
        .output(&topics::WALK_COMMAND)
        .map_err(|e| e.to_string())?;
    let mut aiming_at = 0;

    // From here on every return, `?` or panic drops the supervisor, which
    // stops every process it started.
    let mut processes = Supervisor::start(plan, &namespace, &log_dir)?;
    let started = Instant::now();
    let mut judge = Judge::new(&scenario, time_limit_s, !args.bus.via_bus);
    let mut kills = args.kill.clone();
    kills.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut jumps = judge::GoalJumps::default();
    let mut last_progress = Instant::now();
    let verdict = loop {
        if shutdown.load(Ordering::Relaxed) {
            break Err("interrupted".to_string());
        }
        // The truth is published every tick, in lockstep and via the bus.
        if truths
            .wait(Duration::from_millis(200))
            .map_err(|e| e.to_string())?
            == Woken::Interrupted
        {
            break Err("interrupted".to_string());
        }
        let mut progressed = false;
        while let Some(truth) = truths.next().map_err(|e| e.to_string())? {
            let new = judge.observe(&truth);
            if let (true, Some(csv)) = (new, csv.as_mut()) {
                csv.write(&truth)?;
            }
            if let (true, Some(op)) = (new, operator.as_mut()) {
                if let Some(command) = op.steer(&truth) {
                    walk_commands.send(command).map_err(|e| e.to_string())?;
                }
                if op.aiming_at() != aiming_at {
                    aiming_at = op.aiming_at();
                    log(format!(
                        "hexapod-trial: operator aims at course point {aiming_at} at {:.1} s simulated",
                        judge.time_s()
                    ));
                }
            }
            progressed |= new;
        }
        while let Some(command) = commands.next().map_err(|e| e.to_string())? {
            jumps.observe(&command);
        }
        if progressed {
            last_progress = Instant::now();
        }
        while let Some((name, at)) = kills.first().cloned() {
            if judge.time_s() < at {
                break;
            }
            kills.remove(0);
            log(format!(
                "hexapod-trial: kill -9 {name} at {:.1} s simulated, and restart it",
                judge.time_s()
            ));
            processes.kill_and_restart(&name)?;
            if name == TRUTH_SOURCE {
                judge.truth_source_restarted();
            }
            last_progress = Instant::now();
        }
        if let Some(outcome) = judge.outcome() {
            break Ok(outcome);
        }
        if last_progress.elapsed() > STALL_TIMEOUT {
            break Ok(judge.stalled());
        }
        // Unexpected exits (crashes, kills from outside the trial) are
        // restarted by the system's restart policy, and counted.
        let mut gave_up = None;
        for event in processes.poll() {
            match event {
                Event::Exited {
                    name,
                    status,
                    restart_in_s,
                } => log(format!(
                    "hexapod-trial: {name} exited ({status}) at {:.1} s simulated; restarting it in {restart_in_s} s",
                    judge.time_s()
                )),
                Event::Restarted { name, pid } => {
                    log(format!("hexapod-trial: {name} restarted (pid {pid})"));
                    if name == TRUTH_SOURCE {
                        judge.truth_source_restarted();
                    }
                    last_progress = Instant::now();
                }
                Event::GaveUp {
                    name,
                    status,
                    crashes_in_window,
                } => {
                    gave_up = Some(format!(
                        "{name} crashed {crashes_in_window} times within {} s ({status}); given up on",
                        processes.plan().restart.give_up_window_s
                    ));
                }
            }
        }
        if let Some(why) = gave_up {
            break Ok(judge.failed(&why));
        }
    };
    let wall_time_s = started.elapsed().as_secs_f64();
    // Controllers first, the servo side last: the robot holds its goals.
    processes.stop();
    let outcome = verdict?;
    let mut report = judge.report(&scenario.name, args.gait.label(), outcome, wall_time_s);
    report.max_goal_jump_rad = jumps.max_jump_rad;
    report.max_resume_jump_rad = jumps.max_resume_jump_rad;
    report.restarts = processes.restarts();
    Ok(report)
}

fn table(time_limit: Option<f64>, bus: BusArgs, shutdown: &AtomicBool) -> Result<(), String> {
    println!(
        "| scenario | gait | success | reason | distance m | sim s | speed cm/s | max tilt deg | body contact s | min support legs | peak femur torque / stall | real-time factor |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    // On a terminal a bar on stderr shows how far the table has got, with
    // the trials' lines above it; elsewhere the lines go to stderr as usual.
    let bar = indicatif::ProgressBar::new((BUILT_INS.len() * GaitKind::ALL.len()) as u64)
        .with_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} trials, {elapsed} elapsed, about {eta} left: {msg}",
            )
            .expect("a valid progress template"),
        );
    let log = |line: String| {
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
    };
    for (name, _) in BUILT_INS {
        for &gait in GaitKind::ALL {
            bar.set_message(format!("{name} {gait}"));
            let r = run_one(
                &RunArgs {
                    scenario: name.to_string(),
                    gait,
                    time_limit,
                    log_dir: None,
                    truth_csv: None,
                    bus,
                    heading_hold: false,
                    kill: Vec::new(),
                },
                shutdown,
                &log,
            )?;
            bar.inc(1);
            println!(
                "| {} | {} | {} | {} | {:.2} | {:.0} | {:.2} | {:.1} | {:.1} | {} | {:.2} | {:.1}x |",
                r.scenario,
                r.gait,
                if r.success { "yes" } else { "no" },
                r.reason,
                r.distance_m,
                r.sim_time_s,
                r.speed_m_per_s * 100.0,
                r.max_tilt_deg,
                r.body_contact_s,
                r.min_support_legs,
                r.peak_femur_torque_frac,
                r.realtime_factor
            );
        }
    }
    bar.finish_and_clear();
    Ok(())
}

//! `hexapod-trial`: runs a walking trial and judges it from the simulator's
//! ground truth only. It starts the processes of the system file's `sim`
//! mode (the simulator in lockstep and the three controllers; `via-bus`
//! with `--via-bus`) in their own namespace, supervises them by the
//! system's restart policy, watches `SimTruth` until the body centre
//! crosses the goal line or time runs out, stops everything and prints one
//! JSON line. `table` runs every built-in with both gaits.

mod bench;
mod judge;
mod landing;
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
    /// Every built-in scenario with every gait, each at the reads a tick
    /// it is meant for (`TABLE_ROWS`); prints a Markdown table.
    Table {
        /// Override every scenario's time limit (simulated seconds).
        #[arg(long)]
        time_limit: Option<f64>,
        /// Only these gaits (repeat the option); every gait by default.
        #[arg(long = "gait")]
        gaits: Vec<GaitKind>,
        #[command(flatten)]
        bus: BusArgs,
    },
    /// Randomised variants of every built-in with both gaits, in parallel:
    /// a CSV row per trial and a Markdown table of success rates.
    Bench(bench::BenchArgs),
    /// The benchmark table from the CSV files of one or many runs.
    Merge {
        #[arg(required = true)]
        csv: Vec<PathBuf>,
    },
}

#[derive(Debug, clap::Args)]
pub(crate) struct RunArgs {
    #[arg(long)]
    scenario: String,
    /// adaptive, regular, ripple, tripod, auto or regular-tripod.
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
    /// A randomised robot and world drawn from SEED (`hexapod-sim
    /// --randomize`); the controllers keep the nominal robot file.
    #[arg(long, value_name = "SEED")]
    randomize: Option<u64>,
    /// Physics steps per 33 ms tick (default: the simulator's).
    #[arg(long, value_name = "K")]
    substeps: Option<usize>,
    /// Solver iterations per physics step (default: the simulator's).
    #[arg(long, value_name = "N")]
    solver_iterations: Option<usize>,
    /// Fail at once when the body has not advanced 5 cm in 60 s (instead
    /// of walking in place until the time limit).
    #[arg(long)]
    end_when_stuck: bool,
    /// Print the benchmark's CSV row (no header) as the last line instead
    /// of the JSON report (for `hexapod-trial bench --list`).
    #[arg(long)]
    csv_row: bool,
    /// Servos the direct simulator reads per tick (the bus's read limit).
    /// Default: as many as the latency timer fits (2 at 16 ms, 18 at 1
    /// ms); more than 2 without `--latency-timer-ms` models the 1 ms timer,
    /// and more than the latency timer fits is refused.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=18))]
    reads_per_tick: Option<u8>,
    /// Every Nth tick the direct simulator reads one servo fewer
    /// (`hexapod-sim --fault-short-read-every`): the ticks a bus master's
    /// last read does not fit at 16 ms, in lockstep.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    short_read_every: Option<u64>,
    /// The gait holds its heading from leg odometry (`hexapod-gait
    /// --heading-hold`).
    #[arg(long)]
    heading_hold: bool,
    /// Turn the gait adds per metre walked, deg, counter-clockwise
    /// positive (`hexapod-gait --yaw-trim-deg-per-m`): the correction an
    /// operator sets after watching the robot pull to one side.
    #[arg(long, allow_hyphen_values = true)]
    yaw_trim_deg_per_m: Option<f64>,
}

/// Which servo side a trial runs against.
#[derive(Debug, Clone, Copy, clap::Args)]
pub(crate) struct BusArgs {
    /// Through the bus master: the sim serves a virtual AX-12A chain on a
    /// pty (real time) and `hexapod-bus` drives it.
    #[arg(long)]
    pub(crate) via_bus: bool,
    /// The USB adapter latency timer the servo side models: the virtual
    /// bus with `--via-bus`, else the direct simulator's read moments and
    /// reads per tick. 16 ms is the FTDI default (two reads a tick), 1 ms
    /// the udev-tuned setting (every servo every tick).
    /// Default 16 ms, or 1 ms when `--reads-per-tick` asks for more than 2.
    #[arg(long, value_parser = parse_latency_timer_ms)]
    pub(crate) latency_timer_ms: Option<f64>,
    /// The servo side's pipeline delay, 0 or 1 tick (`hexapod-sim` and
    /// `hexapod-bus --command-lag-ticks`). Default: through the bus what
    /// its timing implies (1 at 16 ms, 0 at 1 ms), and the direct
    /// simulator the same (`hexapod-sim`'s default).
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=1))]
    pub(crate) command_lag_ticks: Option<u64>,
}

/// Why `--short-read-every` is refused through the bus (`run` and `bench`).
pub(crate) const SHORT_READ_VIA_BUS: &str = "--short-read-every is the direct simulator's: through the bus the bus master reads what its deadline allows";

/// The FTDI adapter's default latency timer: a trial's unless told
/// otherwise (two reads a tick).
pub(crate) const DEFAULT_LATENCY_TIMER_MS: f64 = 16.0;

/// The latency timer and reads a tick of a trial: given, or from each
/// other (the latency timer 16 ms unless more than two reads are asked
/// for, then 1 ms; the reads as many as the latency fits).
pub(crate) fn servo_side(
    bus: &BusArgs,
    reads_per_tick: Option<u8>,
) -> Result<(f64, usize), String> {
    let latency_timer_ms =
        bus.latency_timer_ms
            .unwrap_or(if reads_per_tick.is_some_and(|r| r > 2) {
                1.0
            } else {
                DEFAULT_LATENCY_TIMER_MS
            });
    let timing = hexapod_dynamixel::bus_timing::BusTiming {
        baud: 1_000_000,
        return_delay_us: 0,
        latency_timer_ms,
    };
    let fits = timing
        .reads_per_tick(
            hexapod_model::TICK_S,
            NUM_JOINTS,
            hexapod_dynamixel::bus_timing::SERVO_READ_LENGTH,
        )
        .min(NUM_JOINTS);
    match reads_per_tick.map(usize::from) {
        Some(r) if r > fits => Err(format!(
            "--reads-per-tick {r}: a {latency_timer_ms} ms latency timer fits {fits} reads a tick (--latency-timer-ms 1 fits 18)"
        )),
        Some(r) => Ok((latency_timer_ms, r)),
        None => Ok((latency_timer_ms, fits)),
    }
}

pub(crate) fn parse_latency_timer_ms(text: &str) -> Result<f64, String> {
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
                if run_args.csv_row {
                    println!("{}", bench::csv_row(&report, &run_args));
                } else {
                    println!(
                        "{}",
                        serde_json::to_string(&report).expect("report serialises")
                    );
                }
            })
        }
        Cmd::Table {
            time_limit,
            gaits,
            bus,
        } => table(time_limit, &gaits, bus, &shutdown),
        Cmd::Bench(bench_args) => bench::run(&bench_args, &shutdown),
        Cmd::Merge { csv } => bench::merge(&csv),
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
    let (latency_timer_ms, reads) = servo_side(&args.bus, args.reads_per_tick)?;
    if args.bus.via_bus && args.short_read_every.is_some() {
        return Err(SHORT_READ_VIA_BUS.into());
    }
    let latency_timer_ms = latency_timer_ms.to_string();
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
        // many servos a tick as the bus timing fits (or fewer, if asked),
        // at the bus's moments.
        let reads = reads.to_string();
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
    if let Some(lag) = args.bus.command_lag_ticks {
        let pipeline = if args.bus.via_bus {
            "bus"
        } else {
            TRUTH_SOURCE
        };
        plan.add_args(pipeline, &["--command-lag-ticks", &lag.to_string()])?;
    }
    if let Some(n) = args.short_read_every {
        plan.add_args(TRUTH_SOURCE, &["--fault-short-read-every", &n.to_string()])?;
    }
    if let Some(seed) = args.randomize {
        plan.add_args(TRUTH_SOURCE, &["--randomize", &seed.to_string()])?;
    }
    if let Some(k) = args.substeps {
        plan.add_args(TRUTH_SOURCE, &["--substeps", &k.to_string()])?;
    }
    if let Some(n) = args.solver_iterations {
        plan.add_args(TRUTH_SOURCE, &["--solver-iterations", &n.to_string()])?;
    }
    if args.heading_hold {
        for service in plan.services.iter_mut().filter(|s| s.name == "gait") {
            service.args.push("--heading-hold".into());
        }
    }
    if let Some(trim) = args.yaw_trim_deg_per_m {
        // Refused before any process starts (the gait would refuse it too,
        // and crash at each restart).
        hexapod_model::robot::Trim::validate_yaw(trim)
            .map_err(|e| format!("--yaw-trim-deg-per-m: {}", e.problem))?;
        for service in plan.services.iter_mut().filter(|s| s.name == "gait") {
            service
                .args
                .extend(["--yaw-trim-deg-per-m".into(), trim.to_string()]);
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

pub(crate) fn run_one(
    args: &RunArgs,
    shutdown: &AtomicBool,
    log: Log,
) -> Result<TrialReport, String> {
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
    // What the servos report (not the truth): their Alarm Shutdowns.
    let servo_states = ipc.input(&topics::SERVO_STATE).map_err(|e| e.to_string())?;
    let mut shutdowns = judge::Shutdowns::default();
    let mut servo_tick: Option<u64> = None;
    // On a course with waypoints an operator steers; elsewhere the robot
    // walks straight ahead on its own and nothing is sent.
    let mut operator = operator::Operator::for_course(&scenario, !args.bus.via_bus);
    let walk_commands = ipc
        .output(&topics::WALK_COMMAND)
        .map_err(|e| e.to_string())?;
    let mut aiming_at = 0;

    // From here on every return, `?` or panic drops the supervisor, which
    // stops every process it started.
    let mut processes = Supervisor::start(plan, &namespace, &log_dir)?;
    let started = Instant::now();
    let mut judge =
        Judge::new(&scenario, time_limit_s, !args.bus.via_bus).end_when_stuck(args.end_when_stuck);
    let mut kills = args.kill.clone();
    kills.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut jumps = judge::GoalJumps::default();
    let mut last_progress = Instant::now();
    let verdict = loop {
        if shutdown.load(Ordering::Relaxed) {
            break Err("interrupted".to_string());
        }
        // The truth is published every tick, in lockstep and via the bus.
        // (`Woken::Interrupted` is SIGINT or SIGTERM only: `wait` tells
        // them from other signals that cut it short.)
        if truths
            .wait(Duration::from_millis(200))
            .map_err(|e| e.to_string())?
            == Woken::Interrupted
        {
            break Err("interrupted".to_string());
        }
        // The servo states first: the truth CSV notes the servo side's
        // newest tick beside each truth.
        while let Some(state) = servo_states.next().map_err(|e| e.to_string())? {
            shutdowns.observe(&state);
            jumps.observe_state(&state);
            servo_tick = Some(state.tick);
        }
        let mut progressed = false;
        while let Some(truth) = truths.next().map_err(|e| e.to_string())? {
            let new = judge.observe(&truth);
            if let (true, Some(csv)) = (new, csv.as_mut()) {
                csv.write(&truth, servo_tick)?;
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
    report.overload_shutdowns = shutdowns.count;
    Ok(report)
}

/// The table's gaits, each at the reads a tick it is meant for: the
/// pentapods at the paper's two, the multi-leg gaits at the 18 of a 1 ms
/// adapter latency, `auto` at both.
const TABLE_ROWS: &[(GaitKind, u8)] = &[
    (GaitKind::Adaptive, 2),
    (GaitKind::Regular, 2),
    (GaitKind::Ripple, 18),
    (GaitKind::Tripod, 18),
    (GaitKind::RegularTripod, 18),
    (GaitKind::Auto, 2),
    (GaitKind::Auto, 18),
];

/// On a terminal a bar on stderr shows how far a run of many trials has
/// got, with the trials' lines above it; elsewhere it is hidden.
pub(crate) fn progress_bar(trials: u64) -> indicatif::ProgressBar {
    indicatif::ProgressBar::new(trials).with_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} trials, {elapsed} elapsed, about {eta} left: {msg}",
        )
        .expect("a valid progress template"),
    )
}

/// A trial's line: above the bar, or on stderr as usual when it is hidden.
pub(crate) fn log_above(bar: &indicatif::ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

/// `gaits`: only these rows (every row when empty).
fn table(
    time_limit: Option<f64>,
    gaits: &[GaitKind],
    bus: BusArgs,
    shutdown: &AtomicBool,
) -> Result<(), String> {
    let rows: Vec<(GaitKind, u8)> = TABLE_ROWS
        .iter()
        .copied()
        .filter(|(g, _)| gaits.is_empty() || gaits.contains(g))
        .collect();
    println!(
        "| scenario | gait | reads/tick | success | reason | distance m | sim s | speed cm/s | max tilt deg | body contact s | min support legs | peak femur torque / stall | real-time factor |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let bar = progress_bar((BUILT_INS.len() * rows.len()) as u64);
    let log = |line: String| log_above(&bar, line);
    for (name, _) in BUILT_INS {
        for &(gait, row_reads) in &rows {
            // A latency timer given for the whole table decides the reads.
            let reads_per_tick = bus.latency_timer_ms.is_none().then_some(row_reads);
            let (_, reads) = servo_side(&bus, reads_per_tick)?;
            bar.set_message(format!("{name} {gait} {reads} reads"));
            let r = run_one(
                &RunArgs {
                    scenario: name.to_string(),
                    gait,
                    reads_per_tick,
                    short_read_every: None,
                    time_limit,
                    log_dir: None,
                    truth_csv: None,
                    bus,
                    heading_hold: false,
                    yaw_trim_deg_per_m: None,
                    kill: Vec::new(),
                    randomize: None,
                    substeps: None,
                    solver_iterations: None,
                    end_when_stuck: false,
                    csv_row: false,
                },
                shutdown,
                &log,
            )?;
            bar.inc(1);
            println!(
                "| {} | {} | {} | {} | {} | {:.2} | {:.0} | {:.2} | {:.1} | {:.1} | {} | {:.2} | {:.1}x |",
                r.scenario,
                r.gait,
                if bus.via_bus {
                    "bus".to_string()
                } else {
                    reads.to_string()
                },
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

#[cfg(test)]
mod tests {
    use super::*;

    fn run_args(extra: &[&str]) -> RunArgs {
        let mut argv = vec!["hexapod-trial", "run", "--scenario", "flat"];
        argv.extend_from_slice(extra);
        match Args::parse_from(argv).command {
            Cmd::Run(args) => args,
            other => panic!("not a run: {other:?}"),
        }
    }

    /// Every argument of every process of the trial's plan.
    fn all_args(extra: &[&str]) -> Vec<String> {
        let plan = plan(&run_args(extra), Path::new("/tmp/link")).unwrap();
        plan.services.iter().flat_map(|s| s.args.clone()).collect()
    }

    #[test]
    fn only_a_direct_trial_runs_the_simulator_in_lockstep() {
        // Lockstep: simulated time waits for the gait, and its states say
        // so (`ServoState::clock`), so the gait waits for the detector and
        // the leveller however busy the machine.
        for extra in [&[][..], &["--reads-per-tick", "18"]] {
            let args = all_args(extra);
            assert!(
                args.windows(2).any(|w| w == ["--clock", "lockstep"]),
                "{args:?}"
            );
        }
        // Through the bus the servos keep real time: the tick's budget rules.
        let args = all_args(&["--via-bus"]);
        assert!(!args.iter().any(|a| a == "lockstep"), "{args:?}");
        // The gait learns the clock from the states, never from a flag.
        for extra in [&[][..], &["--via-bus"]] {
            let plan = plan(&run_args(extra), Path::new("/tmp/link")).unwrap();
            let gait = plan.services.iter().find(|s| s.name == "gait").unwrap();
            assert!(
                !gait.args.iter().any(|a| a.contains("lockstep")),
                "{:?}",
                gait.args
            );
        }
    }

    /// The trial run with `extra` passes `pair` to `service` alone.
    fn assert_only_one_service_gets(extra: &[&str], pair: [&str; 2], service: &str) {
        let p = plan(&run_args(extra), Path::new("/tmp/link")).unwrap();
        for s in &p.services {
            let has = s.args.windows(2).any(|w| w == pair);
            assert_eq!(has, s.name == service, "{}: {:?}", s.name, s.args);
        }
    }

    #[test]
    fn a_short_read_fault_goes_to_the_direct_simulator_and_not_through_the_bus() {
        assert_only_one_service_gets(
            &["--short-read-every", "4"],
            ["--fault-short-read-every", "4"],
            TRUTH_SOURCE,
        );
        let err = plan(
            &run_args(&["--short-read-every", "4", "--via-bus"]),
            Path::new("/tmp/link"),
        )
        .unwrap_err();
        assert!(err.contains("--short-read-every"), "{err}");
    }

    #[test]
    fn a_yaw_trim_goes_to_the_gait_alone_and_a_bad_one_is_refused_before_any_start() {
        assert_only_one_service_gets(
            &["--yaw-trim-deg-per-m", "-1.5"],
            ["--yaw-trim-deg-per-m", "-1.5"],
            "gait",
        );
        for bad in ["nan", "10.5", "-inf"] {
            let err = plan(
                &run_args(&["--yaw-trim-deg-per-m", bad]),
                Path::new("/tmp/link"),
            )
            .unwrap_err();
            assert!(err.contains("--yaw-trim-deg-per-m"), "{err}");
        }
    }
}

//! The robustness benchmark: N randomised variants (seeds S..S+N) of every
//! built-in terrain with both gaits, J trials at a time, each trial its own
//! processes in its own iceoryx2 namespace. One CSV row per trial (with the
//! command that reruns it alone) and a Markdown table of the rates.
//! `--list` prints the trials as self-contained commands instead, whose
//! rows `merge` turns into the same table: GNU parallel or a job array can
//! spread them over machines.

use crate::judge::TrialReport;
use crate::{BusArgs, RunArgs, run_one};
use hexapod_ipc::messages::GaitKind;
use hexapod_ipc::wire::WireEnum;
use hexapod_model::scenario::BUILT_INS;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::AtomicBool;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Randomised variants per terrain and gait.
    #[arg(long)]
    trials: u64,
    /// Trials run at the same time.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// First variant's seed; the variants are SEED..SEED+TRIALS, the same
    /// for every terrain and gait (paired comparisons).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Physics steps per tick (default: the simulator's).
    #[arg(long)]
    substeps: Option<usize>,
    /// Solver iterations per physics step (default: the simulator's).
    #[arg(long)]
    solver_iterations: Option<usize>,
    /// The direct simulator's pipeline delay, 0 or 1 tick (`hexapod-trial
    /// run --command-lag-ticks`; default the simulator's, the bus's own:
    /// 1 at the 16 ms latency timer, 0 at 1 ms). Not in the
    /// CSV columns: the rows' `rerun` command carries it.
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=1))]
    command_lag_ticks: Option<u64>,
    /// Only these terrains (comma separated; default: every built-in).
    #[arg(long, value_delimiter = ',')]
    scenarios: Vec<String>,
    /// Only these gaits (comma separated; default: the paper's two,
    /// adaptive and regular).
    #[arg(long, value_delimiter = ',')]
    gaits: Vec<GaitKind>,
    /// Where the CSV rows go.
    #[arg(long, default_value = "bench.csv")]
    csv: PathBuf,
    /// Print one self-contained trial command per line and exit.
    #[arg(long)]
    list: bool,
    /// Every trial through the bus master on the virtual AX-12A chain, as a
    /// real robot walks (`hexapod-trial run --via-bus`). These trials run in
    /// real time, about a minute each: give `--jobs` no more than half the
    /// cores, or the physics falls behind the wall clock.
    #[arg(long)]
    via_bus: bool,
    /// The USB adapter latency timer of the servo side (`hexapod-trial run
    /// --latency-timer-ms`): through the bus, 16 ms (the FTDI default, two
    /// reads a tick) unless given; the direct simulator's read moments
    /// otherwise.
    #[arg(long, value_parser = crate::parse_latency_timer_ms)]
    latency_timer_ms: Option<f64>,
    /// Servos the direct simulator reads per tick in every trial
    /// (`hexapod-trial run --reads-per-tick`): 18 for the tripod and the
    /// ripple as they are meant to walk (the 1 ms adapter). Default as
    /// `run`'s: as many as the latency timer fits. Not in the CSV columns:
    /// the rows' `rerun` command carries it, and the table gives such rows
    /// a row of their own. Through the bus the reads are the bus master's.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=18))]
    reads_per_tick: Option<u8>,
    /// Every Nth tick the direct simulator reads one servo fewer in every
    /// trial (`hexapod-trial run --short-read-every`); like
    /// `--reads-per-tick`, carried by the rerun command and given a row of
    /// its own.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    short_read_every: Option<u64>,
}

/// One trial of the benchmark.
#[derive(Debug, Clone)]
struct Job {
    scenario: String,
    gait: GaitKind,
    seed: u64,
}

fn jobs(args: &BenchArgs) -> Result<Vec<Job>, String> {
    let scenarios: Vec<String> = if args.scenarios.is_empty() {
        BUILT_INS.iter().map(|(n, _)| n.to_string()).collect()
    } else {
        for name in &args.scenarios {
            if !BUILT_INS.iter().any(|(n, _)| n == name) {
                return Err(format!("--scenarios: {name} is not a built-in"));
            }
        }
        args.scenarios.clone()
    };
    let gaits = if args.gaits.is_empty() {
        // The paper's comparison; the multi-leg gaits are meant for more
        // reads a tick than the benchmark's direct simulator gives.
        vec![GaitKind::Adaptive, GaitKind::Regular]
    } else {
        args.gaits.clone()
    };
    let mut jobs = Vec::new();
    // Seed-major: a partial run has every terrain and gait at similar N.
    for seed in args.seed..args.seed + args.trials {
        for scenario in &scenarios {
            for &gait in &gaits {
                jobs.push(Job {
                    scenario: scenario.clone(),
                    gait,
                    seed,
                });
            }
        }
    }
    Ok(jobs)
}

/// The servo side of every trial: the FTDI default latency (two reads a
/// tick) unless given; the direct simulator unless the bus is asked for.
fn bus_args(args: &BenchArgs) -> BusArgs {
    BusArgs {
        via_bus: args.via_bus,
        latency_timer_ms: args.latency_timer_ms,
        command_lag_ticks: args.command_lag_ticks,
    }
}

fn run_args(job: &Job, args: &BenchArgs) -> RunArgs {
    RunArgs {
        scenario: job.scenario.clone(),
        gait: job.gait,
        reads_per_tick: args.reads_per_tick,
        short_read_every: args.short_read_every,
        time_limit: None,
        log_dir: None,
        truth_csv: None,
        kill: Vec::new(),
        bus: bus_args(args),
        randomize: Some(job.seed),
        substeps: args.substeps,
        solver_iterations: args.solver_iterations,
        end_when_stuck: true,
        csv_row: false,
        heading_hold: false,
        yaw_trim_deg_per_m: None,
    }
}

/// The command that runs this trial alone and prints its CSV row.
fn command(args: &RunArgs) -> String {
    let binary = std::env::current_exe()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|_| "hexapod-trial".into());
    let mut line = format!(
        "{binary} run --scenario {} --gait {}",
        args.scenario,
        args.gait.label()
    );
    if let Some(seed) = args.randomize {
        line.push_str(&format!(" --randomize {seed}"));
    }
    if let Some(k) = args.substeps {
        line.push_str(&format!(" --substeps {k}"));
    }
    if let Some(n) = args.solver_iterations {
        line.push_str(&format!(" --solver-iterations {n}"));
    }
    if let Some(lag) = args.bus.command_lag_ticks {
        line.push_str(&format!(" --command-lag-ticks {lag}"));
    }
    // Whatever else decides the outcome, so that a row run through the bus
    // (or at another read limit) reruns as it ran.
    if args.bus.via_bus {
        line.push_str(" --via-bus");
    }
    if let Some(ms) = args.bus.latency_timer_ms {
        line.push_str(&format!(" --latency-timer-ms {ms}"));
    }
    if let Some(n) = args.reads_per_tick {
        line.push_str(&format!(" --reads-per-tick {n}"));
    }
    if let Some(n) = args.short_read_every {
        line.push_str(&format!(" --short-read-every {n}"));
    }
    if let Some(s) = args.time_limit {
        line.push_str(&format!(" --time-limit {s}"));
    }
    if args.heading_hold {
        line.push_str(" --heading-hold");
    }
    if let Some(t) = args.yaw_trim_deg_per_m {
        line.push_str(&format!(" --yaw-trim-deg-per-m {t}"));
    }
    if args.end_when_stuck {
        line.push_str(" --end-when-stuck");
    }
    line
}

pub const CSV_HEADER: &str = "scenario,gait,seed,substeps,solver_iterations,success,reason,distance_m,sim_time_s,wall_time_s,realtime_factor,speed_m_per_s,max_tilt_deg,body_contact_s,min_support_legs,ticks_by_feet_down,peak_femur_torque_frac,landings,landing_p95_femur_torque_frac,landing_max_femur_torque_frac,fell,stuck,overload_shutdowns,missed_ticks,landing_torques_frac,rerun";

/// A CSV field, quoted when it holds a comma, a quote or a line break.
fn field(text: &str) -> String {
    if text.contains([',', '"', '\n']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

pub fn csv_row(r: &TrialReport, args: &RunArgs) -> String {
    let torques: Vec<String> = r
        .landing_torques_frac
        .iter()
        .map(|t| format!("{t:.3}"))
        .collect();
    [
        field(&r.scenario),
        field(&r.gait),
        args.randomize.map_or(String::new(), |s| s.to_string()),
        args.substeps.map_or(String::new(), |k| k.to_string()),
        args.solver_iterations
            .map_or(String::new(), |n| n.to_string()),
        r.success.to_string(),
        field(&r.reason),
        format!("{:.4}", r.distance_m),
        format!("{:.2}", r.sim_time_s),
        format!("{:.2}", r.wall_time_s),
        format!("{:.2}", r.realtime_factor),
        format!("{:.5}", r.speed_m_per_s),
        format!("{:.2}", r.max_tilt_deg),
        format!("{:.2}", r.body_contact_s),
        r.min_support_legs.to_string(),
        r.ticks_by_feet_down.map(|n| n.to_string()).join(";"),
        format!("{:.3}", r.peak_femur_torque_frac),
        r.landings.to_string(),
        format!("{:.3}", r.landing_p95_femur_torque_frac),
        format!("{:.3}", r.landing_max_femur_torque_frac),
        r.fell.to_string(),
        r.stuck.to_string(),
        r.overload_shutdowns.to_string(),
        r.missed_ticks.to_string(),
        torques.join(";"),
        field(&format!("{} --csv-row", command(args))),
    ]
    .join(",")
}

/// Splits one CSV line into fields (quotes as `field` writes them).
fn split_csv(line: &str) -> Vec<String> {
    let mut fields = Vec::new();
    let mut current = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                current.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => fields.push(std::mem::take(&mut current)),
            _ => current.push(c),
        }
    }
    fields.push(current);
    fields
}

/// What the table needs of one trial's row.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    scenario: String,
    gait: String,
    /// The servo side the trial ran on, from its rerun command: `None` for
    /// the direct simulator at the default latency timer, else its name
    /// ("bus 16 ms", "direct 1 ms").
    servo_side: Option<String>,
    substeps: String,
    solver_iterations: String,
    success: bool,
    speed_m_per_s: f64,
    realtime_factor: f64,
    /// Through the bus: the trial ran in real time, not lockstep, so its
    /// real-time factor bears on what it measured.
    real_time: bool,
    body_contact_s: f64,
    min_support_legs: u32,
    /// Ticks by feet down (0-6); `None` in rows written before the column
    /// was (left empty there).
    ticks_by_feet_down: Option<[u64; 7]>,
    fell: bool,
    stuck: bool,
    overload_shutdowns: u32,
    landing_torques_frac: Vec<f64>,
}

impl Row {
    /// The physics settings of the row's trial, as the table shows them:
    /// steps per tick ("default" when not given), and "x N" solver
    /// iterations when given.
    fn physics(&self) -> String {
        let steps = if self.substeps.is_empty() {
            "default"
        } else {
            &self.substeps
        };
        if self.solver_iterations.is_empty() {
            steps.to_string()
        } else {
            format!("{steps} x {}", self.solver_iterations)
        }
    }
}

fn parse_row(source: &str, number: usize, line: &str) -> Result<Row, String> {
    let fields = split_csv(line);
    let columns: Vec<&str> = CSV_HEADER.split(',').collect();
    if fields.len() != columns.len() {
        return Err(format!(
            "{source}:{number}: {} fields, expected {} ({CSV_HEADER})",
            fields.len(),
            columns.len()
        ));
    }
    let get = |name: &str| -> &str {
        let i = columns.iter().position(|c| *c == name).expect("a column");
        &fields[i]
    };
    let bad = |name: &str, e: &dyn std::fmt::Display| {
        format!("{source}:{number}: column {name}: {e}: {:?}", get(name))
    };
    let num = |name: &str| get(name).parse::<f64>().map_err(|e| bad(name, &e));
    let flag = |name: &str| get(name).parse::<bool>().map_err(|e| bad(name, &e));
    let landing_torques_frac = get("landing_torques_frac")
        .split(';')
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<f64>()
                .map_err(|e| bad("landing_torques_frac", &e))
        })
        .collect::<Result<_, _>>()?;
    let by_feet = get("ticks_by_feet_down");
    let ticks_by_feet_down = if by_feet.is_empty() {
        None
    } else {
        let counts = by_feet
            .split(';')
            .map(|n| n.parse::<u64>().map_err(|e| bad("ticks_by_feet_down", &e)))
            .collect::<Result<Vec<u64>, _>>()?;
        Some(
            counts
                .try_into()
                .map_err(|_| bad("ticks_by_feet_down", &"not 7 counts"))?,
        )
    };
    Ok(Row {
        scenario: get("scenario").to_string(),
        gait: get("gait").to_string(),
        servo_side: servo_side(get("rerun")),
        real_time: get("rerun").split_whitespace().any(|w| w == "--via-bus"),
        substeps: get("substeps").to_string(),
        solver_iterations: get("solver_iterations").to_string(),
        success: flag("success")?,
        speed_m_per_s: num("speed_m_per_s")?,
        realtime_factor: num("realtime_factor")?,
        body_contact_s: num("body_contact_s")?,
        min_support_legs: get("min_support_legs")
            .parse()
            .map_err(|e| bad("min_support_legs", &e))?,
        ticks_by_feet_down,
        fell: flag("fell")?,
        stuck: flag("stuck")?,
        overload_shutdowns: get("overload_shutdowns")
            .parse()
            .map_err(|e| bad("overload_shutdowns", &e))?,
        landing_torques_frac,
    })
}

/// The servo side named by a row's rerun command: "bus L ms" with
/// `--via-bus`; for the direct simulator "direct L ms" at a latency timer
/// other than the default and "N reads a tick" where the reads were
/// given (else they follow from the latency), joined; `None` for the
/// defaults.
fn servo_side(rerun: &str) -> Option<String> {
    let words: Vec<&str> = rerun.split_whitespace().collect();
    let value_of = |flag: &str| words.windows(2).find(|w| w[0] == flag).map(|w| w[1]);
    let given = value_of("--latency-timer-ms");
    let latency = given.map_or(crate::DEFAULT_LATENCY_TIMER_MS.to_string(), str::to_string);
    if words.contains(&"--via-bus") {
        return Some(format!("bus {latency} ms"));
    }
    let parts: Vec<String> = [
        given
            .filter(|ms| ms.parse::<f64>() != Ok(crate::DEFAULT_LATENCY_TIMER_MS))
            .map(|ms| format!("direct {ms} ms")),
        value_of("--reads-per-tick").map(|n| format!("{n} reads a tick")),
        value_of("--short-read-every").map(|n| format!("a read short every {n} ticks")),
    ]
    .into_iter()
    .flatten()
    .collect();
    (!parts.is_empty()).then(|| parts.join(", "))
}

/// Rows of CSV text; header lines (any number, as concatenated files
/// have) are skipped.
pub fn parse_rows(source: &str, text: &str) -> Result<Vec<Row>, String> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && *l != CSV_HEADER)
        .map(|(i, l)| parse_row(source, i + 1, l))
        .collect()
}

/// 95 % Wilson score interval of `successes` out of `n`.
pub fn wilson_95(successes: u64, n: u64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let n_f = n as f64;
    let p = successes as f64 / n_f;
    let z2n = z * z / n_f;
    let centre = (p + z2n / 2.0) / (1.0 + z2n);
    let half = z * (p * (1.0 - p) / n_f + z2n / (4.0 * n_f)).sqrt() / (1.0 + z2n);
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

fn median(values: &[f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    if n % 2 == 1 {
        sorted[n / 2]
    } else {
        (sorted[n / 2 - 1] + sorted[n / 2]) / 2.0
    }
}

/// The Markdown table, one line per terrain, gait and physics setting, in the
/// order the rows first appear.
pub fn table(rows: &[Row]) -> String {
    let mut groups: BTreeMap<(usize, String, String, String), Vec<&Row>> = BTreeMap::new();
    let mut order: Vec<(String, String, String)> = Vec::new();
    for r in rows {
        // Through the bus (or at another latency) a gait is a row of its
        // own, named with its servo side.
        let gait = match &r.servo_side {
            None => r.gait.clone(),
            Some(side) => format!("{}, {side}", r.gait),
        };
        let key = (r.scenario.clone(), gait, r.physics());
        let index = order.iter().position(|k| *k == key).unwrap_or_else(|| {
            order.push(key.clone());
            order.len() - 1
        });
        groups
            .entry((index, key.0, key.1, key.2))
            .or_default()
            .push(r);
    }
    let mut out = String::from(
        "| scenario | gait | steps/tick (x solver iterations) | trials | success | 95 % interval | median speed cm/s | landings | landing femur torque p95 / max (of stall) | ticks below five feet / fewest feet | falls | body contact | stuck | overload shutdowns | median real-time factor |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for ((_, scenario, gait, steps), group) in groups {
        let n = group.len() as u64;
        let successes = group.iter().filter(|r| r.success).count() as u64;
        let (lo, hi) = wilson_95(successes, n);
        let speeds: Vec<f64> = group.iter().map(|r| r.speed_m_per_s * 100.0).collect();
        let rtf: Vec<f64> = group.iter().map(|r| r.realtime_factor).collect();
        let torques: Vec<f64> = group
            .iter()
            .flat_map(|r| r.landing_torques_frac.iter().copied())
            .collect();
        let p95 = crate::landing::quantile(&torques, 0.95).unwrap_or(f64::NAN);
        let max = crate::landing::quantile(&torques, 1.0).unwrap_or(f64::NAN);
        let count = |f: &dyn Fn(&Row) -> bool| group.iter().filter(|r| f(r)).count();
        let shutdowns: u32 = group.iter().map(|r| r.overload_shutdowns).sum();
        let behind = count(&|r| r.real_time && r.realtime_factor < BEHIND_REAL_TIME_FACTOR);
        let support = support_cell(&group);
        out.push_str(&format!(
            "| {scenario} | {gait} | {steps} | {n} | {successes}/{n} ({:.0} %) | {:.0}-{:.0} % | {:.2} | {} | {p95:.2} / {max:.2} | {support} | {} | {} | {} | {shutdowns} in {} trials | {} |\n",
            100.0 * successes as f64 / n as f64,
            100.0 * lo,
            100.0 * hi,
            median(&speeds),
            torques.len(),
            count(&|r| r.fell),
            count(&|r| r.body_contact_s > 0.0),
            count(&|r| r.stuck),
            count(&|r| r.overload_shutdowns > 0),
            realtime_cell(median(&rtf), behind),
        ));
    }
    out
}

/// A real-time trial (through the bus) whose physics ran slower than this
/// share of the wall clock measured the machine as well as the robot: the
/// bus master ticks by the wall clock, and the simulated servos fell behind
/// it. On b98f63c four of 30 via-bus trials ran at 0.89-0.94x while the
/// (virtual) machine was slow, and three of them tipped the body that the
/// same worlds rerun alone did not; every other ran at 0.98-1.00x.
pub const BEHIND_REAL_TIME_FACTOR: f64 = 0.95;

/// The median real-time factor, and how many real-time trials fell behind
/// the wall clock (`BEHIND_REAL_TIME_FACTOR`), which the median would hide.
fn realtime_cell(median: f64, behind: usize) -> String {
    if behind == 0 {
        format!("{median:.1}x")
    } else {
        format!("{median:.1}x, {behind} under {BEHIND_REAL_TIME_FACTOR}x")
    }
}

/// Share of all the group's ticks with fewer than five feet down, and the
/// fewest feet down in any trial; "-" for the share when a row predates
/// the count.
fn support_cell(group: &[&Row]) -> String {
    let fewest = group.iter().map(|r| r.min_support_legs).min().unwrap_or(0);
    let counts: Option<Vec<[u64; 7]>> = group.iter().map(|r| r.ticks_by_feet_down).collect();
    let share = counts.map(|counts| {
        let below: u64 = counts.iter().map(|c| c[..5].iter().sum::<u64>()).sum();
        let all: u64 = counts.iter().map(|c| c.iter().sum::<u64>()).sum();
        format!("{:.1} %", 100.0 * below as f64 / all.max(1) as f64)
    });
    format!("{} / {fewest}", share.as_deref().unwrap_or("-"))
}

pub fn merge(paths: &[PathBuf]) -> Result<(), String> {
    let mut rows = Vec::new();
    for path in paths {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        rows.extend(parse_rows(&path.display().to_string(), &text)?);
    }
    if rows.is_empty() {
        return Err("no trial rows in the given files".into());
    }
    print!("{}", table(&rows));
    Ok(())
}

pub fn run(args: &BenchArgs, shutdown: &AtomicBool) -> Result<(), String> {
    if args.trials == 0 {
        return Err("--trials must be at least 1".into());
    }
    if !(1..=64).contains(&args.jobs) {
        return Err(format!("--jobs must be 1 to 64, got {}", args.jobs));
    }
    if args.substeps == Some(0) {
        return Err("--substeps must be at least 1".into());
    }
    if args.solver_iterations == Some(0) {
        return Err("--solver-iterations must be at least 1".into());
    }
    if args.via_bus && args.short_read_every.is_some() {
        return Err(crate::SHORT_READ_VIA_BUS.into());
    }
    if args.via_bus && args.reads_per_tick.is_some() {
        return Err("--reads-per-tick is the direct simulator's: through the bus the bus master reads what its latency timer fits (give --latency-timer-ms 1 for every servo every tick)".into());
    }
    // A read limit the latency timer cannot fit is refused before any trial.
    crate::servo_side(&bus_args(args), args.reads_per_tick)?;
    let all = jobs(args)?;
    if args.list {
        for job in &all {
            println!("{} --csv-row", command(&run_args(job, args)));
        }
        return Ok(());
    }
    let csv = open_csv(&args.csv)?;
    let bar = crate::progress_bar(all.len() as u64);
    let log = |line: String| crate::log_above(&bar, line);
    let queue = Mutex::new(all.into_iter());
    let csv = Mutex::new(csv);
    let rows = Mutex::new(Vec::new());
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..args.jobs {
            scope.spawn(|| {
                loop {
                    let Some(job) = queue.lock().expect("queue").next() else {
                        break;
                    };
                    if shutdown.load(std::sync::atomic::Ordering::Relaxed) {
                        break;
                    }
                    let run = run_args(&job, args);
                    let quiet = |_line: String| {};
                    match run_one(&run, shutdown, &quiet) {
                        Ok(report) => {
                            let line = csv_row(&report, &run);
                            let mut out = csv.lock().expect("csv");
                            let written = writeln!(out, "{line}").and_then(|()| out.flush());
                            if let Err(e) = written {
                                failures
                                    .lock()
                                    .expect("failures")
                                    .push(format!("{}: {e}", args.csv.display()));
                            }
                            match parse_row("bench", 0, &line) {
                                Ok(row) => rows.lock().expect("rows").push(row),
                                Err(e) => failures.lock().expect("failures").push(e),
                            }
                            let behind = if run.bus.via_bus
                                && report.realtime_factor < BEHIND_REAL_TIME_FACTOR
                            {
                                " (the physics fell behind the wall clock: the machine is busy or slow; rerun it alone)"
                            } else {
                                ""
                            };
                            log(format!(
                                "{} {} seed {}: {} ({}), {:.2}x real time{behind}",
                                job.scenario,
                                job.gait,
                                job.seed,
                                if report.success { "success" } else { "failure" },
                                report.reason,
                                report.realtime_factor
                            ));
                        }
                        Err(e) => {
                            let message = format!(
                                "{} {} seed {}: {e} (rerun: {})",
                                job.scenario,
                                job.gait,
                                job.seed,
                                command(&run)
                            );
                            log(message.clone());
                            failures.lock().expect("failures").push(message);
                        }
                    }
                    bar.inc(1);
                    bar.set_message(format!(
                        "last {} {} seed {}",
                        job.scenario, job.gait, job.seed
                    ));
                }
            });
        }
    });
    bar.finish_and_clear();
    let rows = rows.into_inner().expect("rows");
    if !rows.is_empty() {
        print!("{}", table(&rows));
    }
    println!("\n(rows in {})", args.csv.display());
    let failures = failures.into_inner().expect("failures");
    if failures.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{} trials could not be run:\n{}",
            failures.len(),
            failures.join("\n")
        ))
    }
}

/// The CSV file, with its header when new; rows of an earlier run are kept
/// (appended to), so a benchmark can be resumed with other seeds.
fn open_csv(path: &Path) -> Result<std::fs::File, String> {
    let new = !path.exists()
        || std::fs::metadata(path)
            .map(|m| m.len() == 0)
            .unwrap_or(true);
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    if new {
        writeln!(file, "{CSV_HEADER}").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `hexapod-trial bench` arguments as the command line gives them.
    fn bench_args(argv: &[&str]) -> BenchArgs {
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            bench: BenchArgs,
        }
        let argv = std::iter::once("bench").chain(argv.iter().copied());
        <Cli as clap::Parser>::try_parse_from(argv).unwrap().bench
    }

    #[test]
    fn wilson_matches_hand_values() {
        // n = 20, z = 1.96: z^2/n = 0.19208.
        // 20/20: centre (1 + 0.09604) / 1.19208 = 0.91944,
        // half 1.96 * sqrt(3.8416 / 1600) / 1.19208 = 0.08056.
        let (lo, hi) = wilson_95(20, 20);
        assert!((lo - 0.8389).abs() < 1e-3, "{lo}");
        assert!((hi - 1.0).abs() < 1e-9, "{hi}");
        // 10/20: centre 0.5, half 1.96 * sqrt(0.0125 + 0.0024) / 1.19208 = 0.2007.
        let (lo, hi) = wilson_95(10, 20);
        assert!(
            (lo - 0.2993).abs() < 1e-3 && (hi - 0.7007).abs() < 1e-3,
            "{lo} {hi}"
        );
        // 0/20 mirrors 20/20.
        let (lo, hi) = wilson_95(0, 20);
        assert!(lo.abs() < 1e-9 && (hi - 0.1611).abs() < 1e-3, "{lo} {hi}");
        assert_eq!(wilson_95(0, 0), (0.0, 1.0));
    }

    fn row(scenario: &str, success: bool, speed: f64, torques: &str) -> String {
        row_with_feet(scenario, success, speed, torques, "")
    }

    /// `by_feet`: the ticks_by_feet_down field ("" as in rows written
    /// before it).
    fn row_with_feet(
        scenario: &str,
        success: bool,
        speed: f64,
        torques: &str,
        by_feet: &str,
    ) -> String {
        format!(
            "{scenario},adaptive,7,6,,{success},\"body on the terrain for more than 2 s, at x = 0.80 m\",1.0,100,10,10.0,{speed},3.0,0.00,5,{by_feet},0.4,2,0.2,0.3,false,false,0,0,{torques},\"hexapod-trial run --scenario {scenario} --csv-row\""
        )
    }

    #[test]
    fn rows_round_trip_and_merge_into_a_table() {
        let text = format!(
            "{CSV_HEADER}\n{}\n{}\n{CSV_HEADER}\n{}\n",
            row("flat", true, 0.011, "0.100;0.300"),
            row("flat", false, 0.013, "0.200"),
            row("incline", true, 0.010, ""),
        );
        let rows = parse_rows("t.csv", &text).unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[0].landing_torques_frac, vec![0.1, 0.3]);
        assert!(rows[2].landing_torques_frac.is_empty());
        let table = table(&rows);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 4, "{table}");
        // flat: 1 of 2, median speed 1.2 cm/s, p95 of {0.1, 0.3, 0.2} = 0.3.
        assert!(
            lines[2].starts_with(
                "| flat | adaptive | 6 | 2 | 1/2 (50 %) | 9-91 % | 1.20 | 3 | 0.30 / 0.30 |"
            ),
            "{}",
            lines[2]
        );
        assert!(lines[3].starts_with("| incline |"), "{}", lines[3]);
    }

    #[test]
    fn support_is_the_share_of_all_ticks_below_five_feet_and_the_fewest_feet() {
        // 10 + 30 of 100 + 100 ticks below five feet: 20.0 %; the rows say 5
        // feet at the fewest.
        let text = format!(
            "{}\n{}\n",
            row_with_feet("flat", true, 0.01, "", "0;0;0;0;10;80;10"),
            row_with_feet("flat", true, 0.01, "", "0;0;0;5;25;70;0"),
        );
        let new_table = table(&parse_rows("t.csv", &text).unwrap());
        assert!(new_table.contains("| 20.0 % / 5 |"), "{new_table}");
        // A row from before the column: no share.
        let old = format!("{text}{}\n", row("flat", true, 0.01, ""));
        let old_table = table(&parse_rows("t.csv", &old).unwrap());
        assert!(old_table.contains("| - / 5 |"), "{old_table}");
        // Six counts are refused with the column's name.
        let bad = row_with_feet("flat", true, 0.01, "", "0;0;0;0;10;80");
        let e = parse_rows("t.csv", &bad).unwrap_err();
        assert!(e.contains("column ticks_by_feet_down"), "{e}");
    }

    #[test]
    fn trials_behind_real_time_are_counted_beside_the_median() {
        // Through the bus, real-time factors 1.00, 0.91 and 0.99: median
        // 0.99, one under 0.95.
        let at = |factor: &str| {
            row("flat", true, 0.01, "")
                .replacen(",10.0,", &format!(",{factor},"), 1)
                .replace("--csv-row", "--via-bus --csv-row")
        };
        let text = format!("{}\n{}\n{}\n", at("1.00"), at("0.91"), at("0.99"));
        let behind = table(&parse_rows("t.csv", &text).unwrap());
        assert!(behind.contains("| 1.0x, 1 under 0.95x |"), "{behind}");
        // At 0.95 and over, the median alone.
        let text = format!("{}\n{}\n", at("0.95"), at("1.00"));
        let kept_up = table(&parse_rows("t.csv", &text).unwrap());
        assert!(kept_up.contains("| 1.0x |"), "{kept_up}");
        // A lockstep trial waits for its physics: slow is only slow.
        let lockstep = row("flat", true, 0.01, "").replacen(",10.0,", ",0.5,", 1);
        let slow = table(&parse_rows("t.csv", &format!("{lockstep}\n")).unwrap());
        assert!(slow.contains("| 0.5x |"), "{slow}");
    }

    #[test]
    fn solver_iterations_make_a_group_of_their_own() {
        let given = row("flat", true, 0.011, "0.1").replacen(",7,6,,", ",7,6,2,", 1);
        let text = format!("{}\n{given}\n", row("flat", true, 0.011, "0.1"));
        let table = table(&parse_rows("t.csv", &text).unwrap());
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 4, "{table}");
        assert!(
            lines[2].starts_with("| flat | adaptive | 6 | 1 |"),
            "{}",
            lines[2]
        );
        assert!(
            lines[3].starts_with("| flat | adaptive | 6 x 2 | 1 |"),
            "{}",
            lines[3]
        );
    }

    #[test]
    fn by_default_the_benchmark_runs_the_papers_two_gaits_on_every_built_in() {
        let all = jobs(&bench_args(&["--trials", "2"])).unwrap();
        assert_eq!(all.len(), 2 * BUILT_INS.len() * 2);
        assert!(
            all.iter()
                .all(|j| matches!(j.gait, GaitKind::Adaptive | GaitKind::Regular))
        );
        assert_eq!((all[0].seed, all[all.len() - 1].seed), (1, 2));
    }

    #[test]
    fn a_row_reruns_through_the_bus_and_at_the_read_limit_it_ran_with() {
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            run: RunArgs,
        }
        let cli = <Cli as clap::Parser>::try_parse_from([
            "run",
            "--scenario",
            "flat",
            "--randomize",
            "3",
            "--via-bus",
            "--latency-timer-ms",
            "1",
            "--reads-per-tick",
            "18",
            "--time-limit",
            "30",
            "--heading-hold",
            "--end-when-stuck",
        ])
        .unwrap();
        let line = command(&cli.run);
        let tail = line.split_once(" run ").unwrap().1;
        assert_eq!(
            tail,
            "--scenario flat --gait adaptive --randomize 3 --via-bus --latency-timer-ms 1 \
             --reads-per-tick 18 --time-limit 30 --heading-hold --end-when-stuck"
        );
    }

    #[test]
    fn a_bench_through_the_bus_runs_every_trial_there_and_tables_it_apart() {
        let bench = bench_args(&[
            "--trials",
            "1",
            "--gaits",
            "adaptive",
            "--via-bus",
            "--latency-timer-ms",
            "1",
        ]);
        let all = jobs(&bench).unwrap();
        let run = run_args(&all[0], &bench);
        assert!(run.bus.via_bus);
        assert_eq!(run.bus.latency_timer_ms, Some(1.0));
        assert!(command(&run).contains(" --via-bus --latency-timer-ms 1 "));
        // Rows through the bus, at either latency, and direct ones group
        // apart; the rerun command says which is which.
        let direct = row("flat", true, 0.011, "0.1");
        let bus_16 = direct.replace(" --csv-row", " --via-bus --csv-row");
        let bus_1 = direct.replace(" --csv-row", " --via-bus --latency-timer-ms 1 --csv-row");
        let direct_1 = direct.replace(" --csv-row", " --latency-timer-ms 1 --csv-row");
        let text = format!("{direct}\n{bus_16}\n{bus_1}\n{direct_1}\n{bus_16}\n");
        let table = table(&parse_rows("t.csv", &text).unwrap());
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 6, "{table}");
        assert!(
            lines[2].starts_with("| flat | adaptive | 6 | 1 |"),
            "{table}"
        );
        assert!(
            lines[3].starts_with("| flat | adaptive, bus 16 ms | 6 | 2 |"),
            "{table}"
        );
        assert!(
            lines[4].starts_with("| flat | adaptive, bus 1 ms | 6 | 1 |"),
            "{table}"
        );
        assert!(
            lines[5].starts_with("| flat | adaptive, direct 1 ms | 6 | 1 |"),
            "{table}"
        );
    }

    #[test]
    fn a_bench_at_a_read_limit_runs_every_trial_at_it_and_tables_it_apart() {
        let parse = |extra: &[&str]| {
            let mut argv = vec!["--trials", "1", "--gaits", "tripod"];
            argv.extend_from_slice(extra);
            bench_args(&argv)
        };
        let bench = parse(&["--reads-per-tick", "18"]);
        let all = jobs(&bench).unwrap();
        let trial = run_args(&all[0], &bench);
        assert_eq!(trial.reads_per_tick, Some(18));
        assert!(command(&trial).contains(" --reads-per-tick 18 "));
        // Refused before any trial: more reads than a 16 ms timer fits, or
        // a read limit through the bus (the bus master's reads are its own).
        let never = AtomicBool::new(false);
        for extra in [
            &["--reads-per-tick", "18", "--latency-timer-ms", "16"][..],
            &["--reads-per-tick", "18", "--via-bus"],
        ] {
            let e = run(&parse(extra), &never).unwrap_err();
            assert!(e.contains("--reads-per-tick"), "{e}");
        }
        // Its rows group apart from the default's.
        let direct = row("flat", true, 0.011, "0.1");
        let at_18 = direct.replace(" --csv-row", " --reads-per-tick 18 --csv-row");
        let at_1_ms = direct.replace(
            " --csv-row",
            " --latency-timer-ms 1 --reads-per-tick 18 --csv-row",
        );
        let text = format!("{direct}\n{at_18}\n{at_1_ms}\n");
        let table = table(&parse_rows("t.csv", &text).unwrap());
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 5, "{table}");
        assert!(
            lines[3].starts_with("| flat | adaptive, 18 reads a tick | 6 | 1 |"),
            "{table}"
        );
        assert!(
            lines[4].starts_with("| flat | adaptive, direct 1 ms, 18 reads a tick | 6 | 1 |"),
            "{table}"
        );
    }

    #[test]
    fn a_short_row_is_refused_with_its_line() {
        let e = parse_rows("t.csv", "flat,adaptive,7\n").unwrap_err();
        assert!(e.starts_with("t.csv:1: 3 fields, expected 26"), "{e}");
    }
}

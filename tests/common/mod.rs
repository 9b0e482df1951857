//! Helpers of the system tests: find the service binaries, give each test
//! its own iceoryx2 namespace, and make sure no child process outlives a test.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The short tripod course (0.3 m of flat ground at friction 0.8) that the
/// tactile tripod walks directly (tests/walking.rs) and through the bus
/// master (tests/via_bus_tripod.rs).
pub const SHORT_FLAT_TRIPOD_COURSE: &str =
    "name = \"short-flat-tripod\"\ngoal_x_m = 0.3\ntime_limit_s = 40\nfriction = 0.8\n";

/// The directory of the binaries built with this test (target/<profile>);
/// the one the trial and the benchmarks use too.
pub fn bin_dir() -> PathBuf {
    hexapod_launch::bin_dir()
}

/// Path of a service binary; fails the test with a hint if it was not built.
pub fn binary(name: &str) -> PathBuf {
    let path = hexapod_launch::binary_path(name);
    assert!(
        path.exists(),
        "{} is missing: build the workspace first (cargo build --release --workspace)",
        path.display()
    );
    path
}

/// A whole system of the system file's `mode` (e.g. "sim" with
/// `[("scenario", "flat"), ("clock", "realtime"), ("gait", "adaptive")]`)
/// in `namespace`, its logs in `log_dir`; stopped when dropped.
pub fn start_system(
    mode: &str,
    values: &[(&str, &str)],
    namespace: &str,
    log_dir: &std::path::Path,
) -> hexapod_launch::Supervisor {
    let plan = hexapod_launch::System::builtin()
        .plan(mode, values)
        .unwrap_or_else(|e| panic!("{e}"));
    hexapod_launch::Supervisor::start(plan, namespace, log_dir).unwrap_or_else(|e| panic!("{e}"))
}

/// A namespace no other test (or run) uses.
pub fn unique_namespace(tag: &str) -> String {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{}-{}",
        std::process::id(),
        tag,
        COUNTER.fetch_add(1, Ordering::Relaxed)
    )
}

/// A child process killed when dropped (a failing test leaves nothing behind).
pub struct ChildGuard {
    pub child: Child,
    pub name: String,
}

impl ChildGuard {
    pub fn spawn(name: &str, args: &[&str], namespace: &str) -> ChildGuard {
        Self::spawn_with_env(name, args, namespace, &[])
    }

    /// `spawn` with more environment variables (e.g. `HEXAPOD_DEBUG`).
    pub fn spawn_with_env(
        name: &str,
        args: &[&str],
        namespace: &str,
        env: &[(&str, &str)],
    ) -> ChildGuard {
        let child = Command::new(binary(name))
            .args(args)
            .env("HEXAPOD_NS", namespace)
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        ChildGuard {
            child,
            name: name.to_string(),
        }
    }

    /// Sends a signal (e.g. "INT", "TERM", "KILL") with kill(1).
    pub fn signal(&self, signal: &str) {
        let status = Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(self.child.id().to_string())
            .status()
            .expect("kill(1) runs");
        assert!(
            status.success(),
            "kill -{signal} {} failed",
            self.child.id()
        );
    }

    /// Kills the process (if it still runs) and returns what it wrote to
    /// stderr: for a failing test's message, so that a failure seen once
    /// (in CI) says which process stopped and why.
    pub fn kill_and_stderr(&mut self) -> String {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
        let mut text = String::new();
        if let Some(stderr) = self.child.stderr.as_mut() {
            let _ = std::io::Read::read_to_string(stderr, &mut text);
        }
        format!("--- {} (stderr) ---\n{text}", self.name)
    }

    /// Waits for the exit code, at most `timeout`.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<i32> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Runs `hexapod-trial run` on a scenario given as TOML text, with extra
/// arguments; returns its JSON report and the gait planner's log.
pub fn run_trial(scenario_toml: &str, gait: &str, extra: &[&str]) -> (serde_json::Value, String) {
    let (code, out, report, gait_log) = run_trial_with(scenario_toml, gait, extra, |_| {});
    assert_eq!(code, Some(0), "trial did not run: {out}");
    (report.expect("a report"), gait_log)
}

/// A running trial, as `during` sees it.
pub struct RunningTrial<'a> {
    pub pid: u32,
    /// The trial's log directory: NAME.log and NAME.pid of each process.
    pub log_dir: &'a Path,
}

impl RunningTrial<'_> {
    /// The pid of one of the trial's processes, once it has started.
    pub fn process_pid(&self, name: &str, timeout: Duration) -> u32 {
        let file = self.log_dir.join(format!("{name}.pid"));
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(pid) = std::fs::read_to_string(&file)
                .ok()
                .and_then(|t| t.trim().parse().ok())
            {
                return pid;
            }
            assert!(
                Instant::now() < deadline,
                "no {} within {timeout:?}",
                file.display()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Runs a trial like `run_trial` and calls `during` while it runs; returns
/// its exit code, its stdout and stderr, the report (if the last line is
/// one) and the gait planner's log.
pub fn run_trial_with(
    scenario_toml: &str,
    gait: &str,
    extra: &[&str],
    during: impl FnOnce(&RunningTrial),
) -> (Option<i32>, String, Option<serde_json::Value>, String) {
    let (code, out, report, logs) = run_trial_keeping_logs(scenario_toml, gait, extra, &[], during);
    let gait_log = logs
        .into_iter()
        .find(|(name, _)| name == "gait")
        .map(|(_, text)| text)
        .unwrap_or_default();
    (code, out, report, gait_log)
}

/// A trial's exit code, stdout and stderr, report (if the last line is one)
/// and every process's log (name without `.log`, text).
pub type TrialOutcome = (
    Option<i32>,
    String,
    Option<serde_json::Value>,
    Vec<(String, String)>,
);

/// `run_trial_with` with more environment variables for its processes,
/// returning every process's log (name without `.log`, text) instead of
/// the gait planner's alone: what a failing real-time test prints, as its
/// log directory is gone when it reports.
pub fn run_trial_keeping_logs(
    scenario_toml: &str,
    gait: &str,
    extra: &[&str],
    env: &[(&str, &str)],
    during: impl FnOnce(&RunningTrial),
) -> TrialOutcome {
    let dir = std::env::temp_dir().join(unique_namespace("trial"));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("course.toml");
    std::fs::write(&file, scenario_toml).unwrap();
    let mut args = vec![
        "run",
        "--scenario",
        file.to_str().unwrap(),
        "--gait",
        gait,
        "--log-dir",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let mut run =
        ChildGuard::spawn_with_env("hexapod-trial", &args, &unique_namespace("unused"), env);
    // Read stderr as it comes: a full pipe would block the trial.
    let mut stderr = run.child.stderr.take().unwrap();
    let stderr_reader = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = std::io::Read::read_to_string(&mut stderr, &mut text);
        text
    });
    during(&RunningTrial {
        pid: run.child.id(),
        log_dir: &dir,
    });
    let code = run.wait_exit(Duration::from_secs(600));
    let mut out = String::new();
    std::io::Read::read_to_string(run.child.stdout.as_mut().unwrap(), &mut out).unwrap();
    let err = stderr_reader.join().unwrap_or_default();
    let report = out
        .lines()
        .last()
        .and_then(|l| serde_json::from_str(l).ok());
    let mut logs: Vec<(String, String)> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter_map(|entry| {
            let path = entry.path();
            let name = path
                .file_name()?
                .to_str()?
                .strip_suffix(".log")?
                .to_string();
            Some((name, std::fs::read_to_string(&path).unwrap_or_default()))
        })
        .collect();
    logs.sort();
    std::fs::remove_dir_all(&dir).unwrap();
    (code, format!("{out}\n{err}"), report, logs)
}

/// What a failing trial through the bus needs to be understood, from its
/// logs (run with `HEXAPOD_DEBUG`): the bus master's tick summary
/// (overruns, commands that missed their tick), every landing, the gait's
/// exit line, and the detector's readings under a goal that stood still.
pub fn bus_trial_diagnosis(logs: &[(String, String)]) -> String {
    logs.iter()
        .flat_map(|(name, text)| {
            let lines: Vec<&str> = text.lines().collect();
            let wanted: Vec<&str> = match name.as_str() {
                "bus" => lines.last().copied().into_iter().collect(),
                "gait" => lines
                    .iter()
                    .copied()
                    .filter(|l| l.contains("landed") || l.contains("stopped after"))
                    .collect(),
                "contact" => lines
                    .iter()
                    .copied()
                    .filter(|l| l.contains(" step 0 ") || l.contains(" step -"))
                    .collect(),
                _ => Vec::new(),
            };
            wanted.into_iter().map(move |l| format!("\n  {name}: {l}"))
        })
        .collect()
}

/// Whether the host fell behind real time during a trial through the bus,
/// and how: ticks the bus master overran (its exit line), the simulator's
/// physics stalled for over a tick (its exit line: it makes the
/// time up afterwards, so the real-time factor no longer shows a stall;
/// on a quiet machine it falls up to 10 ms behind at 16 ms latency, where
/// the chain and the bus master spin out their waits),
/// or a real-time factor under 0.98 (a quiet machine keeps 0.99-1.01).
pub fn host_fell_behind(report: &serde_json::Value, logs: &[(String, String)]) -> Option<String> {
    let overran: u64 = logs
        .iter()
        .find(|(name, _)| name == "bus")
        .and_then(|(_, text)| text.lines().last())
        .and_then(|line| line.split(" overran").next())
        .and_then(|head| head.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    let physics_behind_ms: f64 = logs
        .iter()
        .find(|(name, _)| name == "sim")
        .and_then(|(_, text)| text.lines().find(|l| l.contains("physics fell behind")))
        .and_then(|line| line.split("at most ").nth(1))
        .and_then(|tail| tail.split(" ms").next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0.0);
    let factor = report["realtime_factor"].as_f64().unwrap_or(1.0);
    let tick_ms = hexapod_model::TICK_S * 1e3;
    (overran > 0 || physics_behind_ms > tick_ms || factor < 0.98).then(|| {
        format!(
            "{overran} ticks overran, physics {physics_behind_ms:.1} ms behind at most, \
             {factor:.3}x real time"
        )
    })
}

/// Runs of a trial through the bus at most: a failing run whose host fell
/// behind is run again, twice at most. (One rerun was not enough on CI:
/// the host stalled both runs of one test, at 0.89x and 0.76x real time.)
const BUS_TRIAL_RUNS: u32 = 3;

/// A trial through the bus in real time, held to `check`. A run that fails
/// it while the host fell behind real time (`host_fell_behind`: this
/// virtual machine stalls now and then for 0.1-1 s, and CI's more) says
/// nothing about the controller on a host that keeps time: a stalled
/// simulator's servos stop, and a servo that stops while its goal goes on
/// is what a contact looks like. So it is run again, up to
/// `BUS_TRIAL_RUNS` runs; a run that fails on a host that kept time, or
/// the last, fails the test. Every run's figures are printed. A failure
/// panics with the check's message and `bus_trial_diagnosis`. Returns the
/// report that passed.
pub fn run_bus_trial_checked(
    scenario_toml: &str,
    gait: &str,
    extra: &[&str],
    check: impl Fn(&serde_json::Value) -> Result<(), String>,
) -> serde_json::Value {
    let mut tries = 0;
    loop {
        tries += 1;
        let (code, out, report, logs) = run_trial_keeping_logs(
            scenario_toml,
            gait,
            extra,
            &[("HEXAPOD_DEBUG", "1")],
            |_| {},
        );
        assert_eq!(code, Some(0), "trial did not run: {out}");
        let report = report.expect("a report");
        let Err(failure) = check(&report) else {
            return report;
        };
        let stalled = host_fell_behind(&report, &logs);
        let diagnosis = bus_trial_diagnosis(&logs);
        match stalled {
            Some(how) if tries < BUS_TRIAL_RUNS => {
                println!(
                    "run {tries} failed while the host fell behind ({how}), run again: {failure}: {report}{diagnosis}"
                );
            }
            _ => panic!(
                "{failure} (run {tries}; host: {}): {report}{diagnosis}",
                stalled.as_deref().unwrap_or("kept real time")
            ),
        }
    }
}

/// Pids of live processes whose `HEXAPOD_NS` starts with `prefix` (their
/// iceoryx2 namespace): what is left of a system.
pub fn processes_in_namespace(prefix: &str) -> Vec<u32> {
    let wanted = format!("HEXAPOD_NS={prefix}");
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|n| n.parse::<u32>().ok())
        else {
            continue;
        };
        let Ok(environ) = std::fs::read(entry.path().join("environ")) else {
            continue;
        };
        let zombie = std::fs::read_to_string(entry.path().join("stat"))
            .map(|s| {
                s.rsplit(')')
                    .next()
                    .unwrap_or("")
                    .trim_start()
                    .starts_with('Z')
            })
            .unwrap_or(true);
        if !zombie
            && environ
                .split(|&b| b == 0)
                .any(|var| var.starts_with(wanted.as_bytes()))
        {
            found.push(pid);
        }
    }
    found
}

/// The report's ticks by the fewest feet down in them (index: feet, 0-6).
pub fn ticks_by_feet_down(report: &serde_json::Value) -> Vec<u64> {
    report["ticks_by_feet_down"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_u64().unwrap())
        .collect()
}

/// Fewer than five feet down in at most `share` of a report's ticks, and
/// `fewest` feet at the fewest: the pentapod's support, one foot in the
/// air at a time.
pub fn assert_support(report: &serde_json::Value, share: f64, fewest: u64) {
    if let Some(failure) = support_failure(report, share, fewest) {
        panic!("{failure}: {report}");
    }
}

/// What `assert_support` would fail on, if anything.
pub fn support_failure(report: &serde_json::Value, share: f64, fewest: u64) -> Option<String> {
    let by_feet = ticks_by_feet_down(report);
    let below_five: u64 = by_feet[..5].iter().sum();
    let all: u64 = by_feet.iter().sum();
    let least = report["min_support_legs"].as_u64().unwrap();
    if (below_five as f64) > share * all as f64 {
        Some(format!("{below_five} of {all} ticks below five feet"))
    } else if least < fewest {
        Some(format!("{least} feet at the fewest, under {fewest}"))
    } else {
        None
    }
}

/// A simulator in `ns` serving the virtual AX-12A chain on a pty at the 1 ms
/// latency timer, with extra (fault) arguments; the pty's path once it exists.
pub fn virtual_chain(ns: &str, extra: &[&str]) -> (ChildGuard, PathBuf) {
    let dir = std::env::temp_dir().join(unique_namespace("pty"));
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("servo-bus");
    let mut args = vec![
        "--scenario",
        "flat",
        "--serve-pty",
        link.to_str().unwrap(),
        "--latency-timer-ms",
        "1",
    ];
    args.extend_from_slice(extra);
    let sim = ChildGuard::spawn("hexapod-sim", &args, ns);
    let deadline = Instant::now() + Duration::from_secs(20);
    while !link.exists() {
        assert!(
            Instant::now() < deadline,
            "the sim did not create {}",
            link.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    (sim, link)
}

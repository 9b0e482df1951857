//! Killing parts of the running system: every controller process is killed
//! with SIGKILL once during a lockstep walk over rough ground and restarted;
//! the robot keeps standing meanwhile and the walk goes on without a jump.
//! Restarts are counted by the trial's supervisor, also when the kill comes
//! from outside the trial; and no process of a trial outlives it, however
//! the trial ends.

mod common;

use common::{RunningTrial, processes_in_namespace};
use std::time::{Duration, Instant};

/// The goal lies past the last kill (16 s) at the faster pentapod's pace
/// too (about 2 cm/s: 0.25 m were crossed at 14 s; 1.8 cm/s with eight
/// restarts).
const ROUGH: &str = "name = \"restart-rough\"\ngoal_x_m = 0.45\ntime_limit_s = 90\nfriction = 0.8\n\
                     [heightfield]\norigin_m = [-0.5, -0.6]\nsize_m = [1.4, 1.2]\ncell_m = 0.05\namplitude_m = 0.015\nseed = 5\n";

fn trial(extra: &[&str]) -> serde_json::Value {
    let (report, gait_log) = common::run_trial(ROUGH, "adaptive", extra);
    assert_eq!(report["success"], true, "{report}\n{gait_log}");
    report
}

/// Largest goal change allowed at the first command of a restarted gait
/// planner: one servo unit (0.0051 rad) of rounding, with margin.
const RESUME_JUMP_BOUND_RAD: f64 = 0.01;

fn signal(pid: u32, signal: &str) {
    let status = std::process::Command::new("kill")
        .arg(format!("-{signal}"))
        .arg(pid.to_string())
        .status()
        .unwrap();
    assert!(status.success(), "kill -{signal} {pid}");
}

/// Waits until the trial's log of `name` holds `text`.
fn wait_for_log(trial: &RunningTrial, name: &str, text: &str, timeout: Duration) {
    let file = trial.log_dir.join(format!("{name}.log"));
    let deadline = Instant::now() + timeout;
    while !std::fs::read_to_string(&file).is_ok_and(|log| log.contains(text)) {
        assert!(
            Instant::now() < deadline,
            "{} has no {text:?} within {timeout:?}",
            file.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// What is left of the trial with this pid, waiting up to `timeout` for it
/// to go.
fn left_of_trial(pid: u32, timeout: Duration) -> Vec<u32> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = processes_in_namespace(&format!("trial-{pid}-"));
        if left.is_empty() || Instant::now() > deadline {
            return left;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Each controller killed at moments spread over the step's phases (a kill
/// lands a few ticks after its moment, as the trial sees the simulated time):
/// a gait killed mid-swing, a detector killed while a foot was touching
/// down, a leveller killed between request and answer were each once found
/// to tilt the body 9-14 deg onto three legs.
const KILLS: [&str; 8] = [
    "gait@5",
    "contact@6.45",
    "gait@8.2",
    "contact@9.25",
    "leveller@11",
    "gait@12.5",
    "contact@14",
    "leveller@16",
];

#[test]
fn each_controller_killed_at_several_moments_and_the_walk_goes_on() {
    let args: Vec<&str> = KILLS.iter().flat_map(|k| ["--kill", k]).collect();
    let report = trial(&args);
    // Counted by the supervisor: one restart a kill, and no crash besides.
    assert_eq!(report["restarts"], KILLS.len(), "{report}");
    let resume = report["max_resume_jump_rad"].as_f64().unwrap();
    assert!(
        resume < RESUME_JUMP_BOUND_RAD,
        "goal jump at resume {resume} rad"
    );
    // No bar on `min_support_legs`: see tests/walking.rs.
    assert!(
        report["body_contact_s"].as_f64().unwrap() == 0.0,
        "{report}"
    );
}

#[test]
fn the_simulator_killed_and_restarted_the_controllers_go_on() {
    let report = trial(&["--kill", "sim@8"]);
    assert_eq!(report["restarts"], 1, "{report}");
    // The new world was judged tick by tick from its first tick on, and
    // the controllers walked the restarted robot to the goal standing.
    assert_eq!(report["missed_ticks"], 0, "{report}");
    assert!(report["sim_time_s"].as_f64().unwrap() > 8.0, "{report}");
    assert!(report["distance_m"].as_f64().unwrap() >= 0.25, "{report}");
    assert!(report["max_tilt_deg"].as_f64().unwrap() < 15.0, "{report}");
    assert!(
        report["body_contact_s"].as_f64().unwrap() == 0.0,
        "{report}"
    );
}

#[test]
fn a_controller_killed_from_outside_the_trial_is_restarted_and_counted() {
    let (code, out, report, gait_log) = common::run_trial_with(ROUGH, "adaptive", &[], |trial| {
        let timeout = Duration::from_secs(60);
        // Walking: the planner has its calibration.
        wait_for_log(trial, "gait", "calibration received", timeout);
        let first = trial.process_pid("gait", timeout);
        signal(first, "KILL");
        // The supervisor starts a new planner, which resumes the walk.
        wait_for_log(trial, "gait", "resuming at tick", timeout);
        assert_ne!(trial.process_pid("gait", timeout), first);
    });
    assert_eq!(code, Some(0), "{out}");
    let report = report.expect("a report");
    assert_eq!(report["success"], true, "{report}\n{gait_log}");
    assert!(report["restarts"].as_u64().unwrap() >= 1, "{report}");
    assert!(
        out.contains("gait exited (killed by signal 9)"),
        "the trial did not see the kill: {out}"
    );
    let resume = report["max_resume_jump_rad"].as_f64().unwrap();
    assert!(
        resume < RESUME_JUMP_BOUND_RAD,
        "goal jump at resume {resume} rad"
    );
}

/// A process stopped and continued (SIGSTOP, SIGCONT: a debugger, a
/// shell's Ctrl-Z and `fg`) goes on where it was. Linux cuts the socket
/// wait of a continued process short as a signal does, and every
/// controller once took that for SIGINT and exited.
#[test]
fn a_controller_stopped_and_continued_goes_on_without_a_restart() {
    let (code, out, report, gait_log) = common::run_trial_with(ROUGH, "adaptive", &[], |trial| {
        let timeout = Duration::from_secs(60);
        wait_for_log(trial, "gait", "calibration received", timeout);
        // Quick: the lockstep walk lasts a few seconds of wall time.
        for name in ["contact", "gait", "leveller"] {
            let pid = trial.process_pid(name, timeout);
            signal(pid, "STOP");
            std::thread::sleep(Duration::from_millis(50));
            signal(pid, "CONT");
            std::thread::sleep(Duration::from_millis(100));
        }
    });
    assert_eq!(code, Some(0), "{out}");
    let report = report.expect("a report");
    assert_eq!(report["success"], true, "{report}\n{gait_log}");
    assert_eq!(report["restarts"], 0, "{report}\n{out}");
}

#[test]
fn a_bad_kill_argument_is_refused_and_leaves_no_process() {
    let mut pid = 0;
    let (code, out, report, _) = common::run_trial_with(
        ROUGH,
        "adaptive",
        &["--kill", "gait@3", "--kill", "nosuch@5"],
        |trial| pid = trial.pid,
    );
    assert_eq!(code, Some(2), "{out}");
    assert!(report.is_none(), "{out}");
    assert!(
        out.contains(
            "--kill nosuch@5: no process nosuch in this trial (it has sim, leveller, contact, gait)"
        ),
        "{out}"
    );
    assert_eq!(left_of_trial(pid, Duration::ZERO), Vec::<u32>::new());
}

#[test]
fn an_interrupted_trial_stops_every_process_it_started() {
    let mut pid = 0;
    let mut started = Vec::new();
    let (code, out, _, _) = common::run_trial_with(ROUGH, "adaptive", &[], |trial| {
        pid = trial.pid;
        wait_for_log(
            trial,
            "gait",
            "calibration received",
            Duration::from_secs(60),
        );
        started = processes_in_namespace(&format!("trial-{pid}-"));
        signal(pid, "INT");
    });
    assert_eq!(started.len(), 4, "sim and three controllers: {started:?}");
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("hexapod-trial: error: interrupted"), "{out}");
    assert_eq!(left_of_trial(pid, Duration::ZERO), Vec::<u32>::new());
}

#[test]
fn a_trial_killed_with_sigkill_takes_its_processes_with_it() {
    let mut pid = 0;
    let (code, _, _, _) = common::run_trial_with(ROUGH, "adaptive", &[], |trial| {
        pid = trial.pid;
        wait_for_log(
            trial,
            "gait",
            "calibration received",
            Duration::from_secs(60),
        );
        signal(pid, "KILL");
    });
    assert_eq!(code, None, "killed by a signal");
    // Each gets SIGTERM when the trial dies, and shuts down cleanly.
    assert_eq!(
        left_of_trial(pid, Duration::from_secs(10)),
        Vec::<u32>::new()
    );
}

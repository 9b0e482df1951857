//! Killing parts of the running system: every controller process is killed
//! with SIGKILL once during a lockstep walk over rough ground and restarted;
//! the robot keeps standing meanwhile and the walk goes on without a jump.

mod common;

use common::{ChildGuard, unique_namespace};
use std::time::Duration;

const ROUGH: &str = "name = \"restart-rough\"\ngoal_x_m = 0.25\ntime_limit_s = 90\nfriction = 0.8\n\
                     [heightfield]\norigin_m = [-0.5, -0.6]\nsize_m = [1.4, 1.2]\ncell_m = 0.05\namplitude_m = 0.015\nseed = 5\n";

fn trial(extra: &[&str]) -> serde_json::Value {
    let dir = std::env::temp_dir().join(unique_namespace("restart"));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("course.toml");
    std::fs::write(&file, ROUGH).unwrap();
    let mut args = vec![
        "run",
        "--scenario",
        file.to_str().unwrap(),
        "--gait",
        "adaptive",
        "--log-dir",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let mut run = ChildGuard::spawn("hexapod-trial", &args, &unique_namespace("unused"));
    let code = run.wait_exit(Duration::from_secs(600));
    let mut out = String::new();
    std::io::Read::read_to_string(run.child.stdout.as_mut().unwrap(), &mut out).unwrap();
    assert_eq!(code, Some(0), "trial did not run: {out}");
    let gait_log = std::fs::read_to_string(dir.join("gait.log")).unwrap_or_default();
    let report: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(report["success"], true, "{report}\n{gait_log}");
    report
}

/// Largest goal change allowed at the first command of a restarted gait
/// planner: one servo unit (0.0051 rad) of rounding, with margin.
const RESUME_JUMP_BOUND_RAD: f64 = 0.01;

#[test]
fn each_controller_killed_once_and_the_walk_goes_on() {
    let report = trial(&[
        "--kill",
        "gait@6",
        "--kill",
        "contact@11",
        "--kill",
        "leveller@16",
    ]);
    assert_eq!(report["restarts"], 3);
    let resume = report["max_resume_jump_rad"].as_f64().unwrap();
    assert!(
        resume < RESUME_JUMP_BOUND_RAD,
        "goal jump at resume {resume} rad"
    );
    assert!(
        report["min_support_legs"].as_u64().unwrap() >= 4,
        "{report}"
    );
    assert!(
        report["body_contact_s"].as_f64().unwrap() == 0.0,
        "{report}"
    );
}

#[test]
fn the_simulator_killed_and_restarted_the_controllers_go_on() {
    let report = trial(&["--kill", "sim@8"]);
    assert_eq!(report["restarts"], 1);
}

//! Killing parts of the running system: every controller process is killed
//! with SIGKILL once during a lockstep walk over rough ground and restarted;
//! the robot keeps standing meanwhile and the walk goes on without a jump.

mod common;

const ROUGH: &str = "name = \"restart-rough\"\ngoal_x_m = 0.25\ntime_limit_s = 90\nfriction = 0.8\n\
                     [heightfield]\norigin_m = [-0.5, -0.6]\nsize_m = [1.4, 1.2]\ncell_m = 0.05\namplitude_m = 0.015\nseed = 5\n";

fn trial(extra: &[&str]) -> serde_json::Value {
    let (report, gait_log) = common::run_trial(ROUGH, "adaptive", extra);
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

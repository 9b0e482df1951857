//! Real trials: the simulator in lockstep with the contact detector, gait
//! planner and leveller, each its own process, judged from ground truth.
//! Short goal lines keep them within CI time.

mod common;

use common::{ChildGuard, unique_namespace};
use std::time::Duration;

fn trial(scenario_toml: &str, gait: &str) -> serde_json::Value {
    trial_with(scenario_toml, gait, &[])
}

fn trial_with(scenario_toml: &str, gait: &str, extra: &[&str]) -> serde_json::Value {
    let dir = std::env::temp_dir().join(unique_namespace("walk"));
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
    let mut run = ChildGuard::spawn("hexapod-trial", &args, &unique_namespace("unused"));
    let code = run.wait_exit(Duration::from_secs(600));
    let mut out = String::new();
    std::io::Read::read_to_string(run.child.stdout.as_mut().unwrap(), &mut out).unwrap();
    assert_eq!(code, Some(0), "trial did not run: {out}");
    let report: serde_json::Value =
        serde_json::from_str(out.lines().last().expect("a report line")).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    report
}

fn assert_walked_safely(report: &serde_json::Value) {
    assert_eq!(report["success"], true, "{report}");
    assert!(
        report["min_support_legs"].as_u64().unwrap() >= 4,
        "{report}"
    );
    assert!(
        report["peak_femur_torque_frac"].as_f64().unwrap() < 0.6,
        "{report}"
    );
    assert!(report["max_tilt_deg"].as_f64().unwrap() < 10.0, "{report}");
    assert!(
        report["body_contact_s"].as_f64().unwrap() == 0.0,
        "{report}"
    );
}

#[test]
fn adaptive_gait_walks_on_flat_ground() {
    let report = trial(
        "name = \"short-flat\"\ngoal_x_m = 0.15\ntime_limit_s = 40\nfriction = 0.8\n",
        "adaptive",
    );
    assert_walked_safely(&report);
}

#[test]
fn adaptive_gait_walks_over_rough_ground() {
    // The robot starts on the built-in rough patch's kind of terrain.
    let course = "name = \"short-rough\"\ngoal_x_m = 0.15\ntime_limit_s = 60\nfriction = 0.8\n\
                  [heightfield]\norigin_m = [-0.5, -0.6]\nsize_m = [1.4, 1.2]\ncell_m = 0.05\namplitude_m = 0.015\nseed = 3\n";
    let report = trial(course, "adaptive");
    assert_walked_safely(&report);
}

#[test]
fn adaptive_gait_walks_through_the_bus_master_and_real_protocol_bytes() {
    // Sim serving a virtual AX-12A chain on a pty (16 ms adapter latency:
    // two reads a tick, as on the paper's robot), hexapod-bus driving it.
    // Real time, so a short goal.
    let report = trial_with(
        "name = \"bus-flat\"\ngoal_x_m = 0.1\ntime_limit_s = 40\nfriction = 0.8\n",
        "adaptive",
        &["--via-bus"],
    );
    assert_walked_safely(&report);
}

//! Courses with turns: the trial's operator steers the robot through the
//! waypoints with walk commands (from the true pose, as a person watching
//! would); the controller sees neither the course nor the truth.

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A short version of the built-in `turn`: 0.2 m ahead, 90 deg left on the
/// spot, 0.25 m up +y, on a rough patch of its own.
const SHORT_TURN_COURSE: &str = "name = \"short-turn\"\ngoal_x_m = 0.2\ngoal_y_m = 0.25\ntime_limit_s = 200\nfriction = 0.8\n\
                  [heightfield]\norigin_m = [-0.5, -0.6]\nsize_m = [1.4, 1.4]\ncell_m = 0.05\namplitude_m = 0.015\nseed = 5\n\
                  [[waypoint]]\nx_m = 0.2\ny_m = 0.0\n[[waypoint]]\nx_m = 0.2\ny_m = 0.12\n";

#[test]
fn the_operator_steers_the_adaptive_gait_round_a_left_turn_over_rough_ground() {
    let (report, gait_log) = common::run_trial(SHORT_TURN_COURSE, "adaptive", &[]);
    assert_eq!(report["success"], true, "{report}\n{gait_log}");
    assert_eq!(report["waypoints_passed"], "2/2", "{report}");
    assert!(
        report["lateral_error_m"].as_f64().unwrap().abs() < 0.1,
        "{report}"
    );
    // No bar on `min_support_legs`: see tests/walking.rs.
    assert!(
        report["peak_femur_torque_frac"].as_f64().unwrap() <= 0.5,
        "{report}"
    );
    assert_eq!(report["body_contact_s"].as_f64().unwrap(), 0.0, "{report}");
    // The gait logged the operator's first command, and had every command
    // the operator promised by its tick (lockstep: the trial repeats).
    assert!(gait_log.contains("walk command"), "{gait_log}");
    assert!(
        !gait_log.contains("no answer from the operator"),
        "{gait_log}"
    );
}

#[test]
fn a_course_with_waypoints_repeats_tick_for_tick_however_busy_the_machine() {
    // The operator's commands are stamped with the truth's ticks and waited
    // for (lockstep), so a run beside two spinning threads is the same trial.
    let (quiet, quiet_log) = common::run_trial(SHORT_TURN_COURSE, "adaptive", &[]);
    let stop = Arc::new(AtomicBool::new(false));
    let hogs: Vec<_> = (0..2)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            })
        })
        .collect();
    let (busy, busy_log) = common::run_trial(SHORT_TURN_COURSE, "adaptive", &[]);
    stop.store(true, Ordering::Relaxed);
    for hog in hogs {
        hog.join().unwrap();
    }
    for key in [
        "success",
        "distance_m",
        "sim_time_s",
        "speed_m_per_s",
        "max_tilt_deg",
        "peak_femur_torque_frac",
        "landings",
        "ticks_by_feet_down",
        "lateral_error_m",
        "yaw_drift_deg_per_m",
        "waypoints_passed",
    ] {
        assert_eq!(
            quiet[key],
            busy[key],
            "{key}: quiet {quiet}\nbusy {busy}\nwaits missed, quiet:\n{}\nbusy:\n{}",
            peer_lines(&quiet_log),
            peer_lines(&busy_log)
        );
    }
}

/// The gait's lines about peers that missed a lockstep wait (or came back):
/// what would make a busy run differ.
fn peer_lines(gait_log: &str) -> String {
    gait_log
        .lines()
        .filter(|l| l.contains("no answer from") || l.contains("answers again"))
        .collect::<Vec<_>>()
        .join("\n")
}

//! Courses with turns: the trial's operator steers the robot through the
//! waypoints with walk commands (from the true pose, as a person watching
//! would); the controller sees neither the course nor the truth.

mod common;

#[test]
fn the_operator_steers_the_adaptive_gait_round_a_left_turn_over_rough_ground() {
    // A short version of the built-in `turn`: 0.2 m ahead, 90 deg left on
    // the spot, 0.25 m up +y, on a rough patch of its own.
    let course = "name = \"short-turn\"\ngoal_x_m = 0.2\ngoal_y_m = 0.25\ntime_limit_s = 200\nfriction = 0.8\n\
                  [heightfield]\norigin_m = [-0.5, -0.6]\nsize_m = [1.4, 1.4]\ncell_m = 0.05\namplitude_m = 0.015\nseed = 5\n\
                  [[waypoint]]\nx_m = 0.2\ny_m = 0.0\n[[waypoint]]\nx_m = 0.2\ny_m = 0.12\n";
    let (report, gait_log) = common::run_trial(course, "adaptive", &[]);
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

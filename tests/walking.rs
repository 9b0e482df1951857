//! Real trials: the simulator in lockstep with the contact detector, gait
//! planner and leveller, each its own process, judged from ground truth.
//! Short goal lines keep them within CI time.

mod common;

fn trial(scenario_toml: &str, gait: &str) -> serde_json::Value {
    trial_with(scenario_toml, gait, &[])
}

fn trial_with(scenario_toml: &str, gait: &str, extra: &[&str]) -> serde_json::Value {
    common::run_trial(scenario_toml, gait, extra).0
}

fn assert_walked_safely(report: &serde_json::Value) {
    assert_eq!(report["success"], true, "{report}");
    // No bar on `min_support_legs` on uneven ground since the judge counts
    // a foot as down only while the terrain pushes on it (before, a foot
    // within rapier's 2 cm of speculative contact counted): at worst 2-3
    // feet carry the robot for a few ticks there (README, "Support, counted
    // honestly"). On flat ground the standing feet are felt for load and
    // pressed down (`stance_load`), and `common::assert_support` holds
    // them at the default friction; the tilt, body contact and torque bars hold every trial.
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
fn standing_feet_are_felt_for_load_on_flat_ground() {
    // At the default friction (0.5, hard plastic on wood). Measured on
    // the flat built-in (1 m): 2.7 % of the ticks below five feet, four at
    // the fewest; before the standing feet were felt (f970abf), 21 %, LM
    // carrying nothing through RM's swings. This course: 2.4 %, four. (At
    // friction 0.8, where the feet cannot slide, the stance stays twisted
    // onto a diagonal: 22-29 %, two at the fewest; README, "standing feet
    // felt for load".)
    let report = trial(
        "name = \"short-flat-default-friction\"\ngoal_x_m = 0.3\ntime_limit_s = 40\n",
        "adaptive",
    );
    assert_walked_safely(&report);
    common::assert_support(&report, 0.1, 4);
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
fn tactile_tripod_walks_at_eighteen_reads_a_tick() {
    // A 1 ms adapter latency: every femur is read every tick, so three legs
    // feel for the ground at once; at least three feet stand throughout.
    // A group that lifts into the body shift makes the shift slow enough
    // for the feet left to hold the body's acceleration (in the solved
    // physics, before that bound, the front foot let go for part of a tick;
    // README, "Faster gaits", "The tripod on two feet for a moment").
    let report = trial_with(
        common::SHORT_FLAT_TRIPOD_COURSE,
        "tripod",
        &["--reads-per-tick", "18"],
    );
    assert_eq!(report["success"], true, "{report}");
    assert!(
        report["min_support_legs"].as_u64().unwrap() >= 3,
        "{report}"
    );
    assert!(
        report["peak_femur_torque_frac"].as_f64().unwrap() <= 0.5,
        "{report}"
    );
    assert!(report["max_tilt_deg"].as_f64().unwrap() < 10.0, "{report}");
    assert!(
        report["body_contact_s"].as_f64().unwrap() == 0.0,
        "{report}"
    );
}

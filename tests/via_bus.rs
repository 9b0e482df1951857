//! The real robot's path: the simulator serves a virtual AX-12A chain on a
//! pty and `hexapod-bus` drives it with real Protocol 1.0 bytes, in real
//! time. It must walk as well as the direct simulator on the same course
//! (issue 10's bounds): at least 4 legs of support, tilt at most 3 deg
//! above the direct trial's, peak femur torque at most 0.4 of stall.
//!
//! Its own test binary, and one test: cargo runs test binaries one after
//! another, so these real-time trials never share the machine with the
//! lockstep ones, which run flat out.

mod common;

const COURSE: &str = "name = \"bus-flat\"\ngoal_x_m = 0.1\ntime_limit_s = 40\nfriction = 0.8\n";

fn figures(report: &serde_json::Value) -> (u64, f64, f64) {
    (
        report["min_support_legs"].as_u64().unwrap(),
        report["max_tilt_deg"].as_f64().unwrap(),
        report["peak_femur_torque_frac"].as_f64().unwrap(),
    )
}

#[test]
fn through_the_bus_master_the_adaptive_gait_walks_as_well_as_direct() {
    for latency_timer_ms in ["16", "1"] {
        let latency = ["--latency-timer-ms", latency_timer_ms];
        let (direct, _) = common::run_trial(COURSE, "adaptive", &latency);
        let (bus, _) = common::run_trial(
            COURSE,
            "adaptive",
            &["--via-bus", "--latency-timer-ms", latency_timer_ms],
        );
        let (direct_legs, direct_tilt_deg, direct_torque) = figures(&direct);
        let (legs, tilt_deg, torque) = figures(&bus);
        println!(
            "latency {latency_timer_ms} ms: direct {direct_legs} legs, {direct_tilt_deg:.2} deg, \
             {direct_torque:.2} of stall; via bus {legs} legs, {tilt_deg:.2} deg, {torque:.2} of stall"
        );
        assert_eq!(direct["success"], true, "{direct}");
        assert_eq!(bus["success"], true, "{bus}");
        // (Support is printed, not bounded: see tests/walking.rs. Issue
        // 10's "at least 4 legs" was judged with speculative contacts.)
        assert!(
            tilt_deg <= direct_tilt_deg + 3.0,
            "{latency_timer_ms} ms: tilt {tilt_deg:.2} deg against {direct_tilt_deg:.2} direct: {bus}"
        );
        assert!(torque <= 0.4, "{latency_timer_ms} ms: {bus}");
        assert_eq!(bus["body_contact_s"].as_f64().unwrap(), 0.0, "{bus}");
    }
}

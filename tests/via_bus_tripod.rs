//! The real robot's fast path: with the adapter's latency timer at 1 ms the
//! bus master reads every servo every tick, so the tactile tripod (three
//! legs feeling for the ground at once) runs through `hexapod-bus` and real
//! Protocol 1.0 bytes on the simulator's virtual chain, in real time. It
//! must walk as the direct simulator does on the same course: issue 11's
//! tripod bounds (three feet throughout, peak femur torque at most 0.5 of
//! stall, no body contact) and issue 10's tilt bound (at most 3 deg above
//! the direct trial's).
//!
//! Its own test binary: cargo runs test binaries one after another, so this
//! real-time trial never shares the machine with the lockstep ones.

mod common;

use common::SHORT_FLAT_TRIPOD_COURSE as COURSE;

#[test]
fn through_the_bus_master_at_one_millisecond_the_tactile_tripod_walks_as_direct() {
    let latency = ["--latency-timer-ms", "1"];
    let (direct, _) = common::run_trial(COURSE, "tripod", &latency);
    let tilt_deg = |r: &serde_json::Value| r["max_tilt_deg"].as_f64().unwrap();
    assert_eq!(direct["success"], true, "{direct}");
    let direct_tilt_deg = tilt_deg(&direct);
    let bus = common::run_bus_trial_checked(
        COURSE,
        "tripod",
        &["--via-bus", latency[0], latency[1]],
        |bus| {
            let fail = |what: &str| Err(what.to_string());
            if bus["success"] != true {
                return fail("no success");
            }
            if bus["min_support_legs"].as_u64().unwrap() < 3 {
                return fail("under three feet");
            }
            if bus["peak_femur_torque_frac"].as_f64().unwrap() > 0.5 {
                return fail("over half of stall");
            }
            if tilt_deg(bus) > direct_tilt_deg + 3.0 {
                return Err(format!(
                    "tilted more than 3 deg over direct's {direct_tilt_deg:.2}"
                ));
            }
            if bus["body_contact_s"].as_f64().unwrap() != 0.0 {
                return fail("body contact");
            }
            // The simulator publishes every tick's truth from tick 0 on, in
            // real time as in lockstep: a tick the judge never saw is a
            // lost sample.
            if bus["missed_ticks"] != 0 {
                return fail("missed ticks");
            }
            Ok(())
        },
    );
    println!(
        "direct: {} legs, {:.2} deg, {:.2} of stall, {:.2} cm/s; via bus: {} legs, {:.2} deg, \
         {:.2} of stall, {:.2} cm/s",
        direct["min_support_legs"],
        tilt_deg(&direct),
        direct["peak_femur_torque_frac"].as_f64().unwrap(),
        direct["speed_m_per_s"].as_f64().unwrap() * 100.0,
        bus["min_support_legs"],
        tilt_deg(&bus),
        bus["peak_femur_torque_frac"].as_f64().unwrap(),
        bus["speed_m_per_s"].as_f64().unwrap() * 100.0,
    );
}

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
    // With the gait's and the detector's debugging lines (one a landing,
    // one a watched reading): what a failure on CI needs to be understood.
    let (code, out, bus, logs) = common::run_trial_keeping_logs(
        COURSE,
        "tripod",
        &["--via-bus", latency[0], latency[1]],
        &[("HEXAPOD_DEBUG", "1")],
        |_| {},
    );
    assert_eq!(code, Some(0), "trial did not run: {out}");
    let bus = bus.expect("a report");
    // The bus master's tick summary (overruns, commands that missed their
    // tick), the landings, the gait's exit line, and the readings of
    // descents under a goal that had stood still.
    let diagnosis: String = logs
        .iter()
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
        .collect();
    let bus_failing = |what: &str| format!("{what}: {bus}{diagnosis}");
    let tilt_deg = |r: &serde_json::Value| r["max_tilt_deg"].as_f64().unwrap();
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
    assert_eq!(direct["success"], true, "{direct}");
    assert_eq!(bus["success"], true, "{}", bus_failing("no success"));
    assert!(
        bus["min_support_legs"].as_u64().unwrap() >= 3,
        "{}",
        bus_failing("under three feet")
    );
    assert!(
        bus["peak_femur_torque_frac"].as_f64().unwrap() <= 0.5,
        "{}",
        bus_failing("over half of stall")
    );
    assert!(
        tilt_deg(&bus) <= tilt_deg(&direct) + 3.0,
        "{} against {direct}",
        bus_failing("tilted")
    );
    assert_eq!(
        bus["body_contact_s"].as_f64().unwrap(),
        0.0,
        "{}",
        bus_failing("body contact")
    );
    // The simulator publishes every tick's truth from tick 0 on, in real
    // time as in lockstep: a tick the judge never saw is a lost sample.
    assert_eq!(bus["missed_ticks"], 0, "{}", bus_failing("missed ticks"));
}

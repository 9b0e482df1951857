//! Health while walking, on the virtual AX-12A chain: the supply sags below
//! the servos' minimum mid-walk, or a servo stops answering; the bus master
//! reads the voltage in its READ (or reports the servo gone), the gait stops
//! walking and lowers the body onto the ground slowly, and holds it there.
//! Judged on the simulator's ground truth.

mod common;

use common::{ChildGuard, unique_namespace};
use hexapod_ipc::messages::{GaitMode, GaitState, ServoState, SimTruth};
use hexapod_ipc::node::Ipc;
use hexapod_ipc::topics::{GAIT_STATE, SERVO_STATE, SIM_TRUTH, ServiceNames};
use std::time::{Duration, Instant};

/// Second at which the fault comes (simulated, and for the vanishing servo
/// the virtual chain's wall clock, which the real-time simulator keeps).
const FAULT_AT_S: f64 = 9.0;
const SAG_V: &str = "5.5";

/// What a walk with a fault injected showed until 5 s after the rest began.
struct Run {
    truths: Vec<SimTruth>,
    modes: Vec<(u64, GaitMode)>,
    states: Vec<ServoState>,
    gait_log: String,
}

/// One real-time walk at a time: two side by side on two cores fell behind
/// the wall clock, and one of them came down at 5.0 cm/s (quiet: 3.3).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Walks the adaptive gait on the virtual chain with `faults` until it has
/// rested 5 s.
fn walk_until_rest(faults: &[&str]) -> Run {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ns = unique_namespace("health");
    let (mut sim, link) = common::virtual_chain(&ns, faults);
    let ipc = Ipc::open("health-test", ServiceNames::new(&ns).unwrap()).unwrap();
    let truths = ipc.input(&SIM_TRUTH).unwrap();
    let gaits = ipc.input(&GAIT_STATE).unwrap();
    let states = ipc.input(&SERVO_STATE).unwrap();
    let mut bus = ChildGuard::spawn(
        "hexapod-bus",
        &["--port", link.to_str().unwrap(), "--latency-timer-ms", "1"],
        &ns,
    );
    let mut leveller = ChildGuard::spawn("hexapod-leveller", &[], &ns);
    let mut contact = ChildGuard::spawn("hexapod-contact", &[], &ns);
    let mut gait = ChildGuard::spawn("hexapod-gait", &["--gait", "adaptive"], &ns);

    let mut truth_log: Vec<SimTruth> = Vec::new();
    let mut modes: Vec<(u64, GaitMode)> = Vec::new();
    let mut servo_log: Vec<ServoState> = Vec::new();
    let mut rested_since: Option<f64> = None;
    let deadline = Instant::now() + Duration::from_secs(35);
    // Until 5 s after the stop: about 2 s going down, then held.
    while rested_since.is_none_or(|t| truth_log.last().unwrap().time_s < t + 5.0) {
        if Instant::now() >= deadline {
            // Seen once in CI: not a single gait state in 35 s. Say which
            // process stopped and why.
            let logs: Vec<String> = [&mut sim, &mut bus, &mut leveller, &mut contact, &mut gait]
                .into_iter()
                .map(ChildGuard::kill_and_stderr)
                .collect();
            panic!(
                "no rest in time; modes {:?}, {} servo states, {} truths\n{}",
                modes.last(),
                servo_log.len(),
                truth_log.len(),
                logs.join("\n")
            );
        }
        while let Some(t) = truths.next().unwrap() {
            truth_log.push(t);
        }
        while let Some(g) = gaits.next().unwrap() {
            let g: GaitState = g;
            let mode = g.mode().unwrap();
            if modes.last().is_none_or(|&(_, m)| m != mode) {
                modes.push((g.tick, mode));
            }
        }
        while let Some(s) = states.next().unwrap() {
            servo_log.push(s);
        }
        if rested_since.is_none()
            && modes.last().is_some_and(|&(_, m)| m == GaitMode::Resting)
            && let Some(t) = truth_log.last()
        {
            rested_since = Some(t.time_s);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    gait.signal("INT");
    assert_eq!(gait.wait_exit(Duration::from_secs(10)), Some(0));
    let mut gait_log = String::new();
    std::io::Read::read_to_string(gait.child.stderr.as_mut().unwrap(), &mut gait_log).unwrap();
    Run {
        truths: truth_log,
        modes,
        states: servo_log,
        gait_log,
    }
}

/// The gait walked, then stopped for one of `faults` (pieces of its log
/// line), lowered the body slowly onto the ground and holds it there.
fn assert_rested_slowly(run: &Run, faults: &[&str]) {
    let modes = &run.modes;
    // The gait walked, then rested (it never walks again).
    let walking = modes.iter().position(|&(_, m)| m == GaitMode::Walking);
    let resting = modes.iter().position(|&(_, m)| m == GaitMode::Resting);
    assert!(
        walking.is_some_and(|w| resting.is_some_and(|r| w < r)),
        "{modes:?}"
    );
    assert_eq!(modes.last().unwrap().1, GaitMode::Resting, "{modes:?}");
    let log = &run.gait_log;
    for line in log
        .lines()
        .filter(|l| l.contains("walking stops") || l.contains("resting"))
    {
        eprintln!("{line}");
    }
    assert!(
        log.lines()
            .any(|l| l.contains("walking stops") && faults.iter().any(|f| l.contains(f))),
        "{log}"
    );
    assert!(log.contains("resting at tick"), "{log}");

    // From the truth: the body came down slowly (no fall) and rests.
    let truth_log = &run.truths;
    let standing: Vec<f64> = truth_log
        .iter()
        .filter(|t| t.time_s > FAULT_AT_S - 2.0 && t.time_s < FAULT_AT_S)
        .map(|t| t.body_position_m[2])
        .collect();
    let standing_z = standing.iter().sum::<f64>() / standing.len() as f64;
    let after: Vec<&SimTruth> = truth_log
        .iter()
        .filter(|t| t.time_s >= FAULT_AT_S)
        .collect();
    // Fastest descent over 0.2 s windows.
    let mut fastest_m_s = 0.0f64;
    for (i, t) in after.iter().enumerate() {
        if let Some(later) = after[i..].iter().find(|l| l.time_s >= t.time_s + 0.2) {
            let rate =
                (t.body_position_m[2] - later.body_position_m[2]) / (later.time_s - t.time_s);
            fastest_m_s = fastest_m_s.max(rate);
        }
    }
    let last = truth_log.last().unwrap();
    let rest_z = last.body_position_m[2];
    let held: Vec<f64> = truth_log
        .iter()
        .filter(|t| t.time_s > last.time_s - 1.5)
        .map(|t| t.body_position_m[2])
        .collect();
    let held_span = held.iter().cloned().fold(f64::MIN, f64::max)
        - held.iter().cloned().fold(f64::MAX, f64::min);
    eprintln!(
        "standing z {standing_z:.3} m, rest z {rest_z:.3} m, fastest descent {:.1} cm/s, \
         held within {:.1} mm over the last 1.5 s, body contact {}",
        fastest_m_s * 100.0,
        held_span * 1000.0,
        last.body_contact.get()
    );
    assert!(
        fastest_m_s < 0.05,
        "the body fell: {:.1} cm/s",
        fastest_m_s * 100.0
    );
    assert!(
        standing_z - rest_z > 0.035,
        "the body did not come down: {standing_z:.3} -> {rest_z:.3} m"
    );
    assert!(held_span < 0.003, "not held: {held_span:.4} m");
    // Torque stays on: the feet still carry some of the weight.
    assert!(
        last.foot_contact.iter().filter(|c| c.get()).count() >= 3,
        "feet off the ground"
    );
}

#[test]
fn a_sagging_supply_stops_the_walk_and_lowers_the_body_onto_the_ground() {
    let sag = format!("{FAULT_AT_S}:{SAG_V}");
    let run = walk_until_rest(&["--fault-supply-sag-at", &sag]);
    // The servos read back the supply: 12.0 V before the sag, 5.5 V after.
    let voltage_before = run
        .states
        .iter()
        .filter(|s| s.time_s < FAULT_AT_S - 1.0)
        .flat_map(|s| s.servos.iter().filter(|r| r.fresh.get()))
        .map(|r| r.voltage_dv)
        .collect::<Vec<_>>();
    assert!(!voltage_before.is_empty() && voltage_before.iter().all(|&v| v == 120));
    assert!(
        run.states
            .iter()
            .any(|s| s.servos.iter().any(|r| r.fresh.get() && r.voltage_dv == 55))
    );
    // Whichever the gait sees first: the voltage read, or the servo's own
    // input-voltage error bit.
    assert_rested_slowly(&run, &["supply 5.5 V", "error bits 0x01"]);
}

#[test]
fn a_servo_that_stops_answering_stops_the_walk_and_lowers_the_body() {
    // RR coxa (ID 8) ignores everything from 9 s on, goals too: it holds
    // its last goal, as a servo whose data line came loose would.
    let vanish = format!("8@{FAULT_AT_S}");
    let run = walk_until_rest(&["--fault-vanish", &vanish]);
    // Answering before, reported gone after (joint 15).
    assert!(
        run.states
            .iter()
            .filter(|s| s.time_s < FAULT_AT_S - 1.0)
            .all(|s| !s.servos[15].unresponsive.get())
    );
    assert!(run.states.last().unwrap().servos[15].unresponsive.get());
    assert_rested_slowly(&run, &["servo 8 reports no answer to its reads"]);
}

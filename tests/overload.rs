//! Overload shutdown while walking, in the lockstep direct simulator: one
//! femur servo starts with a low torque limit (a fault), so real physics
//! loads it past what it can hold. It shuts its output off (Alarm Shutdown:
//! torque limit 0, overload bit in every reading), the gait sees the bit,
//! relieves the leg and turns the torque off and on again, which ends the
//! shutdown; the walk goes on and the robot does not fall. Judged on the
//! simulator's ground truth.

mod common;

use common::{ChildGuard, unique_namespace};
use hexapod_dynamixel::protocol::StatusError;
use hexapod_ipc::messages::{ServoState, SimTruth};
use hexapod_ipc::node::Ipc;
use hexapod_ipc::topics::{SERVO_STATE, SIM_TRUTH, ServiceNames};
use std::time::{Duration, Instant};

/// The faulty servo: RM femur (ID 16, joint 13) with this torque limit.
/// RM steps last in the pentapod's order: the gait writes a femur's torque
/// limit when it caps that femur's descent, which would end the fault
/// before it loads the servo past its limit (LM, stepping third, lost its
/// fault so before the shutdown in some runs).
const FAULT: &str = "16:80";
const FEMUR: usize = 13;
/// Simulated seconds of walking.
const WALK_S: f64 = 30.0;

#[test]
fn an_overloaded_femur_shuts_down_is_recovered_and_the_robot_walks_on() {
    let ns = unique_namespace("overload");
    let ipc = Ipc::open("overload-test", ServiceNames::new(&ns).unwrap()).unwrap();
    let truths = ipc.input(&SIM_TRUTH).unwrap();
    let states = ipc.input(&SERVO_STATE).unwrap();
    let _sim = ChildGuard::spawn(
        "hexapod-sim",
        &[
            "--scenario",
            "flat",
            "--clock",
            "lockstep",
            "--fault-torque-limit",
            FAULT,
        ],
        &ns,
    );
    let _leveller = ChildGuard::spawn("hexapod-leveller", &[], &ns);
    let _contact = ChildGuard::spawn("hexapod-contact", &[], &ns);
    let _gait = ChildGuard::spawn("hexapod-gait", &["--gait", "adaptive"], &ns);

    let mut truth_log: Vec<SimTruth> = Vec::new();
    // (tick, overload bit) of every fresh reading of the weak femur.
    let mut femur_reads: Vec<(u64, bool)> = Vec::new();
    let mut last_state_tick: Option<u64> = None;
    let deadline = Instant::now() + Duration::from_secs(240);
    while truth_log.last().is_none_or(|t| t.time_s < WALK_S) {
        assert!(
            Instant::now() < deadline,
            "the walk did not get to {WALK_S} s in time (at {:?})",
            truth_log.last().map(|t| t.time_s)
        );
        while let Some(t) = truths.next().unwrap() {
            truth_log.push(t);
        }
        while let Some(s) = states.next().unwrap() {
            let s: ServoState = s;
            // Every state seen: the overload bit may be in one only.
            if let Some(prev) = last_state_tick {
                assert_eq!(s.tick, prev + 1, "servo states lost after tick {prev}");
            }
            last_state_tick = Some(s.tick);
            let r = &s.servos[FEMUR];
            if r.fresh.get() {
                femur_reads.push((s.tick, r.status_error_bits & StatusError::OVERLOAD != 0));
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let max_torque_nm = truth_log
        .iter()
        .map(|t| t.servo_torque_nm[FEMUR].abs())
        .fold(0.0f32, f32::max);
    eprintln!(
        "overload test: weak femur read {} times, max torque {max_torque_nm:.3} N m",
        femur_reads.len()
    );
    let shutdowns = femur_reads.windows(2).filter(|w| !w[0].1 && w[1].1).count();
    let recoveries = femur_reads.windows(2).filter(|w| w[0].1 && !w[1].1).count();
    assert!(shutdowns >= 1, "the weak femur never shut down");
    assert!(
        recoveries >= 1,
        "the weak femur's shutdown never ended: {:?}",
        femur_reads
            .iter()
            .filter(|r| r.1)
            .take(5)
            .collect::<Vec<_>>()
    );
    // The robot does not fall: upright, body off the ground, and walking.
    let max_tilt_deg = truth_log
        .iter()
        .map(|t| {
            let [x, y, _, _] = t.body_orientation_xyzw;
            // Tilt of the body z axis: 1 - 2 (x^2 + y^2) is its vertical part.
            (1.0 - 2.0 * (x * x + y * y))
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees()
        })
        .fold(0.0, f64::max);
    assert!(max_tilt_deg < 20.0, "tilted {max_tilt_deg:.1} deg");
    let body_contact = truth_log.iter().filter(|t| t.body_contact.get()).count();
    assert_eq!(body_contact, 0, "the body touched the ground");
    let start = truth_log.first().unwrap().body_position_m;
    let end = truth_log.last().unwrap().body_position_m;
    let walked_m = ((end[0] - start[0]).powi(2) + (end[1] - start[1]).powi(2)).sqrt();
    eprintln!(
        "overload test: {shutdowns} shutdowns, {recoveries} recoveries, max tilt {max_tilt_deg:.1} deg, walked {walked_m:.2} m in {WALK_S} s"
    );
    assert!(walked_m > 0.05, "walked only {walked_m:.3} m");
}

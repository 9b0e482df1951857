//! Hand-made inputs for the planner's unit tests.

use hexapod_ipc::messages::{
    BodyTarget, ContactCalibration, ContactState, LegContact, LevelRequest, NEVER, ServoClock,
    ServoReading, ServoSource, ServoState,
};
use hexapod_ipc::wire::Flag;
use hexapod_model::TICK_S;
use hexapod_model::ax12;
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_JOINTS, NUM_LEGS, joint_index};
use hexapod_model::robot::RobotModel;

use super::Planner;

/// A servo state whose goals and present positions are `angles`, all fresh,
/// with no goals in force (a planner's first tick stands up from it).
pub fn state_with(tick: u64, angles: &[f64; NUM_JOINTS]) -> ServoState {
    let servos = std::array::from_fn(|j| {
        let units = ax12::rad_to_units(angles[j]);
        ServoReading::read_at(0, units, units, 0, 120, 30)
    });
    ServoState {
        tick,
        time_s: tick as f64 * TICK_S,
        command_tick: NEVER,
        source: ServoSource::Simulator.into(),
        clock: ServoClock::Lockstep.into(),
        reads_this_tick: 18,
        servos,
    }
}

/// A state at `tick` with the planner's feet as goals and positions, only
/// the femurs of `errors` fresh, each that many units short of its goal.
pub fn femurs_read_at(p: &Planner, tick: u64, errors: &[(LegId, i32)]) -> ServoState {
    let robot = RobotModel::default();
    let mut angles = [0.0; NUM_JOINTS];
    for leg in LegId::ALL {
        let a = robot
            .leg_geometry(leg)
            .inverse(&p.feet[leg.index()])
            .unwrap();
        angles[leg.index() * 3..leg.index() * 3 + 3].copy_from_slice(&a);
    }
    let mut s = state_with(tick, &angles);
    for servo in s.servos.iter_mut() {
        servo.fresh = false.into();
    }
    for &(leg, error) in errors {
        let femur = &mut s.servos[joint_index(leg, JointKind::Femur)];
        femur.present_units = (i32::from(femur.goal_units) - error) as u16;
        femur.fresh = true.into();
    }
    s
}

/// The default stance's joint angles, all 18.
pub fn stance_angles(robot: &RobotModel) -> [f64; NUM_JOINTS] {
    std::array::from_fn(|j| robot.stance_angles(LegId::ALL[j / 3])[j % 3])
}

/// A calibrated detector's state at `tick`; `leg`, if any, touched then.
pub fn contact(tick: u64, leg: Option<LegId>) -> ContactState {
    let none = LegContact {
        contact_tick: NEVER,
        femur_error_units: 0.0,
        foot_body_m: [0.0; 3],
        watching: Flag::FALSE,
        in_contact: Flag::FALSE,
        error_fresh: Flag::FALSE,
        suspect: Flag::FALSE,
    };
    let mut legs = [none; NUM_LEGS];
    if let Some(l) = leg {
        legs[l.index()].in_contact = Flag::TRUE;
        legs[l.index()].contact_tick = tick;
    }
    ContactState {
        tick,
        calibrated: Flag::TRUE,
        threshold_units: 2.0,
        legs,
    }
}

/// A calibration made at tick 1000.
pub fn calibration() -> ContactCalibration {
    ContactCalibration {
        tick: 1000,
        default_error_units: [2.0; NUM_LEGS],
        mean_error_units: 2.0,
        threshold_factor: 1.0,
    }
}

/// The leveller's answer to a request: the body 0.1 m above the plane
/// through the requested feet (paper eqs. 2-8).
pub fn levelled_answer(r: LevelRequest) -> BodyTarget {
    let feet: Vec<nalgebra::Vector3<f64>> = r
        .feet_body_m
        .iter()
        .map(|p| nalgebra::Vector3::new(p[0].into(), p[1].into(), p[2].into()))
        .collect();
    BodyTarget::from_levelled(
        &hexapod_model::levelling::level(&feet, 0.1).unwrap(),
        r.request_id,
    )
}

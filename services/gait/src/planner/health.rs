//! Health while walking: when a servo reports a supply below the robot
//! file's minimum, a temperature at or above its limit, or the input-voltage
//! or overheating error bit, or stops answering altogether, walking stops
//! and the body is lowered onto the ground, slowly, with every foot kept
//! where it is, then held there with torque on (a robot whose servos give
//! out mid-stride would collapse; without a servo's readings the gait
//! walks blind on that leg).
//!
//! Overload is different: a servo that could not hold its load has shut its
//! output off (Alarm Shutdown) and reports the overload bit until its torque
//! comes back. The walk pauses while that leg is relieved: its foot goes up
//! in the body frame (the other legs carry the body), the servo's torque is
//! turned off for a tick and on again (which rewrites its torque limit and
//! ends the shutdown), the leg lifts its foot unloaded, then puts it back
//! down slowly where it was, and the walk goes on where it paused. A leg
//! that overloads again before its next step is put back higher each time
//! (`RELIEF_BACKOFF_M`): where it was, it carried more than its servo can.

use super::{Planner, PlannerEvent, Stage, Step};
use hexapod_dynamixel::protocol::StatusError;
use hexapod_ipc::messages::ServoState;
use hexapod_model::legs::{LegId, NUM_JOINTS};
use nalgebra::Vector3;
use std::fmt;

/// What a servo reported that stops the walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HealthFault {
    /// Present voltage below the robot file's `servo.min_voltage_v`.
    LowVoltage { volts: f64 },
    /// Present temperature at or above `servo.max_temperature_c`.
    Overheated { temperature_c: u8 },
    /// The servo's own input-voltage or overheating error bits.
    ErrorBits { bits: u8 },
    /// The servo stopped answering its reads (`ServoReading::unresponsive`).
    NoAnswer,
}

impl fmt::Display for HealthFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HealthFault::LowVoltage { volts } => write!(f, "supply {volts:.1} V"),
            HealthFault::Overheated { temperature_c } => write!(f, "temperature {temperature_c} C"),
            HealthFault::ErrorBits { bits } => write!(f, "error bits {bits:#04x}"),
            HealthFault::NoAnswer => write!(f, "no answer to its reads"),
        }
    }
}

/// Ticks in a row a servo must have stopped answering (1 s) before the
/// walk stops for it. The bus master reports a servo gone after 5 ticks
/// that tried it without a good reply, and on a slow host that happens to
/// a healthy servo: in the 16 ms via-bus benchmark on b98f63c, while the
/// machine overran 131 ticks, the swing femur was reported gone and
/// answered again soon after. A servo whose cable came loose stays gone.
pub(super) const STOP_AFTER_UNANSWERED_TICKS: u32 = 30;

/// A foot this much above the lowest is in the air (the swing leg).
const AIRBORNE_M: f64 = 0.01;

/// How far an overloaded leg's foot goes up to unload it.
const RELIEF_LIFT_M: f64 = 0.02;
/// Ticks the relieved foot is held up once torque is back (0.33 s).
const RELIEF_HOLD_TICKS: u32 = 10;
/// Ticks over which it is put back down (1 s: the load returns slowly).
const RELIEF_LOWER_TICKS: u32 = 30;
/// How much higher a leg relieved again before its next step is put back,
/// per relief after the first, at most `RELIEF_LIFT_M`. Put back where it
/// was each time, a middle leg next to a foot in a 3 cm trench (untuned
/// trenches, randomised world 3, with the pipeline delay) overloaded 21
/// times, 41 ticks apart, the walk paused all the while, until the servo
/// reached 70 C and the body was lowered onto the ground.
const RELIEF_BACKOFF_M: f64 = 0.005;

/// An overloaded leg being relieved (the walk's stage waits meanwhile).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Relief {
    /// The joint in shutdown.
    pub joint: usize,
    /// Where the foot was when the overload was seen (body frame).
    pub foothold: Vector3<f64>,
    /// How much higher than `foothold` it is put back.
    pub back_m: f64,
    /// Ticks since the relief began: the first is the torque-off tick.
    pub done: u32,
}

impl Planner {
    /// Counts, per servo, the ticks in a row its state says it stopped
    /// answering (every tick, whatever the stage).
    pub(super) fn count_unanswered(&mut self, state: &ServoState) {
        for (count, r) in self.unanswered_ticks.iter_mut().zip(&state.servos) {
            *count = if r.unresponsive.get() {
                count.saturating_add(1)
            } else {
                0
            };
        }
    }

    /// The first servo, in joint order, that stopped answering for
    /// `STOP_AFTER_UNANSWERED_TICKS` or whose fresh reading stops the walk.
    pub(super) fn health_fault(&self, state: &ServoState) -> Option<(usize, HealthFault)> {
        let limits = &self.robot.servo;
        let health_bits = StatusError::INPUT_VOLTAGE | StatusError::OVERHEATING;
        (0..NUM_JOINTS).find_map(|j| {
            let r = &state.servos[j];
            if self.unanswered_ticks[j] >= STOP_AFTER_UNANSWERED_TICKS {
                return Some((j, HealthFault::NoAnswer));
            }
            if !r.fresh.get() {
                return None;
            }
            let fault = if r.status_error_bits & health_bits != 0 {
                HealthFault::ErrorBits {
                    bits: r.status_error_bits,
                }
            } else if r.voltage_v() < limits.min_voltage_v {
                HealthFault::LowVoltage {
                    volts: r.voltage_v(),
                }
            } else if r.temperature_c >= limits.max_temperature_c {
                HealthFault::Overheated {
                    temperature_c: r.temperature_c,
                }
            } else {
                return None;
            };
            Some((j, fault))
        })
    }

    /// The first fresh reading, in joint order, with the overload bit.
    pub(super) fn overloaded_joint(&self, state: &ServoState) -> Option<usize> {
        (0..NUM_JOINTS).find(|&j| {
            let r = &state.servos[j];
            r.fresh.get() && r.status_error_bits & StatusError::OVERLOAD != 0
        })
    }

    /// One tick of relieving an overloaded leg, if one is (or must now be)
    /// relieved: sets the feet and returns true; the walk's stage waits.
    pub(super) fn relieve(&mut self, tick: u64, state: &ServoState) -> bool {
        if self.relief.is_none()
            && let Some(joint) = self.overloaded_joint(state)
        {
            let leg = LegId::ALL[joint / 3];
            self.events.push(PlannerEvent::OverloadRelief {
                tick,
                servo_id: self.robot.servo_id(joint),
                leg,
            });
            let before = self.reliefs_since_step[leg.index()];
            self.reliefs_since_step[leg.index()] += 1;
            self.relief = Some(Relief {
                joint,
                foothold: self.feet[leg.index()],
                back_m: (RELIEF_BACKOFF_M * f64::from(before)).min(RELIEF_LIFT_M),
                done: 0,
            });
        }
        let Some(mut relief) = self.relief else {
            return false;
        };
        let leg = relief.joint / 3;
        let up = relief.foothold + Vector3::new(0.0, 0.0, RELIEF_LIFT_M);
        let back = relief.foothold + Vector3::new(0.0, 0.0, relief.back_m);
        let lowering = relief.done.saturating_sub(RELIEF_HOLD_TICKS);
        let foot = if lowering == 0 {
            up
        } else {
            let s = f64::from(lowering) / f64::from(RELIEF_LOWER_TICKS);
            up + (back - up) * super::smooth(s)
        };
        // A foot the leg cannot reach stays where it is.
        if self
            .robot
            .leg_geometry(LegId::ALL[leg])
            .inverse(&foot)
            .is_ok()
        {
            self.feet[leg] = foot;
        }
        relief.done += 1;
        self.relief = (lowering < RELIEF_LOWER_TICKS).then_some(relief);
        true
    }

    /// Joints whose torque is off this tick: the relieved joint on the
    /// first tick of its relief (off, then on again the next tick).
    pub(super) fn relax_mask(&self) -> u32 {
        match self.relief {
            Some(Relief { joint, done: 1, .. }) => 1 << joint,
            _ => 0,
        }
    }

    /// Walking stops: from now on the body goes down.
    pub(super) fn begin_rest(&mut self, tick: u64, joint: usize, fault: HealthFault) -> Stage {
        self.events.push(PlannerEvent::HealthStop {
            tick,
            servo_id: self.robot.servo_id(joint),
            fault,
        });
        Stage::Resting { settled: false }
    }

    /// One tick of resting: the body goes down by `rest_step_m` (every foot
    /// up by as much in the body frame, so no foot moves on the ground)
    /// until the lowest foot is `rest_body_height_m` below the coxa plane
    /// or a leg cannot follow; then it holds.
    pub(super) fn rest(&mut self, tick: u64, settled: bool) -> Step {
        if settled {
            return Step::to(Stage::Resting { settled });
        }
        let cfg = self.config;
        let lowest_z = self.feet.iter().map(|f| f.z).fold(f64::INFINITY, f64::min);
        let height = -lowest_z;
        let step = (height - cfg.rest_body_height_m).clamp(0.0, cfg.rest_step_m);
        let mut raised = self.feet;
        let mut blocked = false;
        for leg in LegId::ALL {
            let candidate = self.feet[leg.index()] + Vector3::new(0.0, 0.0, step);
            if self.robot.leg_geometry(leg).inverse(&candidate).is_ok() {
                raised[leg.index()] = candidate;
            } else if self.feet[leg.index()].z < lowest_z + AIRBORNE_M {
                // A foot on the ground cannot follow: the body goes no lower.
                blocked = true;
            }
            // A foot in the air (the swing leg) that cannot follow stays
            // where it is in the body frame: it comes down with the body.
        }
        if step <= 1e-9 || blocked {
            self.events.push(PlannerEvent::Rested {
                tick,
                body_height_m: height,
                at_leg_limit: blocked,
            });
            return Step::to(Stage::Resting { settled: true });
        }
        self.feet = raised;
        Step::to(Stage::Resting { settled: false })
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::super::*;
    use super::{HealthFault, STOP_AFTER_UNANSWERED_TICKS};
    use hexapod_dynamixel::protocol::StatusError;
    use hexapod_ipc::wire::Flag;

    fn walking() -> (Planner, ServoState) {
        let robot = RobotModel::default();
        let mut p = Planner::new(robot.clone(), GaitConfig::new(GaitKind::Adaptive));
        let stance = stance_angles(&robot);
        let mut state = state_with(0, &stance);
        state.command_tick = 0;
        // In the middle of a walk: the first leg is lifting.
        p.stage = Stage::Up {
            from: p.feet,
            ticks: 3,
            done: 1,
            carry: None,
        };
        p.angles = stance;
        (p, state)
    }

    #[test]
    fn healthy_readings_stop_nothing() {
        let (p, state) = walking();
        assert_eq!(p.health_fault(&state), None);
    }

    #[test]
    fn a_sagging_supply_an_overheated_servo_or_their_error_bits_stop_the_walk() {
        let (p, mut state) = walking();
        state.servos[4].voltage_dv = 59;
        assert_eq!(
            p.health_fault(&state),
            Some((4, HealthFault::LowVoltage { volts: 5.9 }))
        );
        // 6.0 V is the servos' own minimum: still fine.
        state.servos[4].voltage_dv = 60;
        assert_eq!(p.health_fault(&state), None);
        state.servos[7].temperature_c = 70;
        assert_eq!(
            p.health_fault(&state),
            Some((7, HealthFault::Overheated { temperature_c: 70 }))
        );
        state.servos[7].temperature_c = 69;
        state.servos[2].status_error_bits = StatusError::OVERHEATING;
        assert_eq!(
            p.health_fault(&state),
            Some((2, HealthFault::ErrorBits { bits: 4 }))
        );
        // Other error bits (overload) are not a health stop.
        state.servos[2].status_error_bits = StatusError::OVERLOAD;
        assert_eq!(p.health_fault(&state), None);
    }

    #[test]
    fn a_servo_that_stopped_answering_for_a_second_stops_the_walk() {
        let (mut p, mut state) = walking();
        // Not read this tick: no news.
        state.servos[11].fresh = false.into();
        p.count_unanswered(&state);
        assert_eq!(p.health_fault(&state), None);
        // Reported gone: the walk goes on a second (a slow host's hiccup
        // passes), then stops.
        state.servos[11].unresponsive = true.into();
        for _ in 1..STOP_AFTER_UNANSWERED_TICKS {
            p.count_unanswered(&state);
            assert_eq!(p.health_fault(&state), None);
        }
        p.count_unanswered(&state);
        assert_eq!(p.health_fault(&state), Some((11, HealthFault::NoAnswer)));
        // Answering again before that starts the count afresh.
        state.servos[11].unresponsive = false.into();
        p.count_unanswered(&state);
        state.servos[11].unresponsive = true.into();
        p.count_unanswered(&state);
        assert_eq!(p.health_fault(&state), None);
    }

    #[test]
    fn an_overloaded_leg_is_relieved_its_torque_cycled_and_the_walk_goes_on() {
        let (mut p, mut state) = walking();
        let stage = p.stage.clone();
        let femur = 4; // LM femur
        let foothold = p.feet[1];
        state.servos[femur].status_error_bits = StatusError::OVERLOAD;
        let out = p.tick(&state, Some(&contact(0, None)), Some(&calibration()), None);
        assert!(matches!(
            out.events[..],
            [PlannerEvent::OverloadRelief { leg: LegId::LM, .. }]
        ));
        // First tick: the femur's torque off, the foot goes up 2 cm.
        assert_eq!(out.relax_mask, 1 << femur);
        assert!((p.feet[1].z - foothold.z - 0.02).abs() < 1e-12);
        assert_eq!(out.reads[0], femur as u8, "the relieved servo is read");
        // Then torque on again (the bit clears once the limit is rewritten).
        state.servos[femur].status_error_bits = 0;
        let mut ticks = 1;
        loop {
            state.tick = ticks;
            let out = p.tick(
                &state,
                Some(&contact(ticks, None)),
                Some(&calibration()),
                None,
            );
            assert_eq!(out.relax_mask, 0, "tick {ticks}");
            ticks += 1;
            if p.relief.is_none() {
                break;
            }
            assert_eq!(p.stage, stage, "the walk waits");
            assert!(p.feet[1].z >= foothold.z - 1e-12);
        }
        // Held 10 ticks, lowered over 30: back on its foothold.
        assert_eq!(ticks, 1 + 10 + 30);
        assert!((p.feet[1] - foothold).norm() < 1e-12);
        // The next tick the walk goes on.
        state.tick = ticks;
        p.tick(
            &state,
            Some(&contact(ticks, None)),
            Some(&calibration()),
            None,
        );
        assert_ne!(p.stage, stage);
    }

    #[test]
    fn a_leg_relieved_again_before_its_next_step_is_put_back_higher() {
        let (mut p, mut state) = walking();
        let femur = 4; // LM femur
        let foothold = p.feet[1];
        let mut tick = 0;
        let mut relieve_once = |p: &mut Planner| {
            state.servos[femur].status_error_bits = StatusError::OVERLOAD;
            loop {
                state.tick = tick;
                p.tick(
                    &state,
                    Some(&contact(tick, None)),
                    Some(&calibration()),
                    None,
                );
                state.servos[femur].status_error_bits = 0;
                tick += 1;
                if p.relief.is_none() {
                    return p.feet[1];
                }
            }
        };
        // The first time back where it was, then 5 mm higher.
        assert!((relieve_once(&mut p) - foothold).norm() < 1e-12);
        let second = relieve_once(&mut p);
        assert!((second.z - foothold.z - 0.005).abs() < 1e-12, "{second}");
        // Never higher than the relief's lift.
        p.reliefs_since_step[1] = 10;
        let capped = relieve_once(&mut p);
        assert!((capped.z - second.z - 0.02).abs() < 1e-12, "{capped}");
        // A step of that leg starts the count again.
        p.reliefs_since_step[1] = 0;
        let after_step = relieve_once(&mut p);
        assert!((after_step.z - capped.z).abs() < 1e-12, "{after_step}");
    }

    #[test]
    fn a_stale_reading_does_not_count() {
        let (p, mut state) = walking();
        state.servos[4].voltage_dv = 50;
        state.servos[4].fresh = Flag::FALSE;
        assert_eq!(p.health_fault(&state), None);
    }

    #[test]
    fn the_body_goes_down_slowly_feet_in_place_then_holds() {
        let (mut p, mut state) = walking();
        state.servos[9].voltage_dv = 55;
        let feet_before = p.feet;
        let out = p.tick(&state, Some(&contact(0, None)), Some(&calibration()), None);
        assert_eq!(out.gait_state.mode, GaitMode::Resting);
        assert!(matches!(
            out.events[..],
            [PlannerEvent::HealthStop {
                tick: 0,
                fault: HealthFault::LowVoltage { .. },
                ..
            }]
        ));
        // One step down: every foot up by the same amount in the body
        // frame, none moved sideways.
        for (after, before) in p.feet.iter().zip(feet_before.iter()) {
            assert!((after.z - before.z - p.config.rest_step_m).abs() < 1e-12);
            assert!((after.x - before.x).abs() < 1e-12 && (after.y - before.y).abs() < 1e-12);
        }
        // The supply recovering does not restart the walk; the body goes on
        // down until it rests, then holds.
        state.servos[9].voltage_dv = 120;
        let mut rested = None;
        for tick in 1..200 {
            state.tick = tick;
            let before = p.feet;
            let out = p.tick(
                &state,
                Some(&contact(tick, None)),
                Some(&calibration()),
                None,
            );
            assert_eq!(out.gait_state.mode, GaitMode::Resting);
            for (after, before) in p.feet.iter().zip(before.iter()) {
                assert!(after.z - before.z <= p.config.rest_step_m + 1e-12);
            }
            if let Some(PlannerEvent::Rested { body_height_m, .. }) = out.events.first() {
                rested = Some((tick, *body_height_m));
            }
        }
        let (_, height) = rested.expect("the body came to rest");
        let lowest = -p.feet.iter().map(|f| f.z).fold(f64::INFINITY, f64::min);
        assert!((lowest - height).abs() < 1e-12, "{lowest} vs {height}");
        assert!(
            height < p.robot.stance.body_height_m - 0.03,
            "went down: {height}"
        );
        assert!(height >= p.config.rest_body_height_m - 1e-9);
    }

    #[test]
    fn a_lifted_swing_foot_does_not_keep_the_body_up() {
        let (mut p, mut state) = walking();
        // LF lifted by the full swing height: it reaches its limit first.
        p.feet[LegId::LF.index()].z += p.config.lift_m;
        state.servos[9].temperature_c = 75;
        let mut rested = None;
        for tick in 0..200 {
            state.tick = tick;
            let out = p.tick(
                &state,
                Some(&contact(tick, None)),
                Some(&calibration()),
                None,
            );
            if let Some(PlannerEvent::Rested {
                body_height_m,
                at_leg_limit,
                ..
            }) = out.events.last()
            {
                rested = Some((*body_height_m, *at_leg_limit));
            }
        }
        let (height, at_limit) = rested.expect("rested");
        assert!(!at_limit);
        assert!(
            (height - p.config.rest_body_height_m).abs() < 1e-9,
            "{height}"
        );
        // The lifted foot is still above the others.
        assert!(p.feet[LegId::LF.index()].z > p.feet[LegId::LM.index()].z + 0.005);
    }
}

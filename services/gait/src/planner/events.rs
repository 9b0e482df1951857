//! What the planner reports for the log: it prints nothing itself.

use super::HealthFault;
use hexapod_model::legs::LegId;
use std::fmt;

#[derive(Debug, Clone, PartialEq)]
pub enum PlannerEvent {
    /// The first tick found goals in force (a restarted planner): the walk
    /// picks up from them with `leg`, lowering it first if it was swinging.
    Resumed {
        tick: u64,
        leg: LegId,
        swinging: bool,
        /// No calibration is known (adaptive gait): the legs step back to
        /// the default stance to calibrate there first.
        steps_back: bool,
    },
    /// The contact detector says it has no calibration (it restarted
    /// without one): the legs step back to the default stance to calibrate.
    DetectorUncalibrated { tick: u64 },
    /// Stepping back to the default stance, a calibration turned up: the
    /// walk goes on from here instead.
    CalibrationFound { tick: u64 },
    /// The robot stands in the default stance, all feet down: the contact
    /// detector is asked to calibrate.
    Calibrating { tick: u64 },
    /// A calibration newer than the request arrived: walking starts.
    Calibrated { tick: u64, mean_error_units: f32 },
    /// The swing leg landed: on a contact (`touched`), or at the end of its
    /// lowering. A detail for debugging.
    Landed {
        tick: u64,
        leg: LegId,
        foot_z_m: f64,
        /// Where the standing feet's plane put the ground under it.
        expected_z_m: Option<f64>,
        touched: bool,
        femur_error_units: Option<f32>,
    },
    /// A standing femur was read for its load (`stance_load`): what it
    /// showed and what was done. A detail for debugging.
    StanceFelt {
        tick: u64,
        leg: LegId,
        femur_error_units: f64,
        pressed_m: f64,
        action: &'static str,
    },
    /// A servo reported a sagging supply or overheating, or stopped
    /// answering: walking stops and the body is lowered onto the ground.
    HealthStop {
        tick: u64,
        servo_id: u8,
        fault: HealthFault,
    },
    /// A servo reported an overload (Alarm Shutdown): its leg is relieved
    /// and its torque turned off and on again, then the walk goes on.
    OverloadRelief { tick: u64, servo_id: u8, leg: LegId },
    /// After a health stop the body has come down and is held there.
    Rested {
        tick: u64,
        /// Lowest foot below the coxa plane.
        body_height_m: f64,
        /// A leg could not go further (else the rest height was reached).
        at_leg_limit: bool,
    },
    /// The feet left standing would not hold the body (its centre too near
    /// the edge of their polygon) if the whole group lifted: `leg` swings
    /// alone, the rest of the group after it.
    NarrowSupport { leg: LegId, pattern: &'static str },
    /// `auto` changed its swing groups at the end of a cycle.
    PatternChosen {
        pattern: &'static str,
        reads_per_tick: u16,
        surprise_m: f64,
    },
    /// A foot target has no joint solution within the limits: the leg keeps
    /// its goals. `count` is the number of refusals so far.
    Unreachable {
        leg: LegId,
        foot_body_m: [f64; 3],
        reason: String,
        count: u64,
    },
}

impl fmt::Display for PlannerEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlannerEvent::Resumed {
                tick,
                leg,
                swinging,
                steps_back,
            } => {
                write!(
                    f,
                    "resuming at tick {tick} from the goals in force: {leg} {}",
                    if *swinging {
                        "was swinging; lowering it"
                    } else {
                        "steps next"
                    }
                )?;
                if *steps_back {
                    write!(
                        f,
                        "; no calibration: stepping back to the default stance to calibrate there"
                    )?;
                }
                Ok(())
            }
            PlannerEvent::DetectorUncalibrated { tick } => write!(
                f,
                "the contact detector has no calibration at tick {tick}: stepping back to the default stance to calibrate there"
            ),
            PlannerEvent::CalibrationFound { tick } => write!(
                f,
                "a calibration turned up at tick {tick}: no more steps back, walking on"
            ),
            PlannerEvent::Calibrating { tick } => {
                write!(f, "in the default stance at tick {tick}: calibrating")
            }
            PlannerEvent::Calibrated {
                tick,
                mean_error_units,
            } => write!(
                f,
                "calibrated (e_thr = {mean_error_units:.2} units): walking from tick {tick}"
            ),
            PlannerEvent::Landed {
                tick,
                leg,
                foot_z_m,
                expected_z_m,
                touched,
                femur_error_units,
            } => write!(
                f,
                "landed {leg} tick {tick} z {foot_z_m:.4} expected {:.4} touched {touched} err {:.2}",
                expected_z_m.unwrap_or(f64::NAN),
                femur_error_units.unwrap_or(f32::NAN)
            ),
            PlannerEvent::StanceFelt {
                tick,
                leg,
                femur_error_units,
                pressed_m,
                action,
            } => write!(
                f,
                "stance {leg} tick {tick} err {femur_error_units:.1} pressed {:.1} mm: {action}",
                pressed_m * 1000.0
            ),
            PlannerEvent::HealthStop {
                tick,
                servo_id,
                fault,
            } => write!(
                f,
                "servo {servo_id} reports {fault} at tick {tick}: walking stops, lowering the body onto the ground"
            ),
            PlannerEvent::OverloadRelief {
                tick,
                servo_id,
                leg,
            } => write!(
                f,
                "servo {servo_id} reports overload (shut down) at tick {tick}: relieving {leg}, torque off and on again"
            ),
            PlannerEvent::Rested {
                tick,
                body_height_m,
                at_leg_limit,
            } => write!(
                f,
                "resting at tick {tick}: body {:.1} cm above the feet{}, torque on",
                body_height_m * 100.0,
                if *at_leg_limit {
                    " (a leg at its limit)"
                } else {
                    ""
                }
            ),
            PlannerEvent::NarrowSupport { leg, pattern } => write!(
                f,
                "{pattern}: the feet left standing would not hold the body; {leg} swings alone"
            ),
            PlannerEvent::PatternChosen {
                pattern,
                reads_per_tick,
                surprise_m,
            } => write!(
                f,
                "auto: {pattern} from here ({reads_per_tick} reads a tick, landings up to {:.1} cm off the expected ground)",
                surprise_m * 100.0
            ),
            PlannerEvent::Unreachable {
                leg,
                foot_body_m,
                reason,
                ..
            } => write!(f, "{leg} foot target {foot_body_m:?} refused: {reason}"),
        }
    }
}

//! Lowering: the swing leg goes down in small steps until the contact
//! detector reports contact (adaptive) or it reaches its nominal stance
//! height (regular, and any gait stepping back to the default stance, which
//! has no calibrated detector to feel with).

use super::{GaitKind, Planner, PlannerEvent, Stage, Step};
use hexapod_ipc::messages::{ContactState, NEVER};
use hexapod_model::legs::{LegId, NUM_LEGS};
use nalgebra::Vector3;

impl Planner {
    /// One tick of lowering `leg`; contacts declared after `since_tick`
    /// count. `calibrated`: a calibration is known (it ends steps back to
    /// the default stance).
    pub(super) fn down(
        &mut self,
        tick: u64,
        leg: LegId,
        since_tick: u64,
        contact: Option<&ContactState>,
        calibrated: bool,
    ) -> Step {
        let cfg = self.config;
        // Stepping back to the default stance there is no calibrated
        // detector to feel with, unless a calibration has turned up.
        let sensing = cfg.kind == GaitKind::Adaptive && (self.to_stance.is_none() || calibrated);
        let touched = sensing
            && contact.is_some_and(|c| {
                let l = &c.legs[leg.index()];
                l.in_contact.get() && l.contact_tick != NEVER && l.contact_tick > since_tick
            });
        let foot = self.feet[leg.index()];
        let nominal_z = self.stance[leg.index()].z;
        let floor = if sensing {
            nominal_z - cfg.max_depth_m
        } else {
            nominal_z
        };
        let landed = touched || foot.z <= floor + 1e-9;
        // No word from the contact detector this tick (it is being
        // restarted): hold the leg rather than lower it blind.
        let blind = sensing && contact.is_none();
        if blind && !landed {
            self.blind_ticks += 1;
            return Step::to(Stage::Down { since_tick });
        }
        if landed {
            self.events.push(PlannerEvent::Landed {
                tick,
                leg,
                foot_z_m: foot.z,
                touched,
                femur_error_units: contact.map(|c| c.legs[leg.index()].femur_error_units),
            });
            return self.after_landing(tick, calibrated);
        }
        let next = Vector3::new(foot.x, foot.y, (foot.z - cfg.down_step_m).max(floor));
        if self.robot.leg_geometry(leg).inverse(&next).is_ok() {
            self.feet[leg.index()] = next;
            Step::to(Stage::Down { since_tick })
        } else if self.to_stance.is_some() {
            Step::to(self.next_step_to_stance(tick, calibrated))
        } else {
            // Out of reach below: the foothold is where the leg ends. (The
            // regular gait too asks the leveller here, as it always has.)
            self.ask_leveller(tick)
        }
    }

    /// The swing leg stands: the adaptive gait asks the leveller for the
    /// body pose over the new footholds, the regular gait moves the body a
    /// sixth of a stride forward.
    fn after_landing(&mut self, tick: u64, calibrated: bool) -> Step {
        if self.to_stance.is_some() {
            return Step::to(self.next_step_to_stance(tick, calibrated));
        }
        match self.config.kind {
            GaitKind::Adaptive => self.ask_leveller(tick),
            GaitKind::Regular => {
                let motion = self.steering.motion;
                let step = motion.step_m / NUM_LEGS as f64;
                Step::to(self.begin_shift(self.step_turn(), Vector3::new(step.x, step.y, 0.0)))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::super::*;

    fn lowering(kind: GaitKind, lifted_m: f64) -> (Planner, LegId) {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(kind));
        let leg = p.swing_leg();
        p.feet[leg.index()].z += lifted_m;
        (p, leg)
    }

    #[test]
    fn lowering_goes_on_until_a_contact_newer_than_the_phase() {
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.02);
        let z = p.feet[leg.index()].z;
        // No contact: one step down.
        let step = p.down(11, leg, 10, Some(&contact(11, None)), true);
        assert_eq!(step.next, Stage::Down { since_tick: 10 });
        assert!((p.feet[leg.index()].z - (z - p.config.down_step_m)).abs() < 1e-12);
        // A contact from before this down phase does not count.
        let step = p.down(12, leg, 10, Some(&contact(9, Some(leg))), true);
        assert_eq!(step.next, Stage::Down { since_tick: 10 });
        // A new one lands the leg and asks the leveller.
        let step = p.down(13, leg, 10, Some(&contact(13, Some(leg))), true);
        let request = step.level_request.expect("a levelling request");
        assert_eq!(
            step.next,
            Stage::AwaitLevel {
                request_id: request.request_id,
                waited: 0
            }
        );
        assert!(matches!(
            p.events[..],
            [PlannerEvent::Landed {
                tick: 13,
                touched: true,
                ..
            }]
        ));
    }

    #[test]
    fn without_a_contact_state_the_leg_is_held() {
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.02);
        let before = p.feet[leg.index()];
        let step = p.down(11, leg, 10, None, true);
        assert_eq!(step.next, Stage::Down { since_tick: 10 });
        assert_eq!(p.feet[leg.index()], before);
        assert_eq!(p.blind_ticks, 1);
    }

    #[test]
    fn the_adaptive_gait_stops_at_its_deepest_and_takes_that_as_the_foothold() {
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.0);
        let deepest = p.stance[leg.index()].z - p.config.max_depth_m;
        p.feet[leg.index()].z = deepest;
        let step = p.down(20, leg, 10, Some(&contact(20, None)), true);
        assert!(step.level_request.is_some());
        assert!(matches!(
            p.events[..],
            [PlannerEvent::Landed { touched: false, .. }]
        ));
    }

    #[test]
    fn the_regular_gait_lands_at_the_nominal_height_and_shifts_the_body() {
        let (mut p, leg) = lowering(GaitKind::Regular, 0.002);
        let nominal = p.stance[leg.index()].z;
        // Contact reports are ignored: it goes down to the nominal height.
        let step = p.down(11, leg, 10, Some(&contact(11, Some(leg))), true);
        assert_eq!(step.next, Stage::Down { since_tick: 10 });
        assert!(
            (p.feet[leg.index()].z - nominal).abs() < 1e-12,
            "clamped at nominal"
        );
        let step = p.down(12, leg, 10, None, true);
        assert!(step.level_request.is_none());
        match step.next {
            Stage::Shift {
                rotation, origin, ..
            } => {
                assert_eq!(rotation, UnitQuaternion::identity());
                assert!((origin.x - p.config.stride_m / 6.0).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn stepping_back_uncalibrated_lowers_to_the_nominal_height_unfelt() {
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.002);
        p.to_stance = Some([false; NUM_LEGS]);
        // RM's foot is off its stance point: it steps back next.
        p.feet[LegId::RM.index()].x -= 0.02;
        let nominal = p.stance[leg.index()].z;
        let mut uncalibrated = contact(11, Some(leg));
        uncalibrated.calibrated = false.into();
        // A contact report counts for nothing, the leg stops at its nominal
        // height, and the next leg steps back (no levelling request).
        let step = p.down(11, leg, 10, Some(&uncalibrated), false);
        assert_eq!(step.next, Stage::Down { since_tick: 10 });
        assert!((p.feet[leg.index()].z - nominal).abs() < 1e-12);
        let step = p.down(12, leg, 10, Some(&uncalibrated), false);
        assert!(step.level_request.is_none());
        assert!(matches!(step.next, Stage::Up { done: 0, .. }));
        assert_eq!(p.swing_leg(), LegId::RM);
    }

    #[test]
    fn stepping_back_with_a_calibration_turned_up_feels_for_the_ground_again() {
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.02);
        p.to_stance = Some([false; NUM_LEGS]);
        let step = p.down(11, leg, 10, Some(&contact(11, Some(leg))), true);
        assert!(matches!(
            p.events[..],
            [
                PlannerEvent::Landed { touched: true, .. },
                PlannerEvent::CalibrationFound { tick: 11 }
            ]
        ));
        assert!(p.to_stance.is_none());
        assert!(matches!(step.next, Stage::Up { done: 0, .. }));
    }
}

//! Resuming: a restarted planner finds goals in force and picks the walk up
//! from them without a jump. A planner that has no calibration (the detector
//! never made one) first finishes the step of a lifted leg, then steps each
//! leg back to its default stance point, and calibrates only there: the
//! paper's calibration (eq. 1) is of the default stance, all six feet down.
//! A walk whose contact detector says it has no calibration (it restarted
//! without one) steps back the same way at its next leg cycle.

use super::pattern::{self, LegSet};
use super::{Goals, Planner, PlannerEvent, Stage, Step};
use hexapod_ipc::messages::ServoState;
use hexapod_model::legs::{LegId, NUM_LEGS};
use hexapod_model::plane::Plane;
use nalgebra::Vector3;

/// A foot further than this from its stance point is stepped back to it;
/// one nearer is slid there at the end (the detector wants the goals of the
/// default stance to within a unit or two).
const STANCE_TOLERANCE_M: f64 = 0.002;
/// A foot this far above the plane of the other five is in its swing.
const LIFTED_M: f64 = 0.01;

impl Planner {
    /// Resumes from the goals in force: the feet are where the goals put
    /// them; a foot more than 1 cm above the plane of the others is the swing
    /// leg, to be lowered; else the next leg is the one furthest behind its
    /// stance point (the metachronal order swings the rearmost foot next).
    /// This tick's command holds the goals exactly.
    pub(super) fn resume(&mut self, state: &ServoState, calibrated: bool) -> Step {
        self.angles = state.goals_in_force_rad();
        for leg in LegId::ALL {
            let i = leg.index() * 3;
            let angles = [self.angles[i], self.angles[i + 1], self.angles[i + 2]];
            self.feet[leg.index()] = self.robot.leg_geometry(leg).forward(&angles);
        }
        let lifted = self.lifted_feet();
        let (highest, height) = lifted.first().copied().unwrap_or((LegId::LF, 0.0));
        let rearmost = LegId::ALL
            .iter()
            .copied()
            .min_by(|a, b| {
                let da = self.feet[a.index()].x - self.stance[a.index()].x;
                let db = self.feet[b.index()].x - self.stance[b.index()].x;
                da.total_cmp(&db)
            })
            .unwrap_or(LegId::LF);
        let swinging = height > LIFTED_M;
        let leg = if swinging { highest } else { rearmost };
        self.order_pos = LegId::GAIT_ORDER
            .iter()
            .position(|&l| l == leg)
            .unwrap_or(0);
        // The group after the leg's own swings next.
        self.group_pos = self.group_of(leg);
        self.pending = [false; NUM_LEGS];
        let to_stance = self.senses() && !calibrated;
        if to_stance {
            self.to_stance = Some([false; NUM_LEGS]);
        }
        self.events.push(PlannerEvent::Resumed {
            tick: state.tick,
            leg,
            swinging,
            steps_back: to_stance,
        });
        let next = if swinging {
            // Finish the lifted legs' step first.
            self.swing = [false; NUM_LEGS];
            self.liftoff = self.feet;
            for &(l, h) in &lifted {
                self.swing[l.index()] = true;
                self.liftoff[l.index()] -= Vector3::new(0.0, 0.0, h);
            }
            Stage::Down {
                since_tick: state.tick,
                landed: [false; NUM_LEGS],
            }
        } else if to_stance {
            self.next_step_to_stance(state.tick, calibrated)
        } else {
            // Its group swings.
            self.begin_up()
        };
        Step {
            goals: Goals::Held,
            ..Step::to(next)
        }
    }

    /// The feet in the air, highest first, with their height above the
    /// plane of the others: the highest foot above the plane of the other
    /// five, while it is more than `LIFTED_M` up, then the highest of its
    /// swing partners above the plane of the rest (a tripod has three in
    /// the air). Only partners: on rough ground a standing foot can sit
    /// more than `LIFTED_M` above the plane of four others, and lowering
    /// it as a "swing" leg drives it into the ground beside the real one.
    /// Always the highest foot first, lifted or not.
    fn lifted_feet(&self) -> Vec<(LegId, f64)> {
        let first = self.highest_foot(&[], &[true; NUM_LEGS]);
        let mut lifted = vec![first];
        if first.1 <= LIFTED_M {
            return lifted;
        }
        let partners = pattern::swing_partners(self.config.kind, first.0);
        while lifted.len() < 3 {
            let out: Vec<LegId> = lifted.iter().map(|&(l, _)| l).collect();
            let next = self.highest_foot(&out, &partners);
            if next.1 <= LIFTED_M {
                break;
            }
            lifted.push(next);
        }
        lifted
    }

    /// The foot of `candidates` not in `out` highest above the plane of
    /// the others not in `out`, and its height (minus infinity if there is
    /// no candidate).
    fn highest_foot(&self, out: &[LegId], candidates: &LegSet) -> (LegId, f64) {
        LegId::ALL
            .iter()
            .filter(|l| !out.contains(l) && candidates[l.index()])
            .map(|&leg| {
                let others: Vec<Vector3<f64>> = LegId::ALL
                    .iter()
                    .filter(|&&l| l != leg && !out.contains(&l))
                    .map(|l| self.feet[l.index()])
                    .collect();
                let height = Plane::fit(&others).map_or(0.0, |p| {
                    let f = self.feet[leg.index()];
                    f.z - p.height_at(f.x, f.y)
                });
                (leg, height)
            })
            .fold((LegId::LF, f64::NEG_INFINITY), |best, x| {
                if x.1 > best.1 { x } else { best }
            })
    }

    /// The walk is about to lift a leg but the contact detector says it has
    /// no calibration (it restarted without one): the legs step back to the
    /// default stance, and the robot calibrates there.
    pub(super) fn recalibrate(&mut self, tick: u64) -> Step {
        self.events
            .push(PlannerEvent::DetectorUncalibrated { tick });
        self.to_stance = Some([false; NUM_LEGS]);
        Step::to(self.next_step_to_stance(tick, false))
    }

    /// While stepping back to the default stance, after each landing: the
    /// next leg in the gait order whose foot is off its stance point and has
    /// not had its step back swings; when there is none, the robot stands in
    /// the default stance and calibrates, then walks as after a stand-up. A
    /// calibration that turns up meanwhile (the detector had one; its message
    /// was late) ends the steps back: the walk goes on with the next leg.
    pub(super) fn next_step_to_stance(&mut self, tick: u64, calibrated: bool) -> Stage {
        if calibrated {
            self.to_stance = None;
            self.events.push(PlannerEvent::CalibrationFound { tick });
            self.pending = [false; NUM_LEGS];
            let own = self.group_of(LegId::GAIT_ORDER[self.order_pos]);
            self.group_pos = (own + 1) % self.pattern.groups().len();
            return self.begin_up();
        }
        let mut stepped = self.to_stance.unwrap_or([true; NUM_LEGS]);
        for k in 0..NUM_LEGS {
            let pos = (self.order_pos + k) % NUM_LEGS;
            let leg = LegId::GAIT_ORDER[pos];
            let off = (self.feet[leg.index()] - self.stance[leg.index()]).norm();
            if off > STANCE_TOLERANCE_M && !stepped[leg.index()] {
                stepped[leg.index()] = true;
                self.to_stance = Some(stepped);
                self.order_pos = pos;
                return self.begin_up_alone(leg);
            }
        }
        self.to_stance = None;
        self.order_pos = 0;
        self.feet = self.stance;
        self.in_default_stance(tick)
    }
}
#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::super::*;
    use hexapod_model::ax12;

    /// Goals in force: the stance, with LM lifted `lift_m` and every foot
    /// `behind_m` behind its stance point.
    fn goals_in_force(robot: &RobotModel, lift_m: f64, behind_m: f64) -> [f64; NUM_JOINTS] {
        let mut goals = [0.0; NUM_JOINTS];
        for leg in LegId::ALL {
            let mut foot = robot.stance_foot(leg) - Vector3::new(behind_m, 0.0, 0.0);
            if leg == LegId::LM {
                foot.z += lift_m;
            }
            let a = robot.leg_geometry(leg).inverse(&foot).unwrap();
            goals[leg.index() * 3..leg.index() * 3 + 3].copy_from_slice(&a);
        }
        goals
    }

    fn resumed_state(tick: u64, goals: &[f64; NUM_JOINTS]) -> ServoState {
        let mut state = state_with(tick, goals);
        state.command_tick = tick - 1;
        state
    }

    #[test]
    fn a_restarted_planner_holds_the_goals_in_force_then_goes_on() {
        let robot = RobotModel::default();
        let goals = goals_in_force(&robot, 0.02, 0.0);
        let lifted = robot.stance_foot(LegId::LM) + Vector3::new(0.0, 0.0, 0.02);
        let mut state = resumed_state(500, &goals);
        let mut planner = Planner::new(robot.clone(), GaitConfig::new(GaitKind::Adaptive));
        let first = planner.tick(
            &state,
            Some(&contact(500, None)),
            Some(&calibration()),
            None,
        );
        for (j, goal) in goals.iter().enumerate() {
            let held = ax12::units_to_rad(ax12::rad_to_units(*goal));
            assert!(
                (f64::from(first.goals_rad[j]) - held).abs() < 1e-5,
                "joint {j} jumped at resume"
            );
        }
        assert!(matches!(
            first.events[..],
            [PlannerEvent::Resumed {
                leg: LegId::LM,
                swinging: true,
                steps_back: false,
                ..
            }]
        ));
        // LM was found swinging and is lowered from the next tick.
        assert_eq!(first.gait_state.phases[LegId::LM.index()], LegPhase::Down);
        state.tick = 501;
        let next = planner.tick(
            &state,
            Some(&contact(501, None)),
            Some(&calibration()),
            None,
        );
        assert!(planner.feet[LegId::LM.index()].z < lifted.z - 1e-3);
        assert_eq!(next.gait_state.phases[LegId::LM.index()], LegPhase::Down);
    }

    /// The stance, with LF lifted 3 cm and RR standing 1.5 cm up on a bump.
    fn lf_lifted_rr_on_a_bump(robot: &RobotModel) -> [f64; NUM_JOINTS] {
        let mut goals = [0.0; NUM_JOINTS];
        for leg in LegId::ALL {
            let mut foot = robot.stance_foot(leg);
            foot.z += match leg {
                LegId::LF => 0.03,
                LegId::RR => 0.015,
                _ => 0.0,
            };
            let a = robot.leg_geometry(leg).inverse(&foot).unwrap();
            goals[leg.index() * 3..leg.index() * 3 + 3].copy_from_slice(&a);
        }
        goals
    }

    #[test]
    fn a_standing_foot_on_a_bump_is_no_second_swing_leg() {
        // RR is more than 1 cm above the plane of LM, LR, RF and RM, but a
        // pentapod swings one leg and a tripod never swings RR with LF: only
        // LF is lowered. The ripple swings LF with RR, so there it is too.
        let robot = RobotModel::default();
        let goals = lf_lifted_rr_on_a_bump(&robot);
        for (kind, rr_lowered) in [
            (GaitKind::Adaptive, false),
            (GaitKind::Tripod, false),
            (GaitKind::Ripple, true),
            (GaitKind::Auto, true),
        ] {
            let mut planner = Planner::new(robot.clone(), GaitConfig::new(kind));
            let out = planner.tick(
                &resumed_state(500, &goals),
                Some(&contact(500, None)),
                Some(&calibration()),
                None,
            );
            let phases = out.gait_state.phases;
            assert_eq!(phases[LegId::LF.index()], LegPhase::Down, "{kind}");
            let rr = phases[LegId::RR.index()];
            assert_eq!(rr == LegPhase::Down, rr_lowered, "{kind}: RR {rr:?}");
            for leg in [LegId::LM, LegId::LR, LegId::RF, LegId::RM] {
                assert_eq!(phases[leg.index()], LegPhase::Stance, "{kind}: {leg:?}");
            }
        }
    }

    #[test]
    fn a_detector_calibrated_before_the_restart_is_calibration_enough() {
        // The calibration message has not reached the new planner yet, but
        // the detector says it is calibrated: the walk goes on.
        let robot = RobotModel::default();
        let goals = goals_in_force(&robot, 0.0, 0.02);
        let mut planner = Planner::new(robot, GaitConfig::new(GaitKind::Adaptive));
        let out = planner.tick(
            &resumed_state(300, &goals),
            Some(&contact(300, None)),
            None,
            None,
        );
        assert_eq!(out.gait_state.mode, GaitMode::Walking);
        assert!(matches!(planner.stage, Stage::Up { .. }));
        assert!(planner.to_stance.is_none());
    }

    #[test]
    fn without_a_calibration_it_lowers_the_lifted_leg_steps_to_the_stance_then_calibrates() {
        let robot = RobotModel::default();
        let stance = stance_angles(&robot);
        // LM lifted 3 cm, every foot 2 cm behind its stance point; nobody calibrated.
        let goals = goals_in_force(&robot, 0.03, 0.02);
        let mut planner = Planner::new(robot.clone(), GaitConfig::new(GaitKind::Adaptive));
        let mut uncalibrated = contact(700, None);
        uncalibrated.calibrated = false.into();
        let mut state = resumed_state(700, &goals);
        let first = planner.tick(&state, Some(&uncalibrated), None, None);
        assert!(matches!(
            first.events[..],
            [PlannerEvent::Resumed {
                leg: LegId::LM,
                swinging: true,
                steps_back: true,
                ..
            }]
        ));
        let mut swung = Vec::new();
        let mut calibrating_at = None;
        for tick in 701..1200 {
            state.tick = tick;
            uncalibrated.tick = tick;
            let out = planner.tick(&state, Some(&uncalibrated), None, None);
            let g = out.gait_state;
            if g.active_leg != 255 && swung.last() != Some(&g.active_leg) {
                swung.push(g.active_leg);
            }
            if g.mode == GaitMode::Calibrating {
                calibrating_at = Some(tick);
                // Only in the default stance, all six feet down.
                assert!(g.phases.iter().all(|&p| p == LegPhase::Stance));
                for (j, goal) in out.goals_rad.iter().enumerate() {
                    assert!((f64::from(*goal) - stance[j]).abs() < 1e-6, "joint {j}");
                }
                break;
            }
            assert_eq!(g.mode, GaitMode::Walking, "tick {tick}");
            // The lifted leg is lowered first, to its nominal height.
            if tick == 701 {
                assert_eq!(g.phases[LegId::LM.index()], LegPhase::Down);
            }
        }
        let at = calibrating_at.expect("it calibrates once in the default stance");
        // LM first (its step finished, then stepped back), then the others
        // in the gait order from LM, each once.
        let names: Vec<LegId> = swung
            .iter()
            .map(|&l| LegId::from_index(usize::from(l)).unwrap())
            .collect();
        assert_eq!(
            names,
            [
                LegId::LM,
                LegId::RF,
                LegId::LR,
                LegId::RM,
                LegId::LF,
                LegId::RR
            ]
        );
        // Calibration answered: the walk begins as after a stand-up.
        let fresh = ContactCalibration {
            tick: at + 4,
            ..calibration()
        };
        state.tick = at + 5;
        let out = planner.tick(&state, Some(&contact(at + 5, None)), Some(&fresh), None);
        assert_eq!(out.gait_state.mode, GaitMode::Walking);
        assert_eq!(planner.swing_leg(), LegId::LF);
        assert_eq!(planner.steps(), 0, "steps back are no walking cycles");
    }

    #[test]
    fn a_calibration_turning_up_ends_the_steps_back() {
        let robot = RobotModel::default();
        let goals = goals_in_force(&robot, 0.03, 0.02);
        let mut planner = Planner::new(robot, GaitConfig::new(GaitKind::Adaptive));
        let mut uncalibrated = contact(700, None);
        uncalibrated.calibrated = false.into();
        let mut state = resumed_state(700, &goals);
        planner.tick(&state, Some(&uncalibrated), None, None);
        assert!(planner.to_stance.is_some());
        // The calibration message comes late, while LM is being lowered.
        let mut events = Vec::new();
        for tick in 701..760 {
            state.tick = tick;
            let out = planner.tick(
                &state,
                Some(&contact(tick, None)),
                Some(&calibration()),
                None,
            );
            assert_eq!(out.gait_state.mode, GaitMode::Walking);
            events.extend(out.events);
            if planner.to_stance.is_none() {
                break;
            }
        }
        assert!(
            events
                .iter()
                .any(|e| matches!(e, PlannerEvent::CalibrationFound { .. })),
            "{events:?}"
        );
        // LM landed; the walk goes on with the next leg, RF.
        assert_eq!(planner.swing_leg(), LegId::RF);
        assert!(matches!(planner.stage, Stage::Up { done: 0, .. }));
    }

    #[test]
    fn feet_within_the_tolerance_are_slid_to_their_stance_points_before_calibrating() {
        let robot = RobotModel::default();
        let mut planner = Planner::new(robot, GaitConfig::new(GaitKind::Adaptive));
        // RR 1.5 mm off its stance point, too little for a step of its own;
        // LF off by more, but it has had its step back.
        planner.feet[LegId::RR.index()].x += 0.0015;
        planner.feet[LegId::LF.index()].x += 0.01;
        let mut stepped = [false; NUM_LEGS];
        stepped[LegId::LF.index()] = true;
        planner.to_stance = Some(stepped);
        let next = planner.next_step_to_stance(900, false);
        assert_eq!(next, Stage::Calibrate { since_tick: 900 });
        assert_eq!(planner.feet, planner.stance);
        assert!(planner.to_stance.is_none());
        assert!(matches!(
            planner.events[..],
            [PlannerEvent::Calibrating { tick: 900 }]
        ));
    }

    #[test]
    fn a_detector_without_a_calibration_sends_the_walk_back_to_the_stance() {
        let robot = RobotModel::default();
        let goals = goals_in_force(&robot, 0.0, 0.02);
        let mut planner = Planner::new(robot, GaitConfig::new(GaitKind::Adaptive));
        let mut state = resumed_state(300, &goals);
        planner.tick(
            &state,
            Some(&contact(300, None)),
            Some(&calibration()),
            None,
        );
        let due = planner.swing_leg();
        assert!(matches!(planner.stage, Stage::Up { done: 0, .. }));
        // The detector restarted without a calibration, though the planner
        // still holds the old one's message.
        let mut lost = contact(301, None);
        lost.calibrated = false.into();
        state.tick = 301;
        let out = planner.tick(&state, Some(&lost), Some(&calibration()), None);
        // (The standing femurs read this tick are reported too.)
        let events: Vec<_> = out
            .events
            .iter()
            .filter(|e| !matches!(e, PlannerEvent::StanceFelt { .. }))
            .collect();
        assert!(matches!(
            events[..],
            [PlannerEvent::DetectorUncalibrated { tick: 301 }]
        ));
        assert!(planner.to_stance.is_some());
        // The leg that was due steps back first (every foot is 2 cm behind).
        assert_eq!(planner.swing_leg(), due);
        assert!(matches!(planner.stage, Stage::Up { done: 0, .. }));
        // From there on it steps back, lowering blind, and calibrates in the
        // default stance.
        let mut calibrating = false;
        for tick in 302..700 {
            state.tick = tick;
            lost.tick = tick;
            let out = planner.tick(&state, Some(&lost), Some(&calibration()), None);
            assert!(
                out.level_request.is_none(),
                "no levelling while stepping back"
            );
            if out.gait_state.mode == GaitMode::Calibrating {
                calibrating = true;
                break;
            }
        }
        assert!(calibrating, "never calibrated");
        assert_eq!(planner.feet, planner.stance);
    }

    #[test]
    fn a_calibrated_detector_lets_the_walk_go_on() {
        let robot = RobotModel::default();
        let goals = goals_in_force(&robot, 0.0, 0.02);
        let mut planner = Planner::new(robot, GaitConfig::new(GaitKind::Adaptive));
        let mut state = resumed_state(300, &goals);
        planner.tick(&state, Some(&contact(300, None)), None, None);
        state.tick = 301;
        let out = planner.tick(&state, Some(&contact(301, None)), None, None);
        assert!(out.events.is_empty(), "{:?}", out.events);
        assert!(matches!(planner.stage, Stage::Up { done: 1, .. }));
    }

    #[test]
    fn the_regular_gait_needs_no_calibration_to_resume() {
        let robot = RobotModel::default();
        let goals = goals_in_force(&robot, 0.0, 0.02);
        let mut planner = Planner::new(robot, GaitConfig::new(GaitKind::Regular));
        let out = planner.tick(&resumed_state(300, &goals), None, None, None);
        assert_eq!(out.gait_state.mode, GaitMode::Walking);
        assert!(matches!(planner.stage, Stage::Up { .. }));
    }
}

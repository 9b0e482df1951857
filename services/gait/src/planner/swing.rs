//! The swing: the leg lifts above its foothold, then moves forward at that
//! height to its stance point plus half a stride (or to its stance point
//! itself while stepping back to the default stance).

use super::body_shift::SMOOTH_GROUND_M;
use super::pattern::{self, members};
use super::{CarriedShift, Pattern, Planner, Stage, Step};
use hexapod_model::legs::{LegId, NUM_LEGS};
use nalgebra::Vector3;

/// How far a lifting femur may lag its goal, in units (about 6 deg, a
/// centimetre of foot height at most), and still count as lifted. On the
/// short blocks over 4 randomised worlds (main 2ce246a, the lift then
/// repaced), 20 units left 6-23 slide ticks a run against 7-56 with no
/// wait; in the nominal world 10 units cost more time for no fewer.
const LIFT_LAG_UNITS: i32 = 20;

/// The longest the swing forward waits for a lift to be felt, in ticks
/// (a femur that never gets there, say held by an obstacle above it,
/// swings on after them).
const MAX_LIFT_WAIT_TICKS: u32 = 4;

/// Ground whose recent landings came this far from where the standing
/// feet expected them (`LandingChooser::surprise_m`) is uneven enough for
/// the swing forward to wait for its felt lift. Half the multi-leg
/// patterns' `body_shift::SMOOTH_GROUND_M`: with the bus's pipeline delay, on the
/// short blocks a front foot met a block's face and the robot slid back
/// 4 cm and turned 6 deg after landings within 7.3 mm of the plane
/// (randomised world 2: yaw drift 16.9 deg/m with the 1 cm bar, 4.4 with
/// this one; worlds 1-6 mean 7.5 -> 4.7 deg/m; flat ground, nominal world,
/// at 1.95 cm/s either way, its landings within 3 mm).
const FELT_LIFT_GROUND_M: f64 = 0.005;

/// The heights a lifting leg or group first goes to on uneven ground, one
/// tick each, before it lifts at the servos' pace: its feet hand their
/// load to the feet left standing over two ticks instead of one, and the
/// standing femurs (every one every tick at 18 reads, one a tick at 2)
/// show a foot the handover left light while the lifting feet still carry
/// part of the weight, in time for `stance_load` to press it down. Lifted
/// at once, on rough ground the body dropped onto the feet left standing,
/// and the ripple's four twisted: a diagonal pair took 8-11 N and a foot
/// let go for a few ticks. The pentapod at 2 reads over randomised worlds
/// 1-20 of the five terrains off flat ground: trials over 0.5 of stall
/// 28 -> 8 of 100, 1-9 % slower; the nominal flat world unchanged,
/// randomised flat worlds 2.06 -> 2.03 cm/s median. Ripple at 18 reads,
/// randomised rough worlds 1-40, with the standing feet pressed: worlds with a moment on three feet 36 -> 21
/// (ticks 456 -> 83), trials over 0.5 of stall 27 -> 3, two feet in 4
/// worlds -> none, at 3.41 -> 3.13 cm/s median. Over worlds 1-20 one tick
/// of 2 mm instead: 15 worlds on three feet for a moment against 7; the
/// ease without the presses: 14, the presses without the ease: 15.
pub(super) const LIFT_EASE_M: [f64; 2] = [0.0015, 0.003];

impl Planner {
    /// Lifts the swing legs `lift_m` above the feet `from` over `ticks`;
    /// with `carry`, the standing legs meanwhile make the body shift (the
    /// lifting legs keep to their own path in the body frame, so that no
    /// joint goes faster than the pace of either move). The swing goes on
    /// forward once both are done; gaits paced by the servos' speed make
    /// the swing's first step forward with the lift's last where the
    /// joints keep to the pace (the foot is then three quarters up or
    /// more, above a 3 cm step just ahead).
    pub(super) fn up(
        &mut self,
        tick: u64,
        from: &[Vector3<f64>; NUM_LEGS],
        ticks: u32,
        done: u32,
        mut carry: Option<Box<CarriedShift>>,
    ) -> Step {
        let cfg = self.config;
        let before = self.feet;
        let mut from = *from;
        if let Some(c) = carry.as_deref_mut().filter(|c| !c.stopped) {
            let moved = c.feet_after((done + 1).min(c.ticks));
            let standing: Vec<LegId> = LegId::ALL
                .into_iter()
                .filter(|l| !self.swing[l.index()])
                .collect();
            let reachable = standing.iter().all(|&l| {
                self.robot
                    .leg_geometry(l)
                    .inverse(&moved[l.index()])
                    .is_ok()
            });
            if reachable {
                for l in standing {
                    self.feet[l.index()] = moved[l.index()];
                }
                // The pentapod's lifting foot rises from where it stands in
                // the world, as the standing feet are held, not from a
                // point carried forward with the body: carried, a foot
                // just short of a block's face was dragged into it and the
                // whole robot slid back (2-4 cm, 3-7 deg, six feet down),
                // and a foot waiting to lift was dragged along the ground.
                // Its shift is small (1.3 cm a step) and the joints keep
                // their pace (`every_paced_gait_walks_without_a_goal_jump`);
                // the multi-leg patterns carry only on ground proven smooth,
                // where there is no face, and their 3-4 cm shifts would
                // drive a lifting femur past the servos' speed.
                if self.pattern == Pattern::Pentapod {
                    for l in members(&self.swing.clone()) {
                        from[l.index()] = moved[l.index()];
                        if done < c.lift_delay {
                            self.feet[l.index()] = moved[l.index()];
                        }
                    }
                }
            } else {
                // A pose some foot cannot follow ends the shift where it
                // is, as a shift of its own would; a lift waiting for it
                // starts.
                self.clipped_shifts += 1;
                c.stopped = true;
                c.lift_delay = c.lift_delay.min(done);
            }
        }
        let delay = carry.as_ref().map_or(0, |c| c.lift_delay);
        let shifting = carry
            .as_ref()
            .is_some_and(|c| !c.stopped && done + 1 < c.ticks);
        let lifting = done + 1 < delay + ticks;
        if let Some(k) = done.checked_sub(delay) {
            let s = self.lift_progress(k, ticks);
            for leg in members(&self.swing.clone()) {
                let i = leg.index();
                self.move_swing_foot(leg, from[i] + Vector3::new(0.0, 0.0, cfg.lift_m * s));
            }
        }
        let wait_for_lift = !lifting && !shifting && self.lift_not_felt();
        if wait_for_lift {
            self.lift_wait_ticks += 1;
        }
        Step::to(if !lifting && !shifting && !wait_for_lift {
            let top = self.feet;
            let aims = std::array::from_fn(|i| {
                let aim = self.swing_aim(LegId::ALL[i]);
                Vector3::new(aim.x, aim.y, top[i].z)
            });
            let ticks = self.swing_ticks(&top, &aims, cfg.forward_ticks);
            if pattern::paced_by_servo_speed(cfg.kind) && ticks > 1 {
                let step = self.forward(tick, &top, ticks, 0);
                if self.swing_within_pace(&before) {
                    return step;
                }
                self.feet = top;
            }
            Stage::Forward {
                from: top,
                ticks,
                done: 0,
            }
        } else {
            Stage::Up {
                from,
                ticks,
                done: done + 1,
                carry,
            }
        })
    }

    /// Whether the legs about to lift (`self.swing`) ease into their lift
    /// (`LIFT_EASE_M`): a sensing gait's, on ground that has not proven
    /// smooth. Four or more feet left standing (the pentapod's five, the
    /// ripple's four) carry
    /// the body in more ways than statics fix, and a twist among them
    /// leaves one light: there the ground counts as uneven from
    /// `FELT_LIFT_GROUND_M`. Three feet left standing (the tripod's) carry
    /// the shares statics gives them, and the ease only slows the
    /// handover: from `SMOOTH_GROUND_M`, where the tripod no longer lifts
    /// into the body shift. (At `FELT_LIFT_GROUND_M` the tripod walked
    /// 5.02 cm/s median on flat randomised worlds 1-20 against 5.24, at
    /// `SMOOTH_GROUND_M` 5.26, both with no two-feet moment on rough
    /// worlds 1-20, against 3 worlds without the ease.)
    pub(super) fn eases_lift(&self) -> bool {
        let lifting = members(&self.swing).count();
        if !self.senses() || lifting == 0 {
            return false;
        }
        let bar_m = if NUM_LEGS - lifting > 3 {
            FELT_LIFT_GROUND_M
        } else {
            SMOOTH_GROUND_M
        };
        self.chooser.surprise_m() >= bar_m
    }

    /// How far up the lift is after its tick `k` of `ticks` (0-1 of
    /// `lift_m`): an eased lift's first ticks go to `LIFT_EASE_M`, the
    /// rest at the pace from there.
    pub(super) fn lift_progress(&self, k: u32, ticks: u32) -> f64 {
        let ease = LIFT_EASE_M.len() as u32;
        if !self.lift_eased || ticks <= ease {
            return self.swing_progress(k, ticks);
        }
        let lift_m = self.config.lift_m;
        if k < ease {
            return (LIFT_EASE_M[k as usize] / lift_m).min(1.0);
        }
        let eased = (LIFT_EASE_M[LIFT_EASE_M.len() - 1] / lift_m).min(1.0);
        eased + (1.0 - eased) * self.swing_progress(k - ease, ticks - ease)
    }

    /// A sensing gait on ground that has proven uneven (a landing of the
    /// last ones more than `FELT_LIFT_GROUND_M` from where the standing feet
    /// expected it), whose swing femur, as last read, still lags its lift
    /// (the planner's own last goal for it) by more than `LIFT_LAG_UNITS`: the foot is not up yet (the lift runs
    /// at the servos' full speed, and through the bus its goals apply a
    /// tick late), so the swing forward waits for it, at most
    /// `MAX_LIFT_WAIT_TICKS`. Swung forward on the commanded lift alone, a
    /// foot 30-40 units short of it met the face of a block ahead. On
    /// ground that has proven smooth there is no face to meet, and the wait
    /// would cost 6 % of the speed.
    fn lift_not_felt(&self) -> bool {
        self.senses()
            && self.lift_wait_ticks < MAX_LIFT_WAIT_TICKS
            && self.chooser.surprise_m() >= FELT_LIFT_GROUND_M
            && members(&self.swing)
                .any(|l| self.femur_short_of_command_units[l.index()] > LIFT_LAG_UNITS)
    }

    /// Moves the lifted legs to their aims over `ticks`, keeping their
    /// height; then they are lowered from `tick` on.
    pub(super) fn forward(
        &mut self,
        tick: u64,
        from: &[Vector3<f64>; NUM_LEGS],
        ticks: u32,
        done: u32,
    ) -> Step {
        let before = self.feet;
        let s = self.swing_progress(done, ticks);
        for leg in members(&self.swing.clone()) {
            let i = leg.index();
            let aim = self.swing_aim(leg);
            let to = Vector3::new(aim.x, aim.y, from[i].z);
            self.move_swing_foot(leg, from[i] + (to - from[i]) * s);
        }
        Step::to(if done + 1 >= ticks {
            // The goals of this tick go out with the legs' phase already
            // down: the detector watches the first fast step too.
            self.lower_with_swing_end(&before);
            Stage::Down {
                since_tick: tick,
                landed: [false; NUM_LEGS],
            }
        } else {
            Stage::Forward {
                from: *from,
                ticks,
                done: done + 1,
            }
        })
    }

    /// Where a swing leg's foot goes (only its x and y count): its stance
    /// point while stepping back to the stance, else the pattern's aim
    /// ahead of it (half a stride for the open-loop gaits).
    fn swing_aim(&self, leg: LegId) -> Vector3<f64> {
        let stance = self.stance[leg.index()];
        if self.to_stance.is_some() {
            return stance;
        }
        let ahead = if pattern::senses(self.config.kind) {
            self.pattern.aim_m(self.config.stride_m)
        } else {
            self.config.stride_m / 2.0
        };
        // The commanded cycle motion puts the foot half of it ahead; the
        // multi-leg patterns reach further by the same proportion.
        let motion = self.steering.motion;
        let reach = ahead / (self.config.stride_m / 2.0);
        let extra = motion.step_m * ((reach - 1.0) / 2.0);
        motion.aim(&stance) + Vector3::new(extra.x, extra.y, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::super::*;
    use super::{
        FELT_LIFT_GROUND_M, LIFT_EASE_M, LIFT_LAG_UNITS, MAX_LIFT_WAIT_TICKS, SMOOTH_GROUND_M,
    };

    fn planner() -> Planner {
        Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Adaptive))
    }

    /// The swing goes on forward next.
    fn swings_forward(next: &Stage) {
        assert!(matches!(next, Stage::Forward { .. }), "{next:?}");
    }

    fn swinging(p: &mut Planner, legs: &[LegId]) {
        p.swing = pattern::set_of(legs);
    }

    #[test]
    fn up_lifts_the_foot_and_then_swings_it_forward() {
        let mut p = planner();
        swinging(&mut p, &[LegId::LF]);
        let config = p.config;
        let from = p.feet;
        let step = p.up(0, &from, 3, 0, None);
        assert_eq!(
            step.next,
            Stage::Up {
                from,
                ticks: 3,
                done: 1,
                carry: None
            }
        );
        assert!(p.feet[0].z > from[0].z && p.feet[0].z < from[0].z + config.lift_m);
        // The others stay down.
        assert_eq!(p.feet[1], from[1]);
        let step = p.up(0, &from, 3, 2, None);
        let top = from[0] + Vector3::new(0.0, 0.0, config.lift_m);
        assert!((p.feet[0] - top).norm() < 1e-9);
        match step.next {
            Stage::Forward { from, ticks, done } => {
                assert_eq!(from[0], p.feet[0]);
                assert_eq!(done, 0);
                // Paced by the servos: a 6 cm swing takes a few ticks.
                assert!((2..=6).contains(&ticks), "{ticks}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn on_uneven_ground_the_swing_forward_waits_for_a_lift_its_femur_has_not_made() {
        // Measured (short blocks, the pipeline delay on): the femur read
        // 30-40 units short of its lift when the swing went forward, and
        // the foot met the face of the block ahead.
        let i = LegId::RF.index();
        // RF at the end of its lift, its femur short of it, after a
        // landing `surprise_m` off the expected ground (if any).
        let lifted_after = |surprise_m: Option<f64>| {
            let mut p = planner();
            swinging(&mut p, &[LegId::RF]);
            let from = p.feet;
            p.femur_short_of_command_units[i] = LIFT_LAG_UNITS + 20;
            if let Some(m) = surprise_m {
                p.chooser.observe_landing(m);
            }
            let step = p.up(0, &from, 3, 2, None);
            (p, from, step.next)
        };
        // On ground that has proven smooth it swings on at once; so it
        // does after landings 3 mm off (flat ground's spread).
        for surprise in [None, Some(0.003)] {
            let (_, _, next) = lifted_after(surprise);
            swings_forward(&next);
        }
        // A landing 7 mm off it (the blocks' world that slid): uneven, so
        // it waits.
        let (mut p, from, next) = lifted_after(Some(0.007));
        assert!(matches!(next, Stage::Up { done: 3, .. }), "{next:?}");
        // Held at the top of the lift meanwhile.
        let top = from[i] + Vector3::new(0.0, 0.0, p.config.lift_m);
        assert!((p.feet[i] - top).norm() < 1e-9);
        // Felt within the tolerance: forward.
        p.femur_short_of_command_units[i] = LIFT_LAG_UNITS;
        let step = p.up(0, &from, 3, 3, None);
        swings_forward(&step.next);
    }

    #[test]
    fn a_femur_is_judged_against_the_planners_last_goal_not_the_goal_in_force() {
        // Through a delayed pipeline the state shows a goal a tick older
        // than the planner's last; a femur that has caught up with that
        // one is still short of the lift.
        use hexapod_model::kinematics::JointKind;
        use hexapod_model::legs::joint_index;
        let mut p = planner();
        let j = joint_index(LegId::RF, JointKind::Femur);
        let older = p.angles[j];
        p.angles[j] = older + 30.0 * hexapod_model::ax12::RAD_PER_UNIT;
        let state = crate::planner::test_support::state_with(
            5,
            &std::array::from_fn(|k| if k == j { older } else { p.angles[k] }),
        );
        // present == goal in force: no error as the state shows it.
        assert_eq!(state.servos[j].error_units(), 0);
        p.note_femur_readings(&state);
        assert_eq!(p.femur_short_of_command_units[LegId::RF.index()], -30);
        assert_eq!(p.femur_short_of_command_units[LegId::LF.index()], 0);
    }

    #[test]
    fn a_lift_never_felt_swings_on_after_the_longest_wait() {
        let mut p = planner();
        swinging(&mut p, &[LegId::LM]);
        let from = p.feet;
        p.chooser.observe_landing(-0.02);
        p.femur_short_of_command_units[LegId::LM.index()] = 60;
        let mut done = 2;
        for _ in 0..MAX_LIFT_WAIT_TICKS {
            let step = p.up(0, &from, 3, done, None);
            assert!(matches!(step.next, Stage::Up { .. }), "{:?}", step.next);
            done += 1;
        }
        let step = p.up(0, &from, 3, done, None);
        swings_forward(&step.next);
    }

    #[test]
    fn the_open_loop_gait_does_not_wait_for_its_lift() {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Regular));
        swinging(&mut p, &[LegId::LF]);
        let from = p.feet;
        p.chooser.observe_landing(0.02);
        p.femur_short_of_command_units[LegId::LF.index()] = 60;
        let step = p.up(0, &from, 3, 2, None);
        swings_forward(&step.next);
    }

    #[test]
    fn a_carried_lift_rises_from_where_the_foot_stands_in_the_world() {
        // The body moves 2 cm forward over 4 ticks while LF lifts: the
        // standing feet go 2 cm back in the body frame, and LF's foot goes
        // back with them as it rises instead of being carried forward.
        let mut p = planner();
        swinging(&mut p, &[LegId::LF]);
        let from = p.feet;
        let carry = CarriedShift {
            feet: from,
            rotation: UnitQuaternion::identity(),
            origin: Vector3::new(0.02, 0.0, 0.0),
            ticks: 4,
            lift_delay: 0,
            stopped: false,
        };
        let held = carry.feet_after(1);
        let step = p.up(0, &from, 3, 0, Some(Box::new(carry)));
        let i = LegId::LF.index();
        let s = p.swing_progress(0, 3);
        let expected = held[i] + Vector3::new(0.0, 0.0, p.config.lift_m * s);
        assert!(
            (p.feet[i] - expected).norm() < 1e-9,
            "{:?} vs {expected:?}",
            p.feet[i]
        );
        assert!(p.feet[i].x < from[i].x - 1e-4, "went back with the world");
        // The next tick lifts from there.
        match step.next {
            Stage::Up { from: next, .. } => assert_eq!(next[i], held[i]),
            other => panic!("{other:?}"),
        }
    }

    /// `kind`'s group at `group_pos` begins its lift after a landing
    /// `surprise_m` off the expected ground.
    fn lift_begun(kind: GaitKind, group_pos: usize, surprise_m: f64) -> (Planner, Stage) {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(kind));
        p.chooser.observe_landing(surprise_m);
        p.group_pos = group_pos;
        let stage = p.begin_up();
        (p, stage)
    }

    /// The lift's ticks, and the swing feet's heights above their lift-off
    /// after each tick (every swing foot rises alike).
    fn lift_heights(p: &mut Planner, stage: Stage) -> (u32, Vec<f64>) {
        let Stage::Up { from, ticks, .. } = stage else {
            panic!("{stage:?}");
        };
        let leg = members(&p.swing).next().unwrap().index();
        let heights = (0..ticks)
            .map(|done| {
                p.up(0, &from, ticks, done, None);
                p.feet[leg].z - from[leg].z
            })
            .collect();
        (ticks, heights)
    }

    #[test]
    fn a_group_lifting_together_on_uneven_ground_eases_into_its_lift() {
        // The ripple's middle pair (its second group) after a landing 7 mm
        // off: the ease's heights, then the paced lift from there.
        let (mut p, stage) = lift_begun(GaitKind::Ripple, 1, 0.007);
        assert_eq!(p.swing, pattern::set_of(&[LegId::LM, LegId::RM]));
        let (ticks, heights) = lift_heights(&mut p, stage);
        let lift_m = p.config.lift_m;
        // After landings 3 mm off (flat ground's spread) it lifts at once,
        // in two ticks fewer.
        let (mut smooth, stage) = lift_begun(GaitKind::Ripple, 1, 0.003);
        let (plain_ticks, plain) = lift_heights(&mut smooth, stage);
        assert_eq!(ticks, plain_ticks + LIFT_EASE_M.len() as u32);
        assert!(plain[0] > LIFT_EASE_M[1], "{plain:?}");
        for (height, ease) in heights.iter().zip(LIFT_EASE_M) {
            assert!((height - ease).abs() < 1e-9, "{heights:?}");
        }
        // From the last ease height at the pace of the plain lift's steps.
        let plain_step = plain[1] - plain[0];
        let step = heights[3] - heights[2];
        let eased_m = LIFT_EASE_M[LIFT_EASE_M.len() - 1];
        assert!(
            (step - plain_step * (lift_m - eased_m) / lift_m).abs() < 1e-9,
            "{step} vs {plain_step}"
        );
        assert!((heights[heights.len() - 1] - lift_m).abs() < 1e-9);
        assert!((plain[plain.len() - 1] - lift_m).abs() < 1e-9);
    }

    #[test]
    fn four_or_five_feet_left_standing_ease_from_five_millimetres_three_from_a_centimetre() {
        let eases = |kind, surprise_m| lift_begun(kind, 0, surprise_m).0.lift_eased;
        // The ripple (four feet left) and the pentapod's lone leg (five):
        // from `FELT_LIFT_GROUND_M`.
        for kind in [GaitKind::Ripple, GaitKind::Adaptive] {
            assert!(!eases(kind, FELT_LIFT_GROUND_M - 1e-4), "{kind}");
            assert!(eases(kind, FELT_LIFT_GROUND_M), "{kind}");
        }
        // The tripod's three carry what statics gives them: it eases
        // exactly where it no longer lifts into the body shift.
        for surprise_m in [0.007, SMOOTH_GROUND_M - 1e-4, SMOOTH_GROUND_M, 0.012] {
            let (p, _) = lift_begun(GaitKind::Tripod, 0, surprise_m);
            assert_eq!(p.lift_eased, !p.may_carry_shift(), "{surprise_m}");
        }
        assert!(eases(GaitKind::Tripod, SMOOTH_GROUND_M));
        // The pentapod's lift goes on from the ease's heights.
        let (mut p, stage) = lift_begun(GaitKind::Adaptive, 0, 0.007);
        let (_, heights) = lift_heights(&mut p, stage);
        assert!((heights[0] - LIFT_EASE_M[0]).abs() < 1e-9, "{heights:?}");
        // Never the open-loop gaits, which feel nothing.
        for kind in [GaitKind::RegularTripod, GaitKind::Regular] {
            assert!(!eases(kind, 0.02), "{kind}");
        }
    }

    #[test]
    fn forward_reaches_half_a_stride_ahead_of_the_stance_then_lowers() {
        let mut p = planner();
        swinging(&mut p, &[LegId::RR]);
        let config = p.config;
        let mut from = p.feet;
        from[LegId::RR.index()] += Vector3::new(-0.04, 0.0, 0.045);
        let step = p.forward(77, &from, 4, 0);
        assert_eq!(
            step.next,
            Stage::Forward {
                from,
                ticks: 4,
                done: 1
            }
        );
        let step = p.forward(80, &from, 4, 3);
        assert_eq!(
            step.next,
            Stage::Down {
                since_tick: 80,
                landed: [false; NUM_LEGS]
            }
        );
        let foot = p.feet[LegId::RR.index()];
        let stance = p.stance[LegId::RR.index()];
        assert!((foot.x - (stance.x + config.stride_m / 2.0)).abs() < 1e-9);
        assert!((foot.y - stance.y).abs() < 1e-9);
        assert!(
            (foot.z - from[LegId::RR.index()].z).abs() < 1e-9,
            "height kept"
        );
    }

    #[test]
    fn a_tripod_swings_its_three_legs_together_to_its_longer_aim() {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Tripod));
        let group = [LegId::LF, LegId::LR, LegId::RM];
        swinging(&mut p, &group);
        let from: [Vector3<f64>; NUM_LEGS] = std::array::from_fn(|i| {
            p.feet[i] + Vector3::new(0.0, 0.0, if p.swing[i] { 0.045 } else { 0.0 })
        });
        p.forward(9, &from, 5, 4);
        for leg in LegId::ALL {
            let i = leg.index();
            let stance = p.stance[i];
            if group.contains(&leg) {
                // 2/3 of the 9 cm stride ahead: 6 cm; a rear leg that far
                // forward reaches only lower than its lifted height (up to
                // 3 cm, as for any swing foot out of reach).
                assert!((p.feet[i].x - (stance.x + 0.06)).abs() < 1e-9, "{leg}");
                let below = from[i].z - p.feet[i].z;
                assert!((-1e-9..=0.03).contains(&below), "{leg}: {below}");
            } else {
                assert_eq!(p.feet[i], from[i], "{leg} stands");
            }
        }
    }

    #[test]
    fn stepping_to_stance_aims_at_the_stance_point_itself() {
        let mut p = planner();
        swinging(&mut p, &[LegId::LM]);
        p.to_stance = Some([false; NUM_LEGS]);
        let stance = p.stance[LegId::LM.index()];
        let mut from = p.feet;
        from[LegId::LM.index()] = stance + Vector3::new(0.03, 0.01, 0.045);
        p.forward(5, &from, 4, 3);
        let foot = p.feet[LegId::LM.index()];
        assert!((foot.x - stance.x).abs() < 1e-9 && (foot.y - stance.y).abs() < 1e-9);
    }
}

//! Lowering: each swing leg goes down until the contact detector reports
//! its own contact (sensing gaits) or it reaches its nominal stance height
//! (the open-loop gaits, and any gait stepping back to the default stance,
//! which has no calibrated detector to feel with). Gaits paced by the
//! servos' speed go down fast while the foot is far above the plane of the
//! standing feet, and in the small steps from `fast_down_clearance_m` above
//! it. When every swing leg stands, the body moves.

use super::pattern::{self, members};
use super::{GaitKind, Pattern, Planner, PlannerEvent, Stage, Step};
use hexapod_ipc::messages::{ContactState, NEVER, ServoState};
use hexapod_model::ax12;
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_JOINTS, NUM_LEGS, joint_index};
use hexapod_model::plane::Plane;
use nalgebra::{UnitQuaternion, Vector3};

/// The most a leg's last landing above its expected ground raises the end
/// of its next fast descent (`Planner::ground_lead_m`): two thirds of the
/// 4.5 cm lift, so that a descent always has fast steps to make.
pub(super) const MAX_GROUND_LEAD_M: f64 = 0.03;

impl Planner {
    /// One tick of lowering the swing legs that have not `landed`;
    /// contacts declared after `since_tick` count. `calibrated`: a
    /// calibration is known (it ends steps back to the default stance).
    pub(super) fn down(
        &mut self,
        state: &ServoState,
        since_tick: u64,
        mut landed: [bool; NUM_LEGS],
        contact: Option<&ContactState>,
        calibrated: bool,
    ) -> Step {
        let tick = state.tick;
        let cfg = self.config;
        // Stepping back to the default stance there is no calibrated
        // detector to feel with, unless a calibration has turned up.
        let sensing = self.senses() && (self.to_stance.is_none() || calibrated);
        // No word from the contact detector this tick (it is being
        // restarted): hold the legs rather than lower them blind.
        let blind = sensing && contact.is_none();
        let ground = self.standing_plane();
        let fast = pattern::paced_by_servo_speed(cfg.kind);
        for leg in members(&self.swing.clone()) {
            let i = leg.index();
            if landed[i] {
                continue;
            }
            let touched = sensing
                && contact.is_some_and(|c| {
                    let l = &c.legs[i];
                    l.in_contact.get() && l.contact_tick != NEVER && l.contact_tick > since_tick
                });
            let foot = self.feet[i];
            let nominal_z = self.stance[i].z;
            let floor = if sensing {
                nominal_z - cfg.max_depth_m
            } else {
                nominal_z
            };
            let expected_z = ground.as_ref().map(|g| g.height_at(foot.x, foot.y));
            if touched {
                self.take_foothold_in_force(leg, state);
            }
            // A reading over the speed's scatter, not yet a contact: stop
            // as for one (back to the goals in force), and land only once
            // the next reading confirms it; one that clears goes on down.
            let suspect = sensing && !touched && contact.is_some_and(|c| c.legs[i].suspect.get());
            if suspect {
                self.take_foothold_in_force(leg, state);
                self.suspect_holds += 1;
                self.suspected_since_lift[i] = true;
                continue;
            }
            if touched || foot.z <= floor + 1e-9 {
                self.land(tick, leg, touched, expected_z, contact, &mut landed);
                continue;
            }
            if blind {
                self.blind_ticks += 1;
                continue;
            }
            // Fast while far above the ground the standing feet expect,
            // never past `fast_down_clearance_m` above it (and the leg's
            // lead over that ground).
            let fast_until = expected_z.map(|z| self.fast_until_z(leg, z));
            // A suspect that cleared was most often the ground met at a
            // fast step (the stop backed the foot off it): the rest of the
            // descent feels for it in small steps. (Blocks, randomised
            // world 4: RF met a block at 12 N, was held, cleared with the
            // foot backed off, and its next fast step hit it at 0.47 of
            // stall.)
            let fast = fast && !self.suspected_since_lift[i];
            let next_z = match fast_until {
                Some(until) if fast && foot.z - cfg.down_step_m > until => {
                    (foot.z - self.fast_step_m(leg, foot)).max(until)
                }
                _ => foot.z - self.small_step_m(sensing, foot.z, expected_z),
            }
            .max(floor);
            let next = Vector3::new(foot.x, foot.y, next_z);
            if self.robot.leg_geometry(leg).inverse(&next).is_ok() {
                self.feet[i] = next;
            } else if self.config.kind == GaitKind::Regular && self.to_stance.is_none() {
                // The paper's open-loop pentapod asks the leveller here, as
                // it always has.
                return self.ask_leveller(tick);
            } else {
                // Out of reach below: the foothold is where the leg ends.
                self.land(tick, leg, false, expected_z, contact, &mut landed);
            }
        }
        if members(&self.swing).all(|l| landed[l.index()]) {
            self.after_landing(tick, calibrated)
        } else {
            Step::to(Stage::Down { since_tick, landed })
        }
    }

    /// The first fast step down of a sensing gait paced by the servos'
    /// speed, made with the swing's last move forward: each swing leg whose
    /// foot is still far above the ground the standing feet expect goes
    /// down one fast step where its joints keep to the pace from the feet
    /// `before` this tick (a 3 cm step up under the foot is still cleared:
    /// the foot is at most 7.5 mm below its lift height).
    pub(super) fn lower_with_swing_end(&mut self, before: &[Vector3<f64>; NUM_LEGS]) {
        let cfg = self.config;
        if !pattern::paced_by_servo_speed(cfg.kind) || !self.senses() || self.to_stance.is_some() {
            return;
        }
        let Some(ground) = self.standing_plane() else {
            return;
        };
        for leg in members(&self.swing.clone()) {
            let i = leg.index();
            let foot = self.feet[i];
            let until = self.fast_until_z(leg, ground.height_at(foot.x, foot.y));
            if foot.z - cfg.down_step_m <= until {
                continue;
            }
            let next = Vector3::new(
                foot.x,
                foot.y,
                (foot.z - self.fast_step_m(leg, foot)).max(until),
            );
            if self.robot.leg_geometry(leg).inverse(&next).is_err() {
                continue;
            }
            self.feet[i] = next;
            let alone = pattern::set_of(&[leg]);
            let swing = std::mem::replace(&mut self.swing, alone);
            let within = self.swing_within_pace(before);
            self.swing = swing;
            if !within {
                self.feet[i] = foot;
            }
        }
    }

    /// A contact felt under goals older than this planner's last command
    /// (the bus applies each command a tick late at 16 ms latency): the
    /// steps down sent since were never felt, so the foothold is where the
    /// goals in force put the foot, not where the last command did. Taking
    /// the last command's foot held it one fast step (up to 5 mm) into the
    /// ground, and the body shift after it pushed on it.
    fn take_foothold_in_force(&mut self, leg: LegId, state: &ServoState) {
        if state.command_tick == NEVER || state.command_tick + 1 >= state.tick {
            return;
        }
        let goals = state.goals_in_force_rad();
        let i = leg.index() * 3;
        let in_force = [goals[i], goals[i + 1], goals[i + 2]];
        // Its height only (the steps down are vertical), and only upwards:
        // a foot is never pushed down for a contact.
        let z = self.robot.leg_geometry(leg).forward(&in_force).z;
        let foot = &mut self.feet[leg.index()];
        foot.z = foot.z.max(z);
    }

    /// `leg` stands: logged, and how far from the expected ground it
    /// landed goes to `auto`'s choice.
    fn land(
        &mut self,
        tick: u64,
        leg: LegId,
        touched: bool,
        expected_z: Option<f64>,
        contact: Option<&ContactState>,
        landed: &mut [bool; NUM_LEGS],
    ) {
        let foot = self.feet[leg.index()];
        landed[leg.index()] = true;
        self.reliefs_since_step[leg.index()] = 0;
        self.landed_for_stance_load(leg);
        self.landed_for_load_evening(leg);
        // How far above the ground the standing feet expected it stands.
        let surprise_m = expected_z.map(|z| foot.z - z);
        if let Some(s) = surprise_m {
            self.chooser.observe_landing(s);
        }
        self.ground_lead_m[leg.index()] = surprise_m.unwrap_or(0.0).clamp(0.0, MAX_GROUND_LEAD_M);
        self.events.push(PlannerEvent::Landed {
            tick,
            leg,
            foot_z_m: foot.z,
            expected_z_m: expected_z,
            touched,
            femur_error_units: contact.map(|c| c.legs[leg.index()].femur_error_units),
        });
    }

    /// A small step down from a foot at `foot_z` over ground the standing
    /// feet expect at `expected_z`: `down_step_below_plane_m` where a lone
    /// sensing swing leg's step would take it below that plane, else
    /// `down_step_m`.
    fn small_step_m(&self, sensing: bool, foot_z: f64, expected_z: Option<f64>) -> f64 {
        let cfg = &self.config;
        let below = expected_z.is_some_and(|z| foot_z - cfg.down_step_m < z);
        if sensing && below && self.pattern == Pattern::Pentapod {
            cfg.down_step_below_plane_m
        } else {
            cfg.down_step_m
        }
    }

    /// Where `leg`'s fast descent ends over ground expected at
    /// `expected_z`: `fast_down_clearance_m` above it, plus how far above
    /// its expected ground the leg last landed. The ground under a leg
    /// changes smoothly from one of its steps to the next more often than
    /// not: over 80 randomised trials (blocks, stairs, incline, rough,
    /// f0a3f12) a quarter of the landings met the ground more than the
    /// clearance above the standing feet's plane, during the fast steps
    /// (the front legs on the incline's foot 1-3.5 cm high for ten steps
    /// running as the plane through the feet behind them lagged the
    /// slope), and those 1.5-3.5 cm high made the heaviest landings (femur
    /// p95 0.41-0.44 of stall, against 0.26-0.31 within 1 cm); the leg's
    /// own last landing ended the fast descent above half of them, at 3.5
    /// mm more of small steps a landing.
    pub(super) fn fast_until_z(&self, leg: LegId, expected_z: f64) -> f64 {
        expected_z + self.config.fast_down_clearance_m + self.ground_lead_m[leg.index()]
    }

    /// The largest fast step down from `foot`, in 0.5 mm steps from
    /// `fast_down_step_m` to `down_step_m`, that turns the femur goal by at
    /// most `fast_down_max_femur_units`.
    fn fast_step_m(&self, leg: LegId, foot: Vector3<f64>) -> f64 {
        let cfg = self.config;
        let geometry = self.robot.leg_geometry(leg);
        let femur = |p: &Vector3<f64>| geometry.inverse(p).ok().map(|a| a[1]);
        let Some(now) = femur(&foot) else {
            return cfg.down_step_m;
        };
        let limit_rad = ax12::units_to_rad(512 + cfg.fast_down_max_femur_units.round() as u16)
            - ax12::units_to_rad(512);
        let mut step = cfg.fast_down_step_m;
        while step > cfg.down_step_m {
            let below = foot - Vector3::new(0.0, 0.0, step);
            if femur(&below).is_some_and(|f| (f - now).abs() <= limit_rad) {
                return step;
            }
            step -= 0.0005;
        }
        cfg.down_step_m
    }

    /// Each joint's torque limit this tick: full drive but for the femurs
    /// of a sensing gait's swing legs that feel for the ground, from
    /// `landing_cap_height_m` above the end of their fast steps down.
    pub(super) fn torque_limits(&self) -> [u16; NUM_JOINTS] {
        let full = ax12::MAX_TORQUE_LIMIT_UNITS;
        let mut limits = [full; NUM_JOINTS];
        let Stage::Down { landed, .. } = &self.stage else {
            return limits;
        };
        let cfg = self.config;
        // The open-loop gaits and a step back to the default stance feel
        // for nothing: they are driven to their heights as ever.
        if !self.senses() || self.to_stance.is_some() {
            return limits;
        }
        let cap = (cfg.landing_torque_limit_frac.clamp(0.0, 1.0) * f64::from(full)).round() as u16;
        let ground = self.standing_plane();
        for leg in members(&self.swing) {
            let foot = self.feet[leg.index()];
            let near = ground.as_ref().is_none_or(|g| {
                foot.z
                    < self.fast_until_z(leg, g.height_at(foot.x, foot.y)) + cfg.landing_cap_height_m
            });
            if !landed[leg.index()] && near {
                limits[joint_index(leg, JointKind::Femur)] = cap.max(1);
            }
        }
        limits
    }

    /// The plane through the feet that are not swinging (body frame): the
    /// ground a swing foot expects.
    pub(super) fn standing_plane(&self) -> Option<Plane> {
        let standing: Vec<Vector3<f64>> = LegId::ALL
            .iter()
            .filter(|l| !self.swing[l.index()])
            .map(|l| self.feet[l.index()])
            .collect();
        Plane::fit(&standing)
    }

    /// The swing legs stand: a sensing gait asks the leveller for the body
    /// pose over the new footholds, an open-loop gait moves the body its
    /// group's share of the stride forward.
    fn after_landing(&mut self, tick: u64, calibrated: bool) -> Step {
        if self.to_stance.is_some() {
            return Step::to(self.next_step_to_stance(tick, calibrated));
        }
        if self.senses() {
            self.ask_leveller(tick)
        } else {
            // Open loop: the body makes the group's share of the cycle's
            // commanded motion.
            let share = 1.0 / self.pattern.groups().len() as f64;
            let step = self.steering.motion.step_m * share;
            let turn = UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                self.steering.motion.turn_rad * share,
            );
            Step::to(self.begin_shift(turn, Vector3::new(step.x, step.y, 0.0)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::super::*;
    use hexapod_ipc::wire::Flag;

    const NONE: [bool; NUM_LEGS] = [false; NUM_LEGS];

    /// The servo state of `tick`, its goals those of the command answering
    /// the tick before (no pipeline delay).
    fn now(tick: u64) -> ServoState {
        let mut state = state_with(tick, &stance_angles(&RobotModel::default()));
        state.command_tick = tick - 1;
        state
    }

    #[test]
    fn a_contact_felt_under_older_goals_lands_where_those_put_the_foot() {
        // At 16 ms the bus applies each command a tick late: the state of
        // tick 21 shows the goals answering tick 19, the foot a fast step
        // above the planner's last command. The foothold is the former.
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.0);
        let robot = RobotModel::default();
        let commanded = p.feet[leg.index()];
        let felt = commanded + Vector3::new(0.0, 0.0, 0.004);
        let mut state = now(21);
        state.command_tick = 19;
        let angles = robot.leg_geometry(leg).inverse(&felt).unwrap();
        for (j, a) in angles.iter().enumerate() {
            state.servos[leg.index() * 3 + j].goal_units = hexapod_model::ax12::rad_to_units(*a);
        }
        p.down(&state, 10, NONE, Some(&contact(21, Some(leg))), true);
        let foot = p.feet[leg.index()];
        // To the servo's rounding (half a unit: under 0.5 mm here).
        assert!(
            (foot.z - felt.z).abs() < 5e-4,
            "{} against {}",
            foot.z,
            felt.z
        );
        assert_eq!((foot.x, foot.y), (commanded.x, commanded.y));
        // Without the delay the last command's foot is the foothold.
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.0);
        p.down(&now(21), 10, NONE, Some(&contact(21, Some(leg))), true);
        assert_eq!(p.feet[leg.index()], commanded);
    }

    fn lowering(kind: GaitKind, lifted_m: f64) -> (Planner, LegId) {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(kind));
        let leg = LegId::GAIT_ORDER[0];
        p.swing = pattern::set_of(&[leg]);
        p.feet[leg.index()].z += lifted_m;
        (p, leg)
    }

    #[test]
    fn lowering_goes_on_until_a_contact_newer_than_the_phase() {
        let (mut p, leg) = lowering(GaitKind::Auto, 0.02);
        let z = p.feet[leg.index()].z;
        // No contact, 2 cm above the plane of the standing feet: fast.
        let fast = p.fast_step_m(leg, p.feet[leg.index()]);
        assert!(fast > p.config.down_step_m);
        let step = p.down(&now(11), 10, NONE, Some(&contact(11, None)), true);
        assert_eq!(
            step.next,
            Stage::Down {
                since_tick: 10,
                landed: NONE
            }
        );
        assert!((p.feet[leg.index()].z - (z - fast)).abs() < 1e-12);
        // Fast again, but only to 1 cm above the plane.
        p.feet[leg.index()].z = z - 0.009;
        p.down(&now(11), 10, NONE, Some(&contact(11, None)), true);
        let clearance = p.config.fast_down_clearance_m;
        assert!((p.feet[leg.index()].z - (z - 0.02 + clearance)).abs() < 1e-12);
        // From there in small steps.
        let z = p.feet[leg.index()].z;
        p.down(&now(11), 10, NONE, Some(&contact(11, None)), true);
        assert!((p.feet[leg.index()].z - (z - p.config.down_step_m)).abs() < 1e-12);
        // A contact from before this down phase does not count.
        let step = p.down(&now(12), 10, NONE, Some(&contact(9, Some(leg))), true);
        assert_eq!(
            step.next,
            Stage::Down {
                since_tick: 10,
                landed: NONE
            }
        );
        // A new one lands the leg and asks the leveller.
        let step = p.down(&now(13), 10, NONE, Some(&contact(13, Some(leg))), true);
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
    fn a_lone_leg_feels_below_the_plane_of_the_standing_feet_in_half_steps() {
        // The stance's own feet stand on the plane: the lone swing foot
        // 3 mm above it steps a full small step until that step would take
        // it below, then the finer one; a tripod's legs never do.
        for (kind, fine) in [(GaitKind::Adaptive, true), (GaitKind::Tripod, false)] {
            let (mut p, leg) = lowering(kind, 0.003);
            if kind == GaitKind::Tripod {
                p.swing = pattern::set_of(&[LegId::LF, LegId::LR, LegId::RM]);
                p.feet[LegId::LR.index()].z += 0.003;
                p.feet[LegId::RM.index()].z += 0.003;
            }
            let i = leg.index();
            let plane_z = p
                .standing_plane()
                .expect("feet standing")
                .height_at(p.feet[i].x, p.feet[i].y);
            let down_step = p.config.down_step_m;
            let fine_step = p.config.down_step_below_plane_m;
            assert!((p.feet[i].z - plane_z - 0.003).abs() < 1e-9);
            p.down(&now(11), 10, NONE, Some(&contact(11, None)), true);
            // 3 mm above: a full step leaves it 0.5 mm above.
            assert!((p.feet[i].z - (plane_z + 0.003 - down_step)).abs() < 1e-9);
            let z = p.feet[i].z;
            p.down(&now(12), 10, NONE, Some(&contact(12, None)), true);
            let step = if fine { fine_step } else { down_step };
            assert!((p.feet[i].z - (z - step)).abs() < 1e-9, "{kind:?}");
            let z = p.feet[i].z;
            p.down(&now(13), 10, NONE, Some(&contact(13, None)), true);
            assert!((p.feet[i].z - (z - step)).abs() < 1e-9, "{kind:?}");
        }
        let config = GaitConfig::new(GaitKind::Adaptive);
        assert!((config.down_step_below_plane_m * 2.0 - config.down_step_m).abs() < 1e-12);
    }

    #[test]
    fn a_leg_that_last_landed_high_ends_its_next_fast_descent_that_much_higher() {
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.0);
        let i = leg.index();
        let ground_z = p.feet[i].z;
        let clearance = p.config.fast_down_clearance_m;
        let down_step = p.config.down_step_m;
        // Lands `landed_m` above the plane of the standing feet, goes down
        // again from `from_m` above it: where the first step took the foot.
        let descend_from = |p: &mut Planner, landed_m: f64, from_m: f64, tick: u64| {
            p.feet[i].z = ground_z + landed_m;
            p.down(
                &now(tick),
                tick - 1,
                NONE,
                Some(&contact(tick, Some(leg))),
                true,
            );
            p.feet[i].z = ground_z + from_m;
            p.down(
                &now(tick + 2),
                tick + 1,
                NONE,
                Some(&contact(tick + 2, None)),
                true,
            );
            p.feet[i].z - ground_z
        };
        // 2 cm high: fast steps end at 2.75 cm, so this one is small.
        let z = descend_from(&mut p, 0.02, 0.03, 10);
        assert!((z - (0.03 - down_step)).abs() < 1e-12, "{z}");
        // At or below its expected ground: fast down to the clearance.
        let z = descend_from(&mut p, -0.01, 0.03, 20);
        assert!(z < 0.03 - down_step - 1e-6 && z >= clearance - 1e-12, "{z}");
        // 5 cm high counts as 3 (`MAX_GROUND_LEAD_M`): from 4.5 cm a fast
        // step (5 cm would leave only small ones), not below 3.75 cm.
        let z = descend_from(&mut p, 0.05, 0.045, 30);
        let until = clearance + super::MAX_GROUND_LEAD_M;
        assert!(z < 0.045 - down_step - 1e-6 && z >= until - 1e-12, "{z}");
    }

    #[test]
    fn a_swing_femur_is_capped_while_it_feels_for_the_ground_near_it() {
        let full = hexapod_model::ax12::MAX_TORQUE_LIMIT_UNITS;
        let down = Stage::Down {
            since_tick: 10,
            landed: NONE,
        };
        for (kind, capped) in [(GaitKind::Adaptive, 512), (GaitKind::Regular, full)] {
            let (mut p, leg) = lowering(kind, 0.045);
            let femur = joint_index(leg, JointKind::Femur);
            // Lifting: no cap anywhere.
            assert_eq!(p.torque_limits(), [full; NUM_JOINTS]);
            p.stage = down.clone();
            // 4.5 cm up, above 0.75 + 2 cm: still speeding up, uncapped.
            assert_eq!(p.torque_limits(), [full; NUM_JOINTS]);
            // 2.5 cm up: half of full drive (0.5 x 1023, rounded), the
            // sensing gait only, its swing femur only.
            p.feet[leg.index()].z -= 0.02;
            let limits = p.torque_limits();
            assert_eq!(limits[femur], capped, "{kind:?}");
            assert!(
                limits
                    .iter()
                    .enumerate()
                    .all(|(j, &l)| j == femur || l == full)
            );
            // Landed: full drive again, to carry its share.
            p.stage = Stage::Down {
                since_tick: 10,
                landed: pattern::set_of(&[leg]),
            };
            assert_eq!(p.torque_limits(), [full; NUM_JOINTS]);
        }
    }

    #[test]
    fn a_fast_step_never_turns_the_femur_near_the_compliance_slope() {
        let p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Tripod));
        use hexapod_model::ax12;
        let limit = ax12::units_to_rad(512 + 16) - ax12::units_to_rad(512);
        // A front leg lifted at its stance point, and a rear leg lifted far
        // forward, where its folded femur turns fastest.
        for (leg, ahead_m) in [(LegId::LF, 0.0), (LegId::LR, 0.045)] {
            let foot = p.stance[leg.index()] + Vector3::new(ahead_m, 0.0, 0.04);
            let step = p.fast_step_m(leg, foot);
            let g = p.robot.leg_geometry(leg);
            let before = g.inverse(&foot).unwrap()[1];
            let after = g.inverse(&(foot - Vector3::new(0.0, 0.0, step))).unwrap()[1];
            assert!((after - before).abs() <= limit + 1e-9, "{leg}: {step}");
            assert!(step >= p.config.down_step_m && step <= p.config.fast_down_step_m);
        }
        // The folded rear leg gets the smaller step.
        let front = p.fast_step_m(LegId::LF, p.stance[0] + Vector3::new(0.0, 0.0, 0.04));
        let rear = p.fast_step_m(
            LegId::LR,
            p.stance[LegId::LR.index()] + Vector3::new(0.045, 0.0, 0.04),
        );
        assert!(rear < front, "rear {rear} front {front}");
    }

    /// Still lowering from tick 10, `leg` neither moved nor landed.
    fn assert_held(p: &Planner, step: &Step, leg: LegId, before: Vector3<f64>) {
        assert_eq!(
            step.next,
            Stage::Down {
                since_tick: 10,
                landed: NONE
            }
        );
        assert_eq!(p.feet[leg.index()], before);
    }

    #[test]
    fn without_a_contact_state_the_leg_is_held() {
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.02);
        let before = p.feet[leg.index()];
        let step = p.down(&now(11), 10, NONE, None, true);
        assert_held(&p, &step, leg, before);
        assert_eq!(p.blind_ticks, 1);
    }

    #[test]
    fn a_suspect_contact_holds_the_leg_until_it_is_confirmed_or_cleared() {
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.02);
        let before = p.feet[leg.index()];
        let mut suspect = contact(11, None);
        suspect.legs[leg.index()].watching = Flag::TRUE;
        suspect.legs[leg.index()].suspect = Flag::TRUE;
        // Held where it is, not landed.
        let step = p.down(&now(11), 10, NONE, Some(&suspect), true);
        assert_held(&p, &step, leg, before);
        assert_eq!(p.suspect_holds, 1);
        assert!(p.events.is_empty());
        // Cleared: it goes on down, 2 cm above the plane of the standing
        // feet, in a small step (not the fast one it would take unheld).
        let mut cleared = contact(12, None);
        cleared.legs[leg.index()].watching = Flag::TRUE;
        p.down(&now(12), 10, NONE, Some(&cleared), true);
        let down_step = p.config.down_step_m;
        assert!((p.feet[leg.index()].z - (before.z - down_step)).abs() < 1e-12);
        // Confirmed: it lands.
        let step = p.down(&now(13), 10, NONE, Some(&contact(13, Some(leg))), true);
        assert!(step.level_request.is_some());
        assert!(matches!(
            p.events[..],
            [PlannerEvent::Landed { touched: true, .. }]
        ));
        // Its next lift goes fast again (from 4 cm: above the 2.5 cm its
        // landing's lead holds the small steps to).
        p.begin_up();
        assert_eq!(p.swing, pattern::set_of(&[leg]));
        let from_z = before.z + 0.02;
        p.feet[leg.index()].z = from_z;
        p.down(&now(21), 20, NONE, Some(&cleared), true);
        assert!(p.feet[leg.index()].z < from_z - down_step - 1e-6);
    }

    #[test]
    fn the_adaptive_gait_stops_at_its_deepest_and_takes_that_as_the_foothold() {
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.0);
        let deepest = p.stance[leg.index()].z - p.config.max_depth_m;
        p.feet[leg.index()].z = deepest;
        let step = p.down(&now(20), 10, NONE, Some(&contact(20, None)), true);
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
        let step = p.down(&now(11), 10, NONE, Some(&contact(11, Some(leg))), true);
        assert_eq!(
            step.next,
            Stage::Down {
                since_tick: 10,
                landed: NONE
            }
        );
        assert!(
            (p.feet[leg.index()].z - nominal).abs() < 1e-12,
            "clamped at nominal"
        );
        let step = p.down(&now(12), 10, NONE, None, true);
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
        let step = p.down(&now(11), 10, NONE, Some(&uncalibrated), false);
        assert_eq!(
            step.next,
            Stage::Down {
                since_tick: 10,
                landed: NONE
            }
        );
        assert!((p.feet[leg.index()].z - nominal).abs() < 1e-12);
        let step = p.down(&now(12), 10, NONE, Some(&uncalibrated), false);
        assert!(step.level_request.is_none());
        assert!(matches!(step.next, Stage::Up { done: 0, .. }));
        assert_eq!(p.swing_leg(), LegId::RM);
    }

    #[test]
    fn stepping_back_with_a_calibration_turned_up_feels_for_the_ground_again() {
        let (mut p, leg) = lowering(GaitKind::Adaptive, 0.02);
        p.to_stance = Some([false; NUM_LEGS]);
        let step = p.down(&now(11), 10, NONE, Some(&contact(11, Some(leg))), true);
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

    #[test]
    fn a_tripod_lowers_each_leg_until_its_own_contact_and_levels_once_all_stand() {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Tripod));
        let group = [LegId::LF, LegId::LR, LegId::RM];
        p.swing = pattern::set_of(&group);
        for leg in group {
            p.feet[leg.index()].z += 0.005;
        }
        // LR touches first: it stops, the other two go on down.
        let step = p.down(
            &now(11),
            10,
            NONE,
            Some(&contact(11, Some(LegId::LR))),
            true,
        );
        let Stage::Down { landed, .. } = step.next else {
            panic!("{:?}", step.next)
        };
        assert_eq!(landed, pattern::set_of(&[LegId::LR]));
        assert!(step.level_request.is_none());
        let lr_z = p.feet[LegId::LR.index()].z;
        let lf_z = p.feet[LegId::LF.index()].z;
        let step = p.down(
            &now(12),
            10,
            landed,
            Some(&contact(12, Some(LegId::LF))),
            true,
        );
        let Stage::Down { landed, .. } = step.next else {
            panic!("{:?}", step.next)
        };
        assert_eq!(landed, pattern::set_of(&[LegId::LR, LegId::LF]));
        assert_eq!(p.feet[LegId::LR.index()].z, lr_z, "a landed leg stays");
        assert_eq!(p.feet[LegId::LF.index()].z, lf_z, "landed on its contact");
        // RM's contact: the whole tripod stands, one levelling request.
        let step = p.down(
            &now(13),
            10,
            landed,
            Some(&contact(13, Some(LegId::RM))),
            true,
        );
        assert!(step.level_request.is_some());
        assert!(matches!(step.next, Stage::AwaitLevel { .. }));
        let landings = p
            .events
            .iter()
            .filter(|e| matches!(e, PlannerEvent::Landed { touched: true, .. }))
            .count();
        assert_eq!(landings, 3);
    }

    #[test]
    fn the_open_loop_tripod_moves_the_body_half_a_stride_per_group() {
        let mut p = Planner::new(
            RobotModel::default(),
            GaitConfig::new(GaitKind::RegularTripod),
        );
        p.swing = pattern::set_of(&[LegId::RF, LegId::RR, LegId::LM]);
        // At the nominal height already: all three land, no sensing.
        let step = p.down(&now(11), 10, NONE, Some(&contact(11, None)), true);
        assert!(step.level_request.is_none());
        match step.next {
            Stage::Shift { origin, .. } => {
                assert!((origin.x - p.config.stride_m / 2.0).abs() < 1e-12)
            }
            other => panic!("{other:?}"),
        }
    }
}

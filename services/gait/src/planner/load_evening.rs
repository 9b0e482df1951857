//! The standing feet's loads evened out, within what the body's weight
//! allows: a foot standing too deep or too high is moved until it carries
//! its share.
//!
//! Five position-controlled legs carry the body like springs of about a
//! newton per millimetre (the AX-12A's compliance slope of 32 units: 9.2 N m
//! per radian at the femur, a 0.1 m lever to the foot). Where their goals
//! are consistent (each foot commanded the same depth into the ground it
//! stands on), a rigid body's weight spreads over them as a plane in their
//! positions: `load = a + b x + c y`, whatever the slope and wherever the
//! centre of mass. A foot off that plane by a few millimetres (a landing
//! declared a reading late, a press that overshot) carries millimetres'
//! worth of newtons too much or too little, and the body rests on the
//! diagonal of two heavy feet with the others light: as the next leg lifts
//! it rocks onto that diagonal (on the stairs, randomised world 1: LF and
//! RR carrying 8 and 12 N, RF and RM nothing for 18 ticks, 2 feet down).
//!
//! So each standing femur's error, read while the standing legs hold still
//! but for presses and these moves (a lone leg swinging forward or going
//! down) and once its goal in force has held two ticks, is turned into the foot's
//! load in common units (error times the nominal lever over this foot's:
//! the femur carries the load times the horizontal distance from the femur
//! joint to the foot, which the blocks vary by a third), the latest of each
//! standing foot in this swing are fitted with a plane over the feet's
//! positions, and the foot just read is raised by its excess over that
//! plane (lowered by its shortfall), `load_evening_m_per_unit` a unit, at
//! most `MAX_STEP_M` a reading and `MAX_MOVE_M` between two of its
//! landings, never below the deepest a foot may go. The plane itself (the
//! weight, and where it falls) is left alone: moving every foot by it would
//! only tilt the body. Four feet read at least, else there is no departure
//! to see. A foot `stance_load` is pressing is its alone, and a load read
//! under a femur goal since changed is dropped.
//!
//! Measured (N=20 benchmark, 2 reads a tick, against the same worlds
//! without it): no landing over half of stall (one before), peak femur
//! torque over half of stall in 27 of 100 off-flat trials against 40, ticks
//! below five feet fewer on every terrain but flat, median speeds within
//! 1 %; without the lever (raw errors) the blocks went wrong (a landing at
//! 0.80 of stall, one trial at half its speed).

use super::heading::SETTLE_TICKS;
use super::pattern::{Pattern, members};
use super::{Planner, Stage};
use hexapod_ipc::messages::ServoState;
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_LEGS, joint_index};
use hexapod_model::plane::Plane;
use nalgebra::Vector3;

/// Most a foot is moved at one reading: about two units of femur at the
/// stance.
pub(super) const MAX_STEP_M: f64 = 0.001;

/// Most a foot is moved, up or down, between two of its landings.
pub(super) const MAX_MOVE_M: f64 = 0.01;

/// Feet read before a departure from their plane means anything (three
/// always fit one).
const MIN_FEET: usize = 4;

/// A femur error below this (units) is a foot clear of the ground: how far
/// below says nothing about how far clear.
const UNLOADED_ERROR_UNITS: f64 = -1.0;

/// The latest load of each standing foot this swing, and how far each foot
/// has been moved since it landed.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct LoadEvening {
    /// Femur error at the nominal lever (units), read this swing, and the
    /// tick from which the goal it was read under applies: a load read
    /// under a goal since changed (a press, a move of this module, a
    /// relief's lift) no longer counts.
    pub loads_units: [Option<(f64, u64)>; NUM_LEGS],
    /// Moved since each leg's last landing, metres (up positive).
    pub moved_m: [f64; NUM_LEGS],
    /// Feet moved, for the log.
    pub moves: u64,
}

impl Planner {
    /// Whether this tick's readings of standing femurs show load: a sensing
    /// pentapod with a lone leg swinging forward or going down, so that the
    /// standing legs hold still (lifting, they carry the body shift and lag
    /// it).
    fn loads_are_read(&self) -> bool {
        self.config.load_evening_m_per_unit > 0.0
            && self.stance_is_felt()
            && self.pattern == Pattern::Pentapod
            && members(&self.swing).count() == 1
            && matches!(self.stage, Stage::Forward { .. } | Stage::Down { .. })
    }

    /// The tick from which `leg`'s femur goal in force applies, as leg
    /// odometry keeps it (updated at every tick, before anything can
    /// return).
    fn femur_goal_since(&self, leg: LegId) -> Option<u64> {
        self.odometry
            .goal_since_tick(joint_index(leg, JointKind::Femur))
    }

    /// Takes this tick's fresh standing femurs and moves each one read off
    /// the plane of the others' loads towards it. A reading counts once its
    /// goal in force has held `SETTLE_TICKS`, as for leg odometry: read
    /// right after a goal step (0.7 ms after the write at 1 ms latency) the
    /// femur shows the untravelled step as error, so at 18 reads a tick a
    /// foot just raised read light and was put back down (auto at 18 reads
    /// on the turn course: peak 0.69 of stall before the evening, 0.79 with
    /// every reading taken, 0.69 with the wait).
    pub(super) fn even_loads(&mut self, state: &ServoState) {
        if !self.loads_are_read() {
            return;
        }
        let swing = self.swing;
        let mut fresh = Vec::new();
        for leg in LegId::ALL.into_iter().filter(|l| !swing[l.index()]) {
            let femur = state.servos[joint_index(leg, JointKind::Femur)];
            let since = self.femur_goal_since(leg);
            let settled = since.is_some_and(|t| state.tick >= t + SETTLE_TICKS);
            // A foot being pressed down until loaded is `stance_load`'s: one
            // mechanism moves a foot at a time.
            let pressed = self.stance_load.pressing == Some(leg);
            if !femur.fresh.get() || !settled || pressed {
                continue;
            }
            if let Some(scale) = self.lever_scale(leg) {
                let error = f64::from(femur.error_units()).max(UNLOADED_ERROR_UNITS);
                self.load_evening.loads_units[leg.index()] = since.map(|t| (error * scale, t));
                fresh.push(leg);
            }
        }
        let read: Vec<Vector3<f64>> = LegId::ALL
            .iter()
            .filter(|l| !swing[l.index()])
            .filter_map(|&l| {
                let foot = self.feet[l.index()];
                self.load_now(l)
                    .map(|load| Vector3::new(foot.x, foot.y, load))
            })
            .collect();
        if read.len() < MIN_FEET || fresh.is_empty() {
            return;
        }
        let Some(plane) = Plane::fit(&read) else {
            return;
        };
        let gain = self.config.load_evening_m_per_unit;
        for leg in fresh {
            let i = leg.index();
            let Some(load) = self.load_now(leg) else {
                continue;
            };
            let foot = self.feet[i];
            let excess = load - plane.height_at(foot.x, foot.y);
            let step_m = (gain * excess).clamp(-MAX_STEP_M, MAX_STEP_M);
            let moved = self.load_evening.moved_m[i] + step_m;
            let next = foot + Vector3::new(0.0, 0.0, step_m);
            let floor = self.stance[i].z - self.config.max_depth_m;
            if excess.abs() < 1e-6
                || moved.abs() > MAX_MOVE_M + 1e-9
                || next.z < floor
                || self.robot.leg_geometry(leg).inverse(&next).is_err()
            {
                continue;
            }
            self.feet[i] = next;
            self.load_evening.moved_m[i] = moved;
            self.load_evening.moves += 1;
            // The foot's goal moved under it: leg odometry leaves it out of
            // its next fit, as it does a pressed foot.
            self.odometry.pressed_mask |= 1 << i;
        }
    }

    /// `leg`'s load read this swing, if its femur goal has not changed
    /// since.
    fn load_now(&self, leg: LegId) -> Option<f64> {
        let (load, since) = self.load_evening.loads_units[leg.index()]?;
        (self.femur_goal_since(leg) == Some(since)).then_some(load)
    }

    /// The nominal lever over `leg`'s (femur joint to foot, horizontal), by
    /// which its femur error becomes its load in common units.
    fn lever_scale(&self, leg: LegId) -> Option<f64> {
        let geometry = self.robot.leg_geometry(leg);
        let angles = geometry.inverse(&self.feet[leg.index()]).ok()?;
        let points = geometry.points(&angles);
        let lever_m = (points.foot.xy() - points.femur_joint.xy()).norm();
        let nominal_m = self.robot.stance.foot_reach_m - self.robot.geometry.coxa_length_m;
        (lever_m > 0.2 * nominal_m).then(|| nominal_m / lever_m)
    }

    /// A new swing: loads read in the last one are of another support.
    pub(super) fn new_swing_for_load_evening(&mut self) {
        self.load_evening.loads_units = [None; NUM_LEGS];
    }

    /// `leg` has landed: it may be moved afresh.
    pub(super) fn landed_for_load_evening(&mut self, leg: LegId) {
        self.load_evening.moved_m[leg.index()] = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::super::*;
    use super::*;

    /// A calibrated adaptive planner with LF swinging forward, its goals
    /// held since tick 0.
    fn swinging_forward() -> Planner {
        swinging_forward_as(GaitKind::Adaptive, &[LegId::LF])
    }

    /// A calibrated `kind` planner with `legs` swinging forward, its goals
    /// held since tick 0.
    fn swinging_forward_as(kind: GaitKind, legs: &[LegId]) -> Planner {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(kind));
        p.swing = pattern::set_of(legs);
        p.stage = Stage::Forward {
            from: p.feet,
            ticks: 4,
            done: 0,
        };
        let held = femurs_read_at(&p, 0, &[]);
        feel(&mut p, &held);
        p
    }

    /// One tick of the two steps `Planner::tick` runs.
    fn feel(p: &mut Planner, state: &ServoState) {
        p.odometry_tick(state);
        p.even_loads(state);
    }

    /// `errors` read at tick 10, the goals settled.
    fn read(p: &mut Planner, errors: &[(LegId, i32)]) {
        let state = femurs_read_at(p, 10, errors);
        feel(p, &state);
    }

    const STANDING: [LegId; 5] = [LegId::LM, LegId::LR, LegId::RF, LegId::RM, LegId::RR];

    /// The five standing feet at `units`, RR at `rr_units`.
    fn rr_at(units: i32, rr_units: i32) -> Vec<(LegId, i32)> {
        STANDING
            .iter()
            .map(|&l| (l, if l == LegId::RR { rr_units } else { units }))
            .collect()
    }

    #[test]
    fn loads_on_a_plane_move_no_foot() {
        // The default stance's feet sit at the same lever: equal errors are
        // a plane, and so are errors growing towards the rear (the weight
        // behind the middle).
        for rear_extra in [0, 2] {
            let mut p = swinging_forward();
            let feet = p.feet;
            let errors: Vec<(LegId, i32)> = STANDING
                .iter()
                .map(|&l| {
                    let rear = matches!(l, LegId::LR | LegId::RR);
                    let front = matches!(l, LegId::RF);
                    (
                        l,
                        4 + if rear { rear_extra } else { 0 } - if front { rear_extra } else { 0 },
                    )
                })
                .collect();
            read(&mut p, &errors);
            for (moved, before) in p.feet.iter().zip(&feet) {
                assert!((moved - before).norm() < 1e-9, "{moved} vs {before}");
            }
            assert_eq!(p.load_evening.moves, 0);
        }
    }

    #[test]
    fn a_foot_carrying_more_than_the_plane_of_the_others_is_raised() {
        let mut p = swinging_forward();
        let feet = p.feet;
        // Four feet at 3 units, RR at 5. The least-squares plane over the
        // stance's five feet (LM (0, 0.25), LR (-0.226, 0.166), RF (0.226,
        // -0.166), RM (0, -0.25), RR (-0.226, -0.166)) leans towards RR and
        // misses the loads by LM +0.315, LR -0.570, RF +0.190, RM -0.695,
        // RR +0.760 units (computed by hand from the normal equations).
        read(&mut p, &rr_at(3, 5));
        let gain = p.config.load_evening_m_per_unit;
        for (leg, excess) in [
            (LegId::LM, 0.315),
            (LegId::LR, -0.570),
            (LegId::RF, 0.190),
            (LegId::RM, -0.695),
            (LegId::RR, 0.760),
        ] {
            let i = leg.index();
            let dz = p.feet[i].z - feet[i].z;
            assert!((dz - gain * excess).abs() < 0.01 * gain, "{leg:?}: {dz}");
            assert!((p.load_evening.moved_m[i] - dz).abs() < 1e-12);
        }
        assert_eq!(p.load_evening.moves, 5);
        // Leg odometry leaves the moved feet out of its next fit.
        assert_eq!(p.odometry.pressed_mask, 0b111110);
    }

    #[test]
    fn a_step_is_at_most_a_millimetre_and_a_foot_moves_a_centimetre_a_landing() {
        let mut p = swinging_forward();
        let rr = LegId::RR.index();
        let z0 = p.feet[rr].z;
        read(&mut p, &rr_at(3, 30));
        assert!((p.feet[rr].z - z0 - MAX_STEP_M).abs() < 1e-12);
        // Each move is felt two ticks after its goal took force.
        let mut tick = 10;
        let mut read_rr = |p: &mut Planner| {
            tick += 1;
            let held = femurs_read_at(p, tick, &[]);
            feel(p, &held);
            tick += 2;
            let read = femurs_read_at(p, tick, &rr_at(3, 30));
            feel(p, &read);
        };
        for _ in 0..20 {
            read_rr(&mut p);
        }
        let moved = p.feet[rr].z - z0;
        assert!((moved - MAX_MOVE_M).abs() < 1e-9, "{moved}");
        // Landed again, it may move afresh.
        p.landed_for_load_evening(LegId::RR);
        read_rr(&mut p);
        assert!((p.feet[rr].z - z0 - MAX_MOVE_M - MAX_STEP_M).abs() < 1e-9);
    }

    #[test]
    fn a_reading_right_after_its_goal_moved_is_not_taken() {
        let mut p = swinging_forward();
        let rr = LegId::RR.index();
        read(&mut p, &rr_at(3, 9));
        let raised = p.feet[rr].z;
        // The new goals take force at tick 11; read then and at 12 the
        // femurs still show the untravelled steps, at 13 they count.
        for (tick, moves) in [(11, false), (12, false), (13, true)] {
            let state = femurs_read_at(&p, tick, &rr_at(3, 9));
            feel(&mut p, &state);
            assert_eq!(p.feet[rr].z > raised + 1e-9, moves, "tick {tick}");
        }
    }

    #[test]
    fn three_feet_read_or_a_lifting_stance_move_nothing() {
        let mut p = swinging_forward();
        let feet = p.feet;
        read(&mut p, &[(LegId::LM, 3), (LegId::RM, 3), (LegId::RR, 9)]);
        assert_eq!(p.feet, feet);
        // Lifting, the standing legs carry the body shift: no reading counts.
        p.stage = Stage::Up {
            from: p.feet,
            ticks: 4,
            done: 0,
            carry: None,
        };
        read(&mut p, &rr_at(3, 9));
        assert_eq!(p.feet, feet);
        // A new swing forgets the last one's readings.
        p.stage = Stage::Forward {
            from: p.feet,
            ticks: 4,
            done: 0,
        };
        read(&mut p, &[(LegId::LM, 3), (LegId::RM, 3)]);
        p.new_swing_for_load_evening();
        read(&mut p, &[(LegId::RF, 3), (LegId::RR, 9)]);
        assert_eq!(p.feet, feet);
    }

    #[test]
    fn a_ripple_pair_in_the_air_evens_no_load() {
        // Its standing feet are pressed when light (`stance_load`), but not
        // evened: evened during the swing, over 40 rough worlds the ripple
        // stood on three feet in one world more and its heaviest landing
        // rose from 0.556 to 0.625 of stall.
        let mut p = swinging_forward_as(GaitKind::Ripple, &[LegId::LM, LegId::RM]);
        let feet = p.feet;
        let corners = [
            (LegId::LF, 3),
            (LegId::LR, 3),
            (LegId::RF, 3),
            (LegId::RR, 9),
        ];
        read(&mut p, &corners);
        assert_eq!(p.feet, feet);
        // The same loads with a lone pentapod leg in the air are evened.
        let mut pentapod = swinging_forward();
        read(&mut pentapod, &rr_at(3, 9));
        assert!(pentapod.load_evening.moves > 0);
    }

    #[test]
    fn a_foot_on_a_short_lever_carries_more_for_the_same_error() {
        // Equal forces make errors in proportion to the levers: RR's foot
        // pulled in to half its lever shows half the others' error, which is
        // its share, not a light foot.
        let mut p = swinging_forward();
        let rr = LegId::RR.index();
        let geometry = p.robot.leg_geometry(LegId::RR);
        let points = geometry.points(&geometry.inverse(&p.feet[rr]).unwrap());
        let out = (points.foot - points.femur_joint).xy();
        p.feet[rr] -= Vector3::new(out.x, out.y, 0.0) * 0.5;
        let held = femurs_read_at(&p, 0, &[]);
        feel(&mut p, &held);
        let feet = p.feet;
        let scale = p.lever_scale(LegId::RR).unwrap();
        assert!(
            (scale - 2.0 * p.lever_scale(LegId::LM).unwrap()).abs() < 0.05,
            "{scale}"
        );
        read(&mut p, &rr_at(6, 3));
        for (moved, before) in p.feet.iter().zip(&feet) {
            assert!((moved - before).norm() < 1e-9, "{moved} vs {before}");
        }
    }

    #[test]
    fn a_foot_being_pressed_is_left_to_the_press() {
        let mut p = swinging_forward();
        let rr = LegId::RR.index();
        p.stance_load.pressing = Some(LegId::RR);
        let z = p.feet[rr].z;
        let mut errors = rr_at(3, 0);
        errors[0].1 = 6;
        read(&mut p, &errors);
        assert_eq!(p.feet[rr].z, z);
        // The other four are evened among themselves.
        assert_eq!(p.load_evening.moves, 4);
    }
}

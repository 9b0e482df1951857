//! Leg odometry and heading hold.
//!
//! Once per step, when the swing leg starts down, the stance feet are taken
//! by forward kinematics of each joint's goal in force plus its offset:
//! present minus goal in force at the joint's last read taken with its goal
//! settled (`SETTLE_TICKS` after the goal in force last changed). A read during a body
//! shift (which the paced pentapod overlaps with the next lift) is not
//! one: it shows a posture the joint is leaving. A joint not read since
//! keeps its offset, so a foot is seen the same way in both snapshots of
//! a pair and a switch between present angle and goal is no motion. (At
//! two reads a tick only the swing leg's femur is needed during up and
//! forward, so the second read goes to the stance coxas then: see
//! `odometry_reads`.) The feet that stood through both of two
//! such snapshots give the body's rigid motion between them
//! (`hexapod_model::odometry::body_motion`, a foot that disagrees marked as
//! slipped and left out, and so is a foot the gait pressed down meanwhile
//! while three others remain: see `Odometry::pressed_mask`). The motions
//! add up to an estimated pose; heading hold turns the body by part of the
//! gap between the heading commanded (the commanded turns added up) and
//! the heading estimated.

use super::{Planner, Stage};
use hexapod_ipc::messages::{NEVER, ServoState};
use hexapod_model::ax12;
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_JOINTS, NUM_LEGS, joint_index};
use hexapod_model::odometry::body_motion;
use nalgebra::{Rotation2, UnitQuaternion, Vector2, Vector3};
use std::collections::VecDeque;

/// A foot further than this from where the others say it should be has
/// slipped.
const SLIP_M: f64 = 0.008;
/// Share of the heading error corrected per step.
const HOLD_GAIN: f64 = 0.5;
/// Largest correction per step (0.5 deg): a hold, not a turn.
const MAX_CORRECTION_RAD: f64 = 0.5 * std::f64::consts::PI / 180.0;
/// Snapshots kept for the achieved velocity: one leg cycle.
const HISTORY: usize = NUM_LEGS + 1;
/// Ticks a servo needs after its goal in force last changed before its
/// present angle shows where it stands: the state that first shows a goal
/// in force was read at most 16 ms into the move, and a small move takes
/// about one more tick.
pub(super) const SETTLE_TICKS: u64 = 2;

/// The stance feet after one body shift.
#[derive(Debug, Clone)]
struct Snapshot {
    tick: u64,
    /// Feet in the body frame; `None` for a leg in the air.
    feet: [Option<Vector3<f64>>; NUM_LEGS],
}

/// An estimated pose in the frame the planner started in.
#[derive(Debug, Clone, Copy)]
struct Pose {
    tick: u64,
    position_m: Vector2<f64>,
    heading_rad: f64,
}

#[derive(Debug, Clone)]
pub struct Odometry {
    /// Per joint: the goal last seen and the tick from which it applies.
    goal: [Option<(f64, u64)>; NUM_JOINTS],
    /// Per joint: present minus goal at its last read taken with the goal
    /// settled (the servo's deflection under its load, its backlash).
    offset_rad: [Option<f64>; NUM_JOINTS],
    last: Option<Snapshot>,
    /// Steps already snapshotted (one snapshot per step).
    taken_for_step: Option<u64>,
    poses: VecDeque<Pose>,
    /// Heading the gait should have: the commanded turns added up.
    pub target_heading_rad: f64,
    pub estimated_heading_rad: f64,
    /// Turn added to the next step's by heading hold.
    pub correction_rad: f64,
    pub heading_hold: bool,
    pub slipped_mask: u8,
    /// Standing feet the gait pressed down since the last snapshot: their
    /// goals moved under feet that stood still, and until a settled read
    /// the joints' offsets are those of before, so their forward
    /// kinematics are off by part of the press (a millimetre or two, much
    /// of it along the leg). They are left out of the next fit.
    pub pressed_mask: u8,
    /// Slipped feet seen, for the log.
    pub slips: u64,
}

impl Odometry {
    pub fn new(heading_hold: bool) -> Self {
        Self {
            goal: [None; NUM_JOINTS],
            offset_rad: [None; NUM_JOINTS],
            last: None,
            taken_for_step: None,
            poses: VecDeque::new(),
            target_heading_rad: 0.0,
            estimated_heading_rad: 0.0,
            correction_rad: 0.0,
            heading_hold,
            slipped_mask: 0,
            pressed_mask: 0,
            slips: 0,
        }
    }

    /// The body's velocity over the last leg cycle (body frame): x, y, yaw.
    pub fn achieved_velocity(&self) -> (f64, f64, f64) {
        let (Some(first), Some(last)) = (self.poses.front(), self.poses.back()) else {
            return (0.0, 0.0, 0.0);
        };
        let dt = last.tick.saturating_sub(first.tick) as f64 * hexapod_model::TICK_S;
        if dt <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let world = (last.position_m - first.position_m) / dt;
        let body = Rotation2::new(-last.heading_rad) * world;
        (body.x, body.y, (last.heading_rad - first.heading_rad) / dt)
    }

    /// The tick from which `joint`'s goal in force, as the last state showed
    /// it, applies (`None` before the first state).
    pub(super) fn goal_since_tick(&self, joint: usize) -> Option<u64> {
        self.goal[joint].map(|(_, since)| since)
    }
}

impl Planner {
    /// Keeps the fresh present angles and when each goal last changed;
    /// once per step, when the swing leg starts down, takes the stance feet
    /// and updates the estimate.
    pub(super) fn odometry_tick(&mut self, state: &ServoState) {
        let odo = &mut self.odometry;
        let in_force = state.goals_in_force_rad();
        for (j, s) in state.servos.iter().enumerate() {
            // The goal the servo is tracking: the one in force, not this
            // planner's last, which through the bus at 16 ms (and the
            // direct simulator, lagging as the bus does) applies a tick
            // later. Timed from the planner's last goal, a read one tick
            // into a move counted as settled, and the hold steered on that
            // noise: flat ground 0.77 deg/m with hold against 0.28 without.
            let goal = in_force[j];
            if odo.goal[j].is_none_or(|(g, _)| g != goal) {
                odo.goal[j] = Some((goal, state.tick));
            }
            // A read taken while the goal still moved (the body shift the
            // next lift overlaps) shows a posture the joint has since left.
            let settled = odo.goal[j].is_some_and(|(_, t)| state.tick >= t + SETTLE_TICKS);
            if settled && s.fresh.get() && s.last_read_tick != NEVER {
                odo.offset_rad[j] = Some(ax12::units_to_rad(s.present_units) - goal);
            }
        }
        if !matches!(self.stage, Stage::Down { .. })
            || self.odometry.taken_for_step == Some(self.steps)
        {
            return;
        }
        self.odometry.taken_for_step = Some(self.steps);
        let swing = self.swing;
        let feet = std::array::from_fn(|i| {
            let leg = LegId::ALL[i];
            (!swing[leg.index()]).then(|| {
                let angles: [f64; 3] = std::array::from_fn(|k| {
                    let j = leg.index() * 3 + k;
                    in_force[j] + self.odometry.offset_rad[j].unwrap_or(0.0)
                });
                self.robot.leg_geometry(leg).forward(&angles)
            })
        });
        let snapshot = Snapshot {
            tick: state.tick,
            feet,
        };
        let planned_turn = self.step_turn_rad();
        if let Some(previous) = self.odometry.last.replace(snapshot.clone()) {
            self.odometry_update(&previous, &snapshot, planned_turn);
        }
    }

    fn odometry_update(&mut self, before: &Snapshot, after: &Snapshot, planned_turn: f64) {
        let stood: Vec<usize> = (0..NUM_LEGS)
            .filter(|&i| before.feet[i].is_some() && after.feet[i].is_some())
            .collect();
        let pressed = std::mem::take(&mut self.odometry.pressed_mask);
        let unpressed: Vec<usize> = stood
            .iter()
            .copied()
            .filter(|&i| pressed & (1 << i) == 0)
            .collect();
        // Three feet fix a rigid motion; with fewer the pressed ones stay.
        let legs = if unpressed.len() >= 3 {
            unpressed
        } else {
            stood
        };
        let from: Vec<Vector3<f64>> = legs.iter().filter_map(|&i| before.feet[i]).collect();
        let to: Vec<Vector3<f64>> = legs.iter().filter_map(|&i| after.feet[i]).collect();
        let Some(fit) = body_motion(&from, &to, SLIP_M) else {
            return;
        };
        let odo = &mut self.odometry;
        odo.slipped_mask = legs
            .iter()
            .zip(&fit.slipped)
            .filter(|(_, s)| **s)
            .fold(0u8, |m, (&i, _)| m | (1 << i));
        odo.slips += u64::from(odo.slipped_mask.count_ones());
        let last = odo.poses.back().copied().unwrap_or(Pose {
            tick: before.tick,
            position_m: Vector2::zeros(),
            heading_rad: 0.0,
        });
        let t = fit.motion.translation;
        let pose = Pose {
            tick: after.tick,
            position_m: last.position_m + Rotation2::new(last.heading_rad) * Vector2::new(t.x, t.y),
            heading_rad: last.heading_rad + fit.motion.yaw_rad(),
        };
        if odo.poses.is_empty() {
            odo.poses.push_back(last);
        }
        odo.poses.push_back(pose);
        while odo.poses.len() > HISTORY {
            odo.poses.pop_front();
        }
        odo.estimated_heading_rad = pose.heading_rad;
        odo.target_heading_rad += planned_turn;
        odo.correction_rad = if odo.heading_hold {
            (HOLD_GAIN * (odo.target_heading_rad - odo.estimated_heading_rad))
                .clamp(-MAX_CORRECTION_RAD, MAX_CORRECTION_RAD)
        } else {
            0.0
        };
    }

    /// The heading-hold correction as a turn about the body's vertical.
    pub(super) fn heading_correction(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.odometry.correction_rad)
    }

    /// Reads for leg odometry while the swing leg is up or going forward:
    /// the stance coxas (a stance leg turns in its coxa when the body
    /// yaws), then their tibias and femurs.
    pub(super) fn odometry_reads(&self) -> Vec<u8> {
        let swing = self.swing;
        let stance = || LegId::ALL.into_iter().filter(move |&l| !swing[l.index()]);
        let mut reads: Vec<u8> = [JointKind::Coxa, JointKind::Tibia, JointKind::Femur]
            .into_iter()
            .flat_map(|kind| stance().map(move |l| joint_index(l, kind) as u8))
            .collect();
        // A servo side that reads only the head of the list (two a tick)
        // gets a different stance coxa each tick: all five within the
        // seven ticks of up and forward.
        let coxas = swing.iter().filter(|&&s| !s).count().max(1);
        reads[..coxas].rotate_left((self.steering.now_tick % coxas as u64) as usize);
        reads
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::super::*;
    use super::*;

    fn planner() -> Planner {
        Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Adaptive))
    }

    fn snapshot(tick: u64, feet: &[Vector3<f64>; NUM_LEGS], air: usize) -> Snapshot {
        Snapshot {
            tick,
            feet: std::array::from_fn(|i| (i != air).then_some(feet[i])),
        }
    }

    /// Feet seen from a body that moved forward `dx` and turned `yaw`.
    fn moved(feet: &[Vector3<f64>; NUM_LEGS], dx: f64, yaw: f64) -> [Vector3<f64>; NUM_LEGS] {
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        std::array::from_fn(|i| r.inverse() * (feet[i] - Vector3::new(dx, 0.0, 0.0)))
    }

    #[test]
    fn a_body_motion_between_snapshots_moves_the_estimate() {
        let mut p = planner();
        let feet = p.stance;
        let a = snapshot(0, &feet, 0);
        let b = snapshot(30, &moved(&feet, 0.015, 0.01), 1);
        p.odometry_update(&a, &b, 0.0);
        assert!((p.odometry.estimated_heading_rad - 0.01).abs() < 1e-9);
        let (vx, vy, wz) = p.odometry.achieved_velocity();
        let dt = 30.0 * hexapod_model::TICK_S;
        // Forward 1.5 cm in the old frame = slightly right in the new one.
        assert!((vx - 0.015 * 0.01f64.cos() / dt).abs() < 1e-9, "{vx}");
        assert!((vy + 0.015 * 0.01f64.sin() / dt).abs() < 1e-9, "{vy}");
        assert!((wz - 0.01 / dt).abs() < 1e-9);
        assert_eq!(p.odometry.slipped_mask, 0);
    }

    #[test]
    fn heading_hold_turns_back_against_an_unplanned_yaw_and_a_slip_is_left_out() {
        let mut p = planner();
        p.odometry.heading_hold = true;
        let feet = p.stance;
        let mut after = moved(&feet, 0.015, -0.004);
        // LR (index 2) slid 2 cm: marked, and the fit is not pulled off.
        after[2] += Vector3::new(0.0, 0.02, 0.0);
        p.odometry_update(&snapshot(0, &feet, 0), &snapshot(30, &after, 1), 0.0);
        assert_eq!(p.odometry.slipped_mask, 1 << 2);
        assert!((p.odometry.estimated_heading_rad + 0.004).abs() < 1e-9);
        // Half the 0.004 rad error back, within the 0.5 deg cap.
        assert!((p.odometry.correction_rad - 0.002).abs() < 1e-9);
        let turn = p.heading_correction();
        assert!((turn.angle() - 0.002).abs() < 1e-9);
        // Without heading hold nothing is corrected.
        let mut q = planner();
        q.odometry_update(&snapshot(0, &feet, 0), &snapshot(30, &after, 1), 0.0);
        assert_eq!(q.odometry.correction_rad, 0.0);
    }

    #[test]
    fn a_foot_the_gait_pressed_is_left_out_of_the_fit_while_three_others_stood() {
        let mut p = planner();
        let feet = p.stance;
        let mut after = moved(&feet, 0.015, 0.004);
        // RM (index 4) pressed: its kinematics 3 mm off along the leg,
        // under the 8 mm that would mark it slipped.
        after[4] += Vector3::new(0.0, -0.003, 0.0);
        p.odometry.pressed_mask = 1 << 4;
        p.odometry_update(&snapshot(0, &feet, 0), &snapshot(30, &after, 1), 0.0);
        assert!((p.odometry.estimated_heading_rad - 0.004).abs() < 1e-9);
        assert_eq!(p.odometry.pressed_mask, 0, "cleared for the next pair");
        // Counted in, the same 3 mm turns the estimate.
        let mut q = planner();
        q.odometry_update(&snapshot(0, &feet, 0), &snapshot(30, &after, 1), 0.0);
        assert!((q.odometry.estimated_heading_rad - 0.004).abs() > 1e-4);
    }

    #[test]
    fn a_commanded_turn_is_no_error() {
        let mut p = planner();
        p.odometry.heading_hold = true;
        let feet = p.stance;
        let after = moved(&feet, 0.0, 0.05);
        p.odometry_update(&snapshot(0, &feet, 0), &snapshot(30, &after, 1), 0.05);
        assert!(p.odometry.correction_rad.abs() < 1e-9);
    }

    #[test]
    fn the_snapshot_takes_fresh_present_angles_and_leaves_out_the_swing_leg() {
        let robot = RobotModel::default();
        let mut p = planner();
        let angles = stance_angles(&robot);
        p.angles = angles;
        p.swing = pattern::set_of(&[LegId::LF]);
        let mut state = state_with(10, &angles);
        for s in &mut state.servos {
            s.last_read_tick = 10;
        }
        // The RM coxa reads 5 units (1.5 deg) more than its goal.
        let rm_coxa = joint_index(LegId::RM, JointKind::Coxa);
        state.servos[rm_coxa].present_units += 5;
        // The goals held since tick 8: settled by tick 10.
        p.odometry_tick(&state_with(8, &angles));
        p.stage = Stage::Down {
            since_tick: 5,
            landed: [false; NUM_LEGS],
        };
        p.odometry_tick(&state);
        let snap = p.odometry.last.clone().expect("a snapshot");
        assert!(snap.feet[p.swing_leg().index()].is_none());
        let rm = snap.feet[LegId::RM.index()].unwrap();
        // Every joint of it was read: its present angles, quantised.
        let read = |j: usize| ax12::units_to_rad(state.servos[j].present_units);
        let expected = robot.leg_geometry(LegId::RM).forward(&[
            read(rm_coxa),
            read(rm_coxa + 1),
            read(rm_coxa + 2),
        ]);
        let goals = robot.leg_geometry(LegId::RM).forward(&[
            angles[rm_coxa],
            angles[rm_coxa + 1],
            angles[rm_coxa + 2],
        ]);
        assert!((expected - goals).norm() > 1e-3, "the coxa's 5 units show");
        assert!((rm - expected).norm() < 1e-9);
        // One snapshot per step.
        p.odometry_tick(&state_with(11, &angles));
        assert_eq!(p.odometry.last.as_ref().unwrap().tick, 10);
    }

    /// The paced pentapod lifts the next leg while the body shift goes on:
    /// a stance coxa read then is where the shift had got to, not where it
    /// ends. The snapshot must not take it, and a joint not read since its
    /// goal settled keeps the deflection it showed before.
    #[test]
    fn a_read_during_the_shift_is_left_out_and_the_last_settled_offset_kept() {
        let robot = RobotModel::default();
        let mut p = planner();
        let before = stance_angles(&robot);
        p.swing = pattern::set_of(&[LegId::LF]);
        let rm_coxa = joint_index(LegId::RM, JointKind::Coxa);
        // Settled in the old posture: RM coxa 3 units past its goal.
        p.angles = before;
        let mut settled = state_with(1, &before);
        settled.servos[rm_coxa].present_units += 3;
        p.odometry_tick(&state_with(0, &before));
        p.odometry_tick(&settled);
        settled.tick = 2;
        p.odometry_tick(&settled);
        // The shift turns the RM coxa 2 deg over ticks 3..=5; the reads
        // lag behind the goal in force by one tick.
        let step_rad = 2f64.to_radians() / 3.0;
        let mut goals = before;
        for k in 1..=3u32 {
            goals = before;
            goals[rm_coxa] += step_rad * f64::from(k);
            let mut lagging = before;
            lagging[rm_coxa] += step_rad * f64::from(k - 1);
            p.angles = goals;
            let mut state = state_with(2 + u64::from(k), &goals);
            state.servos[rm_coxa].present_units = ax12::rad_to_units(lagging[rm_coxa]);
            p.odometry_tick(&state);
        }
        // Down starts on the tick after the shift's last goal: no settled
        // read of the RM coxa under its new goal.
        p.stage = Stage::Down {
            since_tick: 6,
            landed: [false; NUM_LEGS],
        };
        let mut state = state_with(6, &goals);
        for s in &mut state.servos {
            s.fresh = hexapod_ipc::wire::Flag::FALSE;
        }
        p.odometry_tick(&state);
        let rm = p.odometry.last.clone().expect("a snapshot").feet[LegId::RM.index()].unwrap();
        let leg = robot.leg_geometry(LegId::RM);
        // Femur and tibia as read in the old posture: their goals, quantised.
        let quantised = |a: f64| ax12::units_to_rad(ax12::rad_to_units(a));
        let rm_angles = |coxa: f64| {
            [
                coxa,
                quantised(before[rm_coxa + 1]),
                quantised(before[rm_coxa + 2]),
            ]
        };
        // The shift's last goal in force plus the 3 units it showed before.
        let offset = 3.0 * ax12::RAD_PER_UNIT;
        let expected = leg.forward(&rm_angles(quantised(p.angles[rm_coxa]) + offset));
        assert!((rm - expected).norm() < 1e-9, "{rm} vs {expected}");
        // Neither the stale mid-shift read nor the bare goal.
        let mid_shift = leg.forward(&rm_angles(before[rm_coxa] + 2.0 * step_rad));
        let goal = leg.forward(&rm_angles(p.angles[rm_coxa]));
        assert!((rm - mid_shift).norm() > 1e-3);
        assert!((rm - goal).norm() > 5e-4);
    }
}

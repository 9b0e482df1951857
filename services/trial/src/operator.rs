//! The trial's operator: a person watching the robot on a course with
//! waypoints. It may use the true pose (a person sees where the robot is);
//! it steers only as a person with a teleop would, with `WalkCommand`s.
//! The controller never sees the scenario or the truth.
//!
//! Steering: head along the course's current segment (from the last
//! waypoint passed to the next), move straight at the next waypoint (the
//! robot walks sideways as well as forward), and turn on the spot first
//! while the heading is far off. After the last waypoint the aim is a point
//! beyond the goal line, on the course's final line.
//!
//! Beside a lockstep simulator, whose truth carries the servo side's tick
//! numbers, each command is stamped for the tick after the truth it answers
//! and promises the next (`WalkCommand::at_tick`, `next_at_tick`): the gait
//! waits for it there, so the trial does not depend on how busy the
//! machine is. Through the bus the servo side counts its own ticks, and the
//! commands go unstamped, taken as they arrive.

use hexapod_ipc::messages::{SimTruth, WalkCommand};
use hexapod_model::kinematics::wrap_angle;
use hexapod_model::scenario::Scenario;
use nalgebra::{Quaternion, UnitQuaternion, Vector2};

/// Ticks between commands (0.5 s, a person's pace).
const COMMAND_EVERY_TICKS: u64 = 15;
/// The operator moves on to the next waypoint this close to it: well
/// inside the judge's tolerance.
const REACHED_M: f64 = 0.04;
/// Faster than the gait's pace: it walks as fast as its reach allows.
const SPEED_M_S: f64 = 0.03;
/// Turn rate per radian of heading error, and its largest value.
const TURN_GAIN_PER_S: f64 = 1.0;
const MAX_TURN_RAD_S: f64 = 0.2;
/// Heading error beyond which the robot turns on the spot.
const TURN_ON_THE_SPOT_RAD: f64 = 0.35;
/// The last aim lies this far beyond the goal line.
const BEYOND_GOAL_M: f64 = 0.3;

pub struct Operator {
    /// Course points: the start, the waypoints, a point beyond the goal.
    points: Vec<Vector2<f64>>,
    /// Index into `points` of the point aimed at.
    next: usize,
    seq: u64,
    last_sent_tick: Option<u64>,
    /// Stamp the commands with the truth's ticks (lockstep, direct).
    stamped: bool,
}

impl Operator {
    /// An operator for a course with waypoints; `None` for a course
    /// without (the robot walks straight ahead on its own). `stamped`: the
    /// truth's ticks are the servo side's (a lockstep simulator).
    pub fn for_course(scenario: &Scenario, stamped: bool) -> Option<Self> {
        if scenario.waypoints.is_empty() {
            return None;
        }
        let mut points = vec![Vector2::new(scenario.start.x_m, scenario.start.y_m)];
        points.extend(
            scenario
                .waypoints
                .iter()
                .map(|w| Vector2::new(w.x_m, w.y_m)),
        );
        let last = *points.last().expect("a waypoint");
        points.push(match scenario.goal_y_m {
            Some(goal_y) => Vector2::new(scenario.goal_x_m, goal_y + BEYOND_GOAL_M),
            None => Vector2::new(scenario.goal_x_m + BEYOND_GOAL_M, last.y),
        });
        Some(Self {
            points,
            next: 1,
            seq: 0,
            last_sent_tick: None,
            stamped,
        })
    }

    /// The command to send after this tick's truth, if one is due.
    pub fn steer(&mut self, truth: &SimTruth) -> Option<WalkCommand> {
        let position = Vector2::new(truth.body_position_m[0], truth.body_position_m[1]);
        while self.next + 1 < self.points.len()
            && (self.points[self.next] - position).norm() <= REACHED_M
        {
            self.next += 1;
        }
        if self
            .last_sent_tick
            .is_some_and(|t| truth.tick < t + COMMAND_EVERY_TICKS && truth.tick >= t)
        {
            return None;
        }
        self.last_sent_tick = Some(truth.tick);
        let [x, y, z, w] = truth.body_orientation_xyzw;
        let yaw = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z))
            .euler_angles()
            .2;
        let (vx, vy, yaw_rate) = self.velocity(position, yaw);
        self.seq += 1;
        let command = WalkCommand::walk(self.seq, vx as f32, vy as f32, yaw_rate as f32).ok()?;
        Some(if self.stamped {
            // The gait takes it at the next tick, and waits for the next one
            // at the tick after the next truth it will answer.
            command.stamped(truth.tick + 1, truth.tick + COMMAND_EVERY_TICKS + 1)
        } else {
            command
        })
    }

    /// Body-frame velocity towards the point aimed at, and the turn rate
    /// towards the segment's heading.
    fn velocity(&self, position: Vector2<f64>, yaw_rad: f64) -> (f64, f64, f64) {
        let aim = self.points[self.next];
        let segment = aim - self.points[self.next - 1];
        let heading = segment.y.atan2(segment.x);
        let error = wrap_angle(heading - yaw_rad);
        let yaw_rate = (TURN_GAIN_PER_S * error).clamp(-MAX_TURN_RAD_S, MAX_TURN_RAD_S);
        if error.abs() > TURN_ON_THE_SPOT_RAD {
            return (0.0, 0.0, yaw_rate);
        }
        let to_aim = aim - position;
        let distance = to_aim.norm();
        if distance < 1e-6 {
            return (0.0, 0.0, yaw_rate);
        }
        let body = nalgebra::Rotation2::new(-yaw_rad) * (to_aim / distance * SPEED_M_S);
        (body.x, body.y, yaw_rate)
    }

    /// Points passed so far, for the log.
    pub fn aiming_at(&self) -> usize {
        self.next
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_ipc::messages::NEVER;

    fn course() -> Scenario {
        Scenario::resolve("turn").unwrap()
    }

    #[test]
    fn no_operator_on_a_course_without_waypoints() {
        assert!(Operator::for_course(&Scenario::resolve("flat").unwrap(), true).is_none());
    }

    #[test]
    fn walks_at_the_first_waypoint_then_turns_on_the_spot_towards_the_second() {
        let mut op = Operator::for_course(&course(), false).unwrap();
        // At the start, heading +x: straight ahead, no turn.
        let (vx, vy, w) = op.velocity(Vector2::new(0.0, 0.0), 0.0);
        assert!((vx - SPEED_M_S).abs() < 1e-12 && vy.abs() < 1e-12 && w.abs() < 1e-12);
        // A little to the left of the line: aims back right, turns right.
        let (_, vy, w) = op.velocity(Vector2::new(0.1, 0.05), 0.1);
        assert!(vy < 0.0 && w < 0.0);
        // At the first waypoint the aim moves on; the segment turns to +y
        // and the robot, heading +x, turns left on the spot.
        let p = op.points[1];
        let mut truth = hexapod_ipc::messages::SimTruth {
            body_position_m: [p.x, p.y, 0.1],
            ..hexapod_ipc::messages::SimTruth::at_rest(0)
        };
        let c = op.steer(&truth).expect("a first command at once");
        assert_eq!(op.aiming_at(), 2);
        assert_eq!((c.vx_m_s, c.vy_m_s), (0.0, 0.0));
        assert!((f64::from(c.yaw_rate_rad_s) - MAX_TURN_RAD_S).abs() < 1e-6);
        // The next command comes half a second later, with a new seq.
        truth.tick = 5;
        assert!(op.steer(&truth).is_none());
        truth.tick = COMMAND_EVERY_TICKS;
        let next = op.steer(&truth).unwrap();
        assert_eq!(next.seq, c.seq + 1);
        // Through the bus: unstamped.
        assert_eq!((next.at_tick, next.next_at_tick), (NEVER, NEVER));
    }

    #[test]
    fn beside_a_lockstep_simulator_each_command_is_stamped_and_promises_the_next() {
        let mut op = Operator::for_course(&course(), true).unwrap();
        let mut truth = hexapod_ipc::messages::SimTruth::at_rest(0);
        let first = op.steer(&truth).unwrap();
        assert_eq!((first.at_tick, first.next_at_tick), (1, 16));
        truth.tick = 15;
        let second = op.steer(&truth).unwrap();
        // Its stamp is the tick the first one promised.
        assert_eq!((second.at_tick, second.next_at_tick), (16, 31));
        assert!(second.checked().is_ok());
    }
}

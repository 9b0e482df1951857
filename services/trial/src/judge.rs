//! Judging a trial from ground truth only.

use hexapod_ipc::messages::{JointCommand, ServoState, SimTruth};
use hexapod_model::TICK_S;
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_JOINTS, NUM_LEGS, joint_index};
use hexapod_model::robot::RobotModel;
use hexapod_model::scenario::{Scenario, Waypoint};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;

/// Body z axis further than this from vertical: tipped over.
const TIP_DEG: f64 = 45.0;
/// Most time the body may touch the terrain in a successful trial.
const MAX_BODY_CONTACT_S: f64 = 2.0;
/// Support and torque are judged once the robot has stood up and calibrated.
const SETTLE_S: f64 = 2.0;
/// Stuck: the body centre has not moved this far from where it last made
/// progress, in any direction (a course with turns heads along y too) ...
pub const STUCK_ADVANCE_M: f64 = 0.05;
/// ... for this long (the adaptive gait walks about 1.1 cm/s: 66 cm).
pub const STUCK_AFTER_S: f64 = 60.0;
/// A waypoint counts as passed when the body centre comes this close.
pub const WAYPOINT_TOLERANCE_M: f64 = 0.1;
/// The path grows in moves of at least this much.
const PATH_RESOLUTION_M: f64 = 0.01;

#[derive(Debug, Clone, Serialize)]
pub struct TrialReport {
    pub scenario: String,
    pub gait: String,
    pub success: bool,
    pub reason: String,
    pub distance_m: f64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub realtime_factor: f64,
    pub speed_m_per_s: f64,
    pub max_tilt_deg: f64,
    pub body_contact_s: f64,
    pub min_support_legs: u32,
    /// Ticks after the settling time by the number of feet down in them
    /// (index 0-6): how long the robot stood on how many feet, where
    /// `min_support_legs` gives only the worst moment.
    pub ticks_by_feet_down: [u32; 7],
    pub peak_femur_torque_frac: f64,
    /// Largest change of any joint goal between consecutive commands.
    pub max_goal_jump_rad: f64,
    /// Largest change at the first command of a restarted gait planner.
    pub max_resume_jump_rad: f64,
    /// Restarts of any process during the trial, counted by its
    /// supervisor: after `--kill`, a crash, or a kill from outside.
    pub restarts: u32,
    /// Ticks whose ground truth never reached the judge (a failure in
    /// lockstep, where every tick must be judged).
    pub missed_ticks: u64,
    /// Touchdowns (see `landing`) and their femur torque, fractions of stall.
    pub landings: u32,
    pub landing_p95_femur_torque_frac: f64,
    pub landing_max_femur_torque_frac: f64,
    #[serde(skip)]
    pub landing_torques_frac: Vec<f64>,
    /// The body tipped past 45 deg.
    pub fell: bool,
    /// At some point STUCK_AFTER_S went by without STUCK_ADVANCE_M of progress.
    pub stuck: bool,
    /// Overload bits coming on in the servos' status (Alarm Shutdown).
    pub overload_shutdowns: u32,
    /// Length of the body centre's path over the ground.
    pub path_m: f64,
    /// How far the heading ended from the course's final direction (the
    /// start heading on a straight course), per metre of path.
    pub yaw_drift_deg_per_m: f64,
    /// Signed distance of the body centre from the course's final line
    /// where it crossed the goal line (left positive), or at the end.
    pub lateral_error_m: f64,
    /// Waypoints passed within the tolerance, in order: "k/n".
    pub waypoints_passed: String,
    /// How far the feet slid on the terrain, all six added up (after the
    /// settling time), per metre of path: what leg odometry, which takes
    /// every standing foot for fixed, cannot see.
    pub foot_slip_mm_per_m: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub success: bool,
    pub reason: String,
}

pub struct Judge {
    goal_x_m: f64,
    goal_y_m: Option<f64>,
    waypoints: Vec<Waypoint>,
    /// Waypoints passed so far (in order).
    passed: usize,
    start: Option<(f64, f64, f64)>,
    y_m: f64,
    yaw_rad: f64,
    path_m: f64,
    /// Where the path was last extended.
    path_point: Option<(f64, f64)>,
    /// Lateral error where the goal line was crossed.
    crossed_lateral_m: Option<f64>,
    time_limit_s: f64,
    stall_torque_nm: f64,
    start_x_m: Option<f64>,
    x_m: f64,
    time_s: f64,
    max_tilt_deg: f64,
    body_contact_ticks: u64,
    min_support_legs: u32,
    ticks_by_feet_down: [u32; 7],
    peak_femur_torque_nm: f64,
    foot_slip_m: f64,
    last_tick: Option<u64>,
    /// Simulated time of earlier simulator runs (restarts).
    time_offset_s: f64,
    /// The simulator was restarted: its next world starts at tick 0.
    new_run_expected: bool,
    /// Lockstep: no tick may go unjudged.
    lockstep: bool,
    /// Ticks never seen: (simulator run, first, last) of each gap.
    gaps: Vec<(u32, u64, u64)>,
    missed_ticks: u64,
    run: u32,
    landings: crate::landing::Landings,
    /// When and where (x, y) the body last made STUCK_ADVANCE_M of progress.
    progress_mark: Option<(f64, f64, f64)>,
    stuck: bool,
    /// End the trial as a failure once stuck (benchmarks), rather than
    /// waiting for the time limit.
    end_when_stuck: bool,
    /// The verdict was reached: later ticks are not judged. (The simulator
    /// may run a tick or two past it before the trial stops it, and how
    /// many depends on how busy the machine is: judged, they made a busy
    /// run's report differ from a quiet one's.)
    decided: bool,
}

/// Gaps listed by number in the failure reason; the rest are counted.
const GAPS_LISTED: usize = 5;

impl Judge {
    /// A judge of `scenario`; `lockstep`: the simulator waits for the
    /// controllers, so every tick's truth must arrive.
    pub fn new(scenario: &Scenario, time_limit_s: f64, lockstep: bool) -> Self {
        let stall_torque_nm = RobotModel::default().servo.stall_torque_nm;
        Self {
            goal_x_m: scenario.goal_x_m,
            goal_y_m: scenario.goal_y_m,
            waypoints: scenario.waypoints.clone(),
            passed: 0,
            start: None,
            y_m: scenario.start.y_m,
            yaw_rad: scenario.start.yaw_deg.to_radians(),
            path_m: 0.0,
            path_point: None,
            crossed_lateral_m: None,
            time_limit_s,
            stall_torque_nm,
            start_x_m: None,
            x_m: scenario.start.x_m,
            time_s: 0.0,
            max_tilt_deg: 0.0,
            body_contact_ticks: 0,
            min_support_legs: 6,
            ticks_by_feet_down: [0; 7],
            peak_femur_torque_nm: 0.0,
            foot_slip_m: 0.0,
            last_tick: None,
            time_offset_s: 0.0,
            new_run_expected: false,
            lockstep,
            gaps: Vec::new(),
            missed_ticks: 0,
            run: 0,
            landings: crate::landing::Landings::new(stall_torque_nm),
            progress_mark: None,
            stuck: false,
            end_when_stuck: false,
            decided: false,
        }
    }

    /// A stuck robot fails the trial at once (see STUCK_AFTER_S).
    pub fn end_when_stuck(mut self, end: bool) -> Self {
        self.end_when_stuck = end;
        self
    }

    /// The simulator was restarted: the next tick not later than the last
    /// one judged begins its new world (ticks numbered from 0 again).
    /// Samples of the old simulator still queued are later ticks of the
    /// old world and are judged as such.
    pub fn truth_source_restarted(&mut self) {
        self.new_run_expected = true;
    }

    /// Takes one tick of truth; true if it was a new tick. The truth's tick
    /// is its sequence number: a tick skipped is recorded as a gap.
    pub fn observe(&mut self, truth: &SimTruth) -> bool {
        if self.decided {
            return false;
        }
        if self.new_run_expected && self.last_tick.is_some_and(|t| truth.tick <= t) {
            // A restarted simulator: a new world from its first tick on.
            // Its clock starts again; the trial's does not.
            self.time_offset_s = self.time_s;
            self.last_tick = None;
            self.new_run_expected = false;
            self.run += 1;
        }
        let expected = self.last_tick.map_or(0, |t| t + 1);
        if truth.tick < expected {
            return false;
        }
        if truth.tick > expected {
            self.gaps.push((self.run, expected, truth.tick - 1));
            self.missed_ticks += truth.tick - expected;
        }
        self.last_tick = Some(truth.tick);
        self.start_x_m.get_or_insert(truth.body_position_m[0]);
        let [px, py, _] = truth.body_position_m;
        // The path counts centimetre moves: the body's sway within a step
        // (millimetres each tick, back and forth) is no travel.
        match self.path_point {
            Some((x0, y0)) => {
                let moved = (px - x0).hypot(py - y0);
                if moved >= PATH_RESOLUTION_M {
                    self.path_m += moved;
                    self.path_point = Some((px, py));
                }
            }
            None => self.path_point = Some((px, py)),
        }
        self.x_m = px;
        self.y_m = py;
        self.time_s = self.time_offset_s + truth.time_s;
        let [x, y, z, w] = truth.body_orientation_xyzw;
        let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        self.yaw_rad = q.euler_angles().2;
        self.start.get_or_insert((px, py, self.yaw_rad));
        if let Some(w) = self.waypoints.get(self.passed)
            && (px - w.x_m).hypot(py - w.y_m) <= WAYPOINT_TOLERANCE_M
        {
            self.passed += 1;
        }
        if self.crossed_lateral_m.is_none() && self.goal_crossed() {
            self.crossed_lateral_m = Some(self.lateral_m());
        }
        let tilt = (q * Vector3::z()).z.clamp(-1.0, 1.0).acos().to_degrees();
        self.max_tilt_deg = self.max_tilt_deg.max(tilt);
        if truth.body_contact.get() {
            self.body_contact_ticks += 1;
        }
        if truth.time_s >= SETTLE_S {
            // (Per simulator run: a restarted robot stands up again.)
            // The fewest feet down in any physics step of the tick, not
            // only at its end: a foot that lets go inside a tick counts.
            let support = u32::from(truth.fewest_feet_down).min(NUM_LEGS as u32);
            self.min_support_legs = self.min_support_legs.min(support);
            self.ticks_by_feet_down[support as usize] += 1;
            for leg in LegId::ALL {
                let torque =
                    f64::from(truth.servo_torque_nm[joint_index(leg, JointKind::Femur)]).abs();
                self.peak_femur_torque_nm = self.peak_femur_torque_nm.max(torque);
            }
            self.foot_slip_m += truth.foot_slip_m.iter().map(|&s| f64::from(s)).sum::<f64>();
            self.landings.observe(truth);
            let (mark_t, mark_x, mark_y) =
                *self
                    .progress_mark
                    .get_or_insert((self.time_s, self.x_m, self.y_m));
            if (self.x_m - mark_x).hypot(self.y_m - mark_y) >= STUCK_ADVANCE_M {
                self.progress_mark = Some((self.time_s, self.x_m, self.y_m));
            } else if self.time_s - mark_t >= STUCK_AFTER_S {
                self.stuck = true;
            }
        }
        self.decided = self.outcome().is_some();
        true
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    fn body_contact_s(&self) -> f64 {
        self.body_contact_ticks as f64 * TICK_S
    }

    /// The verdict, once there is one.
    pub fn outcome(&self) -> Option<Outcome> {
        let fail = |reason: String| {
            Some(Outcome {
                success: false,
                reason,
            })
        };
        if self.lockstep && self.missed_ticks > 0 {
            return fail(self.missed_reason());
        }
        if self.max_tilt_deg > TIP_DEG {
            return fail(format!("tipped over ({:.0} deg)", self.max_tilt_deg));
        }
        if self.body_contact_s() > MAX_BODY_CONTACT_S {
            return fail(format!(
                "body on the terrain for more than {MAX_BODY_CONTACT_S} s, at x = {:.2} m",
                self.x_m
            ));
        }
        if self.goal_crossed() {
            if self.passed < self.waypoints.len() {
                return fail(format!(
                    "goal line crossed, but waypoint {} of {} at ({:.2}, {:.2}) m was not passed within {WAYPOINT_TOLERANCE_M} m",
                    self.passed + 1,
                    self.waypoints.len(),
                    self.waypoints[self.passed].x_m,
                    self.waypoints[self.passed].y_m
                ));
            }
            return Some(Outcome {
                success: true,
                reason: "goal line crossed".into(),
            });
        }
        if self.stuck && self.end_when_stuck {
            return fail(format!(
                "stuck: less than {:.0} cm in {STUCK_AFTER_S:.0} s, at ({:.2}, {:.2}) m",
                STUCK_ADVANCE_M * 100.0,
                self.x_m,
                self.y_m
            ));
        }
        if self.time_s >= self.time_limit_s {
            return fail(match self.goal_y_m {
                Some(goal_y) => format!(
                    "time limit: stuck at ({:.2}, {:.2}) m, goal line y = {goal_y:.2} m, {} waypoints passed",
                    self.x_m,
                    self.y_m,
                    self.waypoints_passed()
                ),
                None => format!(
                    "time limit: stuck at x = {:.2} m of {:.2} m",
                    self.x_m, self.goal_x_m
                ),
            });
        }
        None
    }

    /// The body centre is past the goal line.
    fn goal_crossed(&self) -> bool {
        match self.goal_y_m {
            Some(goal_y) => self.y_m >= goal_y,
            None => self.x_m >= self.goal_x_m,
        }
    }

    /// The course's final direction: +y on a course ending at a y line,
    /// else the start heading.
    fn final_heading_rad(&self) -> f64 {
        match self.goal_y_m {
            Some(_) => std::f64::consts::FRAC_PI_2,
            None => self.start.map_or(0.0, |s| s.2),
        }
    }

    /// Signed distance from the course's final line (left of it positive):
    /// x = goal_x_m on a course ending at a y line, else the line through
    /// the last waypoint (or the start) along +x.
    fn lateral_m(&self) -> f64 {
        match self.goal_y_m {
            Some(_) => self.goal_x_m - self.x_m,
            None => {
                let y_ref = self
                    .waypoints
                    .last()
                    .map(|w| w.y_m)
                    .or(self.start.map(|s| s.1))
                    .unwrap_or(0.0);
                self.y_m - y_ref
            }
        }
    }

    fn waypoints_passed(&self) -> String {
        format!("{}/{}", self.passed, self.waypoints.len())
    }

    fn yaw_drift_deg_per_m(&self) -> f64 {
        if self.path_m <= 0.0 {
            return 0.0;
        }
        let error = hexapod_model::kinematics::wrap_angle(self.yaw_rad - self.final_heading_rad());
        error.abs().to_degrees() / self.path_m
    }

    fn missed_reason(&self) -> String {
        let mut listed: Vec<String> = self
            .gaps
            .iter()
            .take(GAPS_LISTED)
            .map(|&(run, first, last)| {
                let ticks = if first == last {
                    format!("{first}")
                } else {
                    format!("{first}-{last}")
                };
                if run == 0 {
                    ticks
                } else {
                    format!("{ticks} (simulator run {})", run + 1)
                }
            })
            .collect();
        if self.gaps.len() > GAPS_LISTED {
            listed.push(format!("and {} more gaps", self.gaps.len() - GAPS_LISTED));
        }
        format!(
            "the truth of {} ticks never reached the judge (ticks {}): in lockstep every tick must be judged",
            self.missed_ticks,
            listed.join(", ")
        )
    }

    pub fn stalled(&self) -> Outcome {
        self.failed("the simulation stopped advancing")
    }

    pub fn failed(&self, why: &str) -> Outcome {
        Outcome {
            success: false,
            reason: format!("{why} (at {:.1} s simulated)", self.time_s),
        }
    }

    pub fn report(
        &self,
        scenario: &str,
        gait: &str,
        outcome: Outcome,
        wall_time_s: f64,
    ) -> TrialReport {
        let distance = match (self.goal_y_m, self.start) {
            (Some(_), Some(start)) => self.y_m - start.1,
            (Some(_), None) => 0.0,
            (None, _) => self.x_m - self.start_x_m.unwrap_or(self.x_m),
        };
        let landing_torques = self.landings.torques_frac();
        TrialReport {
            scenario: scenario.to_string(),
            gait: gait.to_string(),
            success: outcome.success,
            reason: outcome.reason,
            distance_m: distance,
            sim_time_s: self.time_s,
            wall_time_s,
            realtime_factor: if wall_time_s > 0.0 {
                self.time_s / wall_time_s
            } else {
                0.0
            },
            speed_m_per_s: if self.time_s > 0.0 {
                distance / self.time_s
            } else {
                0.0
            },
            max_tilt_deg: self.max_tilt_deg,
            body_contact_s: self.body_contact_s(),
            min_support_legs: self.min_support_legs,
            ticks_by_feet_down: self.ticks_by_feet_down,
            peak_femur_torque_frac: self.peak_femur_torque_nm / self.stall_torque_nm,
            max_goal_jump_rad: 0.0,
            max_resume_jump_rad: 0.0,
            restarts: 0,
            missed_ticks: self.missed_ticks,
            landings: landing_torques.len() as u32,
            landing_p95_femur_torque_frac: crate::landing::quantile(&landing_torques, 0.95)
                .unwrap_or(0.0),
            landing_max_femur_torque_frac: crate::landing::quantile(&landing_torques, 1.0)
                .unwrap_or(0.0),
            landing_torques_frac: landing_torques,
            fell: self.max_tilt_deg > TIP_DEG,
            stuck: self.stuck,
            overload_shutdowns: 0,
            path_m: self.path_m,
            yaw_drift_deg_per_m: self.yaw_drift_deg_per_m(),
            lateral_error_m: self.crossed_lateral_m.unwrap_or_else(|| self.lateral_m()),
            waypoints_passed: self.waypoints_passed(),
            foot_slip_mm_per_m: if self.path_m > 0.0 {
                self.foot_slip_m * 1e3 / self.path_m
            } else {
                0.0
            },
        }
    }
}

/// Alarm Shutdowns from the servos' own status: an overload bit coming on
/// in a servo's reading (it stays set until torque is re-enabled).
#[derive(Debug, Default)]
pub struct Shutdowns {
    was_overloaded: [bool; NUM_JOINTS],
    pub count: u32,
}

impl Shutdowns {
    pub fn observe(&mut self, state: &hexapod_ipc::messages::ServoState) {
        for (was, servo) in self.was_overloaded.iter_mut().zip(&state.servos) {
            let now =
                servo.status_error_bits & hexapod_dynamixel::protocol::StatusError::OVERLOAD != 0;
            if now && !*was {
                self.count += 1;
            }
            *was = now;
        }
    }
}

/// Goal continuity: how far any joint's goal moves from one command to the
/// next, and how far the first command of a gait planner that replaced
/// another (told apart by the sender's pid) is from the goals in force in
/// the state it answers: what the servos would feel at the take-over. (Not
/// from the dead planner's last command: with the bus's pipeline delay that
/// one was never applied, and the goals in force are a tick behind it.)
#[derive(Debug, Default)]
pub struct GoalJumps {
    previous: Option<([f32; NUM_JOINTS], u32)>,
    /// Goals in force of the last states seen, by tick (rad).
    in_force: std::collections::VecDeque<(u64, [f64; NUM_JOINTS])>,
    /// A take-over command whose state has not been seen yet.
    pending_resume: Option<JointCommand>,
    pub max_jump_rad: f64,
    pub max_resume_jump_rad: f64,
}

/// States kept for matching take-over commands: the trial drains states and
/// commands in turn, a few ticks apart at most.
const STATES_KEPT: usize = 16;

impl GoalJumps {
    pub fn observe(&mut self, command: &JointCommand) {
        if let Some((previous, pid)) = self.previous {
            let jump = previous
                .iter()
                .zip(command.goal_rad)
                .map(|(a, b)| f64::from((b - a).abs()))
                .fold(0.0, f64::max);
            self.max_jump_rad = self.max_jump_rad.max(jump);
            if pid != command.sender_pid {
                self.pending_resume = Some(*command);
                self.judge_resume();
            }
        }
        self.previous = Some((command.goal_rad, command.sender_pid));
    }

    /// A servo state: its goals in force.
    pub fn observe_state(&mut self, state: &ServoState) {
        if self.in_force.len() == STATES_KEPT {
            self.in_force.pop_front();
        }
        self.in_force
            .push_back((state.tick, state.goals_in_force_rad()));
        self.judge_resume();
    }

    fn judge_resume(&mut self) {
        let Some(command) = self.pending_resume else {
            return;
        };
        let Some((_, goals)) = self.in_force.iter().find(|(t, _)| *t == command.tick) else {
            return;
        };
        let jump = goals
            .iter()
            .zip(command.goal_rad)
            .map(|(a, b)| (f64::from(b) - a).abs())
            .fold(0.0, f64::max);
        self.max_resume_jump_rad = self.max_resume_jump_rad.max(jump);
        self.pending_resume = None;
    }
}

/// Ground truth of every tick as CSV: time, body pose (roll/pitch/yaw in
/// degrees), foot contacts and normal forces, femur torques, how far each
/// foot slid in the tick and where it is (x, y), and the fewest feet down
/// in any physics step of the tick; last, the servo side's newest tick
/// when the judge took it (`servo_tick`, empty before the first).
///
/// Why the last column: through the bus the bus master counts its own
/// ticks, which start later than the simulator's (60 ticks apart in a
/// stairs trial), and the gait's and contact detector's logs use the bus
/// master's. Joined on `tick`, a log line lands a couple of seconds off
/// its truth; joined on `servo_tick`, within a tick. In lockstep the two
/// agree to a tick.
pub struct TruthCsv {
    out: std::io::BufWriter<std::fs::File>,
}

impl TruthCsv {
    pub fn create(path: &std::path::Path) -> Result<Self, String> {
        use std::io::Write;
        let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut out = std::io::BufWriter::new(file);
        let mut header =
            String::from("tick,time_s,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg,body_contact");
        for leg in LegId::ALL {
            header.push_str(&format!(
                ",{leg}_contact,{leg}_force_n,{leg}_femur_torque_nm,{leg}_slip_mm,{leg}_x_m,{leg}_y_m"
            ));
        }
        header.push_str(",fewest_feet_down,servo_tick");
        writeln!(out, "{header}").map_err(|e| e.to_string())?;
        Ok(Self { out })
    }

    pub fn write(&mut self, t: &SimTruth, servo_tick: Option<u64>) -> Result<(), String> {
        use std::io::Write;
        let [x, y, z, w] = t.body_orientation_xyzw;
        let (roll, pitch, yaw) =
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).euler_angles();
        let [px, py, pz] = t.body_position_m;
        let mut line = format!(
            "{},{:.3},{px:.4},{py:.4},{pz:.4},{:.2},{:.2},{:.2},{}",
            t.tick,
            t.time_s,
            roll.to_degrees(),
            pitch.to_degrees(),
            yaw.to_degrees(),
            u8::from(t.body_contact.get())
        );
        for leg in LegId::ALL {
            let f = t.foot_force_n[leg.index()];
            let force = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
            let torque = t.servo_torque_nm[joint_index(leg, JointKind::Femur)];
            let [fx, fy, _] = t.foot_position_m[leg.index()];
            line.push_str(&format!(
                ",{},{force:.2},{torque:.3},{:.2},{fx:.4},{fy:.4}",
                u8::from(t.foot_contact[leg.index()].get()),
                t.foot_slip_m[leg.index()] * 1e3
            ));
        }
        line.push_str(&format!(",{}", t.fewest_feet_down));
        line.push(',');
        if let Some(servo_tick) = servo_tick {
            line.push_str(&servo_tick.to_string());
        }
        writeln!(self.out, "{line}").map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_model::ax12;

    fn truth(tick: u64) -> SimTruth {
        SimTruth::at_rest(tick)
    }

    fn at(tick: u64, x: f64, y: f64, yaw_deg: f64) -> SimTruth {
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians());
        SimTruth {
            body_position_m: [x, y, 0.1],
            body_orientation_xyzw: [q.i, q.j, q.k, q.w],
            ..truth(tick)
        }
    }

    /// A servo state of `tick` whose every goal is `goal_units`.
    fn state(tick: u64, goal_units: u16) -> ServoState {
        let reading =
            hexapod_ipc::messages::ServoReading::read_at(tick, goal_units, goal_units, 0, 120, 30);
        ServoState {
            tick,
            time_s: tick as f64 * TICK_S,
            command_tick: tick.saturating_sub(2),
            source: hexapod_ipc::messages::ServoSource::Simulator.into(),
            clock: hexapod_ipc::messages::ServoClock::Lockstep.into(),
            reads_this_tick: 2,
            servos: [reading; NUM_JOINTS],
        }
    }

    fn command(tick: u64, goal_units: u16, sender_pid: u32) -> JointCommand {
        let goal = ax12::units_to_rad(goal_units) as f32;
        JointCommand {
            sender_pid,
            ..JointCommand::new(tick, [goal; NUM_JOINTS], &[])
        }
    }

    #[test]
    fn a_take_over_is_judged_against_the_goals_in_force() {
        // Planner 1 moves 20 units a tick; with the pipeline delay state 11
        // shows the goals of its answer to 9. Planner 2 answers 11 holding
        // them: no jump at the take-over, though 20 units (its step a tick)
        // back from planner 1's last command.
        let mut jumps = GoalJumps::default();
        for tick in 8..=10u64 {
            jumps.observe_state(&state(tick, 300 + 20 * (tick as u16 - 2)));
            jumps.observe(&command(tick, 300 + 20 * tick as u16, 1));
        }
        // The take-over command arrives before its state is drained.
        jumps.observe(&command(11, 480, 2));
        assert_eq!(jumps.max_resume_jump_rad, 0.0);
        jumps.observe_state(&state(11, 480));
        assert!(
            jumps.max_resume_jump_rad < 1e-6,
            "{}",
            jumps.max_resume_jump_rad
        );
        // Planner 3 takes over with a jump of 10 units from the goals in force.
        jumps.observe_state(&state(12, 480));
        jumps.observe(&command(12, 490, 3));
        let ten_units = ax12::units_to_rad(490) - ax12::units_to_rad(480);
        assert!((jumps.max_resume_jump_rad - ten_units).abs() < 1e-6);
    }

    #[test]
    fn yaw_drift_and_lateral_error_at_the_goal_line_from_the_truth() {
        let mut j = judge(true);
        // 1 m straight ahead while the heading drifts to 0.5 deg, ending
        // 2 cm to the right; after the goal line it goes on drifting, which
        // is not judged (the trial has ended there).
        for tick in 0..=100 {
            let s = tick as f64 / 100.0;
            j.observe(&at(tick, s, -0.02 * s, 0.5 * s));
        }
        assert!(j.outcome().unwrap().success);
        assert!(!j.observe(&at(101, 1.01, -0.05, 0.5)));
        let r = j.report("flat", "adaptive", j.outcome().unwrap(), 1.0);
        assert!(
            (r.lateral_error_m + 0.02).abs() < 1e-9,
            "{}",
            r.lateral_error_m
        );
        assert!((r.distance_m - 1.0).abs() < 1e-9, "{}", r.distance_m);
        // Path: 1.0002 m to the line in 1 cm moves.
        let path = (1.0f64 + 0.02 * 0.02).sqrt();
        assert!((r.path_m - path).abs() < 1e-6, "{}", r.path_m);
        assert!((r.yaw_drift_deg_per_m - 0.5 / path).abs() < 1e-6);
        assert_eq!(r.waypoints_passed, "0/0");
    }

    #[test]
    fn foot_slip_counts_after_the_settling_time_per_metre_of_path() {
        let mut j = judge(true);
        // 1 m in 100 ticks of 33 ms; from tick 61 (2.01 s, past the 2 s of
        // settling) on, LF slides 1 mm every tick and RR 0.5 mm: 40 ticks
        // of 1.5 mm = 60 mm over 1 m.
        for tick in 0..=100 {
            let mut t = at(tick, tick as f64 / 100.0, 0.0, 0.0);
            t.foot_slip_m[LegId::LF.index()] = 0.001;
            t.foot_slip_m[LegId::RR.index()] = 0.0005;
            if t.time_s < SETTLE_S {
                assert!(t.tick <= 60);
            }
            j.observe(&t);
        }
        let r = j.report("flat", "adaptive", j.outcome().unwrap(), 1.0);
        assert!((r.path_m - 1.0).abs() < 1e-9, "{}", r.path_m);
        assert!(
            (r.foot_slip_mm_per_m - 40.0 * 1.5).abs() < 1e-3,
            "{}",
            r.foot_slip_mm_per_m
        );
    }

    #[test]
    fn ticks_are_counted_by_feet_down_after_the_settling_time() {
        let mut j = judge(true);
        // Ticks 61-100 (40 past the settling): six feet down at each tick's
        // end, but one foot let go inside every fourth tick and two inside
        // every tenth: the fewest feet in the tick count.
        for tick in 0..=100u64 {
            let mut t = at(tick, tick as f64 / 100.0, 0.0, 0.0);
            for c in t.foot_contact.iter_mut() {
                *c = true.into();
            }
            if tick % 4 == 0 {
                t.fewest_feet_down = 5;
            }
            if tick % 10 == 0 {
                t.fewest_feet_down = 4;
            }
            j.observe(&t);
        }
        let r = j.report("flat", "adaptive", j.outcome().unwrap(), 1.0);
        // Of 61..=100: multiples of 10: 70, 80, 90, 100 (4 feet); of 4 but
        // not 10: 64, 68, 72, 76, 84, 88, 92, 96 (5 feet); 28 more ticks.
        assert_eq!(r.ticks_by_feet_down, [0, 0, 0, 0, 4, 8, 28]);
        assert_eq!(r.min_support_legs, 4);
    }

    fn turn_course() -> Scenario {
        Scenario::parse(
            "test",
            "name = \"t\"\ngoal_x_m = 0.5\ngoal_y_m = 0.5\ntime_limit_s = 100\nfriction = 0.8\n\
             [[waypoint]]\nx_m = 0.5\ny_m = 0.0\n[[waypoint]]\nx_m = 0.5\ny_m = 0.3\n",
        )
        .unwrap()
    }

    #[test]
    fn waypoints_count_only_within_the_tolerance_and_in_order() {
        let mut j = Judge::new(&turn_course(), 100.0, true);
        // Straight up the y axis: the second waypoint's y is reached but
        // the first was never passed, and the goal line is crossed.
        for tick in 0..=60 {
            j.observe(&at(tick, 0.3, tick as f64 * 0.01, 90.0));
        }
        let outcome = j.outcome().unwrap();
        assert!(!outcome.success);
        assert!(
            outcome.reason.contains("waypoint 1 of 2 at (0.50, 0.00) m"),
            "{}",
            outcome.reason
        );
        let r = j.report("t", "adaptive", outcome, 1.0);
        assert_eq!(r.waypoints_passed, "0/2");

        let mut j = Judge::new(&turn_course(), 100.0, true);
        let mut tick = 0;
        for i in 0..=50 {
            j.observe(&at(tick, i as f64 * 0.01, 0.0, 0.0));
            tick += 1;
        }
        // Turned 89 deg on the spot, then up +y 4 cm left of x = 0.5.
        for i in 0..=55 {
            j.observe(&at(tick, 0.54, i as f64 * 0.01, 89.0));
            tick += 1;
        }
        let outcome = j.outcome().unwrap();
        assert!(outcome.success, "{}", outcome.reason);
        let r = j.report("t", "adaptive", outcome, 1.0);
        assert_eq!(r.waypoints_passed, "2/2");
        assert!(
            (r.lateral_error_m + 0.04).abs() < 1e-9,
            "{}",
            r.lateral_error_m
        );
        // Judged up to the tick that crossed the goal line, y = 0.50 m.
        assert!((r.distance_m - 0.50).abs() < 1e-9, "{}", r.distance_m);
        assert!((r.yaw_drift_deg_per_m - 1.0 / r.path_m).abs() < 1e-6);
    }

    #[test]
    fn the_truth_csv_notes_the_servo_sides_tick_in_its_last_column() {
        let path = std::env::temp_dir().join(format!("truth-csv-{}.csv", std::process::id()));
        let mut csv = TruthCsv::create(&path).unwrap();
        csv.write(&truth(3), None).unwrap();
        csv.write(&truth(64), Some(4)).unwrap();
        drop(csv);
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let lines: Vec<Vec<&str>> = text.lines().map(|l| l.split(',').collect()).collect();
        assert_eq!(lines.len(), 3);
        // Every row as long as the header; the truth's tick first, the
        // servo side's last (empty before any state came).
        assert!(lines.iter().all(|l| l.len() == lines[0].len()));
        assert_eq!(
            (lines[0][0], *lines[0].last().unwrap()),
            ("tick", "servo_tick")
        );
        assert_eq!((lines[1][0], *lines[1].last().unwrap()), ("3", ""));
        assert_eq!((lines[2][0], *lines[2].last().unwrap()), ("64", "4"));
    }

    fn judge(lockstep: bool) -> Judge {
        Judge::new(&Scenario::resolve("flat").unwrap(), 100.0, lockstep)
    }

    #[test]
    fn a_gap_in_the_ticks_fails_a_lockstep_trial_naming_the_ticks() {
        let mut j = judge(true);
        for tick in [0, 1, 2, 5] {
            assert!(j.observe(&truth(tick)));
        }
        let outcome = j.outcome().expect("a verdict");
        assert!(!outcome.success);
        assert!(
            outcome
                .reason
                .starts_with("the truth of 2 ticks never reached the judge (ticks 3-4)"),
            "{}",
            outcome.reason
        );
        // The trial ends there: later ticks are not judged.
        assert!(!j.observe(&truth(6)));
        assert_eq!(j.report("flat", "adaptive", outcome, 1.0).missed_ticks, 2);
        // In real time a gap is no verdict: every gap is counted and named.
        let mut j = judge(false);
        for tick in [0, 1, 2, 5, 6, 8] {
            assert!(j.observe(&truth(tick)));
        }
        assert!(j.outcome().is_none());
        assert!(
            j.missed_reason()
                .starts_with("the truth of 3 ticks never reached the judge (ticks 3-4, 7)"),
            "{}",
            j.missed_reason()
        );
    }

    #[test]
    fn a_robot_without_progress_for_a_minute_is_stuck() {
        let ticks_per_s = (1.0 / TICK_S).round() as u64;
        let at = |tick: u64, x: f64| SimTruth {
            body_position_m: [x, 0.0, 0.1],
            ..truth(tick)
        };
        // 4 cm in 70 s after settling: stuck, and the trial ends so.
        let mut j = judge(true).end_when_stuck(true);
        for tick in 0..(72 * ticks_per_s) {
            j.observe(&at(tick, 0.04 * tick as f64 / (72 * ticks_per_s) as f64));
            if j.outcome().is_some() {
                break;
            }
        }
        let outcome = j.outcome().expect("stuck");
        assert!(
            outcome.reason.starts_with("stuck: less than 5 cm in 60 s"),
            "{}",
            outcome.reason
        );
        assert!((j.time_s() - 62.0).abs() < 0.1, "{}", j.time_s());
        // 6 cm a minute is progress; without end_when_stuck the flag alone.
        let mut j = judge(true);
        for tick in 0..(90 * ticks_per_s) {
            j.observe(&at(tick, 0.001 * tick as f64 * TICK_S));
        }
        assert_eq!(j.outcome(), None);
        assert!(!j.stuck);
        // 6 cm a minute along y (after a turn) is progress too.
        let mut j = judge(true).end_when_stuck(true);
        for tick in 0..(90 * ticks_per_s) {
            j.observe(&SimTruth {
                body_position_m: [0.0, 0.001 * tick as f64 * TICK_S, 0.1],
                ..truth(tick)
            });
        }
        assert_eq!(j.outcome(), None);
        assert!(!j.stuck);
    }

    #[test]
    fn a_missed_first_tick_is_a_gap_and_repeats_are_not() {
        let mut j = judge(true);
        assert!(j.observe(&truth(1)));
        assert!(!j.observe(&truth(1)));
        assert!(!j.observe(&truth(0)));
        assert!(j.outcome().unwrap().reason.contains("(ticks 0)"));
    }

    #[test]
    fn outside_lockstep_gaps_are_counted_not_failed() {
        let mut j = judge(false);
        for tick in [0, 1, 4] {
            j.observe(&truth(tick));
        }
        assert_eq!(j.outcome(), None);
        assert_eq!(j.missed_ticks, 2);
    }

    #[test]
    fn a_restarted_simulator_starts_a_new_world_without_a_gap() {
        let mut j = judge(true);
        for tick in 0..=10 {
            j.observe(&truth(tick));
        }
        j.truth_source_restarted();
        // A last sample of the old simulator, then the new one's.
        assert!(j.observe(&truth(11)));
        for tick in 0..=3 {
            assert!(j.observe(&truth(tick)), "tick {tick}");
        }
        assert_eq!(j.outcome(), None);
        assert!((j.time_s() - 14.0 * TICK_S).abs() < 1e-9, "{}", j.time_s());
        // Without a restart announced, an old tick is a repeat, not a world.
        assert!(!j.observe(&truth(0)));

        // The new simulator's first ticks missed: a gap in its run.
        let mut j = judge(true);
        for tick in 0..=10 {
            j.observe(&truth(tick));
        }
        j.truth_source_restarted();
        j.observe(&truth(3));
        let reason = j.outcome().unwrap().reason;
        assert!(reason.contains("(ticks 0-2 (simulator run 2))"), "{reason}");
    }
}

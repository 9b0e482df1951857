//! The pentapod gait, one leg at a time in the order LF-RR-LM-RF-LR-RM
//! (paper section III and Fig. 1), as a pure state machine: servo state,
//! contact state and levelling answers in; 18 goals, a read list, the gait
//! state, levelling requests and events for the log out, once per tick.
//!
//! Foot positions are kept in the body frame. A leg cycle: up (lift above the
//! foothold), forward (to its stance position plus half a stride), down in
//! small steps until the contact detector reports contact or the leg runs out
//! of reach, then the leveller's new body pose is reached over a few ticks
//! with every foot kept where it is. The `regular` gait is the paper's
//! open-loop baseline: every foot goes down to the nominal stance height and
//! the body just moves a sixth of a stride forward, no sensing, no levelling.
//!
//! Each stage is a function of its own that returns the next stage
//! ([`Step`]); [`Planner::tick`] only dispatches and builds the output:
//! - `standing`: stand-up from any posture, calibration in the default stance;
//! - `swing`: the swing leg up and forward;
//! - `lowering`: the swing leg down until contact (or its nominal height);
//! - `body_shift`: waiting for the leveller, then moving the body;
//! - `health`: a servo reports a sagging supply or overheating: walking
//!   stops and the body is lowered onto the ground;
//! - `resume`: a restarted planner picking up from the goals in force, and
//!   the steps back to the default stance when there is no calibration;
//! - `command`: walk commands, applied at each step boundary (the cycle's
//!   step vector and turn), and standing still, sitting and standing up.

mod body_shift;
pub mod command;
mod events;
mod heading;
mod health;
mod lowering;
mod resume;
mod standing;
mod swing;
#[cfg(test)]
mod test_support;

pub use events::PlannerEvent;
pub use health::HealthFault;

use hexapod_ipc::messages::{
    BodyTarget, ContactCalibration, ContactState, GaitKind, GaitMode, GaitState, LegPhase,
    LevelRequest, NEVER, ServoState,
};
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_JOINTS, NUM_LEGS, joint_index};
use hexapod_model::robot::RobotModel;
use nalgebra::{UnitQuaternion, Vector3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitConfig {
    pub kind: GaitKind,
    /// Distance each foot moves forward per cycle (relative to the body).
    pub stride_m: f64,
    /// Lift above the foothold: clears a 4 cm obstacle.
    pub lift_m: f64,
    pub up_ticks: u32,
    pub forward_ticks: u32,
    /// Lowering per tick while feeling for the ground.
    pub down_step_m: f64,
    /// Lowest a foot may go below its nominal stance height.
    pub max_depth_m: f64,
    pub shift_ticks: u32,
    /// Fastest joint motion while moving to the stance at start-up.
    pub startup_speed_rad_s: f64,
    /// Ticks to wait for the leveller before going on without levelling.
    pub level_timeout_ticks: u32,
    /// Lowering of the body per tick after a health stop (1 mm a tick is
    /// 3 cm/s: slow enough that the legs keep the body's weight all the way).
    pub rest_step_m: f64,
    /// The body stops going down when its lowest foot is this far below the
    /// coxa plane (the 4 cm body plate then 1 cm above the ground), or
    /// earlier when a foot on the ground reaches a joint limit.
    pub rest_body_height_m: f64,
}

impl GaitConfig {
    /// Ticks of one leg's step on flat ground: up, forward, down from the
    /// lift height, a tick for the leveller, the shift. Only the first
    /// estimate of the pace; the planner measures its own steps.
    pub fn nominal_step_ticks(&self) -> f64 {
        f64::from(self.up_ticks + self.forward_ticks + 1 + self.shift_ticks)
            + self.lift_m / self.down_step_m
    }

    pub fn new(kind: GaitKind) -> Self {
        Self {
            kind,
            stride_m: 0.09,
            lift_m: 0.045,
            up_ticks: 3,
            forward_ticks: 4,
            down_step_m: 0.0025,
            max_depth_m: 0.05,
            shift_ticks: 4,
            startup_speed_rad_s: 0.8,
            level_timeout_ticks: 30,
            rest_step_m: 0.001,
            rest_body_height_m: 0.03,
        }
    }
}

/// Where the planner is in its cycle.
#[derive(Debug, Clone, PartialEq)]
enum Stage {
    /// Nothing done yet: the first tick stands up, or resumes from the goals
    /// in force.
    Fresh,
    /// Joint-space move from the posture found to the default stance.
    StandUp {
        from: [f64; NUM_JOINTS],
        ticks: u32,
        done: u32,
    },
    /// Holding the default stance until a calibration newer than `since_tick`.
    Calibrate {
        since_tick: u64,
    },
    Up {
        from: Vector3<f64>,
        done: u32,
    },
    Forward {
        from: Vector3<f64>,
        done: u32,
    },
    Down {
        since_tick: u64,
    },
    AwaitLevel {
        request_id: u64,
        waited: u32,
    },
    Shift {
        feet: [Vector3<f64>; NUM_LEGS],
        rotation: UnitQuaternion<f64>,
        origin: Vector3<f64>,
        done: u32,
    },
    /// Walking stopped for the servos' health: the body goes down until
    /// `settled`, then holds.
    Resting {
        settled: bool,
    },
    /// A stop, sit or stand was commanded: every foot down, the body
    /// `lowered_m` below its walking height (see `command`).
    Still {
        lowered_m: f64,
        settled: bool,
    },
}

/// How a stage set this tick's joint goals.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Goals {
    /// From the feet by inverse kinematics (standing and walking).
    FromFeet,
    /// Interpolated in joint space (stand-up): reported as starting.
    StandingUp,
    /// The goals in force, held exactly (the first tick of a resume).
    Held,
}

/// What a stage decided this tick: the next stage and what goes out.
#[derive(Debug, Clone)]
struct Step {
    next: Stage,
    level_request: Option<LevelRequest>,
    goals: Goals,
}

impl Step {
    fn to(next: Stage) -> Self {
        Self {
            next,
            level_request: None,
            goals: Goals::FromFeet,
        }
    }

    fn with_request(next: Stage, request: LevelRequest) -> Self {
        Self {
            level_request: Some(request),
            ..Self::to(next)
        }
    }
}

/// What the planner wants sent this tick.
#[derive(Debug, Clone)]
pub struct Output {
    pub goals_rad: [f32; NUM_JOINTS],
    pub reads: Vec<u8>,
    pub gait_state: GaitState,
    pub level_request: Option<LevelRequest>,
    /// What happened this tick, for the log.
    pub events: Vec<PlannerEvent>,
    /// Bit i set: torque of joint i off this tick (see `health`).
    pub relax_mask: u32,
}

pub struct Planner {
    robot: RobotModel,
    config: GaitConfig,
    stance: [Vector3<f64>; NUM_LEGS],
    feet: [Vector3<f64>; NUM_LEGS],
    /// Foothold of the swing leg at lift-off (for its commanded elevation).
    liftoff: Vector3<f64>,
    angles: [f64; NUM_JOINTS],
    stage: Stage,
    order_pos: usize,
    /// Resumed without a calibration: the legs step back to the default
    /// stance (no sensing, no levelling) before calibrating; the legs that
    /// have had their step back (each has one at most).
    to_stance: Option<[bool; NUM_LEGS]>,
    steps: u64,
    next_request_id: u64,
    /// Events of the tick in progress.
    events: Vec<PlannerEvent>,
    /// IK refusals, for the log.
    pub unreachable: u64,
    /// Body shifts cut short because a foot could not follow.
    pub clipped_shifts: u64,
    /// Ticks a lowering leg was held for want of a contact state.
    pub blind_ticks: u64,
    /// An overloaded leg being relieved (see `health`).
    relief: Option<health::Relief>,
    /// Walk commands and the cycle motion in force (see `command`).
    pub steering: command::Steering,
    /// Leg odometry and heading hold (see `heading`).
    pub odometry: heading::Odometry,
}

impl Planner {
    pub fn new(robot: RobotModel, config: GaitConfig) -> Self {
        let stance = std::array::from_fn(|i| robot.stance_foot(LegId::ALL[i]));
        Self {
            robot,
            config,
            stance,
            feet: stance,
            liftoff: Vector3::zeros(),
            angles: [0.0; NUM_JOINTS],
            stage: Stage::Fresh,
            order_pos: 0,
            to_stance: None,
            steps: 0,
            next_request_id: 1,
            events: Vec::new(),
            unreachable: 0,
            clipped_shifts: 0,
            blind_ticks: 0,
            relief: None,
            steering: command::Steering::new(config.stride_m, config.nominal_step_ticks()),
            odometry: heading::Odometry::new(false),
        }
    }

    fn swing_leg(&self) -> LegId {
        LegId::GAIT_ORDER[self.order_pos]
    }

    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// One tick: the stage in force decides the next, then the goals and
    /// the gait state follow from it.
    pub fn tick(
        &mut self,
        state: &ServoState,
        contact: Option<&ContactState>,
        calibration: Option<&ContactCalibration>,
        target: Option<&BodyTarget>,
    ) -> Output {
        let tick = state.tick;
        self.steering.now_tick = tick;
        self.odometry_tick(state);
        let leg = self.swing_leg();
        // Whether the contact detector has a calibration: its own word when
        // it speaks (it may have restarted without one), else whether its
        // calibration message is here.
        let calibrated = match contact {
            Some(c) => c.calibrated.get(),
            None => calibration.is_some(),
        };
        let lost_calibration = self.config.kind == GaitKind::Adaptive
            && self.to_stance.is_none()
            && contact.is_some_and(|c| !c.calibrated.get());
        // A servo's health stops the walk from any stage with the feet
        // known (not before or during the stand-up, whose goals are in
        // joint space).
        if !matches!(
            self.stage,
            Stage::Fresh | Stage::StandUp { .. } | Stage::Resting { .. }
        ) && let Some((joint, fault)) = self.health_fault(state)
        {
            self.stage = self.begin_rest(tick, joint, fault);
        }
        // An overloaded leg is relieved first; the stage waits meanwhile.
        if !matches!(self.stage, Stage::Fresh | Stage::StandUp { .. }) && self.relieve(tick, state)
        {
            self.solve_feet();
            let mode = self.standing_mode();
            return self.output(tick, mode, None);
        }
        let step = match self.stage.clone() {
            // Goals are in force: another gait planner was driving the robot
            // (this one was restarted). Pick up where it is.
            Stage::Fresh if state.command_tick != NEVER => self.resume(state, calibrated),
            Stage::Fresh => self.begin_stand_up(state),
            Stage::StandUp { from, ticks, done } => self.stand_up(tick, from, ticks, done),
            Stage::Calibrate { since_tick } => self.calibrate(tick, since_tick, calibration),
            // A new leg cycle, every foot down, and the detector has no
            // calibration: back to the default stance to calibrate there.
            Stage::Up { done: 0, .. } if lost_calibration => self.recalibrate(tick),
            Stage::Up { from, done } => self.up(leg, from, done),
            Stage::Forward { from, done } => self.forward(tick, leg, from, done),
            Stage::Down { since_tick } => self.down(tick, leg, since_tick, contact, calibrated),
            Stage::AwaitLevel { request_id, waited } => {
                self.await_level(request_id, waited, target)
            }
            Stage::Shift {
                feet,
                rotation,
                origin,
                done,
            } => self.shift(&feet, rotation, origin, done),
            Stage::Resting { settled } => self.rest(tick, settled),
            Stage::Still { lowered_m, settled } => self.still(lowered_m, settled),
        };
        self.stage = step.next;
        let mode = match step.goals {
            Goals::FromFeet => {
                self.solve_feet();
                self.standing_mode()
            }
            Goals::Held => self.standing_mode(),
            Goals::StandingUp => GaitMode::Starting,
        };
        self.output(tick, mode, step.level_request)
    }

    /// Mode of a tick once standing: calibrating, walking or resting.
    fn standing_mode(&self) -> GaitMode {
        match self.stage {
            Stage::Calibrate { .. } => GaitMode::Calibrating,
            Stage::Resting { .. } => GaitMode::Resting,
            Stage::Still { lowered_m, .. } => self.still_mode(lowered_m),
            _ => GaitMode::Walking,
        }
    }

    /// Moves the swing foot towards `desired`; if the leg cannot reach it,
    /// the highest reachable point up to 3 cm below it, else it stays put.
    fn move_swing_foot(&mut self, leg: LegId, desired: Vector3<f64>) {
        let geometry = self.robot.leg_geometry(leg);
        for drop_mm in 0..=30 {
            let candidate = desired - Vector3::new(0.0, 0.0, f64::from(drop_mm) * 1e-3);
            if geometry.inverse(&candidate).is_ok() {
                self.feet[leg.index()] = candidate;
                return;
            }
        }
        self.unreachable += 1;
    }

    /// The swing leg's cycle starts from where its foot is.
    fn begin_up(&mut self) -> Stage {
        let leg = self.swing_leg();
        self.liftoff = self.feet[leg.index()];
        Stage::Up {
            from: self.feet[leg.index()],
            done: 0,
        }
    }

    /// A leg cycle is complete: the next leg in the gait order swings.
    fn finish_cycle(&mut self) -> Stage {
        self.steps += 1;
        self.order_pos = (self.order_pos + 1) % NUM_LEGS;
        if let Some(still) = self.at_step_boundary() {
            return still;
        }
        self.begin_up()
    }

    /// Sends the footholds to the leveller and waits for its answer.
    fn ask_leveller(&mut self, tick: u64) -> Step {
        let request = self.level_request(tick);
        Step::with_request(
            Stage::AwaitLevel {
                request_id: request.request_id,
                waited: 0,
            },
            request,
        )
    }

    fn level_request(&mut self, tick: u64) -> LevelRequest {
        let id = self.next_request_id;
        self.next_request_id += 1;
        LevelRequest {
            request_id: id,
            tick,
            feet_body_m: std::array::from_fn(|i| {
                [
                    self.feet[i].x as f32,
                    self.feet[i].y as f32,
                    self.feet[i].z as f32,
                ]
            }),
            body_height_m: self.robot.stance.body_height_m as f32,
        }
    }

    fn stance_angles(&self) -> [f64; NUM_JOINTS] {
        let mut out = [0.0; NUM_JOINTS];
        for leg in LegId::ALL {
            let a = self.robot.stance_angles(leg);
            out[leg.index() * 3..leg.index() * 3 + 3].copy_from_slice(&a);
        }
        out
    }

    /// Joint goals for the feet; a leg whose foot has no solution within the
    /// joint limits keeps its previous goals (never driven past a limit).
    fn solve_feet(&mut self) {
        for leg in LegId::ALL {
            let foot = self.feet[leg.index()];
            match self.robot.leg_geometry(leg).inverse(&foot) {
                Ok(a) => self.angles[leg.index() * 3..leg.index() * 3 + 3].copy_from_slice(&a),
                Err(e) => {
                    self.unreachable += 1;
                    self.events.push(PlannerEvent::Unreachable {
                        leg,
                        foot_body_m: [foot.x, foot.y, foot.z],
                        reason: e.to_string(),
                        count: self.unreachable,
                    });
                }
            }
        }
    }

    /// Calibration and start-up: the six femurs, two a tick in rotation.
    fn startup_reads(&self) -> Vec<u8> {
        let femurs: Vec<u8> = LegId::ALL
            .iter()
            .map(|&l| joint_index(l, JointKind::Femur) as u8)
            .collect();
        femurs
    }

    /// Walking: the swing leg's femur first, its tibia and coxa, then the rest.
    fn swing_reads(&self) -> Vec<u8> {
        let leg = self.swing_leg();
        let swing_femur = joint_index(leg, JointKind::Femur) as u8;
        if matches!(self.stage, Stage::Up { .. } | Stage::Forward { .. }) {
            // Nothing to feel for yet: the spare reads go to leg odometry.
            let mut reads = vec![swing_femur];
            reads.extend(self.odometry_reads());
            return reads;
        }
        let mut reads = vec![
            swing_femur,
            joint_index(leg, JointKind::Tibia) as u8,
            joint_index(leg, JointKind::Coxa) as u8,
        ];
        for other in LegId::ALL.iter().filter(|&&l| l != leg) {
            reads.push(joint_index(*other, JointKind::Femur) as u8);
        }
        reads
    }

    fn output(&mut self, tick: u64, mode: GaitMode, level_request: Option<LevelRequest>) -> Output {
        let mut reads = if mode == GaitMode::Walking {
            self.swing_reads()
        } else {
            self.startup_reads()
        };
        // Rotate the tail of the calibration list so that over three ticks
        // every femur gets its turn within a budget of two.
        if mode != GaitMode::Walking {
            let shift = (tick as usize * 2) % reads.len();
            reads.rotate_left(shift);
        }
        if let Some(relief) = &self.relief {
            // The relieved servo first: its shutdown must be seen to end.
            reads.retain(|&j| usize::from(j) != relief.joint);
            reads.insert(0, relief.joint as u8);
        }
        let relax_mask = self.relax_mask();
        let leg = self.swing_leg();
        let mut phases = [LegPhase::Stance; NUM_LEGS];
        let active = match self.stage {
            Stage::Up { .. } => Some(LegPhase::Up),
            Stage::Forward { .. } => Some(LegPhase::Forward),
            Stage::Down { .. } => Some(LegPhase::Down),
            Stage::AwaitLevel { .. } | Stage::Shift { .. } => Some(LegPhase::BodyShift),
            _ => None,
        };
        if let Some(phase) = active {
            phases[leg.index()] = phase;
        }
        let mut elevation = [0.0f32; NUM_LEGS];
        if matches!(
            active,
            Some(LegPhase::Up | LegPhase::Forward | LegPhase::Down)
        ) {
            elevation[leg.index()] = (self.feet[leg.index()].z - self.liftoff.z) as f32;
        }
        Output {
            goals_rad: std::array::from_fn(|j| self.angles[j] as f32),
            reads,
            gait_state: GaitState {
                tick,
                steps: self.steps,
                leg_elevation_m: elevation,
                phases: phases.map(Into::into),
                active_leg: if active.is_some() { leg as u8 } else { 255 },
                mode: mode.into(),
                gait: self.config.kind.into(),
            },
            level_request,
            events: std::mem::take(&mut self.events),
            relax_mask,
        }
    }
}

/// Smoothstep: zero speed at both ends of a move.
fn smooth(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * (3.0 - 2.0 * s)
}

#[cfg(test)]
mod tests {
    //! Whole leg cycles through `tick`, as `main` drives it.
    use super::test_support::*;
    use super::*;

    #[test]
    fn a_leg_cycle_lifts_swings_lowers_until_contact_and_levels() {
        let robot = RobotModel::default();
        let config = GaitConfig::new(GaitKind::Adaptive);
        let mut planner = Planner::new(robot.clone(), config);
        let stance: [f64; NUM_JOINTS] =
            std::array::from_fn(|j| robot.stance_angles(LegId::ALL[j / 3])[j % 3]);
        let mut tick = 0;
        // Stand up, then calibration arrives.
        while planner
            .tick(&state_with(tick, &stance), None, None, None)
            .gait_state
            .mode
            == GaitMode::Starting
        {
            tick += 1;
        }
        let mut phases = Vec::new();
        let mut request = None;
        let mut down_ticks = 0;
        for _ in 0..200 {
            tick += 1;
            // Contact after 8 ticks of lowering.
            let touching = (down_ticks >= 8).then_some(LegId::LF);
            let c = contact(tick, touching);
            let target = request.map(|r: LevelRequest| {
                let feet: Vec<Vector3<f64>> = r
                    .feet_body_m
                    .iter()
                    .map(|p| Vector3::new(p[0].into(), p[1].into(), p[2].into()))
                    .collect();
                BodyTarget::from_levelled(
                    &hexapod_model::levelling::level(&feet, 0.1).unwrap(),
                    r.request_id,
                )
            });
            let out = planner.tick(
                &state_with(tick, &stance),
                Some(&c),
                Some(&calibration()),
                target.as_ref(),
            );
            let phase = out.gait_state.phases[LegId::LF.index()];
            if phase == LegPhase::Down {
                down_ticks += 1;
                // The swing leg's femur is read first.
                assert_eq!(
                    usize::from(out.reads[0]),
                    joint_index(LegId::LF, JointKind::Femur)
                );
            }
            if out.level_request.is_some() {
                request = out.level_request;
            }
            if phases.last() != Some(&phase) {
                phases.push(phase);
            }
            if planner.steps() == 1 {
                break;
            }
        }
        assert_eq!(
            phases,
            [
                LegPhase::Up,
                LegPhase::Forward,
                LegPhase::Down,
                LegPhase::BodyShift,
                LegPhase::Stance
            ]
        );
        let r = request.expect("a levelling request after landing");
        // LF landed forward of its stance by half a stride, 8 steps below its lifted height.
        let lf = r.feet_body_m[0];
        let expect = robot.stance_foot(LegId::LF)
            + Vector3::new(
                config.stride_m / 2.0,
                0.0,
                config.lift_m - 8.0 * config.down_step_m,
            );
        assert!(
            (f64::from(lf[0]) - expect.x).abs() < 1e-3
                && (f64::from(lf[2]) - expect.z).abs() < 1.5 * config.down_step_m,
            "{lf:?} vs {expect}"
        );
        // The body moved forward: every foot is further back now.
        assert!(planner.feet[LegId::RM.index()].x < robot.stance_foot(LegId::RM).x - 1e-3);
    }

    #[test]
    fn the_regular_gait_goes_down_to_the_nominal_height_without_sensing() {
        let robot = RobotModel::default();
        let mut planner = Planner::new(robot.clone(), GaitConfig::new(GaitKind::Regular));
        let stance: [f64; NUM_JOINTS] =
            std::array::from_fn(|j| robot.stance_angles(LegId::ALL[j / 3])[j % 3]);
        let mut lowest = f64::INFINITY;
        for tick in 0..400 {
            let out = planner.tick(&state_with(tick, &stance), None, None, None);
            assert!(out.level_request.is_none());
            if out.gait_state.phases[LegId::LF.index()] == LegPhase::Down {
                lowest = lowest.min(planner.feet[LegId::LF.index()].z);
            }
            if planner.steps() >= 1 {
                break;
            }
        }
        assert!(
            (lowest - robot.stance_foot(LegId::LF).z).abs() < 1e-9,
            "lowest {lowest}"
        );
    }
}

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
//! - `stance_load`: a standing foot whose femur shows no load is pressed
//!   down until it does (while a lone leg swings forward and down);
//! - `load_evening`: a standing foot carrying more or less than the plane
//!   of the others' loads is raised or lowered towards its share;
//! - `health`: a servo reports a sagging supply or overheating: walking
//!   stops and the body is lowered onto the ground;
//! - `resume`: a restarted planner picking up from the goals in force, and
//!   the steps back to the default stance when there is no calibration;
//! - `command`: walk commands, applied at each step boundary (the cycle's
//!   step vector and turn), and standing still, sitting and standing up.

mod auto;
mod body_shift;
pub mod command;
mod events;
mod heading;
mod health;
mod load_evening;
mod lowering;
mod pace;
mod pattern;
mod resume;
mod stance_load;
mod standing;
mod swing;
#[cfg(test)]
mod test_support;

pub use events::PlannerEvent;
pub use health::HealthFault;
pub use pattern::{Pattern, senses};

use pattern::{LegSet, members, set_of};

use hexapod_ipc::messages::{
    BodyTarget, ContactCalibration, ContactState, GaitKind, GaitMode, GaitState, LegPhase,
    LevelRequest, NEVER, ServoState,
};
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_JOINTS, NUM_LEGS, joint_index, joint_of_index};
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
    /// Lowering per tick of a lone sensing swing leg (the pentapods') once
    /// its foot goes below the plane of the standing feet. A contact is
    /// declared two ticks or so after the touch (the read after the goal
    /// write, the bus's pipeline delay at two reads a tick), and every step
    /// made meanwhile is held as the foot's depth: the landing foot then
    /// carried twice its share and lifted the body off its neighbours (flat
    /// ground, randomised world 3: RR declared at 13 units of error 2.3 mm
    /// below the plane, 10 N on it, three standing feet at 0 N). Half the
    /// step halves that depth. Only below the plane, where a foot on
    /// smooth ground meets it, so the descent above is as fast as before;
    /// not for the ripple and tripod at 18 reads, whose contacts come a tick
    /// sooner (there it slowed them and raised the rough ripple's peaks).
    pub down_step_below_plane_m: f64,
    /// Lowering per tick while the foot is far above the plane of the
    /// standing feet (gaits paced by the servos' speed), at most: a step
    /// never turns the femur goal by more than `fast_down_max_femur_units`.
    pub fast_down_step_m: f64,
    /// Read right after the goal write, a free femur shows nearly the
    /// whole goal step as error, and the detector takes a raw error of the
    /// compliance slope (32 units, full torque) for contact whatever its
    /// model: half of it keeps the fast steps clear. (A lifted rear leg
    /// far forward turns its femur 36 units for 7.5 mm: it then went "down"
    /// 2.4 cm in the air. With 22 units the short stairs of the paper-claim
    /// test saw four feet down at one moment.)
    pub fast_down_max_femur_units: f64,
    /// Fast lowering ends this far above that plane; the small steps take
    /// over from there.
    pub fast_down_clearance_m: f64,
    /// A sensing gait's swing femur gives at most this fraction of full
    /// drive (its Torque Limit) while its foot feels for the ground, so a
    /// foot met before the detector declares it presses no harder. A femur
    /// following the fast steps (16 units a tick, 0.4 of the no-load
    /// speed) needs a duty of about 0.4 once at speed; 0.5 leaves it its
    /// pace. 1 turns the cap off.
    pub landing_torque_limit_frac: f64,
    /// The cap starts this far above the end of the fast steps: higher up
    /// the femur is still speeding up from the swing forward and needs
    /// more than the cap (capped from the lift height, the benchmark's
    /// median speeds fell 3-4 %).
    pub landing_cap_height_m: f64,
    /// Swing moves of the gaits paced by the servos' speed go no faster, at
    /// any joint, than this fraction of the no-load speed (59 rpm).
    pub swing_speed_fraction: f64,
    /// Body shifts likewise: the standing legs carry the body, and a servo
    /// near its no-load speed has little torque left (`tau = stall (d - w / w0)`).
    pub shift_speed_fraction: f64,
    /// Fewest ticks of any paced move.
    pub min_move_ticks: u32,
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
    /// A standing foot read off the plane of the standing feet's loads is
    /// moved this much per unit of femur error towards it (see
    /// `load_evening`; 0 turns it off). Half a millimetre a unit is about
    /// half of what a unit's worth of load needs on the PhantomX's legs:
    /// each reading goes half-way, as the others' loads are a few ticks old.
    pub load_evening_m_per_unit: f64,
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
            down_step_below_plane_m: 0.00125,
            fast_down_step_m: 0.0075,
            fast_down_max_femur_units: 16.0,
            fast_down_clearance_m: 0.0075,
            landing_torque_limit_frac: 0.5,
            landing_cap_height_m: 0.02,
            swing_speed_fraction: 0.85,
            shift_speed_fraction: 0.85,
            min_move_ticks: 2,
            max_depth_m: 0.05,
            shift_ticks: 4,
            startup_speed_rad_s: 0.8,
            level_timeout_ticks: 30,
            rest_step_m: 0.001,
            rest_body_height_m: 0.03,
            load_evening_m_per_unit: 0.0005,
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
    /// The swing legs lift over `ticks` from the feet `from`; with
    /// `carry`, the previous landing's body shift goes on meanwhile.
    Up {
        from: [Vector3<f64>; NUM_LEGS],
        ticks: u32,
        done: u32,
        carry: Option<Box<CarriedShift>>,
    },
    Forward {
        from: [Vector3<f64>; NUM_LEGS],
        ticks: u32,
        done: u32,
    },
    /// The swing legs go down, each until its own contact; `landed`: those
    /// that have.
    Down {
        since_tick: u64,
        landed: LegSet,
    },
    AwaitLevel {
        request_id: u64,
        waited: u32,
    },
    Shift {
        feet: [Vector3<f64>; NUM_LEGS],
        rotation: UnitQuaternion<f64>,
        origin: Vector3<f64>,
        ticks: u32,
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

/// A body shift made by the standing legs while the next swing legs lift
/// (gaits paced by the servos' speed): the leveller's answer to a landing
/// and the next lift overlap instead of following each other.
#[derive(Debug, Clone, PartialEq)]
struct CarriedShift {
    /// The feet when the shift began (held in the world).
    feet: [Vector3<f64>; NUM_LEGS],
    rotation: UnitQuaternion<f64>,
    origin: Vector3<f64>,
    ticks: u32,
    /// Ticks of the shift before the swing legs start to lift: 0, or the
    /// whole shift when the feet left standing hold the body only at its
    /// end (see `begin_up`).
    lift_delay: u32,
    /// A foot could not follow: the shift ended where it was.
    stopped: bool,
}

impl CarriedShift {
    /// The feet, held in the world, in the body frame after `done` of
    /// the shift's ticks.
    fn feet_after(&self, done: u32) -> [Vector3<f64>; NUM_LEGS] {
        let s = smooth(f64::from(done) / f64::from(self.ticks.max(1)));
        let r_s = UnitQuaternion::identity().slerp(&self.rotation, s);
        let o_s = self.origin * s;
        std::array::from_fn(|i| r_s.inverse() * (self.feet[i] - o_s))
    }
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
    /// Per joint, the most drive it may give this tick (Torque Limit units).
    pub torque_limit_units: [u16; NUM_JOINTS],
}

pub struct Planner {
    robot: RobotModel,
    config: GaitConfig,
    stance: [Vector3<f64>; NUM_LEGS],
    feet: [Vector3<f64>; NUM_LEGS],
    /// Footholds at lift-off (for the swing legs' commanded elevation).
    liftoff: [Vector3<f64>; NUM_LEGS],
    angles: [f64; NUM_JOINTS],
    stage: Stage,
    /// The swing groups in use (auto changes them between cycles).
    pattern: Pattern,
    /// The group of `pattern` in its swing (or next to swing).
    group_pos: usize,
    /// Legs of that group that have not swung yet (a group whose support
    /// would not hold the body swings one leg at a time).
    pending: LegSet,
    /// The legs in the air, or about to lift, this cycle.
    swing: LegSet,
    /// What `auto` chooses from.
    chooser: auto::Chooser,
    /// Position in `LegId::GAIT_ORDER` of the leg last stepped back to its
    /// stance point (or resumed with): the steps back go on from there.
    order_pos: usize,
    /// Resumed without a calibration: the legs step back to the default
    /// stance (no sensing, no levelling) before calibrating; the legs that
    /// have had their step back (each has one at most).
    to_stance: Option<[bool; NUM_LEGS]>,
    steps: u64,
    next_request_id: u64,
    /// A body shift the next lift is to carry on with (set just before
    /// the cycle ends, taken by `begin_up`).
    next_carry: Option<CarriedShift>,
    /// Events of the tick in progress.
    events: Vec<PlannerEvent>,
    /// IK refusals, for the log.
    pub unreachable: u64,
    /// Body shifts cut short because a foot could not follow.
    pub clipped_shifts: u64,
    /// Ticks a lowering leg was held for want of a contact state.
    pub blind_ticks: u64,
    /// Ticks a lowering leg was held on a suspect contact (a reading over
    /// the speed's scatter, to be confirmed or cleared by the next).
    pub suspect_holds: u64,
    /// Each femur's last fresh reading's distance short of the planner's
    /// own latest goal for it (present minus that goal, units: positive
    /// while a lifting femur lags). Not the goal in force the state shows:
    /// through the bus at 16 ms (and the direct simulator, which lags as
    /// the bus does) that is a tick older, and a femur that had caught up
    /// with it was still 20-30 units short of the lift's top.
    femur_short_of_command_units: [i32; NUM_LEGS],
    /// The tick of each femur's last fresh reading (0: none yet).
    femur_read_tick: [u64; NUM_LEGS],
    /// Ticks the swing forward has waited for this lift to be felt (from 0
    /// at each `begin_up`).
    lift_wait_ticks: u32,
    /// Whether this lift starts with `swing::LIFT_EASE_M` (set at each
    /// `begin_up`, which makes every lift).
    lift_eased: bool,
    /// An overloaded leg being relieved (see `health`).
    relief: Option<health::Relief>,
    /// Overload reliefs of each leg since its foot last landed (see
    /// `health`: each one puts the foot back higher).
    reliefs_since_step: [u32; NUM_LEGS],
    /// Ticks in a row each servo's state has said it stopped answering
    /// (see `health`).
    unanswered_ticks: [u32; NUM_JOINTS],
    /// How far above the ground the standing feet expected each leg last
    /// landed (m, 0 where it landed at or below it): its next fast descent
    /// ends that much higher (see `lowering::MAX_GROUND_LEAD_M`).
    ground_lead_m: [f64; NUM_LEGS],
    /// Legs held on a suspect contact since they lifted: the rest of that
    /// descent goes in small steps.
    suspected_since_lift: [bool; NUM_LEGS],
    /// Walk commands and the cycle motion in force (see `command`).
    pub steering: command::Steering,
    /// Leg odometry and heading hold (see `heading`).
    pub odometry: heading::Odometry,
    /// Standing feet felt for load and pressed down (see `stance_load`).
    stance_load: stance_load::StanceLoad,
    /// Standing feet's loads evened out (see `load_evening`).
    load_evening: load_evening::LoadEvening,
}

impl Planner {
    pub fn new(robot: RobotModel, config: GaitConfig) -> Self {
        let stance = std::array::from_fn(|i| robot.stance_foot(LegId::ALL[i]));
        let yaw_trim_rad_per_m = robot.trim.yaw_rad_per_m();
        Self {
            robot,
            config,
            stance,
            feet: stance,
            liftoff: stance,
            angles: [0.0; NUM_JOINTS],
            stage: Stage::Fresh,
            pattern: Pattern::of(config.kind),
            group_pos: 0,
            pending: [false; NUM_LEGS],
            swing: [false; NUM_LEGS],
            chooser: auto::Chooser::default(),
            order_pos: 0,
            to_stance: None,
            steps: 0,
            next_request_id: 1,
            next_carry: None,
            events: Vec::new(),
            unreachable: 0,
            clipped_shifts: 0,
            blind_ticks: 0,
            suspect_holds: 0,
            femur_short_of_command_units: [0; NUM_LEGS],
            femur_read_tick: [0; NUM_LEGS],
            lift_wait_ticks: 0,
            lift_eased: false,
            relief: None,
            reliefs_since_step: [0; NUM_LEGS],
            unanswered_ticks: [0; NUM_JOINTS],
            ground_lead_m: [0.0; NUM_LEGS],
            suspected_since_lift: [false; NUM_LEGS],
            steering: command::Steering::new(
                config.stride_m,
                config.nominal_step_ticks(),
                yaw_trim_rad_per_m,
                &stance,
            ),
            odometry: heading::Odometry::new(false),
            stance_load: stance_load::StanceLoad::default(),
            load_evening: load_evening::LoadEvening::default(),
        }
    }

    /// The first of the swing legs (the only one of a pentapod).
    #[cfg(test)]
    fn swing_leg(&self) -> LegId {
        members(&self.swing).next().unwrap_or(LegId::LF)
    }

    /// Whether this gait feels for the ground and levels.
    fn senses(&self) -> bool {
        pattern::senses(self.config.kind)
    }

    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Standing feet pressed until loaded, and presses given up (see
    /// `stance_load`).
    pub fn stance_presses(&self) -> (u64, u64) {
        (self.stance_load.presses, self.stance_load.presses_given_up)
    }

    /// Middle feet pressed as the middle leg across lifted (see
    /// `stance_load::pre_press_across`).
    pub fn pre_presses(&self) -> u64 {
        self.stance_load.pre_presses
    }

    /// Standing feet moved towards their share of the load (see
    /// `load_evening`).
    pub fn load_evening_moves(&self) -> u64 {
        self.load_evening.moves
    }

    /// Keeps how far each freshly read femur is short of this planner's
    /// last goal for it (`femur_short_of_command_units`).
    fn note_femur_readings(&mut self, state: &ServoState) {
        for leg in LegId::ALL {
            let j = joint_index(leg, JointKind::Femur);
            let femur = state.servos[j];
            if femur.fresh.get() {
                self.femur_read_tick[leg.index()] = state.tick;
                self.femur_short_of_command_units[leg.index()] = i32::from(femur.present_units)
                    - i32::from(hexapod_model::ax12::rad_to_units(self.angles[j]));
            }
        }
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
        self.note_femur_readings(state);
        self.count_unanswered(state);
        // Whether the contact detector has a calibration: its own word when
        // it speaks (it may have restarted without one), else whether its
        // calibration message is here.
        let calibrated = match contact {
            Some(c) => c.calibrated.get(),
            None => calibration.is_some(),
        };
        let lost_calibration = self.lost_calibration(contact);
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
        self.feel_stance(state, calibration);
        self.even_loads(state);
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
            Stage::Up {
                from,
                ticks,
                done,
                carry,
            } => self.up(tick, &from, ticks, done, carry),
            Stage::Forward { from, ticks, done } => self.forward(tick, &from, ticks, done),
            Stage::Down { since_tick, landed } => {
                self.down(state, since_tick, landed, contact, calibrated)
            }
            Stage::AwaitLevel { request_id, waited } => {
                self.await_level(tick, request_id, waited, target, !lost_calibration)
            }
            shift @ Stage::Shift { .. } => self.shift_stage(shift),
            Stage::Resting { settled } => self.rest(tick, settled),
            Stage::Still { lowered_m, settled } => self.still(lowered_m, settled),
        };
        self.stage = step.next;
        if matches!(
            self.stage,
            Stage::Up { .. } | Stage::Forward { .. } | Stage::Down { .. }
        ) {
            self.chooser.observe_reads(state.reads_this_tick);
        }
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

    /// The detector speaks and has no calibration (it restarted without
    /// one) while this planner walks on its calibration.
    fn lost_calibration(&self, contact: Option<&ContactState>) -> bool {
        self.senses() && self.to_stance.is_none() && contact.is_some_and(|c| !c.calibrated.get())
    }

    /// The leveller answered this tick's request within the tick (`main`
    /// waits for it): a gait paced by the servos' speed starts the body
    /// shift, and the next lift with it, on this tick instead of the next.
    /// The output replaces the one `tick` gave; `None` when `target` is
    /// not the answer, or the gait keeps the paper's pace.
    pub fn level_answered(
        &mut self,
        tick: u64,
        contact: Option<&ContactState>,
        target: &BodyTarget,
    ) -> Option<Output> {
        let Stage::AwaitLevel { request_id, waited } = self.stage else {
            return None;
        };
        if target.request_id != request_id || !pattern::paced_by_servo_speed(self.config.kind) {
            return None;
        }
        let may_carry = !self.lost_calibration(contact);
        let step = self.await_level(tick, request_id, waited, Some(target), may_carry);
        self.stage = step.next;
        self.solve_feet();
        let mode = self.standing_mode();
        Some(self.output(tick, mode, step.level_request))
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

    /// The next swing starts from where the feet are: the legs of the
    /// group in turn that have not swung yet, all of them if the feet left
    /// standing hold the body (its centre at least `MIN_SUPPORT_MARGIN_M`
    /// inside their polygon), else only the first. With a body shift to
    /// carry on with, they must hold it at the shift's end (where the
    /// group would otherwise lift) and at its start too for the lift to
    /// begin at once; else it waits for the shift.
    fn begin_up(&mut self) -> Stage {
        let mut carry = self.next_carry.take();
        if !self.pending.contains(&true) {
            self.pending = set_of(self.pattern.groups()[self.group_pos]);
        }
        let mut swing = self.pending;
        let end_feet = carry.as_ref().map_or(self.feet, |c| c.feet_after(c.ticks));
        if members(&swing).count() > 1
            && pattern::support_margin_m(&end_feet, &swing) < MIN_SUPPORT_MARGIN_M
        {
            let first = members(&swing).next().expect("a pending leg");
            swing = set_of(&[first]);
            self.events.push(PlannerEvent::NarrowSupport {
                leg: first,
                pattern: self.pattern.label(),
            });
        }
        if let Some(c) = carry.as_mut()
            && members(&swing).count() > 1
            && pattern::support_margin_m(&self.feet, &swing) < MIN_SUPPORT_MARGIN_M
        {
            c.lift_delay = c.ticks;
        }
        self.swing = swing;
        self.suspected_since_lift = [false; NUM_LEGS];
        self.liftoff = self.feet;
        self.new_swing_for_stance_load();
        self.pre_press_across(carry.as_mut());
        self.new_swing_for_load_evening();
        // A new lift: a wait cut short by a rest or a stop counts no more.
        self.lift_wait_ticks = 0;
        let lift = Vector3::new(0.0, 0.0, self.config.lift_m);
        let to = std::array::from_fn(|i| self.feet[i] + lift);
        let mut ticks = self.swing_ticks(&self.feet, &to, self.config.up_ticks);
        // The ease's ticks come first (`swing::lift_progress`); a carried
        // lift's pace is checked on that path.
        self.lift_eased = self.eases_lift();
        if self.lift_eased {
            ticks += swing::LIFT_EASE_M.len() as u32;
        }
        if let Some(c) = carry.as_mut().filter(|c| c.lift_delay == 0) {
            if self.pattern == Pattern::Pentapod {
                // Its lifting foot goes back with the shift (see `up`).
                ticks = self.carried_lift_ticks(c, ticks, lift);
            }
            // The lift takes this long anyway: a shift as slow costs no
            // time and asks the standing legs less.
            c.ticks = c.ticks.max(ticks);
            // A group lifting together (never the pentapod's lone leg).
            if members(&swing).count() > 1 {
                c.ticks = c.ticks.max(self.tipping_bound_shift_ticks(c, &swing));
            }
        }
        Stage::Up {
            from: self.feet,
            ticks,
            done: 0,
            carry: carry.map(Box::new),
        }
    }

    /// The swing legs stand again: the rest of their group swings next, or
    /// the next group (and at a cycle's end `auto` chooses its pattern).
    fn finish_cycle(&mut self) -> Stage {
        self.steps += 1;
        for leg in members(&self.swing.clone()) {
            self.pending[leg.index()] = false;
        }
        if !self.pending.contains(&true) {
            self.group_pos = (self.group_pos + 1) % self.pattern.groups().len();
            if self.group_pos == 0 && self.config.kind == GaitKind::Auto {
                let chosen = self.chooser.choose();
                if chosen != self.pattern {
                    self.events.push(PlannerEvent::PatternChosen {
                        pattern: chosen.label(),
                        reads_per_tick: self.chooser.reads_per_tick(),
                        surprise_m: self.chooser.surprise_m(),
                    });
                    self.pattern = chosen;
                }
            }
            // A whole group stands: a step boundary, where a new walk
            // command takes effect.
            if let Some(still) = self.at_step_boundary() {
                return still;
            }
        }
        self.begin_up()
    }

    /// Starts the walk over with the gait's first group (after a
    /// calibration in the default stance).
    fn restart_pattern(&mut self) -> Stage {
        self.pattern = Pattern::of(self.config.kind);
        self.group_pos = 0;
        self.pending = [false; NUM_LEGS];
        self.begin_up()
    }

    /// `leg` swings next, alone (resume and the steps back to the stance),
    /// and the group after its own follows.
    fn begin_up_alone(&mut self, leg: LegId) -> Stage {
        self.group_pos = self.group_of(leg);
        self.pending = set_of(&[leg]);
        self.begin_up()
    }

    /// The group of the pattern in use that holds `leg`.
    fn group_of(&self, leg: LegId) -> usize {
        self.pattern
            .groups()
            .iter()
            .position(|g| g.contains(&leg))
            .expect("every leg is in a group")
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

    /// Walking: the swing legs' femurs first (their tactile sense), then
    /// a standing femur felt for load (`stance_load`, every gait that
    /// senses), then a lone swing leg's tibia and coxa (the pentapod's list
    /// as it was), then the other femurs, then the swing legs' other joints.
    fn swing_reads(&self) -> Vec<u8> {
        let swing: Vec<LegId> = members(&self.swing).collect();
        let mut reads: Vec<u8> = swing
            .iter()
            .map(|&l| joint_index(l, JointKind::Femur) as u8)
            .collect();
        let others = |reads: &mut Vec<u8>| {
            for l in LegId::ALL.iter().filter(|l| !self.swing[l.index()]) {
                reads.push(joint_index(*l, JointKind::Femur) as u8);
            }
        };
        let rest = |reads: &mut Vec<u8>| {
            for &l in &swing {
                reads.push(joint_index(l, JointKind::Tibia) as u8);
                reads.push(joint_index(l, JointKind::Coxa) as u8);
            }
        };
        // A standing femur felt for load comes next (see `stance_load`).
        let probe = self.stance_probe_read();
        reads.extend(probe);
        if swing.len() == 1 && matches!(self.stage, Stage::Up { .. } | Stage::Forward { .. }) {
            // A lone leg in the air has nothing to feel for yet: the spare
            // reads go to leg odometry.
            reads.extend(self.odometry_reads());
        } else if swing.len() == 1 {
            rest(&mut reads);
            others(&mut reads);
        } else {
            others(&mut reads);
            rest(&mut reads);
        }
        if let Some(probe) = probe {
            let mut seen = false;
            reads.retain(|&j| j != probe || !std::mem::replace(&mut seen, true));
        }
        reads
    }

    fn output(&mut self, tick: u64, mode: GaitMode, level_request: Option<LevelRequest>) -> Output {
        let mut reads = if mode == GaitMode::Walking {
            let reads = self.swing_reads();
            self.stance_probe_asked();
            reads
        } else {
            self.startup_reads()
        };
        // Rotate the tail of the calibration list so that over three ticks
        // every femur gets its turn within a budget of two. A femur that
        // rotation has left unread for `STARVED_FEMUR_TICKS` goes first:
        // where the servo side delivers one read a tick (the bus master
        // under host jitter at 16 ms, or a slow host's every tick), the
        // rotation by two reads only LF, LR and RM, and the contact
        // detector, which needs all six, never calibrated (via bus, flat,
        // world 4, at 0.90x real time: 88 % of the ticks with one read,
        // stuck in the stance for 60 s).
        if mode != GaitMode::Walking {
            let shift = (tick as usize * 2) % reads.len();
            reads.rotate_left(shift);
            let starved = |j: u8| {
                joint_of_index(usize::from(j)).is_some_and(|(leg, _)| {
                    tick >= self.femur_read_tick[leg.index()] + STARVED_FEMUR_TICKS
                })
            };
            reads.sort_by_key(|&j| !starved(j));
        }
        if let Some(relief) = &self.relief {
            // The relieved servo first: its shutdown must be seen to end.
            reads.retain(|&j| usize::from(j) != relief.joint);
            reads.insert(0, relief.joint as u8);
        }
        let relax_mask = self.relax_mask();
        let mut phases = [LegPhase::Stance; NUM_LEGS];
        let active = match self.stage {
            Stage::Up { .. } => Some(LegPhase::Up),
            Stage::Forward { .. } => Some(LegPhase::Forward),
            Stage::Down { .. } => Some(LegPhase::Down),
            Stage::AwaitLevel { .. } | Stage::Shift { .. } => Some(LegPhase::BodyShift),
            _ => None,
        };
        let mut elevation = [0.0f32; NUM_LEGS];
        let landed = match &self.stage {
            Stage::Down { landed, .. } => *landed,
            _ => [false; NUM_LEGS],
        };
        if let Some(phase) = active {
            for leg in members(&self.swing) {
                let i = leg.index();
                // A swing leg that has landed stands while the others of
                // its group go on down.
                phases[i] = if landed[i] { LegPhase::Stance } else { phase };
                if matches!(phase, LegPhase::Up | LegPhase::Forward | LegPhase::Down) {
                    elevation[i] = (self.feet[i].z - self.liftoff[i].z) as f32;
                }
            }
        }
        let active_leg = members(&self.swing).next().filter(|_| active.is_some());
        let torque_limit_units = self.torque_limits();
        Output {
            goals_rad: std::array::from_fn(|j| self.angles[j] as f32),
            reads,
            gait_state: GaitState {
                tick,
                steps: self.steps,
                leg_elevation_m: elevation,
                phases: phases.map(Into::into),
                active_leg: active_leg.map_or(255, |l| l as u8),
                mode: mode.into(),
                gait: self.config.kind.into(),
            },
            level_request,
            events: std::mem::take(&mut self.events),
            relax_mask,
            torque_limit_units,
        }
    }
}

/// The body's centre must be this far inside the support polygon of the
/// feet left standing for a whole group to lift (the default stance gives
/// a tripod 8 cm).
const MIN_SUPPORT_MARGIN_M: f64 = 0.03;

/// Ticks a femur may go unread while the robot stands (its calibration
/// list rotating two by two reads each one every third tick) before it is
/// read first.
const STARVED_FEMUR_TICKS: u64 = 6;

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
        let config = GaitConfig::new(GaitKind::Auto);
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
            // Contact after 10 ticks of lowering.
            let touching = (down_ticks >= 10).then_some(LegId::LF);
            let c = contact(tick, touching);
            let target = request.map(levelled_answer);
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
        // LF landed forward of its stance by half a stride. Of its 10 ticks
        // down, the first only turned the swing into lowering, the fast
        // ones (5 mm) took it to its clearance above the plane of the
        // standing feet, then small steps.
        let lf = r.feet_body_m[0];
        let fast_ticks =
            ((config.lift_m - config.fast_down_clearance_m) / config.fast_down_step_m).ceil();
        let small_ticks = 9.0 - fast_ticks;
        let expect = robot.stance_foot(LegId::LF)
            + Vector3::new(
                config.stride_m / 2.0,
                0.0,
                config.fast_down_clearance_m - small_ticks * config.down_step_m,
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

    #[test]
    fn a_group_whose_standing_feet_would_not_hold_the_body_swings_one_leg_at_a_time() {
        let robot = RobotModel::default();
        let mut p = Planner::new(robot, GaitConfig::new(GaitKind::Tripod));
        // The standing tripod's feet (RF, RR, LM) all far to the right:
        // the body's centre is outside their polygon.
        for leg in [LegId::RF, LegId::RR, LegId::LM] {
            p.feet[leg.index()].y -= 0.2;
        }
        let stage = p.begin_up();
        assert!(matches!(stage, Stage::Up { done: 0, .. }));
        assert_eq!(p.swing, pattern::set_of(&[LegId::LF]));
        assert!(matches!(
            p.events[..],
            [PlannerEvent::NarrowSupport { leg: LegId::LF, .. }]
        ));
        // The rest of the group follows when LF stands again.
        p.finish_cycle();
        assert!(p.swing[LegId::LR.index()] && !p.swing[LegId::LF.index()]);
        assert_eq!(p.group_pos, 0);
    }

    #[test]
    fn auto_starts_as_the_pentapod_and_chooses_at_a_cycle_end() {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Auto));
        assert_eq!(p.pattern, Pattern::Pentapod);
        for _ in 0..30 {
            p.chooser.observe_reads(18);
        }
        p.begin_up();
        // Five pentapod steps: still the pentapod.
        for _ in 0..5 {
            p.finish_cycle();
            assert_eq!(p.pattern, Pattern::Pentapod);
        }
        // The sixth ends the cycle: 18 reads, smooth ground: the tripod.
        p.finish_cycle();
        assert_eq!(p.pattern, Pattern::Tripod);
        assert_eq!(members(&p.swing).count(), 3);
    }

    /// Walks `kind` for `ticks` on flat ground made of the planner's own
    /// feet: a lowering foot touches at its nominal height; the leveller
    /// answers every request; every landing is taken as `surprise_m` off
    /// the expected ground (uneven ground's eased lifts). The largest goal
    /// change from one tick to the next, and the walk's steps.
    fn walk_flat(kind: GaitKind, ticks: u64, surprise_m: f64) -> (f64, u64) {
        let robot = RobotModel::default();
        let mut planner = Planner::new(robot.clone(), GaitConfig::new(kind));
        let stance = stance_angles(&robot);
        let mut goals = stance;
        let mut request: Option<LevelRequest> = None;
        let mut worst: f64 = 0.0;
        let mut previous: Option<[f32; NUM_JOINTS]> = None;
        for tick in 0..ticks {
            planner.chooser.observe_landing(surprise_m);
            let mut c = contact(tick, None);
            for leg in LegId::ALL {
                if planner.swing[leg.index()]
                    && planner.feet[leg.index()].z <= planner.stance[leg.index()].z + 1e-9
                {
                    c.legs[leg.index()].in_contact = true.into();
                    c.legs[leg.index()].contact_tick = tick;
                }
            }
            let target = request.map(levelled_answer);
            let mut state = state_with(tick, &goals);
            state.reads_this_tick = 18;
            let out = planner.tick(&state, Some(&c), Some(&calibration()), target.as_ref());
            if let Some(r) = out.level_request {
                request = Some(r);
            }
            if let Some(prev) = previous {
                for (a, b) in prev.iter().zip(&out.goals_rad) {
                    worst = worst.max(f64::from((a - b).abs()));
                }
            }
            previous = Some(out.goals_rad);
            goals = std::array::from_fn(|j| f64::from(out.goals_rad[j]));
        }
        (worst, planner.steps())
    }

    #[test]
    fn every_paced_gait_walks_without_a_goal_jump() {
        let limit =
            0.85 * RobotModel::default().servo.no_load_speed_rad_s() * hexapod_model::TICK_S;
        // The paced gaits (the open-loop pentapod keeps the paper's 3-tick
        // lift, which asks more than the servo's speed).
        for kind in [
            GaitKind::Adaptive,
            GaitKind::Ripple,
            GaitKind::Tripod,
            GaitKind::Auto,
            GaitKind::RegularTripod,
        ] {
            // Smooth ground, and landings 7 mm and 12 mm off: the lifts
            // eased in (the ripple's into a carried shift at 7 mm, the
            // pentapod's always into one).
            for surprise_m in [0.0, 0.007, 0.012] {
                let (worst, steps) = walk_flat(kind, 1500, surprise_m);
                assert!(steps >= 12, "{kind} at {surprise_m}: {steps} steps");
                // The stand-up (0.8 rad/s) and the paced moves stay under the
                // limit, with a margin for the fast lowering's femur steps.
                assert!(
                    worst <= limit * 1.05,
                    "{kind} at {surprise_m}: a goal jumped {worst} rad"
                );
            }
        }
    }

    /// An adaptive planner whose `leg` (its group `group_pos`) has just
    /// landed 4.5 cm ahead and asked the leveller, and the leveller's answer.
    fn landed(leg: LegId, group_pos: usize) -> (Planner, BodyTarget) {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Adaptive));
        p.group_pos = group_pos;
        p.swing = set_of(&[leg]);
        p.pending = set_of(&[leg]);
        p.feet[leg.index()].x += 0.045;
        let request = p.level_request(0);
        p.stage = Stage::AwaitLevel {
            request_id: request.request_id,
            waited: 0,
        };
        (p, levelled_answer(request))
    }

    fn landed_lf() -> (Planner, BodyTarget) {
        landed(LegId::LF, 0)
    }

    /// A copy of `p` (made ready by `prepare`) that makes the leveller's
    /// `target` shift on its own, not carried into the next lift, to its
    /// end: the feet the shift alone puts where.
    fn shifted_alone(
        p: &Planner,
        target: &BodyTarget,
        prepare: impl FnOnce(&mut Planner),
    ) -> Planner {
        let mut alone = Planner::new(RobotModel::default(), p.config);
        alone.group_pos = p.group_pos;
        alone.swing = p.swing;
        alone.pending = p.pending;
        alone.feet = p.feet;
        alone.stage = p.stage.clone();
        prepare(&mut alone);
        let mut shift = alone.await_level(0, 1, 0, Some(target), false);
        while let Stage::Shift {
            feet,
            rotation,
            origin,
            ticks,
            done,
        } = shift.next.clone()
        {
            shift = alone.shift(&feet, rotation, origin, ticks, done);
        }
        alone
    }

    /// Runs `step`'s lift to its end; whether every tick of it carried a
    /// shift.
    fn run_lift(p: &mut Planner, mut step: Step) -> (Step, bool) {
        let mut tick = 1;
        let mut carried = true;
        while let Stage::Up {
            from,
            ticks,
            done,
            carry,
        } = step.next.clone()
        {
            carried &= carry.is_some();
            step = p.up(tick, &from, ticks, done, carry);
            tick += 1;
            assert!(tick < 20);
        }
        (step, carried)
    }

    #[test]
    fn the_next_pentapod_leg_lifts_while_the_standing_legs_shift_the_body() {
        let (mut p, target) = landed_lf();
        let before = p.feet;
        // The same shift on its own, for comparison.
        let alone = shifted_alone(&p, &target, |_| {});
        let step = p.await_level(0, 1, 0, Some(&target), true);
        // LF stands again; RR, next in the order, lifts on the same tick.
        assert_eq!(p.steps(), 1);
        assert_eq!(p.swing, set_of(&[LegId::RR]));
        let rr = LegId::RR.index();
        let (step, _) = run_lift(&mut p, step);
        assert!(matches!(
            step.next,
            Stage::Forward { .. } | Stage::Down { .. }
        ));
        // The standing feet were held in the world as the shift alone holds them.
        for leg in LegId::ALL.iter().filter(|l| **l != LegId::RR) {
            let i = leg.index();
            assert!((p.feet[i] - alone.feet[i]).norm() < 1e-9, "{leg}");
            assert!((p.feet[i] - before[i]).norm() > 1e-3, "{leg} moved");
        }
        // RR rose its lift height above its foothold held in the world,
        // where the shift alone puts it (its x: `swing`'s unit test).
        assert!((p.feet[rr].z - alone.feet[rr].z - p.config.lift_m).abs() < 1e-9);
    }

    #[test]
    fn a_middle_leg_lifting_into_the_shift_carries_the_press_of_the_foot_across() {
        // RR has landed; LM, next in the order, lifts into the shift.
        let (mut p, target) = landed(LegId::RR, 1);
        // (Its RM without room for the press: the shift's own feet.)
        let alone = shifted_alone(&p, &target, |a| {
            a.stance_load.pressed_m[LegId::RM.index()] = stance_load::MAX_PRESS_M;
        });
        assert_eq!(alone.pre_presses(), 0);
        let step = p.await_level(0, 1, 0, Some(&target), true);
        assert_eq!(p.swing, set_of(&[LegId::LM]));
        assert_eq!(p.pre_presses(), 1);
        let (_, carried) = run_lift(&mut p, step);
        assert!(carried, "the lift carries the shift");
        // The shift held RM 2 mm deeper than the shift alone, all the way;
        // the other standing feet where the shift alone puts them.
        let rm = LegId::RM.index();
        let lowered = alone.feet[rm] - Vector3::new(0.0, 0.0, stance_load::PRE_PRESS_M);
        assert!(
            (p.feet[rm] - lowered).norm() < 1e-9,
            "{:?} vs {:?}",
            p.feet[rm],
            lowered
        );
        for leg in [LegId::LF, LegId::LR, LegId::RF, LegId::RR] {
            let i = leg.index();
            assert!((p.feet[i] - alone.feet[i]).norm() < 1e-9, "{leg}");
        }
    }

    #[test]
    fn a_stop_wanted_at_the_boundary_shifts_the_body_first() {
        let (mut p, target) = landed_lf();
        p.steering
            .receive(hexapod_ipc::messages::WalkCommand::mode_only(
                1,
                hexapod_ipc::messages::WalkMode::Stop,
            ));
        let step = p.await_level(0, 1, 0, Some(&target), true);
        assert!(matches!(step.next, Stage::Shift { .. }), "{:?}", step.next);
        assert_eq!(p.steps(), 0);
    }

    #[test]
    fn a_tripod_lifts_during_the_shift_only_on_ground_that_proved_smooth() {
        for (surprise_m, carried) in [(0.002, true), (0.015, false)] {
            let mut p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Tripod));
            let group = [LegId::LF, LegId::LR, LegId::RM];
            p.swing = set_of(&group);
            p.pending = set_of(&group);
            for leg in group {
                p.feet[leg.index()].x += 0.03;
            }
            p.chooser.observe_landing(surprise_m);
            let request = p.level_request(0);
            p.stage = Stage::AwaitLevel {
                request_id: request.request_id,
                waited: 0,
            };
            let step = p.await_level(0, 1, 0, Some(&levelled_answer(request)), true);
            assert_eq!(
                matches!(step.next, Stage::Up { .. } | Stage::Forward { .. }),
                carried,
                "{surprise_m}: {:?}",
                step.next
            );
            assert_eq!(
                matches!(step.next, Stage::Shift { .. }),
                !carried,
                "{surprise_m}"
            );
        }
    }
}

//! Messages exchanged through iceoryx2 at the 33 ms tick. Plain `#[repr(C)]`
//! data so that they travel zero-copy between processes.
//!
//! Positions are in the joint frame (see `hexapod_model::ax12`); arrays of 18 are
//! indexed by `hexapod_model::legs::joint_index`, arrays of 6 by
//! `LegId::index`. A `tick` is the servo side's tick counter:
//! every message that answers or refers to a servo state carries the tick of
//! that state, so lockstep and late joiners can be reasoned about.
//!
//! Payloads carry no Rust `bool` or `enum`: a sample written by another
//! binary may hold any bytes, so flags are [`Flag`]s and enums are
//! [`Code`]s, read through checked accessors (see [`crate::wire`]).

use crate::wire::{Code, Flag, InvalidCode};
use crate::wire_enum;
use hexapod_model::legs::{NUM_JOINTS, NUM_LEGS};
use hexapod_model::levelling::Levelled;
use iceoryx2::prelude::ZeroCopySend;
use nalgebra::Vector3;
use serde::Serialize;

/// Marks a tick that never happened (e.g. a servo never read).
pub const NEVER: u64 = u64::MAX;
/// Most servos a command may ask to read in one tick.
pub const MAX_READS: usize = NUM_JOINTS;

wire_enum! {
    /// Which process produces the servo state.
    pub enum ServoSource { Simulator = 0 => "simulator", BusMaster = 1 => "bus" }
}

wire_enum! {
    /// The servo side's clock. In lockstep (a simulator only) its time
    /// stands still until the tick's command arrives, so the controllers
    /// may wait for each other as long as they take; in real time (a real
    /// bus, or a simulator on the wall clock) a late answer misses its tick.
    pub enum ServoClock { RealTime = 0 => "real time", Lockstep = 1 => "lockstep" }
}

wire_enum! {
    /// Phase of a leg in the gait cycle.
    pub enum LegPhase {
        Stance = 0 => "stance",
        Up = 1 => "up",
        Forward = 2 => "forward",
        Down = 3 => "down",
        /// Body moving to the levelled pose, all feet in place.
        BodyShift = 4 => "body-shift",
    }
}

wire_enum! {
    /// What the gait planner is doing as a whole.
    pub enum GaitMode {
        /// Standing up from the posture the servos report.
        Starting = 0 => "starting",
        /// Holding the default stance while the contact detector calibrates.
        Calibrating = 1 => "calibrating",
        Walking = 2 => "walking",
        /// A servo reported a sagging supply or overheating: walking has
        /// stopped, the body is lowered onto the ground and held there.
        Resting = 3 => "resting",
        /// A stop (or a zero velocity) was commanded: every foot down, the
        /// body held where it is.
        Standing = 4 => "standing",
        /// A sit was commanded: the body lowered towards the ground and
        /// held there, until a stand.
        Sitting = 5 => "sitting",
    }
}

wire_enum! {
    /// What a [`WalkCommand`] asks for.
    pub enum WalkMode {
        /// Walk at the command's velocity (a zero velocity stands still).
        Walk = 0 => "walk",
        /// Finish the step in progress, then stand still.
        Stop = 1 => "stop",
        /// Finish the step in progress, then lower the body and hold it.
        Sit = 2 => "sit",
        /// Raise a sitting body back to its stance height, then stand still.
        Stand = 3 => "stand",
    }
}

wire_enum! {
    /// The gait a planner runs.
    pub enum GaitKind {
        /// Contact sensing and body levelling (the paper's method).
        Adaptive = 0 => "adaptive",
        /// Open loop: every foot to the nominal height (the paper's baseline).
        Regular = 1 => "regular",
        /// Two legs in opposite corners swing at a time, each lowered until
        /// its own contact; levelling after each pair lands.
        Ripple = 2 => "ripple",
        /// Three legs swing at a time (LF-LR-RM, RF-RR-LM), each lowered
        /// until its own contact; levelling after each tripod lands.
        Tripod = 3 => "tripod",
        /// Pentapod, ripple or tripod, chosen from the fresh reads the servo
        /// side delivers and how rough the ground has proven.
        Auto = 4 => "auto",
        /// Open-loop tripod: the baseline for the tactile one.
        RegularTripod = 5 => "regular-tripod",
    }
}

/// What is known about one servo after a tick.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct ServoReading {
    /// Tick of the last successful read of present position and load, or [`NEVER`].
    pub last_read_tick: u64,
    /// Microseconds from the start of the tick's goal write to the moment present
    /// position was sampled (0 if unknown).
    pub sampled_after_goal_us: u32,
    /// Goal position in force (after quantisation and clamping).
    pub goal_units: u16,
    /// Present position at the last read.
    pub present_units: u16,
    /// Present Load register at the last read (AX-12A encoding, see `ax12::decode_load`).
    pub load_raw: u16,
    /// Error bits of the servo's last status packet (Protocol 1.0 layout).
    pub status_error_bits: u8,
    /// Present Voltage at the last read, in 0.1 V (0 if never read).
    pub voltage_dv: u8,
    /// Present Temperature at the last read, in degrees Celsius.
    pub temperature_c: u8,
    /// Read in this tick: present and load are new.
    pub fresh: Flag,
    /// The servo's torque is enabled.
    pub torque_enabled: Flag,
    /// The servo stopped answering: no good reply in several ticks in a
    /// row that tried to read it (the bus master's "stopped answering"; a
    /// single lost reply is line noise and is not this), or it was missing
    /// at start. Cleared by its next good reply.
    pub unresponsive: Flag,
}

impl ServoReading {
    /// A servo never read: no position, load or health yet, torque on,
    /// not (yet) known to be unresponsive. Sides that know more at start
    /// (the bus master: centre goals, torque off) override fields with
    /// struct update syntax, so a new field needs a value only here.
    pub const fn unread() -> Self {
        Self {
            last_read_tick: NEVER,
            sampled_after_goal_us: 0,
            goal_units: 0,
            present_units: 0,
            load_raw: 0,
            status_error_bits: 0,
            voltage_dv: 0,
            temperature_c: 0,
            fresh: Flag::FALSE,
            torque_enabled: Flag::TRUE,
            unresponsive: Flag::FALSE,
        }
    }

    /// A servo read in `tick`: fresh, torque on, no error bits, with the
    /// goal in force and what the read returned.
    pub const fn read_at(
        tick: u64,
        goal_units: u16,
        present_units: u16,
        load_raw: u16,
        voltage_dv: u8,
        temperature_c: u8,
    ) -> Self {
        Self {
            last_read_tick: tick,
            sampled_after_goal_us: 0,
            goal_units,
            present_units,
            load_raw,
            status_error_bits: 0,
            voltage_dv,
            temperature_c,
            fresh: Flag::TRUE,
            torque_enabled: Flag::TRUE,
            unresponsive: Flag::FALSE,
        }
    }

    /// Ticks since the last read, or `None` if never read.
    pub fn age_ticks(&self, now_tick: u64) -> Option<u64> {
        (self.last_read_tick != NEVER).then(|| now_tick.saturating_sub(self.last_read_tick))
    }

    /// Present voltage at the last read, in volts.
    pub fn voltage_v(&self) -> f64 {
        f64::from(self.voltage_dv) / 10.0
    }

    /// Goal minus present, in units: the paper's position error.
    pub fn error_units(&self) -> i32 {
        i32::from(self.goal_units) - i32::from(self.present_units)
    }
}

/// The servo side's state after a tick: published once per tick by the
/// simulator or the bus master, with history, so late joiners get it at once.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct ServoState {
    pub tick: u64,
    /// Servo-side clock: simulated time, or wall time since the bus master started.
    pub time_s: f64,
    /// Tick of the command whose goals are in force, or [`NEVER`].
    pub command_tick: u64,
    pub source: Code<ServoSource>,
    /// Whether the servo side waits for the controllers (only a lockstep
    /// simulator says so; a bus master never does).
    pub clock: Code<ServoClock>,
    /// Servos refreshed in this tick.
    pub reads_this_tick: u8,
    pub servos: [ServoReading; NUM_JOINTS],
}

impl ServoState {
    /// The goals in force, radians in the joint frame (what the servos are
    /// driven to this tick, to the unit they were written in).
    pub fn goals_in_force_rad(&self) -> [f64; NUM_JOINTS] {
        std::array::from_fn(|j| hexapod_model::ax12::units_to_rad(self.servos[j].goal_units))
    }
}

/// Goals for all 18 servos and the servos to read on the next tick.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct JointCommand {
    /// Tick of the servo state this command answers. In lockstep the
    /// simulator advances only with the command of its current tick.
    pub tick: u64,
    /// Goal angles in the joint frame. NaN or out-of-range goals are refused
    /// per servo by the servo side, which then keeps the previous goal.
    pub goal_rad: [f32; NUM_JOINTS],
    /// Joint indices to read on the next tick, most important first.
    pub read_list: [u8; MAX_READS],
    pub read_count: u8,
    /// Bit i set: torque of joint i off (the servo goes limp).
    pub relax_mask: u32,
    /// Per joint, the most drive it may give, in the Torque Limit
    /// register's units (1..=1023 of full drive); the servo side never
    /// goes above the robot file's limit. `JointCommand::new` leaves every
    /// joint at full drive; a gait caps a swing femur so that a foot met
    /// late is pressed no harder than the cap. 0 is refused (torque off is
    /// `relax_mask`'s job): the previous limit is kept. The servo sides'
    /// rule: `hexapod_dynamixel::torque_limit`.
    pub torque_limit_units: [u16; NUM_JOINTS],
    /// Process that sent it (a restarted planner shows as a new one).
    pub sender_pid: u32,
}

impl JointCommand {
    /// The requested read list.
    pub fn reads(&self) -> &[u8] {
        &self.read_list[..usize::from(self.read_count).min(MAX_READS)]
    }

    /// A command holding the given goals, reading the listed joints.
    pub fn new(tick: u64, goal_rad: [f32; NUM_JOINTS], reads: &[u8]) -> Self {
        let mut read_list = [0u8; MAX_READS];
        let count = reads.len().min(MAX_READS);
        read_list[..count].copy_from_slice(&reads[..count]);
        Self {
            tick,
            goal_rad,
            read_list,
            read_count: count as u8,
            relax_mask: 0,
            torque_limit_units: [hexapod_model::ax12::MAX_TORQUE_LIMIT_UNITS; NUM_JOINTS],
            sender_pid: std::process::id(),
        }
    }
}

/// The contact detector's calibration (paper eq. 1), published with history
/// so that a process starting or restarting later gets it.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct ContactCalibration {
    /// Tick at which calibration finished.
    pub tick: u64,
    /// Femur error of each leg in the default stance.
    pub default_error_units: [f32; NUM_LEGS],
    /// e_thr: the mean of `default_error_units`.
    pub mean_error_units: f32,
    /// Factor on e_thr that contact detection uses.
    pub threshold_factor: f32,
}

/// Contact of one leg as the contact detector sees it.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct LegContact {
    /// Tick at which contact was declared, or [`NEVER`].
    pub contact_tick: u64,
    /// Femur error at the last read.
    pub femur_error_units: f32,
    /// Foot position (body frame) by forward kinematics from the present
    /// angles at contact.
    pub foot_body_m: [f32; 3],
    /// The leg is in its down phase and being watched.
    pub watching: Flag,
    pub in_contact: Flag,
    /// The femur error was read in this tick.
    pub error_fresh: Flag,
    /// Watching, not in contact, and the last reading was over the
    /// contact margin at a fast step, where the free femur's speed scatters
    /// its error: the gait holds the leg until the next reading confirms
    /// the contact or clears it.
    pub suspect: Flag,
}

/// The contact detector's output, once per tick.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct ContactState {
    pub tick: u64,
    pub calibrated: Flag,
    /// Threshold in use: factor times e_thr.
    pub threshold_units: f32,
    pub legs: [LegContact; NUM_LEGS],
}

/// What the gait planner is doing, once per tick.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct GaitState {
    pub tick: u64,
    /// Completed leg cycles since start.
    pub steps: u64,
    /// Commanded elevation of each foot over its last foothold.
    pub leg_elevation_m: [f32; NUM_LEGS],
    pub phases: [Code<LegPhase>; NUM_LEGS],
    /// Leg in swing, or 255 for none.
    pub active_leg: u8,
    pub mode: Code<GaitMode>,
    pub gait: Code<GaitKind>,
}

impl GaitState {
    /// Phase of leg `index` (0-5).
    pub fn phase(&self, index: usize) -> Result<LegPhase, InvalidCode> {
        self.phases[index].get()
    }

    /// The planner's mode; a byte naming no mode is an error.
    pub fn mode(&self) -> Result<GaitMode, InvalidCode> {
        self.mode.get()
    }
}

/// Footholds sent to the leveller after a leg has landed.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct LevelRequest {
    pub request_id: u64,
    pub tick: u64,
    /// Foot positions in the current body frame.
    pub feet_body_m: [[f32; 3]; NUM_LEGS],
    /// Body height above the fitted plane to aim for (paper: 0.1 m).
    pub body_height_m: f32,
}

/// The leveller's answer: the new body pose relative to the current one and
/// the foot positions in the new body frame (paper eqs. 2-8).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct BodyTarget {
    pub request_id: u64,
    /// Plane z = a x + b y + c through the footholds, current body frame.
    pub plane_abc: [f32; 3],
    /// Rotation of the new body frame, row-major.
    pub rotation: [[f32; 3]; 3],
    pub translation_m: [f32; 3],
    pub feet_body_m: [[f32; 3]; NUM_LEGS],
}

/// A body velocity to walk at, from an operator (teleop, the trial's
/// operator). The gait applies the latest command at its next step
/// boundary, scaled down to what the legs can reach, and reports what it
/// achieves in [`WalkStatus`]. Velocities are in the body frame.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct WalkCommand {
    /// Raised by the sender with every new command.
    pub seq: u64,
    /// Forward, m/s.
    pub vx_m_s: f32,
    /// Left, m/s.
    pub vy_m_s: f32,
    /// Counter-clockwise seen from above, rad/s.
    pub yaw_rate_rad_s: f32,
    pub mode: Code<WalkMode>,
    /// The servo tick (`ServoState::tick`) from which the gait takes this
    /// command, or [`NEVER`]: as soon as it arrives (a person's teleop).
    /// Only a sender whose ticks are the servo side's stamps it: the
    /// trial's operator beside a lockstep simulator, whose truth carries
    /// the servo side's tick numbers.
    pub at_tick: u64,
    /// The tick the sender's next command will be stamped for, or
    /// [`NEVER`] (no promise). A lockstep simulator's time stands still
    /// while the gait waits, so the gait waits for a promised command:
    /// an operator's commands then take effect at the same tick however
    /// busy the machine is.
    pub next_at_tick: u64,
}

/// A walk command that makes no sense.
#[derive(Debug, Clone, PartialEq)]
pub enum WalkCommandError {
    /// A velocity is NaN or infinite.
    NotFinite {
        field: &'static str,
        value: f32,
    },
    Mode(InvalidCode),
    /// A promised next tick that is not after the command's own.
    Promise {
        at_tick: u64,
        next_at_tick: u64,
    },
}

impl std::fmt::Display for WalkCommandError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WalkCommandError::NotFinite { field, value } => {
                write!(
                    f,
                    "walk command: {field} must be a finite number, got {value}"
                )
            }
            WalkCommandError::Mode(e) => write!(f, "walk command: {e}"),
            WalkCommandError::Promise {
                at_tick,
                next_at_tick,
            } => write!(
                f,
                "walk command: its next command is promised for tick {next_at_tick}, which is not after its own tick {}",
                if *at_tick == NEVER {
                    "(none: unstamped)".to_string()
                } else {
                    at_tick.to_string()
                }
            ),
        }
    }
}

impl std::error::Error for WalkCommandError {}

impl WalkCommand {
    /// Walk at (vx, vy, yaw rate); NaN or infinite values are refused.
    pub fn walk(
        seq: u64,
        vx_m_s: f32,
        vy_m_s: f32,
        yaw_rate_rad_s: f32,
    ) -> Result<Self, WalkCommandError> {
        Self {
            seq,
            vx_m_s,
            vy_m_s,
            yaw_rate_rad_s,
            mode: WalkMode::Walk.into(),
            at_tick: NEVER,
            next_at_tick: NEVER,
        }
        .checked()
    }

    /// The command stamped for servo tick `at_tick`, with the promise of
    /// the next one at `next_at_tick` (see the fields).
    pub fn stamped(self, at_tick: u64, next_at_tick: u64) -> Self {
        Self {
            at_tick,
            next_at_tick,
            ..self
        }
    }

    /// Stop, sit or stand (velocity zero); `Walk` here is a zero velocity.
    pub fn mode_only(seq: u64, mode: WalkMode) -> Self {
        Self {
            seq,
            vx_m_s: 0.0,
            vy_m_s: 0.0,
            yaw_rate_rad_s: 0.0,
            mode: mode.into(),
            at_tick: NEVER,
            next_at_tick: NEVER,
        }
    }

    /// The command as sent, if every field makes sense (a sample from
    /// another binary may hold any bytes).
    pub fn checked(self) -> Result<Self, WalkCommandError> {
        for (field, value) in [
            ("vx_m_s", self.vx_m_s),
            ("vy_m_s", self.vy_m_s),
            ("yaw_rate_rad_s", self.yaw_rate_rad_s),
        ] {
            if !value.is_finite() {
                return Err(WalkCommandError::NotFinite { field, value });
            }
        }
        self.mode.get().map_err(WalkCommandError::Mode)?;
        // An unstamped command is "now", so it can promise nothing.
        if self.next_at_tick != NEVER
            && (self.at_tick == NEVER || self.next_at_tick <= self.at_tick)
        {
            return Err(WalkCommandError::Promise {
                at_tick: self.at_tick,
                next_at_tick: self.next_at_tick,
            });
        }
        Ok(self)
    }

    /// The mode; a byte naming no mode is an error.
    pub fn mode(&self) -> Result<WalkMode, InvalidCode> {
        self.mode.get()
    }
}

/// What the gait makes of the walk commands, once per tick.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct WalkStatus {
    pub tick: u64,
    /// `seq` of the command in force, or [`NEVER`] (none yet: walking
    /// straight ahead at the default pace).
    pub command_seq: u64,
    /// The velocity in force since the last step boundary, after scaling
    /// to the legs' reach (body frame); its yaw rate includes the robot
    /// file's yaw trim.
    pub commanded_vx_m_s: f32,
    pub commanded_vy_m_s: f32,
    pub commanded_yaw_rate_rad_s: f32,
    /// The body's motion over the last leg cycles, from leg odometry
    /// (body frame).
    pub achieved_vx_m_s: f32,
    pub achieved_vy_m_s: f32,
    pub achieved_yaw_rate_rad_s: f32,
    /// Heading the gait holds (the commanded yaw rate, trim included,
    /// integrated), and its
    /// estimate of the heading from leg odometry, since start.
    pub target_heading_rad: f32,
    pub estimated_heading_rad: f32,
    /// Feet left out of the last odometry fit as slipped (bit per leg).
    pub slipped_mask: u8,
    pub mode: Code<GaitMode>,
}

impl WalkStatus {
    /// The planner's mode; a byte naming no mode is an error.
    pub fn mode(&self) -> Result<GaitMode, InvalidCode> {
        self.mode.get()
    }
}

/// The simulator's ground truth. For the monitor, judges and tests only:
/// no controller may read it.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct SimTruth {
    pub tick: u64,
    pub time_s: f64,
    pub body_position_m: [f64; 3],
    /// Unit quaternion x, y, z, w.
    pub body_orientation_xyzw: [f64; 4],
    pub body_velocity_m_s: [f32; 3],
    /// Normal contact force on each foot, world frame, averaged over the tick.
    pub foot_force_n: [[f32; 3]; NUM_LEGS],
    /// Torque each servo applied, averaged over the tick.
    pub servo_torque_nm: [f32; NUM_JOINTS],
    /// True joint angles (not quantised).
    pub joint_angle_rad: [f32; NUM_JOINTS],
    pub foot_contact: [Flag; NUM_LEGS],
    /// Any part of the body plate touches the terrain.
    pub body_contact: Flag,
    /// Any leg link other than a foot touches the terrain.
    pub shin_contact: Flag,
    /// How far each foot that touched the terrain at both ends of the tick
    /// moved horizontally in it: its slide (rolling moves the centre a
    /// twentieth of a millimetre a tick).
    pub foot_slip_m: [f32; NUM_LEGS],
    /// Each foot's centre in the world at the end of the tick.
    pub foot_position_m: [[f32; 3]; NUM_LEGS],
    /// The fewest feet down in any physics step of the tick (a foot is
    /// down until the terrain has not pushed on it for 15 ms): support as
    /// the judge counts it, so that a foot that lets go inside a tick is
    /// seen (`foot_contact` is the last step's).
    pub fewest_feet_down: u8,
}

impl SimTruth {
    /// Tick `tick` of a robot at rest: level at the origin, every foot in
    /// contact and unloaded, nothing else touching. The base that judge and
    /// operator tests change one field of.
    pub fn at_rest(tick: u64) -> Self {
        Self {
            tick,
            time_s: tick as f64 * hexapod_model::TICK_S,
            body_position_m: [0.0; 3],
            body_orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            body_velocity_m_s: [0.0; 3],
            foot_force_n: [[0.0; 3]; NUM_LEGS],
            servo_torque_nm: [0.0; NUM_JOINTS],
            joint_angle_rad: [0.0; NUM_JOINTS],
            foot_contact: [true.into(); NUM_LEGS],
            body_contact: false.into(),
            shin_contact: false.into(),
            foot_slip_m: [0.0; NUM_LEGS],
            foot_position_m: [[0.0; 3]; NUM_LEGS],
            fewest_feet_down: NUM_LEGS as u8,
        }
    }
}

/// Timing of a service, published by every process once per tick it handles,
/// so the monitor can show it without touching the service.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct ServiceStats {
    pub tick: u64,
    pub pid: u32,
    /// Processing time of the last tick.
    pub last_cycle_us: u32,
    pub max_cycle_us: u32,
    /// Ticks that took longer than the period.
    pub late_ticks: u64,
    pub uptime_s: f64,
}

impl BodyTarget {
    /// The message that carries this answer to the gait planner.
    pub fn from_levelled(l: &Levelled, request_id: u64) -> Self {
        let r = l.rotation;
        BodyTarget {
            request_id,
            plane_abc: [l.plane.a as f32, l.plane.b as f32, l.plane.c as f32],
            rotation: std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)] as f32)),
            translation_m: [
                l.translation.x as f32,
                l.translation.y as f32,
                l.translation.z as f32,
            ],
            feet_body_m: std::array::from_fn(|i| {
                let p = l.feet.get(i).copied().unwrap_or_else(Vector3::zeros);
                [p.x as f32, p.y as f32, p.z as f32]
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_walk_command_with_nan_or_infinity_is_refused_by_name() {
        let e = WalkCommand::walk(1, 0.01, f32::NAN, 0.0).unwrap_err();
        assert!(
            e.to_string().contains("vy_m_s must be a finite number"),
            "{e}"
        );
        let e = WalkCommand::walk(1, 0.0, 0.0, f32::INFINITY).unwrap_err();
        assert!(e.to_string().contains("yaw_rate_rad_s"), "{e}");
        let ok = WalkCommand::walk(2, 0.02, -0.01, 0.1).unwrap();
        assert_eq!(ok.mode(), Ok(WalkMode::Walk));
    }

    #[test]
    fn a_walk_command_whose_mode_byte_names_nothing_is_refused() {
        let mut c = WalkCommand::mode_only(3, WalkMode::Sit);
        assert_eq!(c.checked().unwrap().mode(), Ok(WalkMode::Sit));
        c.mode = Code::from_raw(200);
        assert!(matches!(c.checked(), Err(WalkCommandError::Mode(_))));
        let ok = WalkCommand::mode_only(4, WalkMode::Stop);
        assert_eq!(ok.stamped(16, 31).checked(), Ok(ok.stamped(16, 31)));
        assert_eq!(ok.stamped(16, NEVER).checked(), Ok(ok.stamped(16, NEVER)));
        for (at, next) in [(16, 16), (16, 3), (NEVER, 31)] {
            let e = ok.stamped(at, next).checked().unwrap_err();
            assert!(e.to_string().contains("promised for tick"), "{e}");
        }
    }
}

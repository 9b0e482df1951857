//! Every IPC message as it goes to Foxglove and into recordings: protobuf
//! through the SDK's `Encode` derive, so each channel carries its schema (a
//! FileDescriptorSet) and any reader can decode it. Field names are those of
//! `hexapod_ipc::messages`; flags become bools, enum codes their labels, and
//! nested arrays (which protobuf has not) lists of `Vec3`.
//!
//! Each conversion destructures its message completely, so a field added to
//! a message fails to compile here until the recording carries it too.

use foxglove::Encode;
use hexapod_ipc::messages::{
    BodyTarget, ContactCalibration, ContactState, GaitState, JointCommand, LegContact,
    LevelRequest, ServiceStats, ServoReading, ServoState, SimTruth,
};
use hexapod_ipc::wire::{Code, WireEnum};

/// The label of a code, or `invalid:N` for a byte that names nothing (the
/// recording keeps what was sent).
fn label<E: WireEnum>(code: Code<E>) -> String {
    match code.get() {
        Ok(v) => v.label().to_string(),
        Err(_) => format!("invalid:{}", code.raw()),
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Encode)]
pub struct Vec3 {
    pub x: f32,
    pub y: f32,
    pub z: f32,
}

impl From<[f32; 3]> for Vec3 {
    fn from([x, y, z]: [f32; 3]) -> Self {
        Vec3 { x, y, z }
    }
}

#[derive(Debug, Clone, PartialEq, Encode)]
pub struct ServoReadingRec {
    pub last_read_tick: u64,
    pub goal_units: u16,
    pub present_units: u16,
    pub load_raw: u16,
    pub status_error_bits: u8,
    pub voltage_dv: u8,
    pub temperature_c: u8,
    pub fresh: bool,
    pub torque_enabled: bool,
    pub unresponsive: bool,
}

impl From<&ServoReading> for ServoReadingRec {
    fn from(r: &ServoReading) -> Self {
        let ServoReading {
            last_read_tick,
            sampled_after_goal_us: _,
            goal_units,
            present_units,
            load_raw,
            status_error_bits,
            voltage_dv,
            temperature_c,
            fresh,
            torque_enabled,
            unresponsive,
        } = *r;
        ServoReadingRec {
            last_read_tick,
            goal_units,
            present_units,
            load_raw,
            status_error_bits,
            voltage_dv,
            temperature_c,
            fresh: fresh.get(),
            torque_enabled: torque_enabled.get(),
            unresponsive: unresponsive.get(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Encode)]
pub struct ServoStateRec {
    pub tick: u64,
    pub time_s: f64,
    pub command_tick: u64,
    pub source: String,
    pub clock: String,
    pub reads_this_tick: u8,
    pub servos: Vec<ServoReadingRec>,
}

impl From<&ServoState> for ServoStateRec {
    fn from(s: &ServoState) -> Self {
        let ServoState {
            tick,
            time_s,
            command_tick,
            source,
            clock,
            reads_this_tick,
            servos,
        } = s;
        ServoStateRec {
            tick: *tick,
            time_s: *time_s,
            command_tick: *command_tick,
            source: label(*source),
            clock: label(*clock),
            reads_this_tick: *reads_this_tick,
            servos: servos.iter().map(ServoReadingRec::from).collect(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Encode)]
pub struct JointCommandRec {
    pub tick: u64,
    pub goal_rad: Vec<f32>,
    /// Only the requested reads (`read_list[..read_count]`).
    pub reads: Vec<u8>,
    pub relax_mask: u32,
    pub torque_limit_units: Vec<u16>,
    pub sender_pid: u32,
}

impl From<&JointCommand> for JointCommandRec {
    fn from(c: &JointCommand) -> Self {
        let JointCommand {
            tick,
            goal_rad,
            read_list: _,
            read_count: _,
            relax_mask,
            torque_limit_units,
            sender_pid,
        } = c;
        JointCommandRec {
            tick: *tick,
            goal_rad: goal_rad.to_vec(),
            reads: c.reads().to_vec(),
            relax_mask: *relax_mask,
            torque_limit_units: torque_limit_units.to_vec(),
            sender_pid: *sender_pid,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Encode)]
pub struct ContactCalibrationRec {
    pub tick: u64,
    pub default_error_units: Vec<f32>,
    pub mean_error_units: f32,
    pub threshold_factor: f32,
}

impl From<&ContactCalibration> for ContactCalibrationRec {
    fn from(c: &ContactCalibration) -> Self {
        let ContactCalibration {
            tick,
            default_error_units,
            mean_error_units,
            threshold_factor,
        } = c;
        ContactCalibrationRec {
            tick: *tick,
            default_error_units: default_error_units.to_vec(),
            mean_error_units: *mean_error_units,
            threshold_factor: *threshold_factor,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Encode)]
pub struct LegContactRec {
    pub contact_tick: u64,
    pub femur_error_units: f32,
    pub foot_body_m: Vec3,
    pub watching: bool,
    pub in_contact: bool,
    pub error_fresh: bool,
    pub suspect: bool,
}

impl From<&LegContact> for LegContactRec {
    fn from(l: &LegContact) -> Self {
        let LegContact {
            contact_tick,
            femur_error_units,
            foot_body_m,
            watching,
            in_contact,
            error_fresh,
            suspect,
        } = *l;
        LegContactRec {
            contact_tick,
            femur_error_units,
            foot_body_m: foot_body_m.into(),
            watching: watching.get(),
            in_contact: in_contact.get(),
            error_fresh: error_fresh.get(),
            suspect: suspect.get(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Encode)]
pub struct ContactStateRec {
    pub tick: u64,
    pub calibrated: bool,
    pub threshold_units: f32,
    pub legs: Vec<LegContactRec>,
}

impl From<&ContactState> for ContactStateRec {
    fn from(c: &ContactState) -> Self {
        let ContactState {
            tick,
            calibrated,
            threshold_units,
            legs,
        } = c;
        ContactStateRec {
            tick: *tick,
            calibrated: calibrated.get(),
            threshold_units: *threshold_units,
            legs: legs.iter().map(LegContactRec::from).collect(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Encode)]
pub struct GaitStateRec {
    pub tick: u64,
    pub steps: u64,
    pub leg_elevation_m: Vec<f32>,
    pub phases: Vec<String>,
    pub active_leg: u8,
    pub mode: String,
    pub gait: String,
}

impl From<&GaitState> for GaitStateRec {
    fn from(g: &GaitState) -> Self {
        let GaitState {
            tick,
            steps,
            leg_elevation_m,
            phases,
            active_leg,
            mode,
            gait,
        } = g;
        GaitStateRec {
            tick: *tick,
            steps: *steps,
            leg_elevation_m: leg_elevation_m.to_vec(),
            phases: phases.iter().map(|p| label(*p)).collect(),
            active_leg: *active_leg,
            mode: label(*mode),
            gait: label(*gait),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Encode)]
pub struct LevelRequestRec {
    pub request_id: u64,
    pub tick: u64,
    pub feet_body_m: Vec<Vec3>,
    pub body_height_m: f32,
}

impl From<&LevelRequest> for LevelRequestRec {
    fn from(r: &LevelRequest) -> Self {
        let LevelRequest {
            request_id,
            tick,
            feet_body_m,
            body_height_m,
        } = r;
        LevelRequestRec {
            request_id: *request_id,
            tick: *tick,
            feet_body_m: feet_body_m.iter().map(|&p| p.into()).collect(),
            body_height_m: *body_height_m,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Encode)]
pub struct BodyTargetRec {
    pub request_id: u64,
    pub plane_abc: Vec<f32>,
    /// Rows of the rotation matrix.
    pub rotation: Vec<Vec3>,
    pub translation_m: Vec3,
    pub feet_body_m: Vec<Vec3>,
}

impl From<&BodyTarget> for BodyTargetRec {
    fn from(t: &BodyTarget) -> Self {
        let BodyTarget {
            request_id,
            plane_abc,
            rotation,
            translation_m,
            feet_body_m,
        } = t;
        BodyTargetRec {
            request_id: *request_id,
            plane_abc: plane_abc.to_vec(),
            rotation: rotation.iter().map(|&r| r.into()).collect(),
            translation_m: (*translation_m).into(),
            feet_body_m: feet_body_m.iter().map(|&p| p.into()).collect(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Encode)]
pub struct SimTruthRec {
    pub tick: u64,
    pub time_s: f64,
    pub body_position_m: Vec<f64>,
    pub body_orientation_xyzw: Vec<f64>,
    pub body_velocity_m_s: Vec3,
    pub foot_force_n: Vec<Vec3>,
    pub servo_torque_nm: Vec<f32>,
    pub joint_angle_rad: Vec<f32>,
    pub foot_contact: Vec<bool>,
    pub body_contact: bool,
    pub shin_contact: bool,
    pub foot_slip_m: Vec<f32>,
    pub foot_position_m: Vec<Vec3>,
    pub fewest_feet_down: u8,
}

impl From<&SimTruth> for SimTruthRec {
    fn from(t: &SimTruth) -> Self {
        let SimTruth {
            tick,
            time_s,
            body_position_m,
            body_orientation_xyzw,
            body_velocity_m_s,
            foot_force_n,
            servo_torque_nm,
            joint_angle_rad,
            foot_contact,
            body_contact,
            shin_contact,
            foot_slip_m,
            foot_position_m,
            fewest_feet_down,
        } = t;
        SimTruthRec {
            tick: *tick,
            time_s: *time_s,
            body_position_m: body_position_m.to_vec(),
            body_orientation_xyzw: body_orientation_xyzw.to_vec(),
            body_velocity_m_s: (*body_velocity_m_s).into(),
            foot_force_n: foot_force_n.iter().map(|&f| f.into()).collect(),
            servo_torque_nm: servo_torque_nm.to_vec(),
            joint_angle_rad: joint_angle_rad.to_vec(),
            foot_contact: foot_contact.iter().map(|c| c.get()).collect(),
            body_contact: body_contact.get(),
            shin_contact: shin_contact.get(),
            foot_slip_m: foot_slip_m.to_vec(),
            foot_position_m: foot_position_m.iter().map(|&p| p.into()).collect(),
            fewest_feet_down: *fewest_feet_down,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Encode)]
pub struct ServiceStatsRec {
    pub tick: u64,
    pub pid: u32,
    pub last_cycle_us: u32,
    pub max_cycle_us: u32,
    pub late_ticks: u64,
    pub uptime_s: f64,
}

impl From<&ServiceStats> for ServiceStatsRec {
    fn from(s: &ServiceStats) -> Self {
        let ServiceStats {
            tick,
            pid,
            last_cycle_us,
            max_cycle_us,
            late_ticks,
            uptime_s,
        } = *s;
        ServiceStatsRec {
            tick,
            pid,
            last_cycle_us,
            max_cycle_us,
            late_ticks,
            uptime_s,
        }
    }
}

//! AX-12A unit conversions and the servo's drive parameters.
//!
//! Positions are in servo units: 0..=1023 over 300 degrees, 512 at the centre.
//! We take 1024 units per 300 degrees so that unit 512 is exactly 0 rad; the
//! manual's "0.29 degree per unit" is that figure rounded.
//!
//! All positions exchanged between processes are in the *joint frame*: 512 is
//! the kinematic zero of the joint and increasing units turn the joint in its
//! positive direction. The bus master maps joint-frame units to a real servo's
//! raw units with the offset and direction of the robot file; the simulator
//! needs no mapping.

use crate::config::{self, Invalid};
use serde::{Deserialize, Serialize};

/// Highest position the AX-12A accepts.
pub const MAX_POSITION_UNITS: u16 = 1023;
/// Full drive in the Torque Limit register (1/1023 of full drive a unit).
pub const MAX_TORQUE_LIMIT_UNITS: u16 = 1023;
/// Unit that corresponds to 0 rad.
pub const CENTRE_UNITS: u16 = 512;
/// Radians per position unit: 300 degrees over 1024 units.
pub const RAD_PER_UNIT: f64 = (300.0 / 1024.0) * std::f64::consts::PI / 180.0;
/// Magnitude bits of the present-load register (bit 10 is the direction).
pub const LOAD_MAGNITUDE_MASK: u16 = 0x3FF;
/// Direction bit of the present-load register: set when the load is clockwise,
/// that is, when the drive pushes towards decreasing position units.
pub const LOAD_CW_BIT: u16 = 0x400;

/// Continuous position, in units, of a joint angle (not rounded, not clamped).
pub fn rad_to_units_f64(angle_rad: f64) -> f64 {
    f64::from(CENTRE_UNITS) + angle_rad / RAD_PER_UNIT
}

/// The goal position a servo would hold for this angle: rounded to the nearest
/// unit and clamped to the servo's 0..=1023 range.
pub fn rad_to_units(angle_rad: f64) -> u16 {
    let units = rad_to_units_f64(angle_rad).round();
    units.clamp(0.0, f64::from(MAX_POSITION_UNITS)) as u16
}

/// Joint angle of a position in units.
pub fn units_to_rad(units: u16) -> f64 {
    units_f64_to_rad(f64::from(units))
}

/// Joint angle of a continuous position in units.
pub fn units_f64_to_rad(units: f64) -> f64 {
    (units - f64::from(CENTRE_UNITS)) * RAD_PER_UNIT
}

/// Encodes a drive output as the AX-12A reports it in Present Load: the
/// magnitude in 1/1023 of full drive (about 0.1 % a unit), bit 10 set when the
/// output is clockwise (towards decreasing units). `fraction` is signed, with
/// positive meaning counter-clockwise (towards increasing units).
pub fn encode_load(fraction: f64) -> u16 {
    let magnitude = (fraction.abs().min(1.0) * 1023.0).round() as u16;
    if fraction < 0.0 && magnitude > 0 {
        magnitude | LOAD_CW_BIT
    } else {
        magnitude
    }
}

/// Decodes a Present Load register into a signed fraction of full drive,
/// positive counter-clockwise. Bits above bit 10 are ignored.
pub fn decode_load(raw: u16) -> f64 {
    let magnitude = f64::from(raw & LOAD_MAGNITUDE_MASK) / 1023.0;
    if raw & LOAD_CW_BIT != 0 {
        -magnitude
    } else {
        magnitude
    }
}

/// The drive settings and motor constants of one AX-12A.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoParams {
    /// Torque at zero speed and full drive.
    pub stall_torque_nm: f64,
    /// Speed at full drive and no load.
    pub no_load_speed_rpm: f64,
    /// Dead band around the goal, in units, inside which the drive is off.
    pub compliance_margin_units: u16,
    /// Error, in units, over which the drive ramps up to the torque limit.
    pub compliance_slope_units: u16,
    /// Minimum drive outside the dead band, in 1/1023 of full drive.
    pub punch_units: u16,
    /// Torque Limit register, in 1/1023 of full drive.
    pub torque_limit_units: u16,
    /// Gearbox-reflected rotor inertia about the output shaft. Not published by
    /// the maker; this is an estimate for a 254:1 gearbox on a small cored motor.
    pub armature_kg_m2: f64,
    /// Dry friction of the gearbox at the output shaft (an estimate).
    pub friction_torque_nm: f64,
    /// Nominal supply the servos see.
    pub supply_voltage_v: f64,
    /// Below this supply the gait stops walking and lowers the body (the
    /// servos' Min Voltage Limit register).
    pub min_voltage_v: f64,
    /// Below this supply the monitor warns (a nearly empty battery).
    pub warn_voltage_v: f64,
    /// At or above this temperature the gait stops walking and lowers the
    /// body (the servos' Temperature Limit register).
    pub max_temperature_c: u8,
    /// Temperature of a servo at rest.
    pub ambient_temperature_c: u8,
    /// Gear play at the output shaft, in position units: the output link
    /// moves freely within it whenever the drive's torque reverses. Not
    /// published by the maker; an estimate (see the robot file).
    pub backlash_units: f64,
    /// Standard deviation of the position sensor's noise, in units, before
    /// the reading is rounded to a whole unit (an estimate).
    pub encoder_noise_units: f64,
    /// Seed of the encoder noise: the same seed, the same noise (lockstep
    /// trials stay reproducible).
    pub encoder_noise_seed: u64,
    /// Motor current at stall (datasheet: 1.5 A at 12 V).
    pub stall_current_a: f64,
    /// Thermal resistance from the motor to the air (an estimate).
    pub thermal_resistance_k_per_w: f64,
    /// Heat capacity of what the motor warms (an estimate).
    pub thermal_capacity_j_per_k: f64,
    /// The drive at its torque limit and (nearly) not moving for this long
    /// is an overload (the e-manual: "persistent load exceeds maximum
    /// output"; its duration is not published: an estimate).
    pub overload_time_s: f64,
}

/// A voltage as the Present Voltage register holds it (0.1 V steps, 0..=255).
pub fn voltage_dv(volts: f64) -> u8 {
    (volts * 10.0).round().clamp(0.0, 255.0) as u8
}

impl Default for ServoParams {
    /// The servo of the shipped PhantomX robot file (factory settings).
    fn default() -> Self {
        crate::robot::RobotModel::default().servo
    }
}

impl ServoParams {
    /// No-load speed in rad/s.
    pub fn no_load_speed_rad_s(&self) -> f64 {
        self.no_load_speed_rpm * 2.0 * std::f64::consts::PI / 60.0
    }

    /// Winding resistance: the supply over the stall current (8 ohm).
    pub fn winding_resistance_ohm(&self) -> f64 {
        self.supply_voltage_v / self.stall_current_a
    }

    /// Time constant of the first-order thermal model (R * C).
    pub fn thermal_time_constant_s(&self) -> f64 {
        self.thermal_resistance_k_per_w * self.thermal_capacity_j_per_k
    }

    /// Fraction of full drive that the torque limit allows.
    pub fn torque_limit_fraction(&self) -> f64 {
        f64::from(self.torque_limit_units.min(1023)) / 1023.0
    }

    /// Largest torque the drive may produce (torque limit times stall torque).
    pub fn max_torque_nm(&self) -> f64 {
        self.stall_torque_nm * self.torque_limit_fraction()
    }

    /// Stiffness of the proportional region: full stall torque over the
    /// compliance slope (the datasheet's 1.5 N m over 32 units, ~9.2 N m/rad).
    pub fn stiffness_nm_per_rad(&self) -> f64 {
        self.stall_torque_nm / (f64::from(self.compliance_slope_units.max(1)) * RAD_PER_UNIT)
    }

    /// Back-EMF damping of a DC motor driven by PWM: at full drive its torque
    /// falls linearly from stall at rest to zero at the no-load speed.
    pub fn back_emf_damping_nm_s_per_rad(&self) -> f64 {
        self.stall_torque_nm / self.no_load_speed_rad_s()
    }

    /// Checks the values a robot file may set.
    pub fn validate(&self) -> Result<(), Invalid> {
        config::positive("servo.stall_torque_nm", self.stall_torque_nm)?;
        config::positive("servo.no_load_speed_rpm", self.no_load_speed_rpm)?;
        config::non_negative("servo.armature_kg_m2", self.armature_kg_m2)?;
        config::non_negative("servo.friction_torque_nm", self.friction_torque_nm)?;
        config::positive("servo.supply_voltage_v", self.supply_voltage_v)?;
        config::non_negative("servo.backlash_units", self.backlash_units)?;
        config::non_negative("servo.encoder_noise_units", self.encoder_noise_units)?;
        config::positive("servo.stall_current_a", self.stall_current_a)?;
        config::positive(
            "servo.thermal_resistance_k_per_w",
            self.thermal_resistance_k_per_w,
        )?;
        config::positive(
            "servo.thermal_capacity_j_per_k",
            self.thermal_capacity_j_per_k,
        )?;
        config::positive("servo.overload_time_s", self.overload_time_s)?;
        config::positive("servo.min_voltage_v", self.min_voltage_v)?;
        if !(self.min_voltage_v <= self.warn_voltage_v && self.warn_voltage_v <= 25.5) {
            return Err(Invalid::new(
                "servo.warn_voltage_v",
                format!(
                    "must lie between servo.min_voltage_v ({}) and 25.5 V, got {}",
                    self.min_voltage_v, self.warn_voltage_v
                ),
            ));
        }
        if self.supply_voltage_v > 25.5 {
            return Err(Invalid::new(
                "servo.supply_voltage_v",
                format!(
                    "must be at most 25.5 V (the register's range), got {}",
                    self.supply_voltage_v
                ),
            ));
        }
        if ![2, 4, 8, 16, 32, 64, 128].contains(&self.compliance_slope_units) {
            return Err(Invalid::new(
                "servo.compliance_slope_units",
                format!(
                    "must be one of 2, 4, 8, 16, 32, 64, 128 (the AX-12A's steps), got {}",
                    self.compliance_slope_units
                ),
            ));
        }
        for (key, value) in [
            (
                "servo.compliance_margin_units",
                self.compliance_margin_units,
            ),
            ("servo.punch_units", self.punch_units),
            ("servo.torque_limit_units", self.torque_limit_units),
        ] {
            if value > 1023 {
                return Err(Invalid::new(
                    key,
                    format!("must be at most 1023, got {value}"),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_is_zero_and_ends_are_150_degrees() {
        assert_eq!(rad_to_units(0.0), 512);
        assert!((units_to_rad(512)).abs() < 1e-12);
        // 150 degrees is 512 units away from the centre.
        assert!((units_to_rad(0) + 150f64.to_radians()).abs() < 1e-12);
        assert!((units_to_rad(1023) - 1023.0 * RAD_PER_UNIT + 150f64.to_radians()).abs() < 1e-12);
        // 90 degrees = 307.2 units -> 819 after rounding.
        assert_eq!(rad_to_units(90f64.to_radians()), 819);
        assert_eq!(rad_to_units(-90f64.to_radians()), 205);
    }

    #[test]
    fn goals_are_clamped_to_the_servo_range() {
        assert_eq!(rad_to_units(4.0), 1023);
        assert_eq!(rad_to_units(-4.0), 0);
    }

    #[test]
    fn units_round_trip() {
        for units in [0u16, 1, 200, 511, 512, 513, 900, 1023] {
            assert_eq!(rad_to_units(units_to_rad(units)), units);
        }
    }

    #[test]
    fn load_encoding_matches_the_register_layout() {
        assert_eq!(encode_load(0.0), 0);
        assert_eq!(encode_load(1.0), 1023);
        assert_eq!(encode_load(-1.0), 1023 | 0x400);
        // 10 % counter-clockwise: 102.3 -> 102.
        assert_eq!(encode_load(0.1), 102);
        assert_eq!(encode_load(-0.1), 0x400 + 102);
        assert_eq!(encode_load(2.5), 1023);
        assert!((decode_load(0x400 + 512) + 512.0 / 1023.0).abs() < 1e-12);
        assert!((decode_load(300) - 300.0 / 1023.0).abs() < 1e-12);
    }

    #[test]
    fn default_servo_is_a_9_newton_metre_per_radian_spring() {
        let servo = ServoParams::default();
        // 1.5 N m over 32 * 0.293 deg = 0.1636 rad -> 9.17 N m/rad.
        assert!((servo.stiffness_nm_per_rad() - 9.167).abs() < 0.01);
        // 59 rpm = 6.178 rad/s; 1.5 / 6.178 = 0.2428 N m s/rad.
        assert!((servo.no_load_speed_rad_s() - 6.1785).abs() < 1e-3);
        assert!((servo.back_emf_damping_nm_s_per_rad() - 0.24278).abs() < 1e-4);
        assert!((servo.max_torque_nm() - 1.5).abs() < 1e-12);
        servo.validate().unwrap();
    }

    #[test]
    fn bad_servo_values_are_refused() {
        let servo = ServoParams {
            compliance_slope_units: 30,
            ..ServoParams::default()
        };
        assert_eq!(
            servo.validate().unwrap_err().key,
            "servo.compliance_slope_units"
        );
        let servo = ServoParams {
            stall_torque_nm: f64::NAN,
            ..ServoParams::default()
        };
        assert_eq!(servo.validate().unwrap_err().key, "servo.stall_torque_nm");
    }
}

//! The robot model as data: geometry, masses, joint limits, servo IDs and
//! drive parameters. The shipped PhantomX Mark II file is the default; a robot
//! file only needs the keys it changes.

use crate::ax12::ServoParams;
use crate::config::{self, ConfigError, Invalid};
use crate::kinematics::{LegAngles, LegGeometry};
use crate::legs::{LegId, NUM_LEGS};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Environment variable naming the robot file of a whole system.
pub const ROBOT_ENV: &str = "HEXAPOD_ROBOT";

/// The shipped default robot file.
pub const PHANTOMX_TOML: &str = include_str!("../../data/robots/phantomx-mk2.toml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotModel {
    pub name: String,
    pub geometry: Geometry,
    pub body: Body,
    pub links: Links,
    pub joint_limits: JointLimits,
    pub stance: Stance,
    /// Optional in a robot file: no trim.
    #[serde(default)]
    pub trim: Trim,
    pub servo: ServoParams,
    pub legs: Vec<LegMount>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    pub coxa_length_m: f64,
    pub femur_length_m: f64,
    pub tibia_length_m: f64,
    pub foot_radius_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Body {
    pub size_m: [f64; 3],
    pub mass_kg: f64,
    /// Centre of mass of the body plate from its geometric centre, in the
    /// body frame (battery and electronics placed off centre). Optional, 0.
    #[serde(default)]
    pub com_offset_m: [f64; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Links {
    pub coxa_mass_kg: f64,
    pub femur_mass_kg: f64,
    pub tibia_mass_kg: f64,
    /// Radius of the capsules that stand for the links.
    pub radius_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointLimits {
    pub coxa_deg: [f64; 2],
    pub femur_deg: [f64; 2],
    pub tibia_deg: [f64; 2],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stance {
    /// Horizontal distance from the coxa axis to the foot.
    pub foot_reach_m: f64,
    /// Height of the coxa plane above the feet.
    pub body_height_m: f64,
}

/// The most `trim.yaw_deg_per_m` may ask: a little under what servos off
/// by 10 units (3 deg) could turn at worst, far past a hand calibration's
/// error.
pub const MAX_YAW_TRIM_DEG_PER_M: f64 = 10.0;

/// A correction the operator sets after watching the robot walk.
///
/// A coxa off by a few units turns its foot's stance path by as much, and
/// a robot whose servos are off by up to 3 units (a zero pose set by hand)
/// turns 0.2-2.5 deg per metre walking straight (randomised flat worlds
/// 1-8 of the benchmark). Leg odometry reads the joints through the same
/// calibration and cannot see it; a person watching can.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trim {
    /// Turn added per metre walked forward (backwards the other way),
    /// degrees, counter-clockwise (left) positive: a robot that pulls
    /// 1.5 deg/m to the right wants 1.5.
    #[serde(default)]
    pub yaw_deg_per_m: f64,
}

impl Trim {
    /// The trim in radians per metre walked.
    pub fn yaw_rad_per_m(&self) -> f64 {
        self.yaw_deg_per_m.to_radians()
    }

    /// Finite and within `MAX_YAW_TRIM_DEG_PER_M` either way.
    pub fn validate(&self) -> Result<(), Invalid> {
        Self::validate_yaw(self.yaw_deg_per_m)
    }

    /// `validate` for a yaw trim given on its own (a command line's).
    pub fn validate_yaw(yaw_deg_per_m: f64) -> Result<(), Invalid> {
        config::finite("trim.yaw_deg_per_m", yaw_deg_per_m)?;
        if yaw_deg_per_m.abs() > MAX_YAW_TRIM_DEG_PER_M {
            return Err(Invalid::new(
                "trim.yaw_deg_per_m",
                format!(
                    "must be within +-{MAX_YAW_TRIM_DEG_PER_M} deg/m (a robot that turns more \
                     wants calibrating: hexapod-bus calibrate), got {yaw_deg_per_m}"
                ),
            ));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegMount {
    pub leg: LegId,
    /// Coxa joint in the body frame.
    pub mount_m: [f64; 3],
    /// Direction of the leg at coxa zero, counter-clockwise from body x.
    pub mount_yaw_deg: f64,
    /// Servo IDs of coxa, femur, tibia.
    pub servo_ids: [u8; 3],
    /// Raw units of a real servo at joint zero, minus 512.
    pub servo_offsets_units: [i16; 3],
    /// +1 if raw units grow with the joint angle, -1 if the servo is mirrored.
    pub servo_directions: [i8; 3],
}

impl Default for RobotModel {
    fn default() -> Self {
        let model: RobotModel = config::parse_toml("built-in phantomx-mk2.toml", PHANTOMX_TOML)
            .expect("the shipped robot file parses");
        model.validate().expect("the shipped robot file is valid");
        model
    }
}

impl RobotModel {
    /// Loads a robot file: its keys override those of the default robot.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let source = path.display().to_string();
        let text = config::read_file(path)?;
        Self::from_toml_overrides(&source, &text)
    }

    /// The robot a process runs with: the file given on its command line,
    /// else the one `$HEXAPOD_ROBOT` names (the supervisor sets it for every
    /// process of a system, so they all use the same file), else the
    /// default PhantomX.
    pub fn load_given(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            Some(path) => Self::load(path),
            None => match std::env::var_os(ROBOT_ENV).filter(|p| !p.is_empty()) {
                Some(path) => Self::load(Path::new(&path)),
                None => Ok(Self::default()),
            },
        }
    }

    /// Parses robot-file text whose keys override the default robot's.
    pub fn from_toml_overrides(source: &str, text: &str) -> Result<Self, ConfigError> {
        let overrides: toml::Table = config::parse_toml(source, text)?;
        let mut merged: toml::Table =
            toml::from_str(PHANTOMX_TOML).expect("the shipped robot file parses");
        merge_tables(&mut merged, overrides);
        let model: RobotModel = merged.try_into().map_err(|e: toml::de::Error| {
            ConfigError::new(source, None, e.message().trim().to_string())
        })?;
        model.validate().map_err(|e| e.into_config_error(source))?;
        Ok(model)
    }

    /// A fingerprint of every value of the model (FNV-1a over its TOML), so
    /// that what was measured on one robot file is never reused on another.
    pub fn digest(&self) -> u64 {
        let text = toml::to_string(self).expect("a robot model serialises");
        text.bytes().fold(0xcbf2_9ce4_8422_2325, |hash, byte| {
            (hash ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3)
        })
    }

    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<(), Invalid> {
        let g = &self.geometry;
        config::positive("geometry.coxa_length_m", g.coxa_length_m)?;
        config::positive("geometry.femur_length_m", g.femur_length_m)?;
        config::positive("geometry.tibia_length_m", g.tibia_length_m)?;
        config::positive("geometry.foot_radius_m", g.foot_radius_m)?;
        config::all_positive("body.size_m", &self.body.size_m)?;
        config::positive("body.mass_kg", self.body.mass_kg)?;
        config::all_finite("body.com_offset_m", &self.body.com_offset_m)?;
        config::positive("links.coxa_mass_kg", self.links.coxa_mass_kg)?;
        config::positive("links.femur_mass_kg", self.links.femur_mass_kg)?;
        config::positive("links.tibia_mass_kg", self.links.tibia_mass_kg)?;
        config::positive("links.radius_m", self.links.radius_m)?;
        for (key, [min, max]) in [
            ("joint_limits.coxa_deg", self.joint_limits.coxa_deg),
            ("joint_limits.femur_deg", self.joint_limits.femur_deg),
            ("joint_limits.tibia_deg", self.joint_limits.tibia_deg),
        ] {
            config::all_finite(key, &[min, max])?;
            if !(min < max && min >= -150.0 && max <= 150.0) {
                return Err(Invalid::new(
                    key,
                    format!(
                        "must be [min, max] with -150 <= min < max <= 150 (the servo's range), got [{min}, {max}]"
                    ),
                ));
            }
        }
        config::positive("stance.foot_reach_m", self.stance.foot_reach_m)?;
        config::positive("stance.body_height_m", self.stance.body_height_m)?;
        self.trim.validate()?;
        self.servo.validate()?;
        if self.legs.len() != NUM_LEGS {
            return Err(Invalid::new(
                "legs",
                format!("must list 6 legs, got {}", self.legs.len()),
            ));
        }
        let mut ids = Vec::new();
        for (i, (mount, expected)) in self.legs.iter().zip(LegId::ALL).enumerate() {
            let key = format!("legs[{i}]");
            if mount.leg != expected {
                return Err(Invalid::new(
                    format!("{key}.leg"),
                    format!(
                        "legs must be listed in the order LF, LM, LR, RF, RM, RR: expected {expected}, got {}",
                        mount.leg
                    ),
                ));
            }
            config::all_finite(&format!("{key}.mount_m"), &mount.mount_m)?;
            config::finite(&format!("{key}.mount_yaw_deg"), mount.mount_yaw_deg)?;
            for (j, &id) in mount.servo_ids.iter().enumerate() {
                if id > 253 || ids.contains(&id) {
                    return Err(Invalid::new(
                        format!("{key}.servo_ids[{j}]"),
                        format!("servo ID {id} is out of 0..=253 or used twice"),
                    ));
                }
                ids.push(id);
            }
            for (j, &dir) in mount.servo_directions.iter().enumerate() {
                if dir != 1 && dir != -1 {
                    return Err(Invalid::new(
                        format!("{key}.servo_directions[{j}]"),
                        format!("must be 1 or -1, got {dir}"),
                    ));
                }
            }
        }
        for leg in LegId::ALL {
            if let Err(e) = self.leg_geometry(leg).inverse(&self.stance_foot(leg)) {
                return Err(Invalid::new(
                    "stance",
                    format!("the default stance of {leg} is not reachable: {e}"),
                ));
            }
        }
        Ok(())
    }

    pub fn mount(&self, leg: LegId) -> &LegMount {
        &self.legs[leg.index()]
    }

    /// Kinematic model of one leg.
    pub fn leg_geometry(&self, leg: LegId) -> LegGeometry {
        let mount = self.mount(leg);
        let limits = &self.joint_limits;
        let rad = |[a, b]: [f64; 2]| [a.to_radians(), b.to_radians()];
        LegGeometry {
            mount_m: Vector3::from(mount.mount_m),
            mount_yaw_rad: mount.mount_yaw_deg.to_radians(),
            coxa_m: self.geometry.coxa_length_m,
            femur_m: self.geometry.femur_length_m,
            tibia_m: self.geometry.tibia_length_m,
            limits_rad: [
                rad(limits.coxa_deg),
                rad(limits.femur_deg),
                rad(limits.tibia_deg),
            ],
        }
    }

    /// Foot position of the default stance, in the body frame.
    pub fn stance_foot(&self, leg: LegId) -> Vector3<f64> {
        let mount = self.mount(leg);
        let yaw = mount.mount_yaw_deg.to_radians();
        Vector3::from(mount.mount_m)
            + Vector3::new(yaw.cos(), yaw.sin(), 0.0) * self.stance.foot_reach_m
            - Vector3::new(0.0, 0.0, self.stance.body_height_m)
    }

    /// Joint angles of the default stance (validated to exist).
    pub fn stance_angles(&self, leg: LegId) -> LegAngles {
        self.leg_geometry(leg)
            .inverse(&self.stance_foot(leg))
            .expect("validated robot models have a reachable stance")
    }

    /// Servo ID of a joint (index as in messages).
    pub fn servo_id(&self, joint: usize) -> u8 {
        self.legs[joint / 3].servo_ids[joint % 3]
    }

    /// A real servo's raw position for a joint-frame position:
    /// raw = 512 + direction * (joint - 512) + offset, clamped to 0..=1023.
    pub fn joint_to_raw_units(&self, joint: usize, joint_units: u16) -> u16 {
        let mount = &self.legs[joint / 3];
        let (dir, offset) = (
            i32::from(mount.servo_directions[joint % 3]),
            i32::from(mount.servo_offsets_units[joint % 3]),
        );
        let raw = 512 + dir * (i32::from(joint_units) - 512) + offset;
        raw.clamp(0, 1023) as u16
    }

    /// The joint-frame position of a real servo's raw position (inverse of
    /// `joint_to_raw_units`), clamped to 0..=1023.
    pub fn raw_to_joint_units(&self, joint: usize, raw_units: u16) -> u16 {
        let mount = &self.legs[joint / 3];
        let (dir, offset) = (
            i32::from(mount.servo_directions[joint % 3]),
            i32::from(mount.servo_offsets_units[joint % 3]),
        );
        let joint_units = 512 + dir * (i32::from(raw_units) - offset - 512);
        joint_units.clamp(0, 1023) as u16
    }

    /// A Present Load register in the joint frame: a mirrored servo's
    /// clockwise is the joint's positive direction.
    pub fn raw_to_joint_load(&self, joint: usize, raw_load: u16) -> u16 {
        let mirrored = self.legs[joint / 3].servo_directions[joint % 3] < 0;
        let magnitude = raw_load & crate::ax12::LOAD_MAGNITUDE_MASK;
        if mirrored && magnitude > 0 {
            raw_load ^ crate::ax12::LOAD_CW_BIT
        } else {
            raw_load
        }
    }

    /// Mass of one leg's links (the coxa servo is counted in the body).
    pub fn leg_mass_kg(&self) -> f64 {
        self.links.coxa_mass_kg + self.links.femur_mass_kg + self.links.tibia_mass_kg
    }

    pub fn total_mass_kg(&self) -> f64 {
        self.body.mass_kg + NUM_LEGS as f64 * self.leg_mass_kg()
    }
}

/// Deep merge: tables merge key by key, anything else is replaced.
fn merge_tables(base: &mut toml::Table, overrides: toml::Table) {
    for (key, value) in overrides {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(base_table)), toml::Value::Table(over_table)) => {
                merge_tables(base_table, over_table)
            }
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_phantomx() {
        let robot = RobotModel::default();
        assert_eq!(robot.mount(LegId::RM).servo_ids, [14, 16, 18]);
        assert_eq!(robot.mount(LegId::LF).servo_ids, [1, 3, 5]);
        assert!((robot.total_mass_kg() - 1.99).abs() < 1e-9);
        assert_eq!(robot.geometry.tibia_length_m, 0.133);
    }

    #[test]
    fn stance_is_hand_computed() {
        // Left middle leg: mount (0, 0.1, 0), pointing +y; foot 0.15 m out, 0.1 m down.
        let robot = RobotModel::default();
        let foot = robot.stance_foot(LegId::LM);
        assert!((foot - Vector3::new(0.0, 0.25, -0.1)).norm() < 1e-12);
        // Planar: radial 0.15 - 0.052 = 0.098, drop 0.1, d^2 = 0.019604.
        // cos(tibia) = (0.019604 - 0.004356 - 0.017689) / 0.017556 = -0.13904 -> 97.992 deg;
        // femur = atan2(0.1, 0.098) - atan2(0.131708, 0.047508) = 45.579 - 70.165 = -24.587 deg.
        let [coxa, femur, tibia] = robot.stance_angles(LegId::LM);
        assert!(coxa.abs() < 1e-12);
        assert!(
            (tibia.to_degrees() - 97.992).abs() < 0.001,
            "{}",
            tibia.to_degrees()
        );
        assert!(
            (femur.to_degrees() + 24.587).abs() < 0.001,
            "{}",
            femur.to_degrees()
        );
    }

    #[test]
    fn raw_units_follow_offset_and_direction() {
        let robot = RobotModel::from_toml_overrides(
            "mirrored",
            "[[legs]]\nleg = \"LF\"\nmount_m = [0.12, 0.06, 0.0]\nmount_yaw_deg = 45.0\nservo_ids = [1, 3, 5]\n\
             servo_offsets_units = [10, -20, 0]\nservo_directions = [1, -1, 1]\n\
             [[legs]]\nleg = \"LM\"\nmount_m = [0.0, 0.1, 0.0]\nmount_yaw_deg = 90.0\nservo_ids = [13, 15, 17]\nservo_offsets_units = [0, 0, 0]\nservo_directions = [1, 1, 1]\n\
             [[legs]]\nleg = \"LR\"\nmount_m = [-0.12, 0.06, 0.0]\nmount_yaw_deg = 135.0\nservo_ids = [7, 9, 11]\nservo_offsets_units = [0, 0, 0]\nservo_directions = [1, 1, 1]\n\
             [[legs]]\nleg = \"RF\"\nmount_m = [0.12, -0.06, 0.0]\nmount_yaw_deg = -45.0\nservo_ids = [2, 4, 6]\nservo_offsets_units = [0, 0, 0]\nservo_directions = [1, 1, 1]\n\
             [[legs]]\nleg = \"RM\"\nmount_m = [0.0, -0.1, 0.0]\nmount_yaw_deg = -90.0\nservo_ids = [14, 16, 18]\nservo_offsets_units = [0, 0, 0]\nservo_directions = [1, 1, 1]\n\
             [[legs]]\nleg = \"RR\"\nmount_m = [-0.12, -0.06, 0.0]\nmount_yaw_deg = -135.0\nservo_ids = [8, 10, 12]\nservo_offsets_units = [0, 0, 0]\nservo_directions = [1, 1, 1]\n",
        )
        .unwrap();
        // Coxa: +10 offset. Femur: mirrored, -20 offset: joint 600 -> 512 - 88 - 20 = 404.
        assert_eq!(robot.joint_to_raw_units(0, 600), 610);
        assert_eq!(robot.joint_to_raw_units(1, 600), 404);
        for joint in 0..3 {
            for units in [0u16, 100, 512, 700, 1000] {
                let raw = robot.joint_to_raw_units(joint, units);
                if (1..1023).contains(&raw) {
                    assert_eq!(robot.raw_to_joint_units(joint, raw), units);
                }
            }
        }
        assert_eq!(robot.servo_id(4), 15);
        // A mirrored servo's clockwise load is the joint's counter-clockwise.
        assert_eq!(robot.raw_to_joint_load(1, 0x400 | 100), 100);
        assert_eq!(robot.raw_to_joint_load(0, 0x400 | 100), 0x400 | 100);
    }

    #[test]
    fn a_robot_file_overrides_only_its_keys() {
        let robot =
            RobotModel::from_toml_overrides("heavy.toml", "[body]\nmass_kg = 2.5\n").unwrap();
        assert_eq!(robot.body.mass_kg, 2.5);
        assert_eq!(robot.body.size_m, RobotModel::default().body.size_m);
    }

    #[test]
    fn a_yaw_trim_is_read_from_the_robot_file_and_bounded() {
        assert_eq!(RobotModel::default().trim.yaw_deg_per_m, 0.0);
        let trimmed =
            RobotModel::from_toml_overrides("t.toml", "[trim]\nyaw_deg_per_m = -1.5\n").unwrap();
        assert_eq!(trimmed.trim.yaw_deg_per_m, -1.5);
        assert!((trimmed.trim.yaw_rad_per_m() + 1.5f64.to_radians()).abs() < 1e-15);
        for bad in ["nan", "10.5", "-11.0"] {
            let text = format!("[trim]\nyaw_deg_per_m = {bad}\n");
            let err = RobotModel::from_toml_overrides("t.toml", &text).unwrap_err();
            assert!(err.to_string().contains("trim.yaw_deg_per_m"), "{err}");
        }
        let err = RobotModel::from_toml_overrides("t.toml", "[trim]\nyaw = 1.0\n").unwrap_err();
        assert!(err.to_string().contains("yaw"), "{err}");
    }

    #[test]
    fn bad_robot_files_name_the_key() {
        let err = RobotModel::from_toml_overrides("r.toml", "[body]\nmas_kg = 2.5\n").unwrap_err();
        assert!(err.to_string().contains("mas_kg"), "{err}");
        let err =
            RobotModel::from_toml_overrides("r.toml", "[body]\nmass_kg = -1.0\n").unwrap_err();
        assert_eq!(err.key.as_deref(), Some("body.mass_kg"), "{err}");
        let err = RobotModel::from_toml_overrides("r.toml", "[body]\nmass_kg = nan\n").unwrap_err();
        assert_eq!(err.key.as_deref(), Some("body.mass_kg"), "{err}");
        let err = RobotModel::from_toml_overrides("r.toml", "[stance]\nfoot_reach_m = 0.5\n")
            .unwrap_err();
        assert_eq!(err.key.as_deref(), Some("stance"), "{err}");
        let err =
            RobotModel::from_toml_overrides("r.toml", "[servo]\ncompliance_slope_units = 3\n")
                .unwrap_err();
        assert_eq!(
            err.key.as_deref(),
            Some("servo.compliance_slope_units"),
            "{err}"
        );
    }

    #[test]
    fn the_digest_tells_robot_files_apart() {
        let nominal = RobotModel::default();
        assert_eq!(nominal.digest(), RobotModel::default().digest());
        let heavier = RobotModel::from_toml_overrides("test", "[body]\nmass_kg = 2.0\n").unwrap();
        assert_ne!(nominal.digest(), heavier.digest());
    }
}

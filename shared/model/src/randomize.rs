//! Randomised variants of a robot and its world, for robustness trials
//! (`--randomize SEED` on `hexapod-sim` and `hexapod-trial`).
//!
//! A variant is drawn from one seed, the same on every machine (SplitMix64),
//! and perturbs only what the simulator builds: the controller keeps reading
//! the nominal robot file and never sees the variant. Ranges (uniform):
//!
//! | what | range | why |
//! |---|---|---|
//! | link masses (coxa, femur, tibia, each kind) | x0.9-1.1 | servo, bracket and cable spread |
//! | body mass | x0.95-1.05 | battery and electronics |
//! | body centre of mass, x and y | +-1 cm | battery placement |
//! | terrain friction (every surface) | x0.8-1.2 | wood finish, dust, wear of the foot tips |
//! | stall torque, per servo | x0.9-1.1 | servo spread; with it the compliance spring (stall / slope) |
//! | gearbox friction | x0.5-1.5 | an estimate in the robot file |
//! | gear backlash | x0.5-1.5 | an estimate in the robot file |
//! | calibration error, per servo | -3..=3 units | the hand calibration's pose (about 1 deg) |
//! | rough-terrain seed, encoder-noise seed | any | new terrain and noise |

use crate::legs::NUM_JOINTS;
use crate::rng::SplitMix64;
use crate::robot::RobotModel;
use crate::scenario::Scenario;
use serde::Serialize;

pub const LINK_MASS_SPREAD: f64 = 0.10;
pub const BODY_MASS_SPREAD: f64 = 0.05;
pub const COM_OFFSET_M: f64 = 0.01;
pub const FRICTION_SPREAD: f64 = 0.20;
pub const STALL_TORQUE_SPREAD: f64 = 0.10;
pub const GEARBOX_FRICTION_SCALE: [f64; 2] = [0.5, 1.5];
pub const BACKLASH_SCALE: [f64; 2] = [0.5, 1.5];
pub const CALIBRATION_ERROR_UNITS: i16 = 3;

/// One randomised robot and world.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Variant {
    pub seed: u64,
    /// Coxa, femur and tibia link masses, as factors.
    pub link_mass_scale: [f64; 3],
    pub body_mass_scale: f64,
    /// Body centre of mass from its geometric centre, x and y.
    pub com_offset_m: [f64; 2],
    pub friction_scale: f64,
    /// Per servo (joint index), as a factor of the robot file's.
    pub stall_torque_scale: [f64; NUM_JOINTS],
    pub gearbox_friction_scale: f64,
    pub backlash_scale: f64,
    /// Per servo: where the servo's own zero sits from the one the robot
    /// file assumes. The servo reports (and is driven to) true + error.
    pub calibration_error_units: [i16; NUM_JOINTS],
    pub terrain_seed: u64,
    pub encoder_noise_seed: u64,
}

/// Uniform in [lo, hi).
fn uniform(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.next_f64()
}

/// A factor uniform in [1 - spread, 1 + spread).
fn spread(rng: &mut SplitMix64, spread: f64) -> f64 {
    uniform(rng, 1.0 - spread, 1.0 + spread)
}

impl Variant {
    /// The variant of a seed; every draw comes from it in a fixed order.
    pub fn draw(seed: u64) -> Self {
        // Mixed so that neighbouring seeds (0, 1, 2 ...) give unrelated variants.
        let mut rng = SplitMix64::new(seed ^ 0x0005_EED0_FA11_0BE5);
        let link_mass_scale = std::array::from_fn(|_| spread(&mut rng, LINK_MASS_SPREAD));
        let body_mass_scale = spread(&mut rng, BODY_MASS_SPREAD);
        let com_offset_m = std::array::from_fn(|_| uniform(&mut rng, -COM_OFFSET_M, COM_OFFSET_M));
        let friction_scale = spread(&mut rng, FRICTION_SPREAD);
        let stall_torque_scale = std::array::from_fn(|_| spread(&mut rng, STALL_TORQUE_SPREAD));
        let [lo, hi] = GEARBOX_FRICTION_SCALE;
        let gearbox_friction_scale = uniform(&mut rng, lo, hi);
        let [lo, hi] = BACKLASH_SCALE;
        let backlash_scale = uniform(&mut rng, lo, hi);
        let span = (2 * CALIBRATION_ERROR_UNITS + 1) as u64;
        let calibration_error_units =
            std::array::from_fn(|_| (rng.next_u64() % span) as i16 - CALIBRATION_ERROR_UNITS);
        Self {
            seed,
            link_mass_scale,
            body_mass_scale,
            com_offset_m,
            friction_scale,
            stall_torque_scale,
            gearbox_friction_scale,
            backlash_scale,
            calibration_error_units,
            terrain_seed: rng.next_u64(),
            encoder_noise_seed: rng.next_u64(),
        }
    }

    /// The robot as built: masses, centre of mass, gearbox, backlash and
    /// encoder noise. (Per-servo stall torque and calibration error are the
    /// simulator's to apply, servo by servo.)
    pub fn apply_to_robot(&self, robot: &mut RobotModel) {
        robot.body.mass_kg *= self.body_mass_scale;
        robot.body.com_offset_m[0] += self.com_offset_m[0];
        robot.body.com_offset_m[1] += self.com_offset_m[1];
        let [coxa, femur, tibia] = self.link_mass_scale;
        robot.links.coxa_mass_kg *= coxa;
        robot.links.femur_mass_kg *= femur;
        robot.links.tibia_mass_kg *= tibia;
        robot.servo.friction_torque_nm *= self.gearbox_friction_scale;
        robot.servo.backlash_units *= self.backlash_scale;
        robot.servo.encoder_noise_seed = self.encoder_noise_seed;
    }

    /// The world as built: every surface's friction, and a new rough patch.
    /// The goal line and the boxes stay where they are.
    pub fn apply_to_scenario(&self, scenario: &mut Scenario) {
        scenario.friction *= self.friction_scale;
        for b in &mut scenario.boxes {
            if let Some(f) = b.friction.as_mut() {
                *f *= self.friction_scale;
            }
        }
        if let Some(h) = scenario.heightfield.as_mut() {
            h.seed = self.terrain_seed;
            if let Some(f) = h.friction.as_mut() {
                *f *= self.friction_scale;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seed_gives_the_same_variant_and_another_seed_another() {
        assert_eq!(Variant::draw(7), Variant::draw(7));
        assert_ne!(Variant::draw(7), Variant::draw(8));
        assert_ne!(
            Variant::draw(7).calibration_error_units,
            Variant::draw(8).calibration_error_units
        );
    }

    #[test]
    fn every_draw_stays_in_its_range_and_fills_it() {
        let variants: Vec<Variant> = (0..2000).map(Variant::draw).collect();
        let within = |x: f64, lo: f64, hi: f64| (lo..hi).contains(&x);
        let mut calibration_seen = [false; 7];
        for v in &variants {
            assert!(v.link_mass_scale.iter().all(|&s| within(s, 0.9, 1.1)));
            assert!(within(v.body_mass_scale, 0.95, 1.05));
            assert!(v.com_offset_m.iter().all(|&d| within(d, -0.01, 0.01)));
            assert!(within(v.friction_scale, 0.8, 1.2));
            assert!(v.stall_torque_scale.iter().all(|&s| within(s, 0.9, 1.1)));
            assert!(within(v.gearbox_friction_scale, 0.5, 1.5));
            assert!(within(v.backlash_scale, 0.5, 1.5));
            for &c in &v.calibration_error_units {
                assert!((-3..=3).contains(&c), "{c}");
                calibration_seen[(c + 3) as usize] = true;
            }
        }
        assert!(
            calibration_seen.iter().all(|&s| s),
            "every offset -3..=3 occurs"
        );
        // Uniform draws reach near both ends of their range.
        let frictions: Vec<f64> = variants.iter().map(|v| v.friction_scale).collect();
        let lo = frictions.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = frictions.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!(lo < 0.81 && hi > 1.19, "{lo} {hi}");
        let mean = frictions.iter().sum::<f64>() / frictions.len() as f64;
        assert!((mean - 1.0).abs() < 0.01, "{mean}");
    }

    #[test]
    fn the_robot_and_scenario_are_perturbed_by_the_drawn_factors() {
        let v = Variant::draw(3);
        let nominal = RobotModel::default();
        let mut robot = nominal.clone();
        v.apply_to_robot(&mut robot);
        assert!((robot.body.mass_kg - nominal.body.mass_kg * v.body_mass_scale).abs() < 1e-12);
        assert!(
            (robot.links.femur_mass_kg - nominal.links.femur_mass_kg * v.link_mass_scale[1]).abs()
                < 1e-12
        );
        assert_eq!(
            robot.body.com_offset_m,
            [v.com_offset_m[0], v.com_offset_m[1], 0.0]
        );
        assert!(
            (robot.servo.backlash_units - nominal.servo.backlash_units * v.backlash_scale).abs()
                < 1e-12
        );
        assert!(robot.validate().is_ok());

        let mut rough = Scenario::resolve("rough").unwrap();
        let nominal_rough = rough.clone();
        v.apply_to_scenario(&mut rough);
        assert!((rough.friction - nominal_rough.friction * v.friction_scale).abs() < 1e-12);
        assert_eq!(rough.heightfield.as_ref().unwrap().seed, v.terrain_seed);
        assert_eq!(rough.goal_x_m, nominal_rough.goal_x_m);
        assert!(rough.validate().is_ok());
    }
}

//! The stand check: the robot holds its default stance on its own for a
//! while and reports how it carries its weight.

use crate::world::{TickTruth, World};
use hexapod_model::GRAVITY_M_S2;
use hexapod_model::TICK_S;
use hexapod_model::ax12;
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_LEGS, joint_index};
use serde::Serialize;
use std::time::Instant;

#[derive(Debug, Clone, Serialize)]
pub struct LegReport {
    pub leg: &'static str,
    /// Goal minus present position of the femur, as the servo would report it.
    pub femur_error_units: f64,
    /// Magnitude of the foot's contact force, averaged over the last second.
    pub foot_force_n: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct StandReport {
    /// Body origin (the coxa plane) above the terrain under it.
    pub body_height_m: f64,
    pub tilt_deg: f64,
    pub weight_n: f64,
    pub total_foot_force_n: f64,
    /// The physics settings the figures were measured at.
    pub substeps: usize,
    pub solver_iterations: usize,
    pub pgs_iterations: usize,
    pub steps_per_s: f64,
    pub realtime_factor: f64,
    pub legs: Vec<LegReport>,
}

/// Runs `duration_s` of simulated time with the goals as they are and
/// returns the report. Forces are averaged over the last second (or all of
/// it if shorter), so that one tick's contact noise does not decide.
pub fn run(world: &mut World, duration_s: f64) -> StandReport {
    let ticks = (duration_s / TICK_S).round().max(1.0) as usize;
    let averaged = ((1.0 / TICK_S).round() as usize).min(ticks);
    let mut force_sum = [0.0f64; NUM_LEGS];
    let steps_before = world.physics_steps();
    let started = Instant::now();
    for k in 0..ticks {
        let truth: TickTruth = world.step_tick();
        if k >= ticks - averaged {
            for (sum, f) in force_sum.iter_mut().zip(truth.foot_force_n) {
                *sum += f64::from(f[0])
                    .hypot(f64::from(f[1]))
                    .hypot(f64::from(f[2]));
            }
        }
    }
    let wall_s = started.elapsed().as_secs_f64().max(1e-9);
    let (position, _) = world.body_pose();
    let legs: Vec<LegReport> = LegId::ALL
        .iter()
        .map(|&leg| {
            let femur = joint_index(leg, JointKind::Femur);
            let present = ax12::rad_to_units(world.joint_angle_rad(femur));
            LegReport {
                leg: leg.name(),
                femur_error_units: f64::from(
                    i32::from(world.goal_units(femur)) - i32::from(present),
                ),
                foot_force_n: force_sum[leg.index()] / averaged as f64,
            }
        })
        .collect();
    StandReport {
        body_height_m: position.z - world.terrain_height_m(position.x, position.y),
        tilt_deg: world.tilt_deg(),
        weight_n: world.robot_mass_kg() * GRAVITY_M_S2,
        total_foot_force_n: legs.iter().map(|l| l.foot_force_n).sum(),
        substeps: world.settings().substeps,
        solver_iterations: world.settings().solver_iterations,
        pgs_iterations: world.settings().pgs_iterations,
        steps_per_s: (world.physics_steps() - steps_before) as f64 / wall_s,
        realtime_factor: ticks as f64 * TICK_S / wall_s,
        legs,
    }
}

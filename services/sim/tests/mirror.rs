//! The contact forces are solved: the statically indeterminate stance (six
//! feet, more than the three that fix the forces) settles on the forces a
//! converged solver gives, and an open-loop walk and its mirror image (the
//! robot is left-right symmetric) turn the body by opposite amounts. Both
//! failed with 2 Gauss-Seidel passes a physics step (see
//! `PhysicsSettings::default`): the weight spread evenly over the feet, and
//! the walk turned clockwise whether mirrored or not. (The gaits' own walks
//! are still not mirror-exact with the gear backlash: README, "Physics
//! settings and why".) Real physics, in-process.

use hexapod_model::ax12;
use hexapod_model::legs::LegId;
use hexapod_model::robot::RobotModel;
use hexapod_model::scenario::Scenario;
use hexapod_sim::stand;
use hexapod_sim::world::{PhysicsSettings, World};
use nalgebra::Vector3;

/// The pentapod's order. Its mirror image (left and right swapped) is the
/// same cycle started at RF, three legs on.
const ORDER: [LegId; 6] = LegId::GAIT_ORDER;

/// Stride of the open-loop walk below; the body moves a sixth of it a step.
const STRIDE_M: f64 = 0.09;
const LIFT_M: f64 = 0.045;

fn flat_world(settings: PhysicsSettings) -> (RobotModel, World) {
    let robot = RobotModel::default();
    let world = World::new(&robot, &Scenario::resolve("flat").unwrap(), settings);
    (robot, world)
}

/// Commands the feet (body frame) for one tick and steps it.
fn step(robot: &RobotModel, world: &mut World, feet: &[Vector3<f64>; 6]) {
    for leg in LegId::ALL {
        let angles = robot
            .leg_geometry(leg)
            .inverse(&feet[leg.index()])
            .expect("the walk stays within reach");
        for (j, angle) in angles.iter().enumerate() {
            world.set_goal_units(leg.index() * 3 + j, ax12::rad_to_units(*angle));
        }
    }
    world.step_tick();
}

fn yaw_deg(world: &World) -> f64 {
    world.body_pose().1.euler_angles().2.to_degrees()
}

/// The body's turn (deg) over `cycles` of an open-loop pentapod walk, one
/// leg at a time from `ORDER[first]`: lift 3 ticks, swing 4, lower 6, then
/// the body shifts a sixth of the stride in 4.
fn open_loop_turn_deg(settings: PhysicsSettings, first: usize, cycles: usize) -> f64 {
    let (robot, mut world) = flat_world(settings);
    let mut feet: [Vector3<f64>; 6] = std::array::from_fn(|i| robot.stance_foot(LegId::ALL[i]));
    for _ in 0..40 {
        step(&robot, &mut world, &feet);
    }
    let start = yaw_deg(&world);
    for k in 0..cycles * ORDER.len() {
        let leg = ORDER[(first + k) % ORDER.len()];
        let i = leg.index();
        let stance = robot.stance_foot(leg);
        let down = feet[i];
        for t in 1..=3 {
            feet[i].z = down.z + LIFT_M * f64::from(t) / 3.0;
            step(&robot, &mut world, &feet);
        }
        let top = feet[i];
        let aim = Vector3::new(stance.x + STRIDE_M / 2.0, stance.y, top.z);
        for t in 1..=4 {
            feet[i] = top + (aim - top) * f64::from(t) / 4.0;
            step(&robot, &mut world, &feet);
        }
        for t in 1..=6 {
            feet[i].z = top.z + (stance.z - top.z) * f64::from(t) / 6.0;
            step(&robot, &mut world, &feet);
        }
        let from = feet;
        for t in 1..=4 {
            for (foot, before) in feet.iter_mut().zip(from) {
                foot.x = before.x - STRIDE_M / 6.0 * f64::from(t) / 4.0;
            }
            step(&robot, &mut world, &feet);
        }
    }
    yaw_deg(&world) - start
}

#[test]
fn a_walk_and_its_mirror_image_turn_the_body_by_opposite_amounts() {
    // 10 cycles, 0.9 m. At 2 passes: -0.33 and -0.21 deg (sum -0.54;
    // -0.40 to -0.81 over eight start-up lengths); at 8 passes the two
    // cancel to within a few hundredths.
    let settings = PhysicsSettings::default();
    let walk = open_loop_turn_deg(settings, 0, 10);
    let mirrored = open_loop_turn_deg(settings, 3, 10);
    assert!(
        (walk + mirrored).abs() < 0.15,
        "started at LF the body turned {walk:+.3} deg, at RF {mirrored:+.3} deg"
    );
}

#[test]
fn the_stance_settles_on_the_forces_of_a_converged_solver() {
    // Six feet, and three fix the forces: the rest depends on how far the
    // contact solver gets; 32 passes is past any change.
    let forces = |settings: PhysicsSettings| {
        let (_, mut world) = flat_world(settings);
        let report = stand::run(&mut world, 3.0);
        report
            .legs
            .iter()
            .map(|l| l.foot_force_n)
            .collect::<Vec<f64>>()
    };
    let default = forces(PhysicsSettings::default());
    let converged = forces(PhysicsSettings {
        pgs_iterations: 32,
        ..PhysicsSettings::default()
    });
    for (leg, (got, want)) in LegId::ALL.iter().zip(default.iter().zip(&converged)) {
        assert!(
            (got - want).abs() < 0.05 * want,
            "{leg}: {got:.2} N at the default passes, {want:.2} N converged"
        );
    }
    // The converged stance is not an even share (the feet are held
    // sideways by friction as the legs' springs settle): the middle feet
    // carry about 2.3 N, the others 3.7 N. At 2 passes every foot had
    // 3.0-3.4 N.
    for forces in [&default, &converged] {
        let middle = forces[LegId::LM.index()];
        let corner = forces[LegId::LF.index()];
        assert!(
            middle < 0.8 * corner,
            "middle {middle:.2} N, corner {corner:.2} N"
        );
    }
}

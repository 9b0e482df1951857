//! What the simulated PhantomX must show standing still: its weight carried
//! by the feet, the load visible as femur position error, and no sliding on
//! a 20 degree incline. Real physics, in-process.

use hexapod_model::ax12;
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, joint_index};
use hexapod_model::robot::RobotModel;
use hexapod_model::scenario::Scenario;
use hexapod_sim::stand;
use hexapod_sim::world::{PhysicsSettings, World};
use nalgebra::Vector3;

fn femur_error_units(world: &World, leg: LegId) -> i32 {
    let femur = joint_index(leg, JointKind::Femur);
    i32::from(world.goal_units(femur)) - i32::from(ax12::rad_to_units(world.joint_angle_rad(femur)))
}

#[test]
fn standing_on_flat_ground_carries_the_weight_on_the_feet() {
    let robot = RobotModel::default();
    let mut world = World::new(
        &robot,
        &Scenario::resolve("flat").unwrap(),
        PhysicsSettings::default(),
    );
    let report = stand::run(&mut world, 3.0);
    let ratio = report.total_foot_force_n / report.weight_n;
    assert!(
        (ratio - 1.0).abs() < 0.05,
        "foot forces {} N vs weight {} N",
        report.total_foot_force_n,
        report.weight_n
    );
    assert!((report.weight_n - robot.total_mass_kg() * 9.81).abs() < 0.01);
    // The servos are springs: the body sags a little below the stance height.
    let sag = robot.stance.body_height_m - report.body_height_m;
    assert!(
        (0.0..0.005).contains(&sag),
        "body at {} m",
        report.body_height_m
    );
    assert!(report.tilt_deg < 0.5, "tilt {}", report.tilt_deg);
    for leg in &report.legs {
        assert!(
            (2.0..=9.0).contains(&leg.femur_error_units),
            "{}: femur error {}",
            leg.leg,
            leg.femur_error_units
        );
        // Each foot carries part of the weight, none an even sixth: six
        // feet where three fix the forces, and the solved stance puts about
        // 0.12 of it on each middle foot and 0.19 on the others (see
        // `tests/mirror.rs`).
        let share = leg.foot_force_n / report.weight_n;
        assert!(
            (0.1..0.25).contains(&share),
            "{}: {} N",
            leg.leg,
            leg.foot_force_n
        );
    }
}

#[test]
fn a_heavier_robot_shows_a_larger_femur_error() {
    let light = RobotModel::default();
    let heavy = RobotModel::from_toml_overrides("heavy robot", "[body]\nmass_kg = 2.0\n").unwrap();
    let flat = Scenario::resolve("flat").unwrap();
    let mean_error = |robot: &RobotModel| {
        let mut world = World::new(robot, &flat, PhysicsSettings::default());
        let report = stand::run(&mut world, 2.0);
        report.legs.iter().map(|l| l.femur_error_units).sum::<f64>() / 6.0
    };
    let (e_light, e_heavy) = (mean_error(&light), mean_error(&heavy));
    assert!(
        e_heavy >= e_light + 1.0,
        "2 kg robot: {e_light} units, 3 kg robot: {e_heavy} units"
    );
}

#[test]
fn a_lifted_leg_shows_almost_no_femur_error() {
    let robot = RobotModel::default();
    let mut world = World::new(
        &robot,
        &Scenario::resolve("flat").unwrap(),
        PhysicsSettings::default(),
    );
    stand::run(&mut world, 1.0);
    // Raise the left-front foot 3 cm off the ground.
    let leg = LegId::LF;
    let lifted = robot.stance_foot(leg) + Vector3::new(0.0, 0.0, 0.03);
    let angles = robot.leg_geometry(leg).inverse(&lifted).unwrap();
    for (j, angle) in angles.iter().enumerate() {
        world.set_goal_units(leg.index() * 3 + j, ax12::rad_to_units(*angle));
    }
    let report = stand::run(&mut world, 2.0);
    let lifted_report = &report.legs[leg.index()];
    assert!(
        lifted_report.foot_force_n < 0.01,
        "lifted foot still pushes {} N",
        lifted_report.foot_force_n
    );
    // In the air the femur carries only its leg: it sags through the dead
    // band (the compliance margin) and the gear play, no further.
    let lifted_error = femur_error_units(&world, leg);
    let sag = f64::from(robot.servo.compliance_margin_units) + robot.servo.backlash_units;
    assert!(
        f64::from(lifted_error.abs()) <= sag.round(),
        "lifted femur error {lifted_error}"
    );
    // The five others now carry the robot and show it; the leg diagonally
    // opposite the lifted one is unloaded most (a pentapod stance).
    let loaded: Vec<i32> = LegId::ALL
        .iter()
        .filter(|&&l| l != leg)
        .map(|&l| femur_error_units(&world, l))
        .collect();
    let mean = f64::from(loaded.iter().sum::<i32>()) / 5.0;
    assert!(
        mean >= 2.0 && loaded.iter().all(|&e| e >= 1),
        "loaded femur errors {loaded:?}"
    );
}

#[test]
fn standing_on_a_20_degree_incline_does_not_slide() {
    // At friction 0.8.
    let scenario = slope(0.8);
    let robot = RobotModel::default();
    let mut world = World::new(&robot, &scenario, PhysicsSettings::default());
    // Let it settle, then watch it for 5 s.
    stand::run(&mut world, 1.0);
    let (before, _) = world.body_pose();
    let report = stand::run(&mut world, 5.0);
    let (after, _) = world.body_pose();
    let moved = (after - before).norm();
    assert!(moved < 0.002, "body moved {moved} m in 5 s");
    assert!(
        (report.tilt_deg - 20.0).abs() < 2.0,
        "tilt {} deg",
        report.tilt_deg
    );
    assert!((report.total_foot_force_n / report.weight_n - 20f64.to_radians().cos()).abs() < 0.05);
}

/// A long 20 deg ramp of the given friction under the start, its top
/// well above the ground plane everywhere the robot stands.
fn slope(friction: f64) -> Scenario {
    let text = format!(
        "name = \"slope\"\ngoal_x_m = 9\ntime_limit_s = 10\nfriction = {friction}\n\
         [[box]]\ncenter_m = [0.0, 0.0, 0.3]\nsize_m = [3.0, 2.0, 0.4]\nrpy_deg = [0.0, -20.0, 0.0]\n"
    );
    Scenario::parse("slope", &text).unwrap()
}

/// Ticks of standing on `scenario` after 1 s of settling: how far the body
/// moved, how far each foot slid by the world's own measure (summed over
/// the ticks), and how far each foot's centre ended from where it began.
fn slip_while_standing(scenario: &Scenario, ticks: usize) -> (f64, [f64; 6], [f64; 6]) {
    let mut world = World::new(&RobotModel::default(), scenario, PhysicsSettings::default());
    stand::run(&mut world, 1.0);
    let (before, _) = world.body_pose();
    let first = world.step_tick().foot_position_m;
    let mut last = first;
    let mut slid = [0.0; 6];
    for _ in 0..ticks {
        let truth = world.step_tick();
        for (total, s) in slid.iter_mut().zip(truth.foot_slip_m) {
            *total += f64::from(s);
        }
        last = truth.foot_position_m;
    }
    let (after, _) = world.body_pose();
    let net = std::array::from_fn(|l| {
        let d = |k: usize| f64::from(last[l][k] - first[l][k]);
        (d(0) * d(0) + d(1) * d(1) + d(2) * d(2)).sqrt()
    });
    ((after - before).norm(), slid, net)
}

#[test]
fn feet_that_hold_on_a_slope_do_not_creep() {
    // 5 s at friction 0.8 (tan 20 deg = 0.36): no foot ends more than half
    // a millimetre from where it stood (the solver's creep: 0.1-0.6 mm with
    // the default settings; 1.6-5.6 mm with one Gauss-Seidel pass, which
    // this catches), and the world's slip, summed tick by tick (the
    // centre's jitter and rolling as well), stays within 2 mm.
    let (_, slid, net) = slip_while_standing(&slope(0.8), 150);
    assert!(net.iter().all(|&d| d < 0.0006), "feet moved {net:?} m");
    assert!(slid.iter().all(|&s| s < 0.002), "feet slid {slid:?} m");
}

#[test]
fn feet_on_a_slope_too_slippery_to_stand_on_slip_as_far_as_the_body_slides() {
    // Friction 0.3 < tan 20 deg = 0.36: the robot slides down the ramp,
    // every foot with it, so each foot's slip is the body's travel. (At 0.2
    // it slides a metre and a half in the second, and the lightly loaded
    // middle feet bounce off the ramp for part of it.)
    let (moved, slid, _) = slip_while_standing(&slope(0.3), 30);
    assert!(moved > 0.02, "body moved only {moved} m in 1 s");
    for s in slid {
        assert!(
            (s - moved).abs() < 0.2 * moved,
            "a foot slid {s} m, the body {moved} m ({slid:?})"
        );
    }
}

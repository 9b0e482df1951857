//! Builds the robot in rapier: the body plate as the free root of one
//! multibody (reduced coordinates), three revolute joints per leg.
//!
//! Every link's frame has the body's orientation at the zero pose, with its
//! origin at the joint that drives it, so the joint angles rapier integrates
//! are exactly the joint-frame angles of `hexapod_model::kinematics`.

use crate::terrain::{ROBOT_GROUP, TERRAIN_GROUP};
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_JOINTS, NUM_LEGS, joint_index};
use hexapod_model::robot::RobotModel;
use rapier3d::prelude::*;

/// Handles of the robot's parts.
#[derive(Debug, Clone)]
pub struct RobotHandles {
    pub body: RigidBodyHandle,
    pub body_collider: ColliderHandle,
    /// Rigid body of the link each joint drives (coxa link for the coxa joint...).
    pub links: [RigidBodyHandle; NUM_JOINTS],
    /// Multibody joint handle of each joint.
    pub joints: [MultibodyJointHandle; NUM_JOINTS],
    pub feet: [ColliderHandle; NUM_LEGS],
    /// Coxa, femur and tibia colliders (not the feet).
    pub shins: Vec<ColliderHandle>,
}

fn robot_groups() -> InteractionGroups {
    InteractionGroups::new(ROBOT_GROUP, TERRAIN_GROUP, InteractionTestMode::And)
}

fn to_vec(v: nalgebra::Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// A friction coefficient high enough that the terrain's (combined with Min) rules.
const ROBOT_FRICTION: f32 = 10.0;

/// The body plate's mass as a uniform cuboid, its centre of mass moved by
/// the robot file's `body.com_offset_m` (the inertia about the centre of
/// mass is kept: a battery shifted by a centimetre).
fn body_mass_properties(robot: &RobotModel) -> MassProperties {
    let [hx, hy, hz] = robot.body.size_m.map(|s| s / 2.0);
    let m = robot.body.mass_kg;
    let inertia = Vector::new(
        (m / 3.0 * (hy * hy + hz * hz)) as f32,
        (m / 3.0 * (hx * hx + hz * hz)) as f32,
        (m / 3.0 * (hx * hx + hy * hy)) as f32,
    );
    let [cx, cy, cz] = robot.body.com_offset_m.map(|c| c as f32);
    MassProperties::new(Vector::new(cx, cy, cz), m as f32, inertia)
}

/// Adds the robot with its body at `body_pose` and every joint at zero; the
/// caller then sets the joint coordinates (see `World::set_joint_angles`).
pub fn build(
    robot: &RobotModel,
    body_pose: Pose,
    bodies: &mut RigidBodySet,
    colliders: &mut ColliderSet,
    multibodies: &mut MultibodyJointSet,
) -> RobotHandles {
    let dynamic = |pose: Pose| {
        RigidBodyBuilder::dynamic()
            .pose(pose)
            .can_sleep(false)
            .build()
    };
    let body = bodies.insert(dynamic(body_pose));
    let [sx, sy, sz] = robot.body.size_m.map(|s| s as f32 / 2.0);
    let body_collider = colliders.insert_with_parent(
        ColliderBuilder::cuboid(sx, sy, sz)
            .mass_properties(body_mass_properties(robot))
            .friction(ROBOT_FRICTION)
            .friction_combine_rule(CoefficientCombineRule::Min)
            .collision_groups(robot_groups()),
        body,
        bodies,
    );

    let g = &robot.geometry;
    let link_radius = robot.links.radius_m as f32;
    let foot_radius = g.foot_radius_m as f32;
    let mut links = Vec::with_capacity(NUM_JOINTS);
    let mut joints = Vec::with_capacity(NUM_JOINTS);
    let mut feet = Vec::with_capacity(NUM_LEGS);
    let mut shins = Vec::new();
    for leg in LegId::ALL {
        let geometry = robot.leg_geometry(leg);
        let out = to_vec(geometry.outward(0.0));
        let across = Vector::Z.cross(out);
        let mount = to_vec(geometry.mount_m);
        // (joint, anchor on the parent, axis, link length, link mass)
        let segments = [
            (
                JointKind::Coxa,
                mount,
                Vector::Z,
                g.coxa_length_m,
                robot.links.coxa_mass_kg,
            ),
            (
                JointKind::Femur,
                out * g.coxa_length_m as f32,
                across,
                g.femur_length_m,
                robot.links.femur_mass_kg,
            ),
            (
                JointKind::Tibia,
                out * g.femur_length_m as f32,
                across,
                g.tibia_length_m,
                robot.links.tibia_mass_kg,
            ),
        ];
        let mut parent = body;
        let mut parent_pose = body_pose;
        for (joint, anchor, axis, length_m, mass_kg) in segments {
            let pose = parent_pose * Pose::from_translation(anchor);
            let link = bodies.insert(dynamic(pose));
            let length = length_m as f32;
            let shin = match joint {
                JointKind::Tibia => {
                    // The foot ball ends where the kinematic foot is when the
                    // tibia is vertical; the thin shaft stops short of it.
                    let foot = ColliderBuilder::ball(foot_radius)
                        .translation(out * (length - foot_radius))
                        .mass(0.2 * mass_kg as f32)
                        .friction(ROBOT_FRICTION)
                        .friction_combine_rule(CoefficientCombineRule::Min)
                        .collision_groups(robot_groups());
                    feet.push(colliders.insert_with_parent(foot, link, bodies));
                    ColliderBuilder::capsule_from_endpoints(
                        Vector::ZERO,
                        out * (length - 2.5 * foot_radius),
                        0.6 * foot_radius,
                    )
                    .mass(0.8 * mass_kg as f32)
                }
                _ => {
                    ColliderBuilder::capsule_from_endpoints(Vector::ZERO, out * length, link_radius)
                        .mass(mass_kg as f32)
                }
            };
            shins.push(
                colliders.insert_with_parent(
                    shin.friction(ROBOT_FRICTION)
                        .friction_combine_rule(CoefficientCombineRule::Min)
                        .collision_groups(robot_groups()),
                    link,
                    bodies,
                ),
            );
            let [min, max] = geometry.limits_rad[joint as usize];
            let revolute = RevoluteJointBuilder::new(axis.normalize())
                .local_anchor1(anchor)
                .local_anchor2(Vector::ZERO)
                .limits([min as f32, max as f32])
                .motor_model(MotorModel::ForceBased);
            let handle = multibodies
                .insert(parent, link, revolute, true)
                .expect("a leg link joins the robot's multibody once");
            links.push(link);
            joints.push(handle);
            debug_assert_eq!(links.len() - 1, joint_index(leg, joint));
            parent = link;
            parent_pose = pose;
        }
    }
    RobotHandles {
        body,
        body_collider,
        links: links.try_into().expect("18 links"),
        joints: joints.try_into().expect("18 joints"),
        feet: feet.try_into().expect("6 feet"),
        shins,
    }
}

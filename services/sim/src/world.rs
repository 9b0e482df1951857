//! The simulated robot on its terrain: one physics world, stepped a tick at a
//! time, with AX-12A drives on all 18 joints.

use crate::robot_body::{self, RobotHandles};
use crate::servo_drive::{self, MotorSetting};
use crate::servo_model::{ServoModel, Thermal};
use crate::support::SupportCount;
use crate::terrain;
use hexapod_model::ax12;
use hexapod_model::legs::{LegId, NUM_JOINTS, NUM_LEGS};
use hexapod_model::plane::Plane;
use hexapod_model::robot::RobotModel;
use hexapod_model::scenario::Scenario;
use hexapod_model::{GRAVITY_M_S2, TICK_S};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

/// Physics settings. Defaults: see `Default`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhysicsSettings {
    /// Physics steps per 33 ms tick.
    pub substeps: usize,
    /// Solver iterations per step: rapier's substeps, each of which
    /// rebuilds the robot's mass matrix (the cost of a step).
    pub solver_iterations: usize,
    /// Gauss-Seidel passes over the constraints in each solver iteration
    /// (nearly free next to the mass matrix): what holds a foot on static
    /// friction.
    pub pgs_iterations: usize,
}

/// A collider touches the terrain when the terrain pushed on it in a
/// physics step: an impulse of a microsecond of 1 N (0.3 mN over a 3 ms step).
const TOUCH_MIN_IMPULSE_NS: f64 = 1e-6;

impl Default for PhysicsSettings {
    /// 11 steps of 3 ms a tick, one solver iteration (substep) each with 8
    /// Gauss-Seidel passes. Collisions are found and the servo reads
    /// sampled every 3 ms, as with rapier's default of 4 iterations, which
    /// made 44 substeps of 0.75 ms a tick and ran whole trials at 4.0x real
    /// time. The passes are nearly free next to a substep's mass matrix,
    /// and they decide whether the contact forces are solved at all. The
    /// stand check's foot forces (`--stand 3`, flat ground) at 1, 2, 4, 8,
    /// 16 and 32 passes: every foot 3.0-3.4 N at 1 and 2, then middle feet
    /// 2.24, 2.27, 2.28, 2.28 N and the others 3.67-3.78 N from 4 passes
    /// on. The stance, six feet where three fix the forces, has one
    /// answer, and 2 passes stopped short of it with the weight spread
    /// evenly: a kinder robot than the one simulated. Unconverged, the
    /// impulses also depend on the order the solver visits the legs in
    /// (left first): an open-loop walk and its mirror image (the same
    /// gait started at RF instead of LF) both turned the body clockwise,
    /// by 0.33 and 0.21 deg over 0.9 m at 2 passes, and by opposite
    /// amounts within a few hundredths at 8 (`tests/mirror.rs`). Static
    /// friction holds better too: standing on a 20 deg ramp at friction
    /// 0.8 the feet crept 0.01-0.07 mm in 5 s at 4 passes, 0.1-0.6 mm at 2.
    fn default() -> Self {
        Self {
            substeps: 11,
            solver_iterations: 1,
            pgs_iterations: 8,
        }
    }
}

/// What the world measured during one tick (averages over its physics steps).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickTruth {
    pub foot_force_n: [[f32; 3]; NUM_LEGS],
    /// Each foot in contact at the end of the tick (its last physics step).
    /// A touch in one step of a swing that lifts off again is not support.
    pub foot_contact: [bool; NUM_LEGS],
    /// Body and shins: touching in any step of the tick (a fault, counted
    /// however briefly it lasted).
    pub servo_torque_nm: [f32; NUM_JOINTS],
    /// Present Load register values at the end of the tick.
    pub load_raw: [u16; NUM_JOINTS],
    pub body_contact: bool,
    pub shin_contact: bool,
    /// How far each foot touching the ground at both ends of the tick moved
    /// along it (horizontally) in the tick: its slide.
    pub foot_slip_m: [f32; NUM_LEGS],
    /// Each foot's centre in the world at the end of the tick.
    pub foot_position_m: [[f32; 3]; NUM_LEGS],
    /// The fewest feet down in any physics step of the tick
    /// (`support::SupportCount`): support as the judge counts it.
    pub fewest_feet_down: usize,
}

/// Sums over the physics steps of a tick being simulated.
#[derive(Debug, Clone)]
pub struct TickInProgress {
    steps: usize,
    force_sum: [[f64; 3]; NUM_LEGS],
    torque_sum: [f64; NUM_JOINTS],
    /// What each drive's controller asks for (its duty: Present Load).
    settings: [MotorSetting; NUM_JOINTS],
    /// What reaches the output: nothing while the gear crosses its play.
    applied: [MotorSetting; NUM_JOINTS],
    truth: TickTruth,
}

impl Default for TickInProgress {
    fn default() -> Self {
        Self {
            steps: 0,
            force_sum: [[0.0; 3]; NUM_LEGS],
            torque_sum: [0.0; NUM_JOINTS],
            settings: [MotorSetting::Off; NUM_JOINTS],
            applied: [MotorSetting::Off; NUM_JOINTS],
            truth: TickTruth::default(),
        }
    }
}

impl TickInProgress {
    /// Physics steps done so far in this tick.
    pub fn steps(&self) -> usize {
        self.steps
    }
}

pub struct World {
    physics: PhysicsWorld,
    robot: RobotModel,
    handles: RobotHandles,
    terrain: Vec<ColliderHandle>,
    multibody: MultibodyIndex,
    /// Link id of each joint's link inside the multibody.
    link_ids: [usize; NUM_JOINTS],
    /// Each joint's degree of freedom in the multibody (damping, armature).
    dof_ids: [usize; NUM_JOINTS],
    /// Backlash, heat, overload and sensor of each servo.
    servos: Vec<ServoModel>,
    goals_units: [u16; NUM_JOINTS],
    /// Per servo: its zero's error against the robot file's (randomised
    /// trials); the servo reports true + error.
    calibration_error_units: [i16; NUM_JOINTS],
    torque_enabled: [bool; NUM_JOINTS],
    /// Compliance, punch and torque limit in force per servo.
    drive_registers: [servo_drive::DriveRegisters; NUM_JOINTS],
    settings: PhysicsSettings,
    time_s: f64,
    steps: u64,
    /// Wall time spent inside rapier's step (where a tick's time goes).
    rapier_time: std::time::Duration,
    /// Each foot's centre and whether it touched, at the last tick's end.
    feet_at_tick_end: [([f32; 3], bool); NUM_LEGS],
    /// Feet down step by step, for the judge's support count.
    support: SupportCount,
}

/// Gap left under the lowest foot when the robot is placed, so that it
/// starts just above the terrain and settles onto it.
const DROP_GAP_M: f64 = 0.002;

impl World {
    /// The robot in its default stance, standing on the terrain under the
    /// scenario's start position, its servos holding the stance.
    pub fn new(robot: &RobotModel, scenario: &Scenario, settings: PhysicsSettings) -> World {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, -GRAVITY_M_S2 as f32);
        physics.integration_parameters.dt = (TICK_S / settings.substeps as f64) as f32;
        physics.integration_parameters.num_solver_iterations = settings.solver_iterations;
        physics.integration_parameters.num_internal_pgs_iterations = settings.pgs_iterations;
        let terrain = terrain::build(scenario, &mut physics.colliders);

        let stance: Vec<[f64; 3]> = LegId::ALL
            .iter()
            .map(|&leg| robot.stance_angles(leg))
            .collect();
        let body_pose = place_on_terrain(robot, scenario, &physics.colliders, &terrain);
        let handles = robot_body::build(
            robot,
            body_pose,
            &mut physics.bodies,
            &mut physics.colliders,
            &mut physics.multibody_joints,
        );
        let multibody = physics
            .multibody_joints
            .rigid_body_link(handles.body)
            .expect("the body roots the multibody")
            .multibody;
        let mb = physics
            .multibody_joints
            .get_multibody_mut(multibody)
            .expect("multibody exists");
        mb.set_self_contacts_enabled(false);
        let mut link_ids = [0usize; NUM_JOINTS];
        for (i, link) in handles.links.iter().enumerate() {
            link_ids[i] = physics
                .multibody_joints
                .rigid_body_link(*link)
                .expect("link in multibody")
                .id;
        }
        let mb = physics
            .multibody_joints
            .get_multibody(multibody)
            .expect("multibody exists");
        let dof_ids: [usize; NUM_JOINTS] =
            std::array::from_fn(|i| mb.link(link_ids[i]).expect("link").assembly_id());

        let mut goals_units = [ax12::CENTRE_UNITS; NUM_JOINTS];
        for (leg, angles) in LegId::ALL.iter().zip(&stance) {
            for (j, angle) in angles.iter().enumerate() {
                goals_units[leg.index() * 3 + j] = ax12::rad_to_units(*angle);
            }
        }
        let mut world = World {
            physics,
            robot: robot.clone(),
            handles,
            terrain,
            multibody,
            link_ids,
            dof_ids,
            servos: Vec::new(),
            goals_units,
            calibration_error_units: [0; NUM_JOINTS],
            torque_enabled: [true; NUM_JOINTS],
            drive_registers: [servo_drive::DriveRegisters::from_params(&robot.servo); NUM_JOINTS],
            settings,
            time_s: 0.0,
            steps: 0,
            rapier_time: std::time::Duration::ZERO,
            feet_at_tick_end: [([0.0; 3], false); NUM_LEGS],
            support: SupportCount::new(settings.substeps),
        };
        world.configure_servo_dofs();
        let angles: Vec<f64> = stance.iter().flatten().copied().collect();
        world.set_joint_angles(&angles.try_into().expect("18 angles"));
        world.servos = (0..NUM_JOINTS)
            .map(|j| ServoModel::new(&robot.servo, j, world.joint_angle_rad(j)))
            .collect();
        world
    }

    /// Armature (reflected rotor inertia), back-EMF damping and gearbox
    /// friction on the 18 servo DoFs; nothing on the free root.
    fn configure_servo_dofs(&mut self) {
        let servo = &self.robot.servo;
        let (armature, damping, friction) = (
            servo.armature_kg_m2 as f32,
            servo.back_emf_damping_nm_s_per_rad() as f32,
            servo.friction_torque_nm as f32,
        );
        let mb = self.multibody_mut();
        mb.damping_mut().fill(0.0);
        mb.armature_mut().fill(0.0);
        mb.frictions_mut().fill(0.0);
        let dofs: Vec<usize> = mb.links().skip(1).map(|l| l.assembly_id()).collect();
        for dof in dofs {
            mb.damping_mut()[dof] = damping;
            mb.armature_mut()[dof] = armature;
            mb.frictions_mut()[dof] = friction;
        }
    }

    fn multibody(&self) -> &Multibody {
        self.physics
            .multibody_joints
            .get_multibody(self.multibody)
            .expect("multibody exists")
    }

    fn multibody_mut(&mut self) -> &mut Multibody {
        self.physics
            .multibody_joints
            .get_multibody_mut(self.multibody)
            .expect("multibody exists")
    }

    /// Puts every joint at the given angle (used for placement and tests),
    /// with all velocities zero.
    pub fn set_joint_angles(&mut self, angles_rad: &[f64; NUM_JOINTS]) {
        let link_ids = self.link_ids;
        let mb = self
            .physics
            .multibody_joints
            .get_multibody_mut(self.multibody)
            .expect("multibody exists");
        // Make sure the root is a free joint before counting DoFs.
        mb.forward_kinematics(&self.physics.bodies, true);
        let mut disp = vec![0.0f32; mb.ndofs()];
        for (i, &link_id) in link_ids.iter().enumerate() {
            let link = mb.link(link_id).expect("link");
            disp[link.assembly_id()] = angles_rad[i] as f32 - link.joint().coords()[3];
        }
        mb.apply_displacements(&disp);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(&self.physics.bodies, true);
        mb.update_rigid_bodies(&mut self.physics.bodies, true);
    }

    /// True angle of a joint.
    pub fn joint_angle_rad(&self, joint: usize) -> f64 {
        let mb = self.multibody();
        f64::from(
            mb.link(self.link_ids[joint])
                .expect("link")
                .joint()
                .coords()[3],
        )
    }

    /// True angular velocity of a joint.
    pub fn joint_velocity_rad_s(&self, joint: usize) -> f64 {
        let mb = self.multibody();
        let link = mb.link(self.link_ids[joint]).expect("link");
        f64::from(mb.joint_velocity(link)[0])
    }

    /// Sets a goal in servo units; clamped to the joint's limits as a real
    /// servo's angle-limit registers would.
    /// (In the servo's own units: with a calibration error the drive
    /// aims at goal - error in the kinematic frame.)
    pub fn set_goal_units(&mut self, joint: usize, goal_units: u16) {
        let (leg, kind) = hexapod_model::legs::joint_of_index(joint).expect("joint index < 18");
        let [min, max] = self.robot.leg_geometry(leg).limits_rad[kind as usize];
        let lo = ax12::rad_to_units(min);
        let hi = ax12::rad_to_units(max);
        let servo_goal = i32::from(goal_units.clamp(lo, hi));
        let true_goal = servo_goal - i32::from(self.calibration_error_units[joint]);
        self.goals_units[joint] = true_goal.clamp(0, i32::from(ax12::MAX_POSITION_UNITS)) as u16;
    }

    /// The Goal Position register (the servo's own units).
    pub fn goal_units(&self, joint: usize) -> u16 {
        let servo_goal =
            i32::from(self.goals_units[joint]) + i32::from(self.calibration_error_units[joint]);
        servo_goal.clamp(0, i32::from(ax12::MAX_POSITION_UNITS)) as u16
    }

    /// A servo whose own zero sits `error_units` from the one the robot
    /// file assumes (an imperfect calibration): it reports true + error and
    /// is driven to goal - error. The goal in force keeps its true angle.
    pub fn set_calibration_error_units(&mut self, joint: usize, error_units: i16) {
        self.calibration_error_units[joint] = error_units;
    }

    pub fn set_torque_enabled(&mut self, joint: usize, enabled: bool) {
        self.torque_enabled[joint] = enabled;
    }

    /// The drive registers a servo's controller uses from now on (the
    /// virtual chain's, as a bus master wrote them).
    pub fn set_drive_registers(&mut self, joint: usize, registers: servo_drive::DriveRegisters) {
        self.drive_registers[joint] = registers;
    }

    pub fn torque_enabled(&self, joint: usize) -> bool {
        self.torque_enabled[joint]
    }

    /// Scales one servo's stall torque (a weak or worn servo; fault injection).
    pub fn set_servo_strength(&mut self, joint: usize, fraction: f64) {
        self.servos[joint].strength = fraction;
    }

    /// Scales one servo's stall torque by `factor` (a randomised servo).
    pub fn scale_servo_strength(&mut self, joint: usize, factor: f64) {
        self.servos[joint].strength *= factor;
    }

    /// Present Position as the servo's sensor reads it now: the output's
    /// angle with the sensor's noise, in whole units.
    pub fn read_position_units(&mut self, joint: usize) -> u16 {
        let angle = self.joint_angle_rad(joint)
            + f64::from(self.calibration_error_units[joint]) * ax12::RAD_PER_UNIT;
        self.servos[joint].encoder.read_units(angle)
    }

    /// Present Temperature of a servo (whole degrees).
    pub fn temperature_c(&self, joint: usize) -> u8 {
        self.servos[joint].thermal.register_c()
    }

    /// Temperature of a servo, unrounded.
    pub fn temperature_exact_c(&self, joint: usize) -> f64 {
        self.servos[joint].thermal.temperature_c()
    }

    /// Whether a servo's drive is in the overload condition now.
    pub fn overloaded(&self, joint: usize) -> bool {
        self.servos[joint]
            .overload
            .overloaded(&self.servos[joint].params(&self.robot.servo))
    }

    /// The gear's position in the play (tests and diagnostics).
    pub fn gear_angle_rad(&self, joint: usize) -> f64 {
        self.servos[joint].backlash.gear_rad()
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    pub fn physics_steps(&self) -> u64 {
        self.steps
    }

    /// Wall time spent in rapier's steps so far.
    pub fn rapier_time(&self) -> std::time::Duration {
        self.rapier_time
    }

    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    pub fn settings(&self) -> PhysicsSettings {
        self.settings
    }

    /// Body pose in the world: position and orientation.
    pub fn body_pose(&self) -> (Vector3<f64>, UnitQuaternion<f64>) {
        let pose = self.physics.bodies[self.handles.body].position();
        let t = pose.translation;
        let q = pose.rotation;
        let quat = nalgebra::Quaternion::new(
            f64::from(q.w),
            f64::from(q.x),
            f64::from(q.y),
            f64::from(q.z),
        );
        (
            Vector3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z)),
            UnitQuaternion::from_quaternion(quat),
        )
    }

    pub fn body_velocity_m_s(&self) -> Vector3<f64> {
        let v = self.physics.bodies[self.handles.body].linvel();
        Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
    }

    /// Angle between the body's z axis and the vertical.
    pub fn tilt_deg(&self) -> f64 {
        let (_, q) = self.body_pose();
        let z = q * Vector3::z();
        z.z.clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// Terrain height under a point.
    pub fn terrain_height_m(&self, x: f64, y: f64) -> f64 {
        f64::from(terrain::height_at(
            &self.physics.colliders,
            &self.terrain,
            x as f32,
            y as f32,
        ))
    }

    /// Total mass of the simulated robot, as rapier sees it.
    pub fn robot_mass_kg(&self) -> f64 {
        std::iter::once(self.handles.body)
            .chain(self.handles.links)
            .map(|h| f64::from(self.physics.bodies[h].mass()))
            .sum()
    }

    /// Advances one 33 ms tick with the current goals.
    pub fn step_tick(&mut self) -> TickTruth {
        let mut tick = TickInProgress::default();
        for _ in 0..self.settings.substeps {
            self.step_physics(&mut tick);
        }
        self.finish_tick(tick)
    }

    /// One physics step of a tick in progress (for callers that interleave
    /// the steps with wall time, like the virtual servo chain).
    pub fn step_physics(&mut self, tick: &mut TickInProgress) {
        let dt = f64::from(self.physics.integration_parameters.dt);
        self.apply_drives(&mut tick.settings, &mut tick.applied);
        let started = std::time::Instant::now();
        self.physics.step();
        self.rapier_time += started.elapsed();
        self.steps += 1;
        tick.steps += 1;
        let ambient_c = f64::from(self.robot.servo.ambient_temperature_c);
        for j in 0..NUM_JOINTS {
            let angle = self.joint_angle_rad(j);
            let velocity = self.joint_velocity_rad_s(j);
            let params = self.servos[j].params(&self.robot.servo);
            let torque = servo_drive::output_torque_nm(&params, &tick.applied[j], angle, velocity);
            tick.torque_sum[j] += torque;
            let registers = self.drive_registers[j];
            let limit_nm =
                params.stall_torque_nm * f64::from(registers.torque_limit_units.min(1023)) / 1023.0;
            let duty_nm = servo_drive::duty_torque_nm(&tick.settings[j], angle).abs();
            let saturated = limit_nm > 0.0 && duty_nm >= limit_nm * (1.0 - 1e-9);
            let servo = &mut self.servos[j];
            servo.backlash.follow(angle);
            servo
                .thermal
                .step(&params, Thermal::current_a(&params, torque), ambient_c, dt);
            servo.overload.step(&params, saturated, velocity, dt);
        }
        for (leg, sum) in tick.force_sum.iter_mut().enumerate() {
            let (impulse, touching) = self.contact_impulse(self.handles.feet[leg]);
            for (total, part) in sum.iter_mut().zip(impulse) {
                *total += part;
            }
            // Overwritten each step: the last step's state stands.
            tick.truth.foot_contact[leg] = touching;
        }
        self.support.step(&tick.truth.foot_contact);
        tick.truth.body_contact |= self.contact_impulse(self.handles.body_collider).1;
        tick.truth.shin_contact |= self
            .handles
            .shins
            .iter()
            .any(|&c| self.contact_impulse(c).1);
    }

    /// Present Load register of a joint as the drive stands now.
    pub fn load_raw(&self, tick: &TickInProgress, joint: usize) -> u16 {
        servo_drive::present_load_raw(
            &self.servos[joint].params(&self.robot.servo),
            &tick.settings[joint],
            self.joint_angle_rad(joint),
        )
    }

    /// Ends a tick: averages over its steps, the clock advances 33 ms.
    pub fn finish_tick(&mut self, tick: TickInProgress) -> TickTruth {
        let dt = f64::from(self.physics.integration_parameters.dt);
        let steps = tick.steps.max(1) as f64;
        let mut truth = tick.truth;
        truth.fewest_feet_down = self.support.end_tick();
        self.time_s += TICK_S;
        for (force, sum) in truth.foot_force_n.iter_mut().zip(tick.force_sum) {
            *force = sum.map(|f| (f / (dt * steps)) as f32);
        }
        for j in 0..NUM_JOINTS {
            truth.servo_torque_nm[j] = (tick.torque_sum[j] / steps) as f32;
            truth.load_raw[j] = self.load_raw(&tick, j);
        }
        for leg in 0..NUM_LEGS {
            let t = self.physics.colliders[self.handles.feet[leg]]
                .position()
                .translation;
            truth.foot_position_m[leg] = [t.x, t.y, t.z];
            // A foot on the ground at both ends of the tick that moved
            // along it slid (rolling moves the centre only by the radius
            // times the tibia's turn: a twentieth of a millimetre a tick).
            let (before, was_touching) = self.feet_at_tick_end[leg];
            if was_touching && truth.foot_contact[leg] {
                truth.foot_slip_m[leg] = (t.x - before[0]).hypot(t.y - before[1]);
            }
            self.feet_at_tick_end[leg] = ([t.x, t.y, t.z], truth.foot_contact[leg]);
        }
        truth
    }

    /// Sets every joint motor from the drive law for this physics step.
    /// `settings` gets what each controller asks for; `applied` what
    /// reaches the output through the gear play: while the gear crosses
    /// the play (at the speed the duty gives an unloaded motor) the output
    /// gets no drive, and is decoupled from the rotor's inertia and
    /// back-EMF too.
    fn apply_drives(
        &mut self,
        settings: &mut [MotorSetting; NUM_JOINTS],
        applied: &mut [MotorSetting; NUM_JOINTS],
    ) {
        let dt = f64::from(self.physics.integration_parameters.dt);
        let mut coupled = [true; NUM_JOINTS];
        let mut damping = [0.0f32; NUM_JOINTS];
        let mut armature = [0.0f32; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let params = self.servos[j].params(&self.robot.servo);
            let angle = self.joint_angle_rad(j);
            let setting = servo_drive::motor_setting(
                &params,
                &self.drive_registers[j],
                self.robot.legs[j / 3].servo_directions[j % 3],
                self.goals_units[j],
                angle,
                self.torque_enabled[j],
            );
            settings[j] = setting;
            let duty_nm = servo_drive::duty_torque_nm(&setting, angle);
            let backlash = &mut self.servos[j].backlash;
            let engaged = if duty_nm != 0.0 {
                let speed = duty_nm.abs() / params.stall_torque_nm * params.no_load_speed_rad_s();
                backlash.advance(angle, duty_nm.signum(), speed * dt)
            } else {
                false
            };
            applied[j] = if engaged { setting } else { MotorSetting::Off };
            coupled[j] = engaged || backlash.coupled(angle);
            damping[j] = params.back_emf_damping_nm_s_per_rad() as f32;
            armature[j] = params.armature_kg_m2 as f32;
        }
        let (link_ids, dof_ids) = (self.link_ids, self.dof_ids);
        let mb = self.multibody_mut();
        for j in 0..NUM_JOINTS {
            let on = if coupled[j] { 1.0 } else { 0.0 };
            mb.damping_mut()[dof_ids[j]] = damping[j] * on;
            mb.armature_mut()[dof_ids[j]] = armature[j] * on;
        }
        for (j, setting) in applied.iter().enumerate() {
            let data = &mut mb.link_mut(link_ids[j]).expect("link").joint.data;
            match *setting {
                MotorSetting::Off => {
                    data.set_motor(JointAxis::AngX, 0.0, 0.0, 0.0, 0.0);
                    data.set_motor_max_force(JointAxis::AngX, 0.0);
                }
                MotorSetting::Spring {
                    target_rad,
                    stiffness_nm_per_rad,
                    max_torque_nm,
                } => {
                    data.set_motor(
                        JointAxis::AngX,
                        target_rad as f32,
                        0.0,
                        stiffness_nm_per_rad as f32,
                        0.0,
                    );
                    data.set_motor_max_force(JointAxis::AngX, max_torque_nm as f32);
                }
                MotorSetting::Constant { torque_nm } => {
                    // A velocity motor asking for far more than it may give
                    // saturates at its max force: a constant torque.
                    let toward = 1.0e3f32.copysign(torque_nm as f32);
                    data.set_motor(JointAxis::AngX, 0.0, toward, 0.0, 1.0e3);
                    data.set_motor_max_force(JointAxis::AngX, torque_nm.abs() as f32);
                }
            }
        }
    }

    /// Impulse of the last physics step on a collider from the terrain, and
    /// whether it touches: whether the terrain pushed on it in that step.
    /// (A pair with active solver contacts is not yet a touch: rapier makes
    /// speculative contacts up to 2 cm out, and a foot that hovered over a
    /// bump, or stood unloaded in a dip, counted as support.)
    fn contact_impulse(&self, collider: ColliderHandle) -> ([f64; 3], bool) {
        let mut impulse = [0.0f64; 3];
        for pair in self.physics.narrow_phase.contact_pairs_with(collider) {
            if !pair.has_any_active_contact() {
                continue;
            }
            // The pair's impulse pushes collider2 away from collider1.
            let sign = if pair.collider2 == collider {
                1.0
            } else {
                -1.0
            };
            let total = pair.total_impulse();
            impulse[0] += sign * f64::from(total.x);
            impulse[1] += sign * f64::from(total.y);
            impulse[2] += sign * f64::from(total.z);
        }
        let [x, y, z] = impulse;
        let touching = (x * x + y * y + z * z).sqrt() > TOUCH_MIN_IMPULSE_NS;
        (impulse, touching)
    }
}

/// Body pose for the default stance over the terrain at the scenario's
/// start: the body parallel to the least-squares plane through the terrain
/// under the six feet (the paper's levelling), the lowest foot just above it.
fn place_on_terrain(
    robot: &RobotModel,
    scenario: &Scenario,
    colliders: &ColliderSet,
    terrain: &[ColliderHandle],
) -> Pose {
    let start = &scenario.start;
    let heading = Rotation3::from_axis_angle(&Vector3::z_axis(), start.yaw_deg.to_radians());
    let centre = Vector3::new(start.x_m, start.y_m, 0.0);
    let feet: Vec<Vector3<f64>> = LegId::ALL
        .iter()
        .map(|&leg| robot.stance_foot(leg))
        .collect();
    let ground = |p: &Vector3<f64>| {
        f64::from(terrain::height_at(
            colliders, terrain, p.x as f32, p.y as f32,
        ))
    };
    let mut rotation: Matrix3<f64> = *heading.matrix();
    // Two passes: the footprint moves a little once the body is tilted.
    for _ in 0..2 {
        // Terrain under each foot, in the heading frame.
        let samples: Vec<Vector3<f64>> = feet
            .iter()
            .map(|f| {
                let world = centre + rotation * f;
                let local = heading.inverse() * (world - centre);
                Vector3::new(local.x, local.y, ground(&world))
            })
            .collect();
        let plane = Plane::fit(&samples).unwrap_or(Plane {
            a: 0.0,
            b: 0.0,
            c: 0.0,
        });
        rotation = heading.matrix() * plane.rotation();
    }
    let lift = feet
        .iter()
        .map(|f| {
            let world = centre + rotation * f;
            ground(&world) - world.z
        })
        .fold(f64::NEG_INFINITY, f64::max);
    let position = centre + Vector3::new(0.0, 0.0, lift + DROP_GAP_M);
    let q = UnitQuaternion::from_matrix(&rotation);
    let rot = Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32);
    Pose::from_parts(
        Vector::new(position.x as f32, position.y as f32, position.z as f32),
        rot,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat() -> Scenario {
        Scenario::resolve("flat").unwrap()
    }

    #[test]
    fn rapier_links_follow_the_shared_kinematics() {
        // Where rapier puts each foot link must be where our FK says.
        let robot = RobotModel::default();
        let mut world = World::new(&robot, &flat(), PhysicsSettings::default());
        let angles: [f64; NUM_JOINTS] =
            std::array::from_fn(|j| [0.3, -0.4, 1.2][j % 3] * if j < 9 { 1.0 } else { -0.5 });
        world.set_joint_angles(&angles);
        let (p, q) = world.body_pose();
        for leg in LegId::ALL {
            let i = leg.index() * 3;
            let foot_body =
                robot
                    .leg_geometry(leg)
                    .forward(&[angles[i], angles[i + 1], angles[i + 2]]);
            let tibia_link = world.physics.bodies[world.handles.links[i + 2]].position();
            let out = robot.leg_geometry(leg).outward(angles[i]);
            // The tibia link's frame origin is the tibia joint; the foot is
            // along the tibia; compare the joint positions instead.
            let points = robot
                .leg_geometry(leg)
                .points(&[angles[i], angles[i + 1], angles[i + 2]]);
            let expect = p + q * points.tibia_joint;
            let got = Vector3::new(
                f64::from(tibia_link.translation.x),
                f64::from(tibia_link.translation.y),
                f64::from(tibia_link.translation.z),
            );
            assert!(
                (got - expect).norm() < 1e-5,
                "{leg}: {got} vs {expect} (foot {foot_body}, out {out})"
            );
            for j in 0..3 {
                assert!((world.joint_angle_rad(i + j) - angles[i + j]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn a_foot_is_support_if_in_contact_at_the_end_of_the_tick() {
        let robot = RobotModel::default();
        let mut world = World::new(&robot, &flat(), PhysicsSettings::default());
        for _ in 0..30 {
            world.step_tick();
        }
        let leg = LegId::LF;
        let stance = robot.stance_foot(leg);
        let lifted = robot
            .leg_geometry(leg)
            .inverse(&(stance + Vector3::new(0.0, 0.0, 0.03)))
            .unwrap();
        let down = robot.leg_geometry(leg).inverse(&stance).unwrap();
        let mut seen = [false, false];
        // Lift the foot, then put it down again, a tick at a time.
        for (k, angles) in std::iter::repeat_n(lifted, 20)
            .chain(std::iter::repeat_n(down, 20))
            .enumerate()
        {
            for (j, angle) in angles.iter().enumerate() {
                world.set_goal_units(leg.index() * 3 + j, ax12::rad_to_units(*angle));
            }
            let truth = world.step_tick();
            let at_end = world.contact_impulse(world.handles.feet[leg.index()]).1;
            assert_eq!(truth.foot_contact[leg.index()], at_end, "tick {k}");
            seen[usize::from(at_end)] = true;
            // The other feet stand throughout.
            assert!(
                truth.foot_contact.iter().filter(|&&c| c).count() >= 5,
                "tick {k}"
            );
        }
        assert_eq!(seen, [true, true], "the foot was lifted and put down");
    }

    #[test]
    fn placed_with_the_lowest_foot_just_above_flat_ground() {
        let robot = RobotModel::default();
        let world = World::new(&robot, &flat(), PhysicsSettings::default());
        let (p, q) = world.body_pose();
        assert!(
            (p.z - (robot.stance.body_height_m + DROP_GAP_M)).abs() < 1e-5,
            "{p}"
        );
        assert!(q.angle() < 1e-6);
        assert!((world.robot_mass_kg() - robot.total_mass_kg()).abs() < 1e-3);
    }

    #[test]
    fn a_calibration_error_shifts_what_the_servo_reports_and_where_it_drives() {
        let robot = RobotModel::default();
        let mut world = World::new(&robot, &flat(), PhysicsSettings::default());
        let mut reference = World::new(&robot, &flat(), PhysicsSettings::default());
        let femur = hexapod_model::legs::joint_index(
            LegId::LM,
            hexapod_model::kinematics::JointKind::Femur,
        );
        world.set_calibration_error_units(femur, 3);
        // At rest in the same pose, the servo with the error reads 3 more.
        let shifted = i32::from(world.read_position_units(femur));
        let true_units = i32::from(reference.read_position_units(femur));
        assert!(
            (shifted - true_units - 3).abs() <= 1,
            "{shifted} vs {true_units}"
        );
        // A goal goes into the register as written and is driven 3 units
        // lower in the kinematic frame.
        world.set_goal_units(femur, 600);
        reference.set_goal_units(femur, 597);
        assert_eq!(world.goal_units(femur), 600);
        assert_eq!(world.goals_units[femur], reference.goals_units[femur]);
    }

    #[test]
    fn the_body_centre_of_mass_moves_with_the_robot_file() {
        let mut robot = RobotModel::default();
        robot.body.com_offset_m = [0.01, -0.005, 0.0];
        let world = World::new(&robot, &flat(), PhysicsSettings::default());
        let body = &world.physics.bodies[world.handles.body];
        let com = body.mass_properties().local_mprops.local_com;
        assert!(
            (com.x - 0.01).abs() < 1e-6 && (com.y + 0.005).abs() < 1e-6,
            "{com:?}"
        );
        assert!((world.robot_mass_kg() - robot.total_mass_kg()).abs() < 1e-3);
    }
}

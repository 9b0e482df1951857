//! `hexapod-bus calibrate`: a robot file fitted to the real robot. With
//! torque off, the user puts the robot in the kinematic-zero pose; the raw
//! positions give `servo_offsets_units`. Then each joint is turned by hand in
//! its positive direction; the sign of the change gives `servo_directions`
//! (or they are taken from another robot file with `--directions-from`).
//! Every prompt waits for a line on stdin, so the steps can be scripted.

use crate::link::{self, Link};
use crate::query;
use hexapod_dynamixel::control_table as reg;
use hexapod_dynamixel::protocol::{BROADCAST_ID, Instruction};
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{NUM_JOINTS, joint_of_index};
use hexapod_model::robot::{RobotModel, Trim};
use std::io::{BufRead, Write};
use std::path::Path;
use std::time::Duration;

/// Raw units a servo sits from 512 beyond which its horn is likely off by a
/// spline tooth or the pose is wrong (about 29 degrees).
const SUSPICIOUS_OFFSET_UNITS: i32 = 100;

pub struct Options<'a> {
    pub device: &'a str,
    pub baud: u32,
    pub latency_timer_ms: f64,
    pub out: &'a Path,
    /// Directions taken from this robot file instead of asked for.
    pub directions_from: Option<RobotModel>,
    /// A joint turned by hand must move at least this far.
    pub min_move_units: u16,
}

/// Runs the guided calibration, prompts on stdout, answers from `input`.
pub fn run(base: &RobotModel, options: &Options, input: &mut impl BufRead) -> Result<(), String> {
    let mut link = link::open(options.device, options.baud)?;
    let timeout = query::reply_timeout(options.latency_timer_ms, options.baud);
    let missing: Vec<String> = (0..NUM_JOINTS)
        .filter(|&j| !query::ping_listed(&mut link, base.servo_id(j), timeout))
        .map(|j| crate::joint_name(base, j))
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "no answer from {}: run `hexapod-bus scan` first",
            missing.join(", ")
        ));
    }
    let off = Instruction::Write {
        address: reg::TORQUE_ENABLE.address,
        data: vec![0],
    };
    link.send(BROADCAST_ID, &off).map_err(|e| e.to_string())?;
    say("Torque is off on every servo.");
    say(
        "Put the robot in the kinematic-zero pose: every coxa along its mounting direction, \
         femurs and tibias straight and horizontal (the legs stretched out flat). \
         Press Enter when it is there.",
    );
    wait_for_enter(input, "the zero pose")?;
    let raw = read_positions(&mut link, base, timeout)?;
    let mut robot = base.clone();
    // A trim corrected the old offsets' error, which the new ones replace:
    // it starts again from none, to be set after a straight walk.
    if robot.trim != Trim::default() {
        say(&format!(
            "note: the yaw trim of {} deg/m is reset to 0 (it corrected the old calibration): \
             walk a straight metre and set [trim] again if it pulls to one side",
            robot.trim.yaw_deg_per_m
        ));
        robot.trim = Trim::default();
    }
    for (joint, &position) in raw.iter().enumerate() {
        let offset = i32::from(position) - 512;
        if offset.abs() > SUSPICIOUS_OFFSET_UNITS {
            say(&format!(
                "warning: {} reads {position}, {offset} units from the centre: check its horn and the pose",
                crate::joint_name(base, joint)
            ));
        }
        robot.legs[joint / 3].servo_offsets_units[joint % 3] = offset as i16;
    }
    match &options.directions_from {
        Some(source) => {
            for joint in 0..NUM_JOINTS {
                robot.legs[joint / 3].servo_directions[joint % 3] =
                    source.legs[joint / 3].servo_directions[joint % 3];
            }
            say("Directions taken from the given robot file.");
        }
        None => {
            for joint in 0..NUM_JOINTS {
                let direction = ask_direction(&mut link, base, joint, options, timeout, input)?;
                robot.legs[joint / 3].servo_directions[joint % 3] = direction;
            }
        }
    }
    robot
        .validate()
        .map_err(|e| e.into_config_error("the calibrated robot").to_string())?;
    write_robot(&robot, options.out)?;
    // What was written must load as a robot file.
    RobotModel::load(options.out).map_err(|e| format!("the written file does not load: {e}"))?;
    say(&format!("Wrote {}.", options.out.display()));
    Ok(())
}

fn say(line: &str) {
    println!("{line}");
    let _ = std::io::stdout().flush();
}

fn wait_for_enter(input: &mut impl BufRead, step: &str) -> Result<(), String> {
    let mut line = String::new();
    match input.read_line(&mut line) {
        Ok(0) => Err(format!("stdin closed while waiting for {step}")),
        Ok(_) => Ok(()),
        Err(e) => Err(format!("reading stdin: {e}")),
    }
}

fn read_positions(
    link: &mut Link,
    robot: &RobotModel,
    timeout: Duration,
) -> Result<[u16; NUM_JOINTS], String> {
    let mut raw = [0u16; NUM_JOINTS];
    for (joint, slot) in raw.iter_mut().enumerate() {
        *slot = read_position(link, robot, joint, timeout)?;
    }
    Ok(raw)
}

fn read_position(
    link: &mut Link,
    robot: &RobotModel,
    joint: usize,
    timeout: Duration,
) -> Result<u16, String> {
    query::read_register(link, robot.servo_id(joint), reg::PRESENT_POSITION, timeout)
        .map(|(value, _)| value)
        .map_err(|e| {
            format!(
                "reading the position of {}: {e}",
                crate::joint_name(robot, joint)
            )
        })
}

/// What "positive" means for a joint, in words a person holding the leg
/// can follow (see the kinematics' conventions).
fn positive_hint(kind: JointKind) -> &'static str {
    match kind {
        JointKind::Coxa => "counter-clockwise seen from above",
        JointKind::Femur | JointKind::Tibia => "downwards (the foot goes down)",
    }
}

fn ask_direction(
    link: &mut Link,
    robot: &RobotModel,
    joint: usize,
    options: &Options,
    timeout: Duration,
    input: &mut impl BufRead,
) -> Result<i8, String> {
    let (_, kind) = joint_of_index(joint).expect("joint index");
    let name = crate::joint_name(robot, joint);
    let before = read_position(link, robot, joint, timeout)?;
    say(&format!(
        "Turn {name} by hand {} by about 20 degrees, hold it there and press Enter.",
        positive_hint(kind)
    ));
    wait_for_enter(input, &format!("{name} to be turned"))?;
    let after = read_position(link, robot, joint, timeout)?;
    infer_direction(before, after, options.min_move_units)
        .map_err(|moved| {
            format!(
                "{name} moved {moved} units (from {before} to {after}); at least {} are needed to tell its direction",
                options.min_move_units
            )
        })
}

/// +1 if the raw position grew when the joint turned positive, -1 if it
/// fell; Err(the move) if it moved too little to tell.
pub fn infer_direction(before: u16, after: u16, min_move_units: u16) -> Result<i8, i32> {
    let moved = i32::from(after) - i32::from(before);
    if moved.unsigned_abs() < u32::from(min_move_units) {
        Err(moved)
    } else {
        Ok(moved.signum() as i8)
    }
}

fn write_robot(robot: &RobotModel, path: &Path) -> Result<(), String> {
    let text = toml::to_string(robot).map_err(|e| format!("writing the robot file: {e}"))?;
    let header = "# Written by `hexapod-bus calibrate`: servo_offsets_units from the\n\
                  # kinematic-zero pose, servo_directions from turning each joint.\n";
    std::fs::write(path, format!("{header}{text}"))
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_direction_is_the_sign_of_the_move() {
        assert_eq!(infer_direction(500, 560, 20), Ok(1));
        assert_eq!(infer_direction(500, 440, 20), Ok(-1));
        assert_eq!(infer_direction(500, 519, 20), Err(19));
        assert_eq!(infer_direction(500, 481, 20), Err(-19));
        assert_eq!(infer_direction(0, 1023, 20), Ok(1));
    }
}

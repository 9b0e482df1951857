//! `hexapod-bus scan`: which servos answer, at which baud, against the robot
//! file's list.

use crate::link::{self, Link};
use crate::query;
use hexapod_dynamixel::control_table::{self as reg, AX12A_MODEL_NUMBER};
use hexapod_dynamixel::protocol::{MAX_ID, StatusError};
use hexapod_model::legs::NUM_JOINTS;
use hexapod_model::robot::RobotModel;
use serde_json::json;

/// The common AX-12A rates (register values 1, 3, 4, 7, 9, 16, 34, 103,
/// 207; the last four within 3 % of the usual serial rates).
pub const COMMON_AX_BAUDS: [u32; 9] = [
    1_000_000, 500_000, 400_000, 250_000, 200_000, 115_200, 57_600, 19_200, 9_600,
];

/// One servo that answered.
struct Found {
    id: u8,
    baud: u32,
    model: u16,
    firmware: u16,
    voltage_v: f64,
    temperature_c: u16,
    error: StatusError,
}

/// Pings IDs 0..=253 at each baud rate; prints a line per servo, the
/// robot's missing IDs and the unexpected ones, and a JSON summary last.
/// Ok(true) when every servo of the robot answered.
pub fn run(
    device: &str,
    bauds: &[u32],
    robot: &RobotModel,
    latency_timer_ms: f64,
) -> Result<bool, String> {
    let mut found: Vec<Found> = Vec::new();
    for &baud in bauds {
        let mut link = link::open(device, baud)?;
        let timeout = query::reply_timeout(latency_timer_ms, baud);
        eprintln!("hexapod-bus: scanning {device} at {baud} baud (IDs 0-{MAX_ID})");
        // The robot's own IDs get more tries: one late reply must not make
        // a servo "missing".
        let robot_ids: Vec<u8> = (0..NUM_JOINTS).map(|j| robot.servo_id(j)).collect();
        for id in 0..=MAX_ID {
            if found.iter().any(|f| f.id == id) {
                continue;
            }
            let answered = if robot_ids.contains(&id) {
                query::ping_listed(&mut link, id, timeout)
            } else {
                query::ping(&mut link, id, timeout)
            };
            if !answered {
                continue;
            }
            let servo = describe(&mut link, id, baud, timeout)?;
            let model_name = if servo.model == AX12A_MODEL_NUMBER {
                " (AX-12A)"
            } else {
                ""
            };
            println!(
                "ID {id:3} at {baud} baud: model {}{model_name}, firmware {}, {:.1} V, {} C, errors: {}",
                servo.model, servo.firmware, servo.voltage_v, servo.temperature_c, servo.error
            );
            found.push(servo);
        }
        drop(link);
    }
    let robot_ids: Vec<u8> = (0..NUM_JOINTS).map(|j| robot.servo_id(j)).collect();
    let found_ids: Vec<u8> = found.iter().map(|f| f.id).collect();
    let missing: Vec<u8> = robot_ids
        .iter()
        .copied()
        .filter(|id| !found_ids.contains(id))
        .collect();
    let unexpected: Vec<u8> = found_ids
        .iter()
        .copied()
        .filter(|id| !robot_ids.contains(id))
        .collect();
    for &id in &missing {
        let joint = robot_ids.iter().position(|&r| r == id).unwrap_or(0);
        println!(
            "missing: ID {id} ({}) of the robot file did not answer",
            crate::joint_name(robot, joint)
        );
    }
    for &id in &unexpected {
        println!("unexpected: ID {id} answered but the robot file does not list it");
    }
    let servos: Vec<serde_json::Value> = found
        .iter()
        .map(|f| {
            json!({
                "id": f.id,
                "baud": f.baud,
                "model": f.model,
                "firmware": f.firmware,
                "voltage_v": f.voltage_v,
                "temperature_c": f.temperature_c,
                "error_bits": f.error.0,
            })
        })
        .collect();
    println!(
        "{}",
        json!({
            "found": found_ids,
            "missing": missing,
            "unexpected": unexpected,
            "bauds": bauds,
            "servos": servos,
        })
    );
    Ok(missing.is_empty())
}

/// Model, firmware, voltage and temperature of a servo that answered a ping.
fn describe(
    link: &mut Link,
    id: u8,
    baud: u32,
    timeout: std::time::Duration,
) -> Result<Found, String> {
    let fail = |what: &str, e: link::LinkError| {
        format!("ID {id} answered a ping but reading its {what} failed: {e}")
    };
    let (identity, _) = query::read_bytes(link, id, reg::MODEL_NUMBER.address, 3, timeout)
        .map_err(|e| fail("model", e))?;
    let (condition, error) = query::read_bytes(link, id, reg::PRESENT_VOLTAGE.address, 2, timeout)
        .map_err(|e| fail("voltage", e))?;
    Ok(Found {
        id,
        baud,
        model: query::word(&identity, 0),
        firmware: u16::from(identity[2]),
        voltage_v: f64::from(condition[0]) / 10.0,
        temperature_c: u16::from(condition[1]),
        error,
    })
}

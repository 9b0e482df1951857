//! When a servo side writes a command's torque limit to a servo: one rule
//! for the bus master and the direct simulator, which stands in for it.
//!
//! A gait caps a femur while its foot feels for the ground and lifts the cap
//! when it lands, so limits change every step. Any non-zero Torque Limit
//! write ends an Alarm Shutdown (e-manual, Torque Limit), and the gait
//! recovers a shut-down servo by turning its torque off and on again: a
//! limit that changes on a servo seen shut down must wait for that.

use crate::protocol::StatusError;

/// What the servo side knows of one servo when a command comes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoTorque {
    /// The limit the servo side last wrote (0: unknown, a write failed).
    pub in_force_units: u16,
    pub torque_was_on: bool,
    /// Torque on once the command's relax mask is applied.
    pub torque_on: bool,
    /// The error bits of the servo's last read.
    pub error_bits: u8,
}

/// The limit to write to one servo for a command, if any. The command's
/// `commanded_units` is held to `ceiling_units` (the robot file's); a
/// commanded 0 is refused (torque off is the relax mask's job): the limit
/// in force stays, or the ceiling where that is unknown. With the torque
/// back on it is always written (that ends a shutdown); with the torque on,
/// when it changed, unless the servo's last read showed a shutdown; never
/// to a servo whose torque is off.
pub fn limit_to_write(commanded_units: u16, ceiling_units: u16, servo: ServoTorque) -> Option<u16> {
    let wanted_units = match (commanded_units, servo.in_force_units) {
        (0, 0) => ceiling_units,
        (0, in_force) => in_force,
        (commanded, _) => commanded.min(ceiling_units),
    };
    let shut_down_seen = servo.error_bits & StatusError::SHUTS_DOWN != 0;
    let back_on = servo.torque_on && !servo.torque_was_on;
    let changed = servo.torque_on && wanted_units != servo.in_force_units && !shut_down_seen;
    (back_on || changed).then_some(wanted_units)
}

#[cfg(test)]
mod tests {
    use super::{ServoTorque, limit_to_write};
    use crate::protocol::StatusError;

    #[test]
    fn a_limit_is_written_when_it_changes_or_the_torque_comes_back() {
        let ok = 0;
        let shut = StatusError::OVERLOAD;
        // (commanded, in force, torque was on, is on, error bits) -> write,
        // under a ceiling of 1023.
        let cases = [
            ((1023, 1023, true, true, ok), None),
            ((512, 1023, true, true, ok), Some(512)),
            ((1023, 512, true, true, ok), Some(1023)),
            // Relaxed: nothing, whatever changed.
            ((512, 1023, true, false, ok), None),
            ((512, 1023, false, false, shut), None),
            // Torque back on: written even unchanged (ends a shutdown).
            ((1023, 1023, false, true, ok), Some(1023)),
            ((512, 1023, false, true, shut), Some(512)),
            // Seen shut down (overload or overheating): a change waits for
            // the torque cycle; other error bits do not hold it.
            ((512, 1023, true, true, shut), None),
            ((512, 1023, true, true, StatusError::OVERHEATING), None),
            ((512, 1023, true, true, StatusError::ANGLE_LIMIT), Some(512)),
            // 0 refused: the limit in force stays, the ceiling if unknown.
            ((0, 512, true, true, ok), None),
            ((0, 512, false, true, ok), Some(512)),
            ((0, 0, true, true, ok), Some(1023)),
            // A failed write left it unknown: the next command sends it.
            ((512, 0, true, true, ok), Some(512)),
        ];
        for ((commanded, in_force, was_on, on, bits), expected) in cases {
            let servo = ServoTorque {
                in_force_units: in_force,
                torque_was_on: was_on,
                torque_on: on,
                error_bits: bits,
            };
            assert_eq!(
                limit_to_write(commanded, 1023, servo),
                expected,
                "{commanded} {servo:?}"
            );
        }
    }

    #[test]
    fn no_command_goes_above_the_ceiling() {
        let servo = ServoTorque {
            in_force_units: 800,
            torque_was_on: true,
            torque_on: true,
            error_bits: 0,
        };
        assert_eq!(limit_to_write(1023, 800, servo), None);
        assert_eq!(limit_to_write(700, 800, servo), Some(700));
    }
}

//! When a servo side writes a command's torque limit to a servo: one rule
//! for the bus master and the direct simulator, which stands in for it.
//!
//! A gait caps a femur while its foot feels for the ground and lifts the cap
//! when it lands, so limits change every step. Any non-zero Torque Limit
//! write ends an Alarm Shutdown (e-manual, Torque Limit), and the gait
//! recovers a shut-down servo by turning its torque off and on again: a
//! limit that changes on a servo seen shut down must wait for that.

/// The limit to write to one servo for a command, if any: `wanted_units`
/// (the command's, already held to the robot file's), against the limit in
/// force as the servo side last wrote it. With the torque back on it is
/// always written (that ends a shutdown); with the torque on, when it
/// changed, unless the servo's last read showed a shutdown; never to a
/// servo whose torque is off.
pub fn limit_to_write(
    wanted_units: u16,
    in_force_units: u16,
    torque_was_on: bool,
    torque_on: bool,
    shut_down_seen: bool,
) -> Option<u16> {
    let back_on = torque_on && !torque_was_on;
    let changed = torque_on && wanted_units != in_force_units && !shut_down_seen;
    (back_on || changed).then_some(wanted_units)
}

#[cfg(test)]
mod tests {
    use super::limit_to_write;

    #[test]
    fn a_limit_is_written_when_it_changes_or_the_torque_comes_back() {
        // (wanted, in force, torque was on, is on, shutdown seen) -> write
        let cases = [
            ((1023, 1023, true, true, false), None),
            ((512, 1023, true, true, false), Some(512)),
            ((1023, 512, true, true, false), Some(1023)),
            // Relaxed: nothing, whatever changed.
            ((512, 1023, true, false, false), None),
            ((512, 1023, false, false, true), None),
            // Torque back on: written even unchanged (ends a shutdown).
            ((1023, 1023, false, true, false), Some(1023)),
            ((512, 1023, false, true, true), Some(512)),
            // Seen shut down: a change waits for the torque cycle.
            ((512, 1023, true, true, true), None),
        ];
        for ((wanted, in_force, was_on, on, shut), expected) in cases {
            assert_eq!(
                limit_to_write(wanted, in_force, was_on, on, shut),
                expected,
                "{wanted} {in_force} {was_on} {on} {shut}"
            );
        }
    }
}

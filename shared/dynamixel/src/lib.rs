//! The servo bus: Dynamixel Protocol 1.0 (codec and stream decoder), the
//! AX-12A control table, a virtual AX-12A that answers instruction packets,
//! and the model of what a read costs on the wire. Used by the bus master
//! and by the simulator's virtual chain only.

pub mod bus_timing;
pub mod command_pipeline;
pub mod control_table;
pub mod protocol;
pub mod torque_limit;
pub mod virtual_servo;

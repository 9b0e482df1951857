//! The physics simulator of the PhantomX: a rapier3d world whose 18 joints
//! are driven like AX-12A servos, offered to the controller through the same
//! iceoryx2 services as the real bus master.

pub mod clock;
pub mod pty_server;
pub mod readout;
pub mod robot_body;
pub mod server;
pub mod servo_chain;
pub mod servo_drive;
pub mod servo_model;
pub mod servo_registers;
pub mod stand;
pub mod step_pacer;
pub mod support;
pub mod terrain;
pub mod world;

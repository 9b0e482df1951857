//! The library every hexapod process uses: the robot model, leg kinematics,
//! AX-12A conversions, the levelling geometry, scenario files, and the
//! messages and service names exchanged through iceoryx2.

pub mod ax12;
pub mod bus_timing;
pub mod config;
pub mod control_table;
pub mod ipc;
pub mod kinematics;
pub mod legs;
pub mod levelling;
pub mod messages;
pub mod plane;
pub mod protocol;
pub mod rng;
pub mod robot;
pub mod scenario;
pub mod services;
pub mod virtual_servo;

/// The control period of the whole system (the paper's 33 ms loop).
pub const TICK_S: f64 = 0.033;
/// Standard gravity.
pub const GRAVITY_M_S2: f64 = 9.81;

//! The robot and its world as data, with no IPC: the robot model (TOML),
//! leg kinematics, AX-12A conversions, the levelling geometry (paper eqs.
//! 2-8), scenario files and terrain height queries. Every process and tool
//! uses it; nothing in it starts a thread or opens a file it was not given.

pub mod ax12;
pub mod config;
pub mod kinematics;
pub mod legs;
pub mod levelling;
pub mod odometry;
pub mod plane;
pub mod randomize;
pub mod rng;
pub mod robot;
pub mod scenario;
pub mod terrain;

/// The control period of the whole system (the paper's 33 ms loop).
pub const TICK_S: f64 = 0.033;
/// Standard gravity.
pub const GRAVITY_M_S2: f64 = 9.81;

//! The system's topics, in one place: each ties a service name to its
//! payload type, so a process cannot open a name with the wrong type. Every
//! name lives under a namespace (default `hexapod`, or `$HEXAPOD_NS`), so two
//! systems (or two tests) side by side never see each other's services.

use crate::messages::{
    BodyTarget, ContactCalibration, ContactState, GaitState, JointCommand, LevelRequest,
    ServiceStats, ServoState, SimTruth, WalkCommand, WalkStatus,
};
use std::marker::PhantomData;

/// Environment variable that selects the namespace.
pub const NAMESPACE_ENV: &str = "HEXAPOD_NS";
pub const DEFAULT_NAMESPACE: &str = "hexapod";

/// Samples a subscriber may queue by default; older ones are overwritten
/// (safe overflow), so a slow or stopped reader never blocks a writer.
const DEFAULT_BUFFER: usize = 8;
/// The servo states and commands are judged too (overload shutdowns, goal
/// jumps, a test's view of a servo's error bits): a reader starved for a
/// few ticks under load lost the one state with an overload bit in it.
/// Controllers take the newest sample, so a deep queue costs them nothing.
const JUDGED_BUFFER: usize = 1024;
/// The truth is judged tick by tick: a judge that falls behind by up to
/// this many ticks (31 s of simulated time) loses nothing. It still checks
/// the sequence and fails loudly on a gap.
const TRUTH_BUFFER: usize = 1024;

/// A service name and its payload type.
pub struct Topic<T> {
    tail: &'static str,
    buffer: usize,
    _payload: PhantomData<fn() -> T>,
}

impl<T> Topic<T> {
    const fn new(tail: &'static str) -> Self {
        Self {
            tail,
            buffer: DEFAULT_BUFFER,
            _payload: PhantomData,
        }
    }

    const fn with_buffer(mut self, buffer: usize) -> Self {
        self.buffer = buffer;
        self
    }

    /// The name under the namespace, without it.
    pub const fn tail(&self) -> &'static str {
        self.tail
    }

    /// Samples each subscriber may queue.
    pub const fn buffer(&self) -> usize {
        self.buffer
    }
}

/// From the simulator or the bus master, once per tick.
pub const SERVO_STATE: Topic<ServoState> = Topic::new("servo/state").with_buffer(JUDGED_BUFFER);
/// From the gait planner, answering each servo state.
pub const JOINT_COMMAND: Topic<JointCommand> =
    Topic::new("servo/command").with_buffer(JUDGED_BUFFER);
/// From the contact detector, once per tick.
pub const CONTACT_STATE: Topic<ContactState> = Topic::new("contact/state");
/// From the contact detector, when it has calibrated (kept for late joiners).
pub const CONTACT_CALIBRATION: Topic<ContactCalibration> = Topic::new("contact/calibration");
/// From the gait planner, once per tick.
pub const GAIT_STATE: Topic<GaitState> = Topic::new("gait/state");
/// From the gait planner to the leveller, after each landing.
pub const LEVEL_REQUEST: Topic<LevelRequest> = Topic::new("leveller/request");
/// From the leveller, answering each request.
pub const BODY_TARGET: Topic<BodyTarget> = Topic::new("leveller/target");
/// From an operator (teleop, the trial's operator) to the gait planner.
pub const WALK_COMMAND: Topic<WalkCommand> = Topic::new("walk/command");
/// From the gait planner, once per tick: the command in force and what it achieves.
pub const WALK_STATUS: Topic<WalkStatus> = Topic::new("walk/status");
/// Ground truth from the simulator: for monitor, judges and tests only.
pub const SIM_TRUTH: Topic<SimTruth> = Topic::new("sim/truth").with_buffer(TRUTH_BUFFER);

/// The processes of the system, as they name their own timing topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Process {
    Sim,
    Bus,
    Contact,
    Gait,
    Leveller,
}

impl Process {
    pub const ALL: [Process; 5] = [
        Process::Sim,
        Process::Bus,
        Process::Contact,
        Process::Gait,
        Process::Leveller,
    ];

    pub const fn name(self) -> &'static str {
        match self {
            Process::Sim => "sim",
            Process::Bus => "bus",
            Process::Contact => "contact",
            Process::Gait => "gait",
            Process::Leveller => "leveller",
        }
    }

    /// `ServiceStats` the process publishes for every tick it handles.
    pub const fn stats_topic(self) -> Topic<ServiceStats> {
        Topic::new(match self {
            Process::Sim => "stats/sim",
            Process::Bus => "stats/bus",
            Process::Contact => "stats/contact",
            Process::Gait => "stats/gait",
            Process::Leveller => "stats/leveller",
        })
    }
}

/// The service names of one namespace.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    namespace: String,
}

impl ServiceNames {
    /// Names in the namespace of `$HEXAPOD_NS`, or the default one.
    pub fn from_env() -> Result<Self, String> {
        match std::env::var(NAMESPACE_ENV) {
            Ok(ns) if !ns.is_empty() => Self::new(&ns),
            _ => Self::new(DEFAULT_NAMESPACE),
        }
    }

    /// Letters, digits, `_` and `-` only, at most 32.
    pub fn new(namespace: &str) -> Result<Self, String> {
        let valid = !namespace.is_empty()
            && namespace.len() <= 32
            && namespace
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if valid {
            Ok(Self {
                namespace: namespace.to_string(),
            })
        } else {
            Err(format!(
                "namespace {namespace:?} (from ${NAMESPACE_ENV}) must be 1-32 letters, digits, '_' or '-'"
            ))
        }
    }

    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// The full service name of `topic`.
    pub fn of<T>(&self, topic: &Topic<T>) -> String {
        format!("{}/{}", self.namespace, topic.tail)
    }

    /// The event service raised after each sample on `topic`, for those
    /// who wait for it rather than poll.
    pub fn event_for<T>(&self, topic: &Topic<T>) -> String {
        format!("{}/event", self.of(topic))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_live_under_the_namespace() {
        let names = ServiceNames::new("test-7").unwrap();
        assert_eq!(names.of(&SERVO_STATE), "test-7/servo/state");
        assert_eq!(names.of(&Process::Gait.stats_topic()), "test-7/stats/gait");
        assert_eq!(
            names.event_for(&JOINT_COMMAND),
            "test-7/servo/command/event"
        );
    }

    #[test]
    fn every_process_has_its_own_stats_topic() {
        let tails: std::collections::HashSet<&str> = Process::ALL
            .iter()
            .map(|p| p.stats_topic().tail())
            .collect();
        assert_eq!(tails.len(), Process::ALL.len());
        for p in Process::ALL {
            assert_eq!(p.stats_topic().tail(), format!("stats/{}", p.name()));
        }
    }

    #[test]
    fn bad_namespaces_are_refused() {
        assert!(ServiceNames::new("").is_err());
        assert!(ServiceNames::new("a/b").is_err());
        assert!(ServiceNames::new(&"x".repeat(33)).is_err());
    }
}

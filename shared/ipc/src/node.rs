//! iceoryx2 plumbing shared by every process: one node per process, the one
//! set of service settings that all processes open their services with
//! (iceoryx2 refuses to open a service with settings beyond its creator's),
//! and the typed ports a process talks through: an [`Input`] (subscriber
//! plus the listener of its event) and an [`Output`] (publisher plus
//! notifier) per [`Topic`].
//!
//! Isolation between systems running side by side is by service name (the
//! namespace of `ServiceNames`), not by iceoryx2 file prefix: every distinct
//! prefix leaves a management file behind that only deleting by hand removes.

use crate::messages::ServiceStats;
use crate::topics::{Process, ServiceNames, Topic};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

pub type IpcService = ipc::Service;

/// Every pub-sub service keeps the latest sample for late joiners.
const HISTORY_SIZE: usize = 1;
const MAX_PUBLISHERS: usize = 4;
const MAX_SUBSCRIBERS: usize = 16;
const MAX_NODES: usize = 24;
const MAX_LISTENERS: usize = 16;
const MAX_NOTIFIERS: usize = 8;

/// An error of the IPC layer, with what was being done.
#[derive(Debug, Clone, PartialEq)]
pub struct IpcError(pub String);

impl std::fmt::Display for IpcError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for IpcError {}

fn err(what: impl std::fmt::Display, e: impl Debug) -> IpcError {
    IpcError(format!("{what}: {e:?}"))
}

/// One process's connection to the system.
pub struct Ipc {
    pub node: Node<IpcService>,
    pub names: ServiceNames,
}

impl Ipc {
    /// A node called `process` for the services of `names`. Signals are left
    /// to the process (ctrlc); resources of dead processes are cleaned up
    /// first, through iceoryx2's own API.
    pub fn open(process: &str, names: ServiceNames) -> Result<Ipc, IpcError> {
        set_log_level_from_env_or(LogLevel::Error);
        // Explicit defaults: no search for an iceoryx2.toml of the machine.
        let config = Config::default();
        let node_name =
            NodeName::new(process).map_err(|e| err(format!("node name {process}"), e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<IpcService>()
            .map_err(|e| err(format!("creating iceoryx2 node {process}"), e))?;
        let ipc = Ipc { node, names };
        ipc.cleanup_dead_nodes();
        Ok(ipc)
    }

    /// Removes what dead processes left behind (their
    /// nodes, ports and, where they were the last user, services). Returns
    /// how many dead nodes were cleaned.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }

    fn service_name(name: &str) -> Result<ServiceName, IpcError> {
        ServiceName::new(name).map_err(|e| err(format!("service name {name}"), e))
    }

    /// The pub-sub service `name`, opened (or created) with the system's
    /// one set of settings and the topic's queue depth (`buffer` samples a
    /// subscriber may queue; older ones are overwritten, so a slow or
    /// stopped reader never blocks a writer).
    fn pubsub_service<T: Debug + ZeroCopySend + 'static>(
        &self,
        name: &str,
        buffer: usize,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<IpcService, T, ()>,
        IpcError,
    > {
        self.node
            .service_builder(&Self::service_name(name)?)
            .publish_subscribe::<T>()
            .history_size(HISTORY_SIZE)
            .subscriber_max_buffer_size(buffer)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| err(format!("opening service {name}"), e))
    }

    fn event_service(
        &self,
        name: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<IpcService>, IpcError> {
        self.node
            .service_builder(&Self::service_name(name)?)
            .event()
            .max_listeners(MAX_LISTENERS)
            .max_notifiers(MAX_NOTIFIERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| err(format!("opening event service {name}"), e))
    }

    fn notifier(&self, name: &str) -> Result<Notifier<IpcService>, IpcError> {
        self.event_service(name)?
            .notifier_builder()
            .create()
            .map_err(|e| err(format!("notifier on {name}"), e))
    }

    fn listener(&self, name: &str) -> Result<Listener<IpcService>, IpcError> {
        self.event_service(name)?
            .listener_builder()
            .create()
            .map_err(|e| err(format!("listener on {name}"), e))
    }

    /// The input port of `topic`: its subscriber and the listener of its
    /// event.
    pub fn input<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Input<T>, IpcError> {
        let name = self.names.of(topic);
        let subscriber = self
            .pubsub_service::<T>(&name, topic.buffer())?
            .subscriber_builder()
            .buffer_size(topic.buffer())
            .create()
            .map_err(|e| err(format!("subscriber on {name}"), e))?;
        let listener = self.listener(&self.names.event_for(topic))?;
        Ok(Input {
            subscriber,
            listener,
            name,
        })
    }

    /// The output port of `topic`: its publisher and the notifier of its
    /// event.
    pub fn output<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Output<T>, IpcError> {
        let name = self.names.of(topic);
        let publisher = self
            .pubsub_service::<T>(&name, topic.buffer())?
            .publisher_builder()
            .create()
            .map_err(|e| err(format!("publisher on {name}"), e))?;
        let notifier = self.notifier(&self.names.event_for(topic))?;
        Ok(Output {
            publisher,
            notifier,
            name,
        })
    }
}

/// What a process reads from one topic.
pub struct Input<T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<IpcService, T, ()>,
    listener: Listener<IpcService>,
    name: String,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Input<T> {
    /// The next waiting sample, oldest first.
    pub fn next(&self) -> Result<Option<T>, IpcError> {
        match self.subscriber.receive() {
            Ok(sample) => Ok(sample.map(|s| *s)),
            Err(e) => Err(err(format!("receiving from {}", self.name), e)),
        }
    }

    /// The newest waiting sample, if any (older ones are dropped).
    pub fn latest(&self) -> Result<Option<T>, IpcError> {
        let mut newest = None;
        while let Some(sample) = self.next()? {
            newest = Some(sample);
        }
        Ok(newest)
    }

    /// Waits for this topic's event, at most `timeout`.
    pub fn wait(&self, timeout: Duration) -> Result<Woken, IpcError> {
        wait_event(&self.listener, timeout)
    }

    /// Waits until `deadline` for a sample satisfying `wanted` and returns
    /// the newest such sample; `None` at the deadline or on an interrupt.
    /// Samples that do not satisfy it are consumed.
    pub fn wait_for(
        &self,
        deadline: Instant,
        wanted: impl Fn(&T) -> bool,
    ) -> Result<Option<T>, IpcError> {
        loop {
            let mut found = None;
            while let Some(sample) = self.next()? {
                if wanted(&sample) {
                    found = Some(sample);
                }
            }
            if found.is_some() {
                return Ok(found);
            }
            let now = Instant::now();
            if now >= deadline || self.wait(deadline - now)? == Woken::Interrupted {
                return Ok(None);
            }
        }
    }

    /// The service name, for messages.
    pub fn name(&self) -> &str {
        &self.name
    }
}

/// What a process writes to one topic.
pub struct Output<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<IpcService, T, ()>,
    notifier: Notifier<IpcService>,
    name: String,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Output<T> {
    /// Publishes `value` and raises the topic's event.
    pub fn send(&self, value: T) -> Result<(), IpcError> {
        publish(&self.publisher, value).map_err(|e| IpcError(format!("{}: {}", self.name, e.0)))?;
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| err(format!("notifying {}", self.name), e))
    }

    /// Looks for subscribers that joined since the last send, so that they
    /// get the history (the last sample) without waiting for the next one.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher
            .update_connections()
            .map_err(|e| err(format!("connecting {}", self.name), e))
    }
}

/// Publishes a process's own timing every tick it handles (`ServiceStats`),
/// so a monitor can show it without any change to the process.
pub struct StatsReporter {
    output: Output<ServiceStats>,
    started: Instant,
    max_cycle_us: u32,
    late_ticks: u64,
}

impl StatsReporter {
    /// Reporter of process `name` (`sim`, `bus`, `contact`, `gait`, `leveller`).
    pub fn new(ipc: &Ipc, name: &str) -> Result<Self, IpcError> {
        let process = Process::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| IpcError(format!("no process called {name}")))?;
        Self::of(ipc, process)
    }

    /// Reporter of `process`.
    pub fn of(ipc: &Ipc, process: Process) -> Result<Self, IpcError> {
        Ok(Self {
            output: ipc.output(&process.stats_topic())?,
            started: Instant::now(),
            max_cycle_us: 0,
            late_ticks: 0,
        })
    }

    /// One handled tick and how long its processing took.
    pub fn report(&mut self, tick: u64, cycle: Duration) -> Result<(), IpcError> {
        let cycle_us = cycle.as_micros().min(u128::from(u32::MAX)) as u32;
        self.max_cycle_us = self.max_cycle_us.max(cycle_us);
        if cycle.as_secs_f64() > hexapod_model::TICK_S {
            self.late_ticks += 1;
        }
        self.output.send(ServiceStats {
            tick,
            pid: std::process::id(),
            last_cycle_us: cycle_us,
            max_cycle_us: self.max_cycle_us,
            late_ticks: self.late_ticks,
            uptime_s: self.started.elapsed().as_secs_f64(),
        })
    }

    /// Counts a tick that missed its deadline for reasons outside the
    /// measured processing (e.g. the servo side's schedule slipped).
    pub fn count_late(&mut self) {
        self.late_ticks += 1;
    }
}

/// What a wait for an event ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Woken {
    /// An event came, or the timeout passed: look at the subscribers.
    Ready,
    /// SIGINT or SIGTERM arrived: stop.
    Interrupted,
}

/// How long a wait that a signal cut short gives the stop flag to be set:
/// ctrlc sets it from its own thread, moments after the signal.
const STOP_FLAG_GRACE: Duration = Duration::from_millis(20);

/// Waits for an event on `listener`, at most `timeout`.
fn wait_event(listener: &Listener<IpcService>, timeout: Duration) -> Result<Woken, IpcError> {
    use iceoryx2::port::listener::ListenerWaitError;
    match listener.timed_wait(|_| {}, timeout) {
        Ok(_) => Ok(Woken::Ready),
        Err(ListenerWaitError::InterruptSignal) => stop_or_spurious_wake(),
        Err(e) => Err(err("waiting for an event", e)),
    }
}

/// A wait cut short by a signal stops the process only if the signal was
/// SIGINT or SIGTERM, whose flag follows within moments. Linux also cuts a
/// socket wait short when a stopped process is continued (SIGSTOP, then
/// SIGCONT: a debugger, a shell's Ctrl-Z and `fg`), and every controller
/// took that for a stop request and exited.
fn stop_or_spurious_wake() -> Result<Woken, IpcError> {
    let stop = shutdown_flag()?;
    let deadline = Instant::now() + STOP_FLAG_GRACE;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(Woken::Interrupted);
        }
        if Instant::now() >= deadline {
            return Ok(Woken::Ready);
        }
        std::thread::sleep(Duration::from_micros(500));
    }
}

/// The process's stop flag, set on SIGINT or SIGTERM. The handler is
/// installed once; later calls return the same flag.
pub fn shutdown_flag() -> Result<Arc<AtomicBool>, IpcError> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    if let Some(flag) = FLAG.get() {
        return Ok(flag.clone());
    }
    let flag = Arc::new(AtomicBool::new(false));
    let setter = flag.clone();
    ctrlc::set_handler(move || setter.store(true, Ordering::Relaxed))
        .map_err(|e| err("installing the SIGINT/SIGTERM handler", e))?;
    Ok(FLAG.get_or_init(|| flag).clone())
}

/// Publishes one sample by copy (our messages are a few hundred bytes).
fn publish<T: Debug + ZeroCopySend + Copy + 'static>(
    publisher: &Publisher<IpcService, T, ()>,
    value: T,
) -> Result<(), IpcError> {
    let sample = publisher
        .loan_uninit()
        .map_err(|e| err("loaning a sample", e))?;
    sample
        .write_payload(value)
        .send()
        .map(|_| ())
        .map_err(|e| err("sending a sample", e))
}

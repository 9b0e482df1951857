//! Starting, watching and stopping the processes of a plan. Every process
//! gets the namespace in `HEXAPOD_NS`, the log directory as its run
//! directory in `HEXAPOD_STATE_DIR`, its output in `NAME.log` and its pid
//! in `NAME.pid` there. One that exits without being asked
//! to (a crash, or a kill from outside) is restarted by the plan's restart
//! policy, without blocking the caller, and counted. Dropping the
//! supervisor stops everything it started, so every exit path of its
//! owner (an error, `?`, a panic) cleans up.

use crate::policy::{CrashHistory, Decision};
use crate::system::{Plan, PlannedService, Side};
use crate::{LaunchError, bin_dir};
use std::fs::OpenOptions;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The run directory every process is given, for state that must outlive
/// one process of the run (the contact detector's saved calibration; the
/// name is `hexapod-contact`'s `saved_calibration::STATE_DIR_ENV`).
pub const STATE_DIR_ENV: &str = "HEXAPOD_STATE_DIR";

/// Something the supervisor did or saw, for its owner to log or act on.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Exited unexpectedly; restarted after `restart_in_s`.
    Exited {
        name: String,
        status: String,
        restart_in_s: f64,
    },
    Restarted {
        name: String,
        pid: u32,
    },
    /// Too many crashes: no longer restarted.
    GaveUp {
        name: String,
        status: String,
        crashes_in_window: u32,
    },
}

enum State {
    Running(Child),
    WaitingToRestart {
        at: Instant,
    },
    GaveUp,
    /// Asked to stop, or expected to have exited.
    Stopped,
}

struct Process {
    spec: PlannedService,
    state: State,
    history: CrashHistory,
    restarts: u32,
    started: Instant,
}

pub struct Supervisor {
    plan: Plan,
    namespace: String,
    log_dir: PathBuf,
    /// Started so far, in start order.
    processes: Vec<Process>,
    epoch: Instant,
    stopped: bool,
}

/// Full path of a binary: as given if it is a path, else in `bin_dir()`.
pub fn binary_path(binary: &str) -> PathBuf {
    if binary.contains('/') {
        PathBuf::from(binary)
    } else {
        bin_dir().join(binary)
    }
}

impl PlannedService {
    /// The command that starts this process (binary and arguments only).
    pub fn command(&self) -> Command {
        let mut command = Command::new(binary_path(&self.binary));
        command.args(&self.args);
        command
    }
}

impl Supervisor {
    /// Starts the plan's processes in order, each after the one before is
    /// ready. If one cannot start, those already started are stopped again.
    pub fn start(plan: Plan, namespace: &str, log_dir: &Path) -> Result<Supervisor, LaunchError> {
        std::fs::create_dir_all(log_dir)
            .map_err(|e| LaunchError(format!("{}: {e}", log_dir.display())))?;
        let log_dir = &std::path::absolute(log_dir)
            .map_err(|e| LaunchError(format!("{}: {e}", log_dir.display())))?;
        let mut supervisor = Supervisor {
            plan: plan.clone(),
            namespace: namespace.to_string(),
            log_dir: log_dir.to_path_buf(),
            processes: Vec::new(),
            epoch: Instant::now(),
            stopped: false,
        };
        for spec in plan.services {
            let child = supervisor.spawn(&spec)?;
            let ready_file = spec.ready_file.clone();
            supervisor.processes.push(Process {
                spec,
                state: State::Running(child),
                history: CrashHistory::default(),
                restarts: 0,
                started: Instant::now(),
            });
            if let Some(file) = ready_file {
                supervisor.wait_ready(supervisor.processes.len() - 1, &file)?;
            }
        }
        Ok(supervisor)
    }

    fn spawn(&self, spec: &PlannedService) -> Result<Child, LaunchError> {
        let binary = binary_path(&spec.binary);
        if !binary.exists() {
            return Err(LaunchError(format!(
                "{} is missing: build the workspace first (cargo build --release --workspace)",
                binary.display()
            )));
        }
        let log_path = self.log_dir.join(format!("{}.log", spec.name));
        // Appending: a restarted process adds to its log.
        let log = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .map_err(|e| LaunchError(format!("{}: {e}", log_path.display())))?;
        let log_err = log
            .try_clone()
            .map_err(|e| LaunchError(format!("{}: {e}", log_path.display())))?;
        let mut command = Command::new(&binary);
        command
            .args(&spec.args)
            .env(hexapod_ipc::topics::NAMESPACE_ENV, &self.namespace)
            .env(STATE_DIR_ENV, &self.log_dir)
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(log_err);
        let parent = std::process::id() as libc::pid_t;
        // SAFETY: only async-signal-safe calls (signal, prctl, getppid)
        // between fork and exec. If the supervising process dies without
        // stopping its children (SIGKILL), they get SIGTERM and shut down
        // cleanly. SIGINT and SIGTERM go back to their defaults: started in
        // the background by a non-interactive shell (`cmd &`), the
        // supervisor inherits SIGINT ignored, an ignored signal stays
        // ignored across exec, and a child without a handler of its own
        // would sit out every stop until its SIGKILL.
        unsafe {
            command.pre_exec(move || {
                if libc::signal(libc::SIGINT, libc::SIG_DFL) == libc::SIG_ERR
                    || libc::signal(libc::SIGTERM, libc::SIG_DFL) == libc::SIG_ERR
                {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::getppid() != parent {
                    return Err(std::io::Error::other("the supervisor is gone"));
                }
                Ok(())
            });
        }
        let child = command
            .spawn()
            .map_err(|e| LaunchError(format!("cannot start {}: {e}", binary.display())))?;
        let _ = std::fs::write(self.pid_file(&spec.name), format!("{}\n", child.id()));
        Ok(child)
    }

    fn pid_file(&self, name: &str) -> PathBuf {
        self.log_dir.join(format!("{name}.pid"))
    }

    fn wait_ready(&mut self, index: usize, file: &Path) -> Result<(), LaunchError> {
        let timeout = Duration::from_secs_f64(self.plan.start.ready_timeout_s);
        let deadline = Instant::now() + timeout;
        let name = self.processes[index].spec.name.clone();
        while !file.exists() {
            if let State::Running(child) = &mut self.processes[index].state
                && let Ok(Some(status)) = child.try_wait()
            {
                return Err(LaunchError(format!(
                    "{name} exited ({status}) before it was ready (no {}); see {}",
                    file.display(),
                    self.log_dir.join(format!("{name}.log")).display()
                )));
            }
            if Instant::now() > deadline {
                return Err(LaunchError(format!(
                    "{name} was not ready within {timeout:?}: no {}",
                    file.display()
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(())
    }

    fn process(&mut self, name: &str) -> Result<&mut Process, LaunchError> {
        let known = self.plan.names().join(", ");
        self.processes
            .iter_mut()
            .find(|p| p.spec.name == name)
            .ok_or_else(|| LaunchError(format!("no process {name} (there are {known})")))
    }

    /// Looks at every process once, without blocking: notes unexpected
    /// exits and restarts those whose backoff has passed.
    pub fn poll(&mut self) -> Vec<Event> {
        let mut events = Vec::new();
        let policy = self.plan.restart;
        let now = Instant::now();
        let now_s = now.duration_since(self.epoch).as_secs_f64();
        for index in 0..self.processes.len() {
            let p = &mut self.processes[index];
            match &mut p.state {
                State::Running(child) => {
                    let Ok(Some(status)) = child.try_wait() else {
                        continue;
                    };
                    let ran_s = now.duration_since(p.started).as_secs_f64();
                    let name = p.spec.name.clone();
                    let status = describe(status);
                    match p.history.record(&policy, now_s, ran_s) {
                        Decision::RestartAfter { backoff_s } => {
                            p.state = State::WaitingToRestart {
                                at: now + Duration::from_secs_f64(backoff_s),
                            };
                            events.push(Event::Exited {
                                name,
                                status,
                                restart_in_s: backoff_s,
                            });
                        }
                        Decision::GiveUp { crashes_in_window } => {
                            p.state = State::GaveUp;
                            events.push(Event::GaveUp {
                                name,
                                status,
                                crashes_in_window,
                            });
                        }
                    }
                    let _ = std::fs::remove_file(self.pid_file(&self.processes[index].spec.name));
                }
                State::WaitingToRestart { at } if now >= *at => {
                    let spec = p.spec.clone();
                    match self.spawn(&spec) {
                        Ok(child) => {
                            let pid = child.id();
                            let p = &mut self.processes[index];
                            p.state = State::Running(child);
                            p.restarts += 1;
                            p.started = Instant::now();
                            events.push(Event::Restarted {
                                name: spec.name,
                                pid,
                            });
                        }
                        Err(e) => {
                            let p = &mut self.processes[index];
                            p.state = State::GaveUp;
                            events.push(Event::GaveUp {
                                name: spec.name,
                                status: e.0,
                                crashes_in_window: p.history.crash_times_s().len() as u32,
                            });
                        }
                    }
                }
                _ => {}
            }
        }
        events
    }

    /// SIGKILL, then the same process again at once (fault injection). It
    /// counts as a restart, not as a crash of the restart policy.
    pub fn kill_and_restart(&mut self, name: &str) -> Result<u32, LaunchError> {
        let p = self.process(name)?;
        match std::mem::replace(&mut p.state, State::Stopped) {
            State::Running(mut child) => {
                let _ = child.kill();
                let _ = child.wait();
            }
            State::WaitingToRestart { .. } => {}
            State::GaveUp => return Err(LaunchError(format!("{name} was given up on"))),
            State::Stopped => return Err(LaunchError(format!("{name} is stopped"))),
        }
        let spec = p.spec.clone();
        let child = self.spawn(&spec)?;
        let pid = child.id();
        let p = self.process(name)?;
        p.state = State::Running(child);
        p.restarts += 1;
        p.started = Instant::now();
        Ok(pid)
    }

    /// Waits up to `timeout` for a process that is expected to exit by
    /// itself (e.g. a simulator given `--max-ticks`); it is not restarted.
    pub fn expect_exit(
        &mut self,
        name: &str,
        timeout: Duration,
    ) -> Result<ExitStatus, LaunchError> {
        let pid_file = self.pid_file(name);
        let p = self.process(name)?;
        let State::Running(child) = &mut p.state else {
            return Err(LaunchError(format!("{name} is not running")));
        };
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = child
                .try_wait()
                .map_err(|e| LaunchError(format!("{name}: {e}")))?
            {
                p.state = State::Stopped;
                let _ = std::fs::remove_file(pid_file);
                return Ok(status);
            }
            if Instant::now() > deadline {
                return Err(LaunchError(format!(
                    "{name} did not exit within {timeout:?}"
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The pid of a running process.
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.processes.iter().find_map(|p| match &p.state {
            State::Running(child) if p.spec.name == name => Some(child.id()),
            _ => None,
        })
    }

    /// Restarts so far, of every process: after unexpected exits and by
    /// `kill_and_restart`.
    pub fn restarts(&self) -> u32 {
        self.processes.iter().map(|p| p.restarts).sum()
    }

    pub fn restarts_of(&self, name: &str) -> u32 {
        self.processes
            .iter()
            .filter(|p| p.spec.name == name)
            .map(|p| p.restarts)
            .sum()
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    pub fn log_dir(&self) -> &Path {
        &self.log_dir
    }

    /// Stops everything: the controllers first (together), then the servo
    /// side one by one in reverse start order; each gets SIGINT, then the
    /// grace period, then SIGKILL. Returns the names that had to be killed.
    pub fn stop(&mut self) -> Vec<String> {
        self.stopped = true;
        let grace = self.plan.stop.grace();
        let mut killed = Vec::new();
        let controllers: Vec<usize> = (0..self.processes.len())
            .rev()
            .filter(|&i| self.processes[i].spec.side == Side::Controller)
            .collect();
        let servo_side: Vec<usize> = (0..self.processes.len())
            .rev()
            .filter(|&i| self.processes[i].spec.side == Side::Servo)
            .collect();
        let mut groups = vec![controllers];
        groups.extend(servo_side.into_iter().map(|i| vec![i]));
        for group in groups {
            for &i in &group {
                if let State::Running(child) = &self.processes[i].state {
                    // SAFETY: kill(2) on our own child's pid, not yet reaped.
                    unsafe {
                        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
                    }
                }
            }
            let deadline = Instant::now() + grace;
            for &i in &group {
                let p = &mut self.processes[i];
                if let State::Running(child) = &mut p.state {
                    let exited = loop {
                        match child.try_wait() {
                            Ok(Some(_)) | Err(_) => break true,
                            Ok(None) if Instant::now() >= deadline => break false,
                            Ok(None) => std::thread::sleep(Duration::from_millis(10)),
                        }
                    };
                    if !exited {
                        let _ = child.kill();
                        let _ = child.wait();
                        killed.push(p.spec.name.clone());
                    }
                }
                p.state = State::Stopped;
                let _ = std::fs::remove_file(self.log_dir.join(format!("{}.pid", p.spec.name)));
            }
        }
        for name in &killed {
            eprintln!(
                "hexapod-launch: {name} ignored SIGINT for {grace:?}; killed it (see its log)"
            );
        }
        killed
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        if !self.stopped {
            self.stop();
        }
    }
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(signal)) => format!("killed by signal {signal}"),
        _ => status.to_string(),
    }
}

//! The supervisor with real processes (small shell scripts standing in for
//! the services): restarts after a kill from outside, the give-up rule,
//! the stop order, SIGKILL after the grace period, and nothing left behind
//! when a start fails part-way or the supervisor is dropped.

use hexapod_launch::{Event, Supervisor, System};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("launch-test-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A process that appends `NAME` to FILE when it gets SIGINT, and exits.
/// Its pid file is written once the trap is set, so a test that waits for
/// it never stops the shell before it can answer.
fn polite(name: &str) -> String {
    format!(
        "[[{{list}}]]\nname = \"{name}\"\nbinary = \"/bin/sh\"\n\
         args = [\"-c\", \"trap 'echo {name} >> {{link}}; exit 0' INT; echo $$ > {{link}}.{name}; while :; do sleep 0.02; done\"]\n"
    )
}

/// A system file with the given servo side and controllers (each an entry
/// made by a function like `polite`) in one mode `test`.
fn system_of(servo: &[String], controllers: &[String], policy: &str) -> System {
    let mut text =
        format!("{policy}\n[start]\nready_timeout_s = 5.0\n[modes.test]\nabout = \"test\"\n");
    for s in servo {
        text.push_str(&s.replace("{list}", "modes.test.servo_side"));
    }
    for c in controllers {
        text.push_str(&c.replace("{list}", "controller"));
    }
    System::parse("test.toml", &text).unwrap()
}

const POLICY: &str = "[restart]\nfirst_backoff_s = 0.5\nmax_backoff_s = 8.0\ngive_up_crashes = 5\ngive_up_window_s = 60.0\n[stop]\ngrace_s = 2.0\n";

fn pid_of(file: &Path) -> u32 {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        if let Ok(text) = std::fs::read_to_string(file)
            && let Ok(pid) = text.trim().parse()
        {
            return pid;
        }
        assert!(Instant::now() < deadline, "no pid in {}", file.display());
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Alive and not a zombie.
fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            !s.rsplit(')')
                .next()
                .unwrap_or("")
                .trim_start()
                .starts_with('Z')
        })
        .unwrap_or(false)
}

fn kill(pid: u32, signal: i32) {
    // SAFETY: kill(2) on a pid this test started.
    assert_eq!(unsafe { libc::kill(pid as i32, signal) }, 0);
}

fn poll_until(
    supervisor: &mut Supervisor,
    timeout: Duration,
    mut done: impl FnMut(&Event) -> bool,
) -> Vec<Event> {
    let deadline = Instant::now() + timeout;
    let mut seen = Vec::new();
    while Instant::now() < deadline {
        for event in supervisor.poll() {
            let stop = done(&event);
            seen.push(event);
            if stop {
                return seen;
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("timed out; events so far {seen:?}");
}

#[test]
fn a_process_killed_from_outside_is_restarted_after_the_backoff_and_counted() {
    let dir = temp_dir("outside");
    let stops = dir.join("stops");
    let system = system_of(&[polite("servo")], &[polite("ctl")], POLICY);
    let plan = system
        .plan("test", &[("link", stops.to_str().unwrap())])
        .unwrap();
    let mut supervisor = Supervisor::start(plan, "ns-test", &dir).unwrap();
    let first = supervisor.pid("ctl").unwrap();
    assert_eq!(
        std::fs::read_to_string(dir.join("ctl.pid")).unwrap().trim(),
        first.to_string()
    );
    kill(first, libc::SIGKILL);
    let killed_at = Instant::now();
    let events = poll_until(&mut supervisor, Duration::from_secs(5), |e| {
        matches!(e, Event::Restarted { .. })
    });
    let waited = killed_at.elapsed();
    assert_eq!(
        events[0],
        Event::Exited {
            name: "ctl".into(),
            status: "killed by signal 9".into(),
            restart_in_s: 0.5
        }
    );
    assert!(
        waited >= Duration::from_millis(500) && waited < Duration::from_secs(2),
        "restarted after {waited:?}"
    );
    let second = supervisor.pid("ctl").unwrap();
    assert_ne!(first, second);
    assert!(alive(second));
    assert_eq!(supervisor.restarts(), 1);
    assert_eq!(supervisor.restarts_of("ctl"), 1);
    assert_eq!(supervisor.restarts_of("servo"), 0);
    // And the fault injection: at once, counted too.
    let third = supervisor.kill_and_restart("servo").unwrap();
    assert!(alive(third));
    assert_eq!(supervisor.restarts(), 2);
    assert!(supervisor.kill_and_restart("nosuch").is_err());
}

#[test]
fn a_process_that_keeps_crashing_is_given_up_on_at_the_fifth_crash() {
    let dir = temp_dir("crashing");
    let crashing =
        "[[{list}]]\nname = \"bad\"\nbinary = \"/bin/sh\"\nargs = [\"-c\", \"exit 3\"]\n";
    let policy = POLICY.replace("first_backoff_s = 0.5", "first_backoff_s = 0.02");
    let system = system_of(&[polite("servo")], &[crashing.to_string()], &policy);
    let plan = system
        .plan("test", &[("link", dir.join("stops").to_str().unwrap())])
        .unwrap();
    let mut supervisor = Supervisor::start(plan, "ns-test", &dir).unwrap();
    let events = poll_until(&mut supervisor, Duration::from_secs(10), |e| {
        matches!(e, Event::GaveUp { .. })
    });
    let backoffs: Vec<f64> = events
        .iter()
        .filter_map(|e| match e {
            Event::Exited { restart_in_s, .. } => Some(*restart_in_s),
            _ => None,
        })
        .collect();
    assert_eq!(backoffs, [0.02, 0.04, 0.08, 0.16]);
    assert_eq!(
        events.last().unwrap(),
        &Event::GaveUp {
            name: "bad".into(),
            status: "exit code 3".into(),
            crashes_in_window: 5
        }
    );
    assert_eq!(supervisor.restarts_of("bad"), 4);
    assert!(supervisor.pid("bad").is_none());
    assert!(supervisor.pid("servo").is_some());
}

#[test]
fn stop_takes_the_controllers_first_and_the_servo_side_last() {
    let dir = temp_dir("order");
    let stops = dir.join("stops");
    let system = system_of(
        &[polite("sim"), polite("bus")],
        &[polite("a"), polite("b"), polite("c")],
        POLICY,
    );
    let plan = system
        .plan("test", &[("link", stops.to_str().unwrap())])
        .unwrap();
    let mut supervisor = Supervisor::start(plan, "ns-test", &dir).unwrap();
    for name in ["sim", "bus", "a", "b", "c"] {
        pid_of(&dir.join(format!("stops.{name}")));
    }
    let killed = supervisor.stop();
    assert!(killed.is_empty(), "{killed:?}");
    let order = std::fs::read_to_string(&stops).unwrap();
    let order: Vec<&str> = order.lines().collect();
    assert_eq!(order.len(), 5, "{order:?}");
    let mut controllers = order[..3].to_vec();
    controllers.sort();
    assert_eq!(controllers, ["a", "b", "c"]);
    assert_eq!(order[3..], ["bus", "sim"]);
    for name in ["sim", "bus", "a"] {
        assert!(!dir.join(format!("{name}.pid")).exists());
    }
}

#[test]
fn a_child_is_stopped_by_sigint_even_when_the_supervisor_ignores_it() {
    // As when started in the background by a non-interactive shell. (The
    // other tests of this binary then run with SIGINT ignored too, and
    // pass only because the children get it back.)
    // SAFETY: setting a signal disposition; no handler runs.
    unsafe { libc::signal(libc::SIGINT, libc::SIG_IGN) };
    let dir = temp_dir("inherited-ignore");
    let stops = dir.join("stops");
    let system = system_of(&[polite("sim")], &[], POLICY);
    let plan = system
        .plan("test", &[("link", stops.to_str().unwrap())])
        .unwrap();
    let mut supervisor = Supervisor::start(plan, "ns-test", &dir).unwrap();
    pid_of(&dir.join("stops.sim"));
    assert!(supervisor.stop().is_empty());
    assert_eq!(std::fs::read_to_string(&stops).unwrap(), "sim\n");
}

#[test]
fn a_process_ignoring_sigint_is_killed_after_the_grace_period() {
    let dir = temp_dir("stubborn");
    let stubborn = "[[{list}]]\nname = \"stubborn\"\nbinary = \"/bin/sh\"\n\
                    args = [\"-c\", \"trap '' INT; while :; do sleep 0.02; done\"]\n";
    let policy = POLICY.replace("grace_s = 2.0", "grace_s = 0.3");
    let system = system_of(&[stubborn.to_string()], &[], &policy);
    let plan = system.plan("test", &[]).unwrap();
    let mut supervisor = Supervisor::start(plan, "ns-test", &dir).unwrap();
    let pid = supervisor.pid("stubborn").unwrap();
    // Give the shell time to install its trap.
    std::thread::sleep(Duration::from_millis(200));
    let started = Instant::now();
    assert_eq!(supervisor.stop(), ["stubborn"]);
    assert!(started.elapsed() >= Duration::from_millis(300));
    assert!(!alive(pid));
}

#[test]
fn a_start_that_fails_part_way_leaves_nothing_running() {
    let dir = temp_dir("partway");
    let stops = dir.join("stops");
    let missing =
        "[[{list}]]\nname = \"ghost\"\nbinary = \"/nonexistent/hexapod-ghost\"\nargs = []\n";
    // The sim is ready (its pid written, its trap set) before the ghost.
    let ready = polite("sim").replace("while :", "touch {link}.ready; while :")
        + "ready_file = \"{link}.ready\"\n";
    let system = system_of(&[ready], &[missing.to_string()], POLICY);
    let plan = system
        .plan("test", &[("link", stops.to_str().unwrap())])
        .unwrap();
    let Err(e) = Supervisor::start(plan, "ns-test", &dir) else {
        panic!("started without its binary");
    };
    assert!(e.0.contains("/nonexistent/hexapod-ghost is missing"), "{e}");
    let sim = pid_of(&dir.join("stops.sim"));
    assert!(!alive(sim), "sim {sim} still running");
    assert_eq!(std::fs::read_to_string(&stops).unwrap(), "sim\n");
}

#[test]
fn a_dropped_supervisor_stops_what_it_started() {
    let dir = temp_dir("dropped");
    let stops = dir.join("stops");
    let system = system_of(&[polite("sim")], &[polite("gait")], POLICY);
    let plan = system
        .plan("test", &[("link", stops.to_str().unwrap())])
        .unwrap();
    let supervisor = Supervisor::start(plan, "ns-test", &dir).unwrap();
    let pids = [
        supervisor.pid("sim").unwrap(),
        supervisor.pid("gait").unwrap(),
    ];
    pid_of(&dir.join("stops.sim"));
    pid_of(&dir.join("stops.gait"));
    drop(supervisor);
    for pid in pids {
        assert!(!alive(pid), "{pid} still running");
    }
    assert_eq!(std::fs::read_to_string(&stops).unwrap(), "gait\nsim\n");
}

#[test]
fn the_next_process_starts_once_the_ready_file_exists() {
    let dir = temp_dir("ready");
    let link = dir.join("link");
    let slow = "[[{list}]]\nname = \"sim\"\nbinary = \"/bin/sh\"\n\
                args = [\"-c\", \"sleep 0.3; touch {link}; while :; do sleep 0.02; done\"]\nready_file = \"{link}\"\n";
    let after = "[[{list}]]\nname = \"bus\"\nbinary = \"/bin/sh\"\n\
                 args = [\"-c\", \"test -e {link} && echo saw > {link}.bus; while :; do sleep 0.02; done\"]\n";
    let system = system_of(&[slow.to_string(), after.to_string()], &[], POLICY);
    let plan = system
        .plan("test", &[("link", link.to_str().unwrap())])
        .unwrap();
    let started = Instant::now();
    let _supervisor = Supervisor::start(plan, "ns-test", &dir).unwrap();
    assert!(started.elapsed() >= Duration::from_millis(300));
    let deadline = Instant::now() + Duration::from_secs(5);
    while !dir.join("link.bus").exists() {
        assert!(Instant::now() < deadline, "the bus did not see the link");
        std::thread::sleep(Duration::from_millis(10));
    }

    // One that dies before it is ready fails the start, with its log named.
    let dead = "[[{list}]]\nname = \"sim\"\nbinary = \"/bin/sh\"\nargs = [\"-c\", \"exit 2\"]\nready_file = \"{link}.never\"\n";
    let dying = system_of(&[dead.to_string()], &[], POLICY);
    let plan = dying
        .plan("test", &[("link", link.to_str().unwrap())])
        .unwrap();
    let Err(e) = Supervisor::start(plan, "ns-test", &dir) else {
        panic!("started");
    };
    assert!(
        e.0.contains("sim exited (exit status: 2) before it was ready") && e.0.contains("sim.log"),
        "{e}"
    );
}

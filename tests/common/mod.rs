//! Helpers of the system tests: find the service binaries, give each test
//! its own iceoryx2 namespace, and make sure no child process outlives a test.

#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The directory of the binaries built with this test (target/<profile>).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>
    exe.parent()
        .and_then(|p| p.parent())
        .expect("target dir")
        .to_path_buf()
}

/// Path of a service binary; fails the test with a hint if it was not built.
pub fn binary(name: &str) -> PathBuf {
    let path = bin_dir().join(name);
    assert!(
        path.exists(),
        "{} is missing: build the workspace first (cargo build --release --workspace)",
        path.display()
    );
    path
}

/// A namespace no other test (or run) uses.
pub fn unique_namespace(tag: &str) -> String {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{}-{}",
        std::process::id(),
        tag,
        COUNTER.fetch_add(1, Ordering::Relaxed)
    )
}

/// A child process killed when dropped (a failing test leaves nothing behind).
pub struct ChildGuard {
    pub child: Child,
    pub name: String,
}

impl ChildGuard {
    pub fn spawn(name: &str, args: &[&str], namespace: &str) -> ChildGuard {
        let child = Command::new(binary(name))
            .args(args)
            .env("HEXAPOD_NS", namespace)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        ChildGuard {
            child,
            name: name.to_string(),
        }
    }

    /// Sends a signal (e.g. "INT", "TERM", "KILL") with kill(1).
    pub fn signal(&self, signal: &str) {
        let status = Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(self.child.id().to_string())
            .status()
            .expect("kill(1) runs");
        assert!(
            status.success(),
            "kill -{signal} {} failed",
            self.child.id()
        );
    }

    /// Waits for the exit code, at most `timeout`.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<i32> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Runs `hexapod-trial run` on a scenario given as TOML text, with extra
/// arguments; returns its JSON report and the gait planner's log.
pub fn run_trial(scenario_toml: &str, gait: &str, extra: &[&str]) -> (serde_json::Value, String) {
    let dir = std::env::temp_dir().join(unique_namespace("trial"));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("course.toml");
    std::fs::write(&file, scenario_toml).unwrap();
    let mut args = vec![
        "run",
        "--scenario",
        file.to_str().unwrap(),
        "--gait",
        gait,
        "--log-dir",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let mut run = ChildGuard::spawn("hexapod-trial", &args, &unique_namespace("unused"));
    let code = run.wait_exit(Duration::from_secs(600));
    let mut out = String::new();
    std::io::Read::read_to_string(run.child.stdout.as_mut().unwrap(), &mut out).unwrap();
    assert_eq!(code, Some(0), "trial did not run: {out}");
    let report: serde_json::Value =
        serde_json::from_str(out.lines().last().expect("a report line")).unwrap();
    let gait_log = std::fs::read_to_string(dir.join("gait.log")).unwrap_or_default();
    std::fs::remove_dir_all(&dir).unwrap();
    (report, gait_log)
}

//! The control loop in real time: `cargo bench --bench realtime_loop`.
//! The simulator on its wall clock with the leveller, contact detector and
//! gait planner walking, 1100 ticks; the simulator measures its tick period
//! and jitter, and the latency from publishing a servo state to receiving the
//! gait's command for it. Targets on this 2-core machine: p99 latency under
//! 1 ms, p99 jitter under 2 ms.

use std::process::{Child, Command, Stdio};

fn bin(name: &str) -> std::path::PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(|p| p.parent()).unwrap().join(name)
}

fn spawn(name: &str, args: &[&str], ns: &str, stderr: Stdio) -> Child {
    Command::new(bin(name))
        .args(args)
        .env("HEXAPOD_NS", ns)
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .unwrap_or_else(|e| panic!("{name}: {e} (build the workspace in release first)"))
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let ns = format!("rtbench-{}", std::process::id());
    let mut controllers = vec![
        spawn("hexapod-leveller", &[], &ns, Stdio::null()),
        spawn("hexapod-contact", &[], &ns, Stdio::null()),
        spawn("hexapod-gait", &[], &ns, Stdio::null()),
    ];
    let sim = spawn(
        "hexapod-sim",
        &[
            "--scenario",
            "flat",
            "--clock",
            "realtime",
            "--max-ticks",
            "1100",
        ],
        &ns,
        Stdio::piped(),
    );
    let out = sim.wait_with_output().expect("sim runs");
    for c in &mut controllers {
        let _ = Command::new("kill")
            .arg("-INT")
            .arg(c.id().to_string())
            .status();
        let _ = c.wait();
    }
    let err = String::from_utf8_lossy(&out.stderr);
    match err.lines().find(|l| l.contains("real-time timing")) {
        Some(line) => println!("{}", line.trim_start_matches("hexapod-sim: ")),
        None => println!("no timing line from the simulator:\n{err}"),
    }
}

//! How fast the simulator runs: `cargo bench --bench sim_speed [-- --substeps 6,11,11x1] [-- --trial-only]`.
//!
//! 1. Physics alone, in the `hexapod-sim` process: each built-in scenario,
//!    the robot holding its stance (`--stand 10`), single-threaded.
//! 2. The `hexapod-sim` process in lockstep, pinned to one core, driven
//!    through iceoryx2 by this process (on the other core) that answers
//!    every state at once: the real-time factor the sim process reaches alone.
//! 3. A whole lockstep trial, `hexapod-trial run --scenario flat --gait
//!    adaptive` (the sim, the three controllers and the judge): its
//!    real-time factor, the CPU time of all its processes, and where the
//!    sim's wall time went (its own stop line).
//!
//! With `--substeps K1,K2,...` every figure is measured at each step size in
//! turn, back to back (A/B pairs at similar load); `KxN` also sets the
//! solver iterations per step (`--solver-iterations N`); by default at the
//! simulator's default. Each figure carries the load average at its end:
//! real-time factors are only comparable at similar load. Prints figures;
//! the target is at least 10x real time for the whole trial, alone.

use hexapod_ipc::messages::JointCommand;
use hexapod_ipc::node::Ipc;
use hexapod_ipc::topics::{JOINT_COMMAND, SERVO_STATE, ServiceNames};
use hexapod_launch::{Supervisor, System, binary_path};
use hexapod_model::TICK_S;
use std::process::Command;
use std::time::{Duration, Instant};

/// The 1-minute load average, for the figure next to it.
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "?".into())
}

/// CPU time (user + system) of every child process waited for so far,
/// grandchildren included when their parent waited for them.
fn children_cpu_s() -> f64 {
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage only writes the struct it is given.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) };
    assert_eq!(rc, 0, "getrusage");
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    s(usage.ru_utime) + s(usage.ru_stime)
}

/// One physics setting under test: steps per tick and solver iterations
/// per step, each the simulator's default when not given.
#[derive(Debug, Clone, Copy)]
struct Physics {
    substeps: Option<usize>,
    iterations: Option<usize>,
}

impl Physics {
    fn args(self) -> Vec<String> {
        let mut args = Vec::new();
        if let Some(k) = self.substeps {
            args.extend(["--substeps".to_string(), k.to_string()]);
        }
        if let Some(n) = self.iterations {
            args.extend(["--solver-iterations".to_string(), n.to_string()]);
        }
        args
    }

    /// A name for its processes' namespace and logs.
    fn tag(self) -> String {
        format!(
            "{}x{}",
            self.substeps.unwrap_or(0),
            self.iterations.unwrap_or(0)
        )
    }
}

fn stand_figures(scenario: &str, physics: Physics) -> serde_json::Value {
    let out = Command::new("taskset")
        .args(["-c", "0"])
        .arg(binary_path("hexapod-sim"))
        .args(["--scenario", scenario, "--stand", "10"])
        .args(physics.args())
        .output()
        .expect("hexapod-sim runs (build the workspace in release first)");
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().last().unwrap_or("{}")).expect("stand report")
}

fn lockstep_factor(ticks: u64, physics: Physics) -> (f64, f64) {
    let ns = format!("bench-{}-{}", std::process::id(), physics.tag());
    let log_dir = std::env::temp_dir().join(format!("hexapod-{ns}"));
    // The system file's lockstep simulator alone (this process answers for
    // the controllers), pinned to core 0 by taskset.
    let mut plan = System::builtin()
        .plan(
            "sim",
            &[
                ("scenario", "rough"),
                ("clock", "lockstep"),
                ("gait", "adaptive"),
            ],
        )
        .expect("the sim mode plans");
    let extra = physics.args();
    let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
    plan.add_args("sim", &extra).expect("the plan has a sim");
    plan.services.retain(|s| s.name == "sim");
    let sim = &mut plan.services[0];
    let mut argv = vec!["-c".to_string(), "0".to_string()];
    argv.push(binary_path(&sim.binary).to_string_lossy().into_owned());
    argv.append(&mut sim.args);
    sim.binary = "/usr/bin/taskset".into();
    sim.args = argv;
    let _sim = Supervisor::start(plan, &ns, &log_dir).expect("hexapod-sim starts");
    let ipc = Ipc::open("bench-driver", ServiceNames::new(&ns).unwrap()).unwrap();
    let states = ipc.input(&SERVO_STATE).unwrap();
    let commands = ipc.output(&JOINT_COMMAND).unwrap();
    let mut started = None;
    let mut expected = 0u64;
    let deadline = Instant::now() + Duration::from_secs(120);
    while expected <= ticks && Instant::now() < deadline {
        let mut state = None;
        while let Some(s) = states.next().unwrap() {
            if s.tick == expected {
                state = Some(s);
            }
        }
        let Some(state) = state else {
            // Wakes on the sim's event; the timeout only bounds a lost one.
            states.wait(Duration::from_millis(5)).unwrap();
            continue;
        };
        if expected == 0 {
            started = Some(Instant::now());
        }
        let goals = std::array::from_fn(|j| {
            hexapod_model::ax12::units_to_rad(state.servos[j].goal_units) as f32
        });
        commands
            .send(JointCommand::new(state.tick, goals, &[1, 4]))
            .unwrap();
        expected += 1;
    }
    let wall = started.unwrap().elapsed().as_secs_f64();
    let factor = ticks as f64 * TICK_S / wall;
    (factor, wall / ticks as f64 * 1e3)
}

/// What one whole trial showed.
struct TrialFigures {
    report: serde_json::Value,
    cpu_s: f64,
    sim_breakdown: String,
}

fn whole_trial(physics: Physics) -> TrialFigures {
    let log_dir = std::env::temp_dir().join(format!(
        "hexapod-sim-speed-{}-{}",
        std::process::id(),
        physics.tag()
    ));
    let cpu_before = children_cpu_s();
    let out = Command::new(binary_path("hexapod-trial"))
        .args([
            "run",
            "--scenario",
            "flat",
            "--gait",
            "adaptive",
            "--log-dir",
        ])
        .arg(&log_dir)
        .args(physics.args())
        .output()
        .expect("hexapod-trial runs (build the workspace in release first)");
    let cpu_s = children_cpu_s() - cpu_before;
    let text = String::from_utf8_lossy(&out.stdout);
    let report = serde_json::from_str(text.lines().last().unwrap_or("{}")).expect("trial report");
    let sim_breakdown = std::fs::read_to_string(log_dir.join("sim.log"))
        .unwrap_or_default()
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix("hexapod-sim: lockstep wall time per tick: "))
        .unwrap_or("?")
        .to_string();
    TrialFigures {
        report,
        cpu_s,
        sim_breakdown,
    }
}

/// `--substeps K1,K2x2,...`: each entry steps per tick, optionally with
/// `xN` solver iterations.
fn parse_physics(args: &[String]) -> Vec<Physics> {
    let whole = |t: &str| {
        t.trim()
            .parse()
            .expect("--substeps: whole numbers, K or KxN")
    };
    match args.iter().position(|a| a == "--substeps") {
        Some(i) => args
            .get(i + 1)
            .expect("--substeps K1,K2xN,...")
            .split(',')
            .map(|entry| match entry.split_once('x') {
                Some((k, n)) => Physics {
                    substeps: Some(whole(k)),
                    iterations: Some(whole(n)),
                },
                None => Physics {
                    substeps: Some(whole(entry)),
                    iterations: None,
                },
            })
            .collect(),
        None => vec![Physics {
            substeps: None,
            iterations: None,
        }],
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "--list") {
        return;
    }
    let trial_only = args.iter().any(|a| a == "--trial-only");
    let settings = parse_physics(&args);
    println!("hexapod-sim speed (steps/tick: physics steps per 33 ms tick)");
    println!(
        "| steps/tick | solver iterations | what | real-time factor | detail | load average |"
    );
    println!("|---|---|---|---|---|---|");
    for &physics in &settings {
        // The settings in force, as the simulator reports them.
        let flat = stand_figures("flat", physics);
        let (k, iterations) = (
            flat["substeps"].as_u64().unwrap_or(0),
            flat["solver_iterations"].as_u64().unwrap_or(0),
        );
        if !trial_only {
            for scenario in ["flat", "incline", "stairs", "blocks", "rough"] {
                let r = stand_figures(scenario, physics);
                println!(
                    "| {k} | {iterations} | stand 10 s, {scenario}, one core | {:.1}x | {:.0} physics steps/s | {} |",
                    r["realtime_factor"].as_f64().unwrap_or(f64::NAN),
                    r["steps_per_s"].as_f64().unwrap_or(f64::NAN),
                    load_average()
                );
            }
            let ticks = 3000;
            let (factor, ms_per_tick) = lockstep_factor(ticks, physics);
            println!(
                "| {k} | {iterations} | sim process alone in lockstep, rough, one core, {ticks} ticks answered over iceoryx2 | {factor:.1}x | {ms_per_tick:.2} ms per tick | {} |",
                load_average()
            );
        }
        let t = whole_trial(physics);
        let sim_s = t.report["sim_time_s"].as_f64().unwrap_or(f64::NAN);
        println!(
            "| {k} | {iterations} | whole trial, flat, adaptive (sim, contact, gait, leveller, judge) | {:.1}x | {} in {:.1} s simulated, {:.1} s wall; CPU of all its processes {:.1} s ({:.1} simulated s per CPU s); sim: {} | {} |",
            t.report["realtime_factor"].as_f64().unwrap_or(f64::NAN),
            t.report["reason"].as_str().unwrap_or("?"),
            sim_s,
            t.report["wall_time_s"].as_f64().unwrap_or(f64::NAN),
            t.cpu_s,
            sim_s / t.cpu_s,
            t.sim_breakdown,
            load_average()
        );
    }
}

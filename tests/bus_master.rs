//! The bus master against the virtual AX-12A chain: real Protocol 1.0 bytes
//! over a pseudo-terminal, the simulated robot behind it.

mod common;

use common::{ChildGuard, unique_namespace};
use hexapod_ipc::messages::{JointCommand, ServoClock, ServoSource, ServoState, SimTruth};
use hexapod_ipc::node::{Input, Ipc};
use hexapod_ipc::topics::{JOINT_COMMAND, SERVO_STATE, SIM_TRUTH, ServiceNames};
use hexapod_model::ax12;
use hexapod_model::legs::NUM_JOINTS;
use hexapod_model::robot::RobotModel;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn bus(ns: &str, link: &Path, extra: &[&str]) -> ChildGuard {
    let mut args = vec!["--port", link.to_str().unwrap(), "--latency-timer-ms", "1"];
    args.extend_from_slice(extra);
    ChildGuard::spawn("hexapod-bus", &args, ns)
}

fn stderr_of(child: &mut ChildGuard) -> String {
    let mut err = String::new();
    std::io::Read::read_to_string(child.child.stderr.as_mut().unwrap(), &mut err).unwrap();
    err
}

type TruthSubscriber = Input<SimTruth>;

/// The body height and simulated time of the newest ground truth, waiting
/// for one if none is waiting.
fn latest_truth_height(truths: &TruthSubscriber) -> (f64, f64) {
    let deadline = Instant::now() + Duration::from_secs(30);
    let t = truths
        .wait_for(deadline, |_| true)
        .unwrap()
        .expect("no ground truth");
    (t.body_position_m[2], t.time_s)
}

/// The body height once `sim_s` more of simulated time has passed. The
/// real-time physics falls behind the wall clock on a loaded machine (and
/// may pause for a while), so a wall-clock sleep would give the robot less
/// time to move than it says.
fn height_after_sim_time(truths: &TruthSubscriber, sim_s: f64) -> f64 {
    let (_, start_s) = latest_truth_height(truths);
    let deadline = Instant::now() + Duration::from_secs(30);
    truths
        .wait_for(deadline, |t| t.time_s >= start_s + sim_s)
        .unwrap()
        .expect("simulated time stopped")
        .body_position_m[2]
}

/// States from the bus `master`, waiting until `count` have arrived; if
/// they do not, the failure says what the master said.
fn collect(states: &Input<ServoState>, count: usize, master: &mut ChildGuard) -> Vec<ServoState> {
    let mut out = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while out.len() < count {
        if Instant::now() >= deadline {
            panic!(
                "only {} states arrived; the bus master said: {}",
                out.len(),
                master.kill_and_stderr()
            );
        }
        while let Some(s) = states.next().unwrap() {
            out.push(s);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    out
}

#[test]
fn a_missing_device_is_named() {
    let out = std::process::Command::new(common::binary("hexapod-bus"))
        .args(["--port", "/dev/does-not-exist-42"])
        .env("HEXAPOD_NS", unique_namespace("nodev"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/dev/does-not-exist-42") && err.contains("does not exist"),
        "{err}"
    );
}

#[test]
fn a_busy_port_is_named() {
    let ns = unique_namespace("busy");
    let (_sim, link) = common::virtual_chain(&ns, &[]);
    let _first = bus(&ns, &link, &[]);
    std::thread::sleep(Duration::from_millis(500));
    let mut second = bus(&ns, &link, &[]);
    assert_eq!(second.wait_exit(Duration::from_secs(20)), Some(2));
    let err = stderr_of(&mut second);
    assert!(
        err.contains(link.to_str().unwrap()) && err.contains("busy"),
        "{err}"
    );
}

#[test]
fn a_missing_servo_stops_start_up_with_its_name() {
    let ns = unique_namespace("missing");
    let (_sim, link) = common::virtual_chain(&ns, &["--fault-missing", "12"]);
    let mut master = bus(&ns, &link, &[]);
    assert_eq!(master.wait_exit(Duration::from_secs(30)), Some(2));
    let err = stderr_of(&mut master);
    assert!(
        err.contains("RR tibia (ID 12)") && err.contains("1 of 18"),
        "{err}"
    );
}

#[test]
fn drives_the_simulated_robot_through_faults_and_stops_cleanly() {
    let ns = unique_namespace("busrun");
    // Every 5th reply dropped, every 7th corrupted, LF tibia (ID 5)
    // reporting overload, RR coxa (ID 8) gone after 3 s.
    let (_sim, link) = common::virtual_chain(
        &ns,
        &[
            "--fault-drop-every",
            "5",
            "--fault-corrupt-every",
            "7",
            "--fault-error-bits",
            "5:32",
            "--fault-vanish",
            "8@3",
        ],
    );
    let ipc = Ipc::open("bus-test", ServiceNames::new(&ns).unwrap()).unwrap();
    let states = ipc.input(&SERVO_STATE).unwrap();
    let commands = ipc.output(&JOINT_COMMAND).unwrap();
    let mut master = bus(&ns, &link, &[]);

    // Start-up: the posture is published before any goal (tick 0, all read).
    let first = collect(&states, 1, &mut master)[0];
    assert_eq!(first.tick, 0);
    assert_eq!(first.source, ServoSource::BusMaster);
    // A bus master always keeps real time: the gait never waits long on it.
    assert_eq!(first.clock, ServoClock::RealTime);
    assert!(first.servos.iter().all(|s| s.fresh.get()));
    // The simulated robot stands in its stance: the bus reads it back.
    let robot = RobotModel::default();
    let stance_femur = ax12::rad_to_units(robot.stance_angles(hexapod_model::legs::LegId::LF)[1]);
    assert!((i32::from(first.servos[1].present_units) - i32::from(stance_femur)).abs() <= 4);

    // Commands: hold the posture, but LF femur asked past its limit and LM
    // femur given NaN.
    let mut goals: [f32; NUM_JOINTS] =
        std::array::from_fn(|j| ax12::units_to_rad(first.servos[j].goal_units) as f32);
    goals[1] = 3.0;
    goals[4] = f32::NAN;
    let mut seen = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(8);
    while Instant::now() < deadline {
        commands
            .send(JointCommand::new(0, goals, &[1, 2, 15]))
            .unwrap();
        while let Some(s) = states.next().unwrap() {
            seen.push(s);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(seen.len() > 150, "only {} ticks in 8 s", seen.len());
    let last = seen.last().unwrap();
    // Clamped to the femur's +100 deg limit; NaN refused, previous goal kept.
    assert_eq!(
        last.servos[1].goal_units,
        ax12::rad_to_units(100f64.to_radians())
    );
    assert_eq!(last.servos[4].goal_units, first.servos[4].goal_units);
    // Dropped and corrupted replies do not stop the reads: besides the
    // read list, the oldest-first rotation reached every servo that still
    // answers in the last 4 s. (How many reads fit a tick depends on how
    // fast this host lets the virtual chain answer: 11 a tick here alone,
    // under 3 in CI beside other tests' physics, so that is not asserted.)
    let reads_per_tick = seen
        .iter()
        .map(|s| f64::from(s.reads_this_tick))
        .sum::<f64>()
        / seen.len() as f64;
    let recent: Vec<&ServoState> = seen.iter().rev().take(120).collect();
    for j in (0..NUM_JOINTS).filter(|&j| j != 15) {
        assert!(
            recent.iter().any(|s| s.servos[j].fresh.get()),
            "joint {j} unread in the last 120 ticks ({reads_per_tick:.1} reads a tick)"
        );
    }
    // The overload bit of ID 5 (LF tibia, joint 2) is surfaced.
    assert!(
        seen.iter()
            .any(|s| s.servos[2].fresh.get() && s.servos[2].status_error_bits == 32)
    );
    // ID 8 (RR coxa, joint 15) stopped answering; the others went on.
    assert!(last.servos[15].unresponsive.get(), "RR coxa still answers");
    assert!(
        seen.iter()
            .rev()
            .take(30)
            .all(|s| s.servos[15].last_read_tick < s.tick - 30 || !s.servos[15].fresh.get())
    );
    // The others went on: LF femur, first in every read list, was read in
    // most of the last 30 ticks despite a third of the replies being lost.
    let femur_reads = seen
        .iter()
        .rev()
        .take(30)
        .filter(|s| s.servos[1].fresh.get())
        .count();
    assert!(
        femur_reads >= 20,
        "LF femur read in only {femur_reads} of the last 30 ticks"
    );

    master.signal("INT");
    assert_eq!(master.wait_exit(Duration::from_secs(10)), Some(0));
    let err = stderr_of(&mut master);
    assert!(err.contains("LF tibia (ID 5) status: overload"), "{err}");
    assert!(err.contains("RR coxa (ID 8) stopped answering"), "{err}");
    // Error bits are logged once per change, not every tick they are seen.
    // (The LF femur, held at its +100 deg limit against the standing leg,
    // may stall into a real overload shutdown of the servo model: that too
    // is one line.)
    assert_eq!(
        err.matches("LF tibia (ID 5) status: overload").count(),
        1,
        "error bits logged once per change: {err}"
    );
    assert!(
        err.matches("LF femur (ID 3) status: overload").count() <= 1,
        "error bits logged once per change: {err}"
    );
}

/// A bring-up command run to its end: exit code, stdout, stderr.
fn bring_up(ns: &str, args: &[&str], stdin: &str) -> (Option<i32>, String, String) {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let mut child = Command::new(common::binary("hexapod-bus"))
        .args(args)
        .env("HEXAPOD_NS", ns)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut input = child.stdin.take().unwrap();
    input.write_all(stdin.as_bytes()).unwrap();
    drop(input);
    let out = child.wait_with_output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn summary_line(stdout: &str) -> serde_json::Value {
    let last = stdout.lines().last().expect("some output");
    serde_json::from_str(last).unwrap_or_else(|e| panic!("{e}: {last}"))
}

#[test]
fn bad_bus_settings_are_refused_with_the_option_named() {
    for (args, option) in [
        (["--baud", "0"], "--baud"),
        (["--latency-timer-ms", "1e300"], "--latency-timer-ms"),
        (["--latency-timer-ms", "NaN"], "--latency-timer-ms"),
        (["--return-delay-us", "600"], "--return-delay-us"),
    ] {
        let out = std::process::Command::new(common::binary("hexapod-bus"))
            .args(["--port", "/dev/does-not-exist-42"])
            .args(args)
            .env("HEXAPOD_NS", unique_namespace("badarg"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(option) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn scan_finds_the_servos_at_their_baud_and_names_missing_and_unlisted_ids() {
    let ns = unique_namespace("scan");
    let (_sim, link) = common::virtual_chain(&ns, &["--fault-missing", "12"]);
    // A robot file that calls LF coxa ID 30: ID 1 is then not in it.
    let dir = link.parent().unwrap();
    let robot = dir.join("renumbered.toml");
    let text = hexapod_model::robot::PHANTOMX_TOML
        .replace("servo_ids = [1, 3, 5]", "servo_ids = [30, 3, 5]");
    std::fs::write(&robot, text).unwrap();
    let port = link.to_str().unwrap();
    let (code, stdout, stderr) = bring_up(
        &ns,
        &[
            "scan",
            "--port",
            port,
            "--baud",
            "57600",
            "--baud",
            "1000000",
            "--latency-timer-ms",
            "1",
            "--robot",
            robot.to_str().unwrap(),
        ],
        "",
    );
    assert_eq!(code, Some(1), "missing servos exit 1: {stderr}");
    let summary = summary_line(&stdout);
    let ids = |key: &str| -> Vec<u64> {
        summary[key]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect()
    };
    let mut expected_found: Vec<u64> = (1..=18).filter(|&id| id != 12).collect();
    expected_found.sort();
    assert_eq!(ids("found"), expected_found, "{stdout}");
    assert_eq!(ids("missing"), [30, 12], "{stdout}");
    assert_eq!(ids("unexpected"), [1], "{stdout}");
    // The chain's servos run at 1 Mbps: none answered at 57600.
    for servo in summary["servos"].as_array().unwrap() {
        assert_eq!(servo["baud"], 1_000_000);
        assert_eq!(servo["model"], 12);
    }
    assert!(
        stdout.contains("missing: ID 12 (RR tibia (ID 12))"),
        "{stdout}"
    );
    assert!(
        stdout.contains("ID   5 at 1000000 baud: model 12 (AX-12A)"),
        "{stdout}"
    );
}

#[test]
fn check_exits_non_zero_on_an_error_bit_and_warns_on_low_voltage() {
    let ns = unique_namespace("check");
    let (_sim, link) = common::virtual_chain(
        &ns,
        &["--fault-error-bits", "5:32", "--supply-voltage-v", "9.6"],
    );
    let port = link.to_str().unwrap();
    let (code, stdout, stderr) = bring_up(
        &ns,
        &["check", "--port", port, "--latency-timer-ms", "1"],
        "",
    );
    assert_eq!(code, Some(1), "{stdout}{stderr}");
    assert!(
        stdout.contains("LF tibia (ID 5): 9.6 V, 30 C, errors: overload"),
        "{stdout}"
    );
    assert!(
        stdout.contains("warning: LF coxa (ID 1): 9.6 V is below 10 V"),
        "{stdout}"
    );
    let summary = summary_line(&stdout);
    assert_eq!(summary["healthy"], false);
    assert_eq!(summary["errors"].as_array().unwrap().len(), 1, "{stdout}");
    assert_eq!(
        summary["warnings"].as_array().unwrap().len(),
        18,
        "{stdout}"
    );
}

#[test]
fn check_passes_a_healthy_chain() {
    let ns = unique_namespace("checkok");
    let (_sim, link) = common::virtual_chain(&ns, &[]);
    let port = link.to_str().unwrap();
    let (code, stdout, stderr) = bring_up(
        &ns,
        &["check", "--port", port, "--latency-timer-ms", "1"],
        "",
    );
    assert_eq!(code, Some(0), "{stdout}{stderr}");
    let summary = summary_line(&stdout);
    assert_eq!(summary["healthy"], true);
    assert!(
        summary["warnings"].as_array().unwrap().is_empty(),
        "{stdout}"
    );
}

/// A robot file whose servos are mounted with offsets and some mirrored:
/// what the calibration has to find.
fn mounted_robot_file(dir: &Path) -> PathBuf {
    let text = hexapod_model::robot::PHANTOMX_TOML
        .replacen(
            "servo_offsets_units = [0, 0, 0]",
            "servo_offsets_units = [12, -30, 7]",
            1,
        )
        .replacen(
            "servo_directions = [1, 1, 1]",
            "servo_directions = [1, -1, -1]",
            1,
        );
    let path = dir.join("mounted.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn calibrate_takes_the_offsets_from_the_pose_and_directions_from_a_file() {
    let ns = unique_namespace("calib");
    let dir = std::env::temp_dir().join(unique_namespace("calibdir"));
    std::fs::create_dir_all(&dir).unwrap();
    let mounted = mounted_robot_file(&dir);
    let (_sim, link) = common::virtual_chain(&ns, &["--robot", mounted.to_str().unwrap()]);
    let ipc = Ipc::open("calib-test", ServiceNames::new(&ns).unwrap()).unwrap();
    let truths = ipc.input(&SIM_TRUTH).unwrap();
    let out = dir.join("calibrated.toml");
    // The robot file calibrated from carries a yaw trim, which corrected
    // its old offsets: the new file must start again from none.
    let trimmed = dir.join("trimmed.toml");
    std::fs::write(&trimmed, "[trim]\nyaw_deg_per_m = 1.5\n").unwrap();
    // The robot, limp, settles where it falls; that pose stands in for the
    // zero pose here (a test cannot pose it by hand): the offsets must be
    // the raw positions of that pose, joint by joint.
    let mut child = std::process::Command::new(common::binary("hexapod-bus"))
        .args([
            "calibrate",
            "--robot",
            trimmed.to_str().unwrap(),
            "--port",
            link.to_str().unwrap(),
            "--latency-timer-ms",
            "1",
            "--out",
            out.to_str().unwrap(),
            "--directions-from",
            mounted.to_str().unwrap(),
        ])
        .env("HEXAPOD_NS", &ns)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    let mut latest = None;
    while let Some(t) = truths.next().unwrap() {
        latest = Some(t);
    }
    let settled = latest.expect("ground truth while settling");
    let sent = std::io::Write::write_all(child.stdin.as_mut().unwrap(), b"\n");
    let output = child.wait_with_output().unwrap();
    assert!(
        sent.is_ok(),
        "calibrate ended early: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert_eq!(
        output.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains("Torque is off") && stdout.contains("kinematic-zero pose"),
        "{stdout}"
    );
    let calibrated = RobotModel::load(&out).unwrap();
    assert_eq!(calibrated.trim.yaw_deg_per_m, 0.0);
    assert!(
        stdout.contains("yaw trim of 1.5 deg/m is reset to 0"),
        "{stdout}"
    );
    let mounted_robot = RobotModel::load(&mounted).unwrap();
    for j in 0..NUM_JOINTS {
        let units = ax12::rad_to_units(f64::from(settled.joint_angle_rad[j]));
        let raw = mounted_robot.joint_to_raw_units(j, units);
        let offset = calibrated.legs[j / 3].servo_offsets_units[j % 3];
        assert!(
            (i32::from(offset) - (i32::from(raw) - 512)).abs() <= 3,
            "joint {j}: offset {offset}, the servo sits at raw {raw}"
        );
        assert_eq!(
            calibrated.legs[j / 3].servo_directions[j % 3],
            mounted_robot.legs[j / 3].servo_directions[j % 3]
        );
    }
}

#[test]
fn calibrate_refuses_a_joint_that_was_not_turned() {
    let ns = unique_namespace("calibdir");
    let (_sim, link) = common::virtual_chain(&ns, &[]);
    let out = link.parent().unwrap().join("never.toml");
    let args = [
        "calibrate",
        "--port",
        link.to_str().unwrap(),
        "--latency-timer-ms",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    // Enter for the pose, then Enter without turning anything.
    let (code, stdout, stderr) = bring_up(&ns, &args, "\n\n\n");
    assert_eq!(code, Some(2), "{stdout}{stderr}");
    assert!(
        stdout.contains("Turn LF coxa (ID 1) by hand counter-clockwise"),
        "{stdout}"
    );
    assert!(
        stderr.contains("LF coxa (ID 1) moved") && stderr.contains("at least 20"),
        "{stderr}"
    );
    assert!(!out.exists());
    // Stdin closed before the pose: a clear error, not a hang.
    let (code, _, stderr) = bring_up(&ns, &args, "");
    assert_eq!(code, Some(2));
    assert!(
        stderr.contains("stdin closed while waiting for the zero pose"),
        "{stderr}"
    );
}

#[test]
fn on_exit_relax_lets_the_robot_down() {
    let ns = unique_namespace("relax");
    let (_sim, link) = common::virtual_chain(&ns, &[]);
    let ipc = Ipc::open("relax-test", ServiceNames::new(&ns).unwrap()).unwrap();
    let states = ipc.input(&SERVO_STATE).unwrap();
    let truths = ipc.input(&SIM_TRUTH).unwrap();
    let mut master = bus(&ns, &link, &["--on-exit", "relax"]);
    collect(&states, 20, &mut master);
    let (standing, _) = latest_truth_height(&truths);
    master.signal("INT");
    assert_eq!(master.wait_exit(Duration::from_secs(10)), Some(0));
    assert!(stderr_of(&mut master).contains("servos relaxed"));
    let lying = height_after_sim_time(&truths, 1.5);
    assert!(
        standing - lying > 0.03,
        "body at {standing:.3} m standing, {lying:.3} m after relax"
    );
}

#[test]
fn the_torque_limit_the_master_writes_drives_the_simulated_servos() {
    let ns = unique_namespace("weak");
    let (_sim, link) = common::virtual_chain(&ns, &[]);
    // The bus master's robot file asks for 3 % of the torque (the stance
    // needs about 6 %): the sim's own file keeps the full torque, so only the
    // written register can weaken the servos.
    let weak = link.parent().unwrap().join("weak.toml");
    let text = hexapod_model::robot::PHANTOMX_TOML
        .replace("torque_limit_units = 1023", "torque_limit_units = 30");
    assert_ne!(text, hexapod_model::robot::PHANTOMX_TOML);
    std::fs::write(&weak, text).unwrap();
    let ipc = Ipc::open("weak-test", ServiceNames::new(&ns).unwrap()).unwrap();
    let states = ipc.input(&SERVO_STATE).unwrap();
    let truths = ipc.input(&SIM_TRUTH).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let (standing, _) = latest_truth_height(&truths);
    let mut master = bus(&ns, &link, &["--robot", weak.to_str().unwrap()]);
    collect(&states, 45, &mut master);
    let weakened = height_after_sim_time(&truths, 1.5);
    assert!(
        standing - weakened > 0.015,
        "body at {standing:.3} m before, {weakened:.3} m with 3 % of the torque"
    );
}

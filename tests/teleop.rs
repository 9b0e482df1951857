//! A teleop run driven from a script: the whole system in lockstep on flat
//! ground, `hexapod-teleop` fed script lines on stdin; the truth shows the
//! robot walked sideways as commanded, stopped, sat down and stood up. And
//! one driven by a gamepad: joystick events (the kernel's joydev format)
//! written into a FIFO that `hexapod-teleop --gamepad` reads as its device.

mod common;

use hexapod_ipc::messages::SimTruth;
use hexapod_ipc::node::Ipc;
use hexapod_ipc::topics::{SIM_TRUTH, ServiceNames};
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Waits for the teleop's next `status` line and returns its JSON.
fn next_status(lines: &mut impl Iterator<Item = std::io::Result<String>>) -> serde_json::Value {
    for line in lines {
        let line = line.expect("teleop output");
        if let Some(json) = line.strip_prefix("status ") {
            return serde_json::from_str(json).expect("a JSON walk status");
        }
        assert!(line.starts_with("sent "), "unexpected teleop line {line:?}");
    }
    panic!("teleop ended before its status line");
}

fn latest_truth(truths: &hexapod_ipc::node::Input<SimTruth>) -> SimTruth {
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut last = None;
    while last.is_none() && Instant::now() < deadline {
        last = truths.latest().expect("truth");
        std::thread::sleep(Duration::from_millis(20));
    }
    last.expect("a truth")
}

/// The whole system in lockstep on flat ground in a namespace of its own:
/// the namespace, its log directory, the system and a node in it.
fn flat_lockstep_system(
    tag: &str,
) -> (String, std::path::PathBuf, hexapod_launch::Supervisor, Ipc) {
    let namespace = common::unique_namespace(tag);
    let log_dir = std::env::temp_dir().join(format!("hexapod-{namespace}"));
    std::fs::create_dir_all(&log_dir).unwrap();
    let system = common::start_system(
        "sim",
        &[
            ("scenario", "flat"),
            ("clock", "lockstep"),
            ("gait", "adaptive"),
        ],
        &namespace,
        &log_dir,
    );
    let ipc = Ipc::open(
        &format!("{tag}-test"),
        ServiceNames::new(&namespace).unwrap(),
    )
    .unwrap();
    (namespace, log_dir, system, ipc)
}

#[test]
fn a_scripted_teleop_walks_sideways_stops_sits_and_stands() {
    let (namespace, _log_dir, _system, ipc) = flat_lockstep_system("teleop");
    let truths = ipc.input(&SIM_TRUTH).unwrap();
    let child = Command::new(common::binary("hexapod-teleop"))
        .env("HEXAPOD_NS", &namespace)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("hexapod-teleop starts");
    let mut teleop = common::ChildGuard {
        child,
        name: "hexapod-teleop".into(),
    };
    let mut stdin = teleop.child.stdin.take().unwrap();
    let mut lines = BufReader::new(teleop.child.stdout.take().unwrap()).lines();
    let mut say = |line: &str| writeln!(stdin, "{line}").expect("teleop stdin");

    say("until walking # calibrated, walking straight ahead on its own");
    let status = next_status(&mut lines);
    assert_eq!(status["command_seq"], u64::MAX, "{status}");
    let before = latest_truth(&truths);

    // Half a centimetre a second to the left, for 20 s of simulated time.
    say("walk 0 0.005 0");
    say("ticks 600");
    let status = next_status(&mut lines);
    assert_eq!(status["mode"], "walking", "{status}");
    let commanded = status["commanded_vy_m_s"].as_f64().unwrap();
    assert!((commanded - 0.005).abs() < 1e-4, "{status}");
    let achieved = status["achieved_vy_m_s"].as_f64().unwrap();
    assert!(
        achieved > 0.002 && status["achieved_vx_m_s"].as_f64().unwrap().abs() < 0.002,
        "{status}"
    );
    let walked = latest_truth(&truths);
    let dy = walked.body_position_m[1] - before.body_position_m[1];
    let dx = walked.body_position_m[0] - before.body_position_m[0];
    assert!(dy > 0.04 && dx.abs() < 0.03, "dx {dx} dy {dy}");

    say("stop");
    say("until standing");
    next_status(&mut lines);
    let stopped = latest_truth(&truths);
    say("ticks 90");
    next_status(&mut lines);
    let still = latest_truth(&truths);
    let moved = (0..2)
        .map(|i| (still.body_position_m[i] - stopped.body_position_m[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(moved < 0.005, "moved {moved} m while standing");

    say("sit");
    say("until sitting");
    next_status(&mut lines);
    say("ticks 120");
    next_status(&mut lines);
    let sitting = latest_truth(&truths);
    let lowered = still.body_position_m[2] - sitting.body_position_m[2];
    assert!(lowered > 0.04, "sat only {lowered} m lower");
    assert!(
        !sitting.body_contact.get(),
        "the body sits above the ground"
    );

    say("stand");
    say("until standing");
    next_status(&mut lines);
    let stood = latest_truth(&truths);
    assert!(
        (stood.body_position_m[2] - still.body_position_m[2]).abs() < 0.01,
        "stood at {} m, was {} m",
        stood.body_position_m[2],
        still.body_position_m[2]
    );
    say("quit");
    drop(stdin);
    assert_eq!(teleop.wait_exit(Duration::from_secs(10)), Some(0));
}

/// One `struct js_event` (linux/joystick.h): time ms, value, type, number.
fn js_event(time_ms: u32, value: i16, kind: u8, number: u8) -> [u8; 8] {
    let mut bytes = [0u8; 8];
    bytes[..4].copy_from_slice(&time_ms.to_le_bytes());
    bytes[4..6].copy_from_slice(&value.to_le_bytes());
    bytes[6] = kind;
    bytes[7] = number;
    bytes
}

const JS_BUTTON: u8 = 0x01;
const JS_AXIS: u8 = 0x02;
const JS_INIT: u8 = 0x80;

/// The gait's walk status once `done` holds, within `timeout` of wall time.
fn status_when(
    statuses: &hexapod_ipc::node::Input<hexapod_ipc::messages::WalkStatus>,
    timeout: Duration,
    done: impl Fn(&hexapod_ipc::messages::WalkStatus) -> bool,
) -> hexapod_ipc::messages::WalkStatus {
    let deadline = Instant::now() + timeout;
    let mut last = None;
    while Instant::now() < deadline {
        while let Some(s) = statuses.next().expect("walk status") {
            if done(&s) {
                return s;
            }
            last = Some(s);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("no such walk status within {timeout:?}; last {last:?}");
}

#[test]
fn a_gamepad_walks_the_robot_left_and_its_release_stops_it() {
    use hexapod_ipc::messages::GaitMode;
    use hexapod_ipc::topics::WALK_STATUS;
    let (namespace, log_dir, _system, ipc) = flat_lockstep_system("gamepad");
    let truths = ipc.input(&SIM_TRUTH).unwrap();
    let statuses = ipc.input(&WALK_STATUS).unwrap();
    let fifo = log_dir.join("js0");
    let made = Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo runs");
    assert!(made.success(), "mkfifo {}", fifo.display());
    let mut teleop = common::ChildGuard::spawn(
        "hexapod-teleop",
        &[
            "--gamepad",
            fifo.to_str().unwrap(),
            "--pad-speed-m-s",
            "0.005",
        ],
        &namespace,
    );
    let mut lines = BufReader::new(teleop.child.stdout.take().unwrap()).lines();
    // Opening blocks until the teleop has opened its end.
    let mut pad = std::fs::OpenOptions::new()
        .write(true)
        .open(&fifo)
        .expect("the FIFO");
    // As the driver reports a pad at open: sticks centred, buttons up.
    for number in 0..4 {
        pad.write_all(&js_event(0, 0, JS_AXIS | JS_INIT, number))
            .unwrap();
    }
    for number in 0..3 {
        pad.write_all(&js_event(0, 0, JS_BUTTON | JS_INIT, number))
            .unwrap();
    }
    status_when(&statuses, Duration::from_secs(60), |s| {
        s.mode() == Ok(GaitMode::Walking)
    });

    // Left stick fully left: 0.5 cm/s to the left.
    pad.write_all(&js_event(100, -32767, JS_AXIS, 0)).unwrap();
    // After its banner, the command it sent.
    let sent = lines
        .find_map(|l| l.ok().filter(|l| l.starts_with("sent ")))
        .expect("a sent line");
    let command: serde_json::Value = serde_json::from_str(&sent["sent ".len()..]).unwrap();
    assert!(
        (command["vy_m_s"].as_f64().unwrap() - 0.005).abs() < 1e-6
            && command["vx_m_s"].as_f64().unwrap() == 0.0,
        "{sent}"
    );
    let status = status_when(&statuses, Duration::from_secs(60), |s| {
        (s.commanded_vy_m_s - 0.005).abs() < 1e-4
    });
    assert!(status.commanded_vx_m_s.abs() < 1e-6, "{status:?}");
    // Measured from the step boundary the command took force at: until
    // then the gait walks straight ahead at its own pace (about 1.5 cm a
    // step), which is no drift of the walk to the left.
    let before = latest_truth(&truths);
    // 600 ticks (20 s of simulated time) on.
    status_when(&statuses, Duration::from_secs(120), |s| {
        s.tick >= status.tick + 600
    });
    let walked = latest_truth(&truths);
    let dy = walked.body_position_m[1] - before.body_position_m[1];
    let dx = walked.body_position_m[0] - before.body_position_m[0];
    println!("gamepad, 600 ticks to the left: dx {dx:.4} m, dy {dy:.4} m");
    assert!(dy > 0.04 && dx.abs() < 0.03, "dx {dx} dy {dy}");

    // Let go (back to 5 % off centre, inside the dead zone): it stops.
    pad.write_all(&js_event(200, -1600, JS_AXIS, 0)).unwrap();
    status_when(&statuses, Duration::from_secs(60), |s| {
        s.mode() == Ok(GaitMode::Standing)
    });
    // Button 2 pressed and released: it sits.
    pad.write_all(&js_event(300, 1, JS_BUTTON, 2)).unwrap();
    pad.write_all(&js_event(350, 0, JS_BUTTON, 2)).unwrap();
    status_when(&statuses, Duration::from_secs(60), |s| {
        s.mode() == Ok(GaitMode::Sitting)
    });
    // The pad unplugged: the teleop says so and exits non-zero.
    drop(pad);
    assert_eq!(teleop.wait_exit(Duration::from_secs(10)), Some(2));
}

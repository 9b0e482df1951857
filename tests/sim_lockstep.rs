//! The simulator as a separate process, driven through iceoryx2 only: tick
//! numbering in lockstep, the bus read limit, the bus's pipeline delay (and its
//! default from the bus timing), the stand check's figures, standing still without
//! commands, late joiners, refused NaN goals and a clean shutdown.

mod common;

use common::{ChildGuard, unique_namespace};
use hexapod_ipc::messages::{JointCommand, ServoClock, ServoState};
use hexapod_ipc::node::{Input, Ipc};
use hexapod_ipc::topics::{JOINT_COMMAND, SERVO_STATE, SIM_TRUTH, ServiceNames};
use hexapod_model::ax12;
use hexapod_model::legs::NUM_JOINTS;
use hexapod_model::robot::RobotModel;
use std::time::{Duration, Instant};

/// Waits for a state with this tick; panics after `timeout`.
fn wait_state(subscriber: &Input<ServoState>, tick: u64, timeout: Duration) -> ServoState {
    let deadline = Instant::now() + timeout;
    loop {
        while let Some(sample) = subscriber.next().expect("receive") {
            assert!(
                sample.tick <= tick,
                "state of tick {} arrived while waiting for {tick}",
                sample.tick
            );
            if sample.tick == tick {
                return sample;
            }
        }
        assert!(
            Instant::now() < deadline,
            "no state of tick {tick} within {timeout:?}"
        );
        std::thread::sleep(Duration::from_micros(200));
    }
}

fn goals_of(state: &ServoState) -> [f32; NUM_JOINTS] {
    std::array::from_fn(|j| ax12::units_to_rad(state.servos[j].goal_units) as f32)
}

/// The lockstep simulator on flat ground with this pipeline delay.
fn lockstep_sim_on_flat(ns: &str, command_lag_ticks: u64) -> ChildGuard {
    let lag = command_lag_ticks.to_string();
    let args = [
        "--scenario",
        "flat",
        "--clock",
        "lockstep",
        "--command-lag-ticks",
        &lag,
    ];
    ChildGuard::spawn("hexapod-sim", &args, ns)
}

#[test]
fn lockstep_ticks_reads_and_shutdown() {
    let ns = unique_namespace("lockstep");
    // No pipeline delay: tick k + 1 applies the answer to k (the delay has
    // its own test below).
    let mut sim = lockstep_sim_on_flat(&ns, 0);
    let ipc = Ipc::open("test-driver", ServiceNames::new(&ns).unwrap()).unwrap();
    let states = ipc.input(&SERVO_STATE).unwrap();
    let truths = ipc.input(&SIM_TRUTH).unwrap();
    let commands = ipc.output(&JOINT_COMMAND).unwrap();
    let send = |command: JointCommand| commands.send(command).unwrap();

    // Tick 0: published at start-up, every servo read once.
    let state = wait_state(&states, 0, Duration::from_secs(20));
    assert!(
        state
            .servos
            .iter()
            .all(|s| s.fresh.get() && s.last_read_tick == 0)
    );
    let goals = goals_of(&state);

    for k in 0..30u64 {
        // Three requested, the budget is two: the first two listed are read.
        let list = [(k % 18) as u8, ((k + 7) % 18) as u8, ((k + 11) % 18) as u8];
        send(JointCommand::new(k, goals, &list));
        let state = wait_state(&states, k + 1, Duration::from_secs(5));
        assert_eq!(state.command_tick, k);
        assert_eq!(state.reads_this_tick, 2);
        for (j, servo) in state.servos.iter().enumerate() {
            let requested = j == usize::from(list[0]) || j == usize::from(list[1]);
            assert_eq!(servo.fresh.get(), requested, "tick {}: servo {j}", k + 1);
            if requested {
                assert_eq!(servo.last_read_tick, k + 1);
            } else {
                assert!(servo.last_read_tick <= k, "servo {j} was refreshed unasked");
            }
        }
    }

    // No command: simulated time stands still.
    let truth_before = truths.latest().unwrap().expect("truth published");
    assert_eq!(truth_before.tick, 30);
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        states.latest().unwrap().is_none(),
        "the sim advanced without a command"
    );
    // A stale command (an older tick) does not advance it either.
    send(JointCommand::new(12, goals, &[0, 1]));
    std::thread::sleep(Duration::from_millis(200));
    assert!(
        states.latest().unwrap().is_none(),
        "a stale command advanced the sim"
    );

    // A late joiner gets the latest state at once.
    let late = ipc.input(&SERVO_STATE).unwrap();
    let state = wait_state(&late, 30, Duration::from_secs(2));
    assert_eq!(state.tick, 30);
    // Its states say lockstep, which is what makes the gait wait for its peers.
    assert_eq!(state.clock, ServoClock::Lockstep);

    // NaN goals are refused per servo: the previous goal is kept.
    let mut bad = goals;
    bad[4] = f32::NAN;
    bad[5] = goals[5] + 0.1;
    send(JointCommand::new(30, bad, &[4, 5]));
    let after = wait_state(&states, 31, Duration::from_secs(5));
    assert_eq!(after.servos[4].goal_units, state.servos[4].goal_units);
    assert_eq!(
        after.servos[5].goal_units,
        ax12::rad_to_units(f64::from(bad[5]))
    );

    sim.signal("INT");
    assert_eq!(
        sim.wait_exit(Duration::from_secs(10)),
        Some(0),
        "sim did not exit cleanly on SIGINT"
    );
}

#[test]
fn stand_check_prints_its_figures_as_one_json_line_last() {
    let ns = unique_namespace("stand");
    let mut sim = ChildGuard::spawn("hexapod-sim", &["--scenario", "flat", "--stand", "3"], &ns);
    assert_eq!(sim.wait_exit(Duration::from_secs(60)), Some(0));
    let mut out = String::new();
    std::io::Read::read_to_string(sim.child.stdout.as_mut().unwrap(), &mut out).unwrap();
    let last = out.lines().last().expect("some output");
    let report: serde_json::Value = serde_json::from_str(last).expect("last line is JSON");
    let number = |key: &str| {
        report[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} missing in {last}"))
    };
    let robot = RobotModel::default();
    // The weight of the default PhantomX, carried by its six feet.
    let weight_n = number("weight_n");
    assert!(
        (weight_n - robot.total_mass_kg() * 9.81).abs() < 0.01,
        "{last}"
    );
    assert!(
        (number("total_foot_force_n") / weight_n - 1.0).abs() < 0.05,
        "{last}"
    );
    // At the stance height (0.1 m), sagging a little on the servo springs.
    let sag_m = robot.stance.body_height_m - number("body_height_m");
    assert!((0.0..0.005).contains(&sag_m), "{last}");
    assert!(number("tilt_deg") < 0.5, "{last}");
    assert!(number("steps_per_s") > 0.0 && number("realtime_factor") > 0.0);
    let legs = report["legs"].as_array().unwrap();
    let names: Vec<&str> = legs.iter().map(|l| l["leg"].as_str().unwrap()).collect();
    assert_eq!(names, ["LF", "LM", "LR", "RF", "RM", "RR"]);
    for leg in legs {
        // The load shows as femur position error (paper: a few units).
        let error = leg["femur_error_units"].as_f64().unwrap();
        assert!((2.0..=9.0).contains(&error), "{leg}");
        // Each foot carries part of the weight, not an even sixth (about
        // 0.12 of it on a middle foot, 0.19 on the others: see
        // `services/sim/tests/mirror.rs`).
        let share = leg["foot_force_n"].as_f64().unwrap() / weight_n;
        assert!((0.1..0.25).contains(&share), "{leg}");
    }
}

#[test]
fn a_malformed_scenario_is_refused_with_its_key() {
    let dir = std::env::temp_dir().join(unique_namespace("bad"));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bad.toml");
    std::fs::write(&file, "name = \"x\"\ngoal_x_m = 1\ntime_limit_s = 5\nfriction = 0.8\n[[box]]\ncenter_m = [0, 0, 0]\nsize_m = [1, -2, 1]\n").unwrap();
    let out = std::process::Command::new(common::binary("hexapod-sim"))
        .args(["--scenario", file.to_str().unwrap(), "--stand", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("box[0].size_m[1]") && err.contains("-2"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Drives a lockstep sim started with `args` for ten ticks and checks that
/// each state's goals are those of the answer `lag_ticks` before the one
/// to the state just before it.
fn answers_apply_with_lag(tag: &str, args: &[&str], lag_ticks: u64) {
    let ns = unique_namespace(tag);
    let mut all = vec!["--scenario", "flat", "--clock", "lockstep"];
    all.extend_from_slice(args);
    let mut sim = ChildGuard::spawn("hexapod-sim", &all, &ns);
    let ipc = Ipc::open("test-driver", ServiceNames::new(&ns).unwrap()).unwrap();
    let states = ipc.input(&SERVO_STATE).unwrap();
    let commands = ipc.output(&JOINT_COMMAND).unwrap();
    let state = wait_state(&states, 0, Duration::from_secs(20));
    let stance = goals_of(&state);
    // Answer k turns the first coxa k units from its goal at start-up.
    let unit_rad = ax12::units_to_rad(513) - ax12::units_to_rad(512);
    let turned = |k: u64| {
        let mut goals = stance;
        goals[0] = (f64::from(stance[0]) + k as f64 * unit_rad) as f32;
        goals
    };
    let start_units = state.servos[0].goal_units;
    for k in 0..10u64 {
        commands
            .send(JointCommand::new(k, turned(k), &[0, 1]))
            .unwrap();
        let state = wait_state(&states, k + 1, Duration::from_secs(5));
        match k.checked_sub(lag_ticks) {
            // The first ticks under a delay hold the goals.
            None => {
                assert_eq!(state.command_tick, hexapod_ipc::messages::NEVER);
                assert_eq!(state.servos[0].goal_units, start_units);
            }
            Some(answered) => {
                assert_eq!(state.command_tick, answered, "{args:?}, tick {}", k + 1);
                assert_eq!(
                    state.servos[0].goal_units,
                    ax12::rad_to_units(f64::from(turned(answered)[0])),
                    "{args:?}, tick {}",
                    k + 1
                );
            }
        }
    }
    sim.signal("INT");
    assert_eq!(sim.wait_exit(Duration::from_secs(10)), Some(0));
}

#[test]
fn with_the_bus_pipeline_delay_each_answer_applies_a_tick_later() {
    // `--command-lag-ticks 1`: as a bus master at 16 ms does, tick k + 1
    // applies the answer to state k - 1; the first tick holds the goals.
    answers_apply_with_lag("lag", &["--command-lag-ticks", "1"], 1);
}

#[test]
fn by_default_the_delay_is_the_one_the_bus_would_have() {
    // At the default 16 ms latency two reads fill the tick: the bus's
    // delay. At 1 ms the 18 reads end in time: none. The direct and the
    // bus paths see the same lag.
    answers_apply_with_lag("lag-16ms", &[], 1);
    answers_apply_with_lag("lag-1ms", &["--latency-timer-ms", "1"], 0);
}

//! The paper's central claim on short versions of its three courses: the
//! adaptive gait (contact sensing and body levelling) crosses the 20 deg
//! incline, the stairs and the blocks, and the regular open-loop gait does
//! measurably worse. Lockstep trials judged from the simulator's ground
//! truth; the courses are the built-in ones (shared/data/scenarios, made by
//! scripts/gen-scenarios.py) cut short and moved closer to the start, so
//! that the robot still stands up on flat ground (its front feet stand at
//! x = 0.23 m) and the whole file takes about 90 s of wall time on 2 cores (160 s one
//! test at a time).
//!
//! Neither gait is tuned here: both run with their defaults. The numbers in
//! the comments are those measured when the tests were written.

mod common;

use serde_json::Value;

/// The 20 deg ramp of `incline.toml` from x = 0.3 m, rising 0.15 m to a
/// plateau at x = 0.712 m; the goal puts the body over the plateau.
const INCLINE: &str = "name = \"short-incline\"\ngoal_x_m = 0.9\ntime_limit_s = 110\n\
    [[box]]\ncenter_m = [0.5095, 0.0, 0.0656]\nsize_m = [0.4386, 1.2, 0.02]\nrpy_deg = [0.0, -20.0, 0.0]\n\
    [[box]]\ncenter_m = [1.1121, 0.0, 0.075]\nsize_m = [0.8, 1.2, 0.15]\n";

/// The first two 3 cm steps of `stairs.toml` (18 cm treads), from x = 0.3 m;
/// the goal puts the body over the second step.
const STAIRS: &str = "name = \"short-stairs\"\ngoal_x_m = 0.65\ntime_limit_s = 80\n\
    [[box]]\ncenter_m = [0.75, 0.0, 0.015]\nsize_m = [0.9, 1.2, 0.03]\n\
    [[box]]\ncenter_m = [0.84, 0.0, 0.03]\nsize_m = [0.72, 1.2, 0.06]\n";

/// The first five columns of `blocks.toml` (seed 11), in 0.5 cm: rows from
/// y = -0.45 m, columns from x = 0.3 m, 0.1 m squares, 0 to 4 cm high,
/// neighbours at most 2 cm apart.
const BLOCK_HEIGHTS_HALF_CM: [[u8; 5]; 9] = [
    [7, 7, 6, 5, 4],
    [6, 5, 3, 1, 4],
    [7, 8, 5, 5, 1],
    [3, 7, 5, 8, 4],
    [1, 4, 5, 7, 7],
    [0, 4, 2, 6, 3],
    [1, 0, 3, 5, 6],
    [2, 2, 0, 3, 4],
    [0, 0, 3, 7, 4],
];

/// The blocks course; the goal puts the body past their middle and the
/// rear legs on them.
fn blocks() -> String {
    let mut text = String::from("name = \"short-blocks\"\ngoal_x_m = 0.8\ntime_limit_s = 95\n");
    for (row, heights) in BLOCK_HEIGHTS_HALF_CM.iter().enumerate() {
        for (column, &h) in heights.iter().enumerate() {
            let height_m = f64::from(h) * 0.005;
            if h > 0 {
                text.push_str(&format!(
                    "[[box]]\ncenter_m = [{:.4}, {:.4}, {:.4}]\nsize_m = [0.1, 0.1, {height_m:.4}]\n",
                    0.3 + 0.1 * (column as f64 + 0.5),
                    -0.45 + 0.1 * (row as f64 + 0.5),
                    height_m / 2.0
                ));
            }
        }
    }
    text
}

/// What the ground truth shows over a trial, after the 2 s of stand-up
/// the judge leaves out too.
struct Truth {
    /// Share of the ticks in which fewer than five feet touch the terrain.
    below_five_feet: f64,
    /// Mean over the ticks of the largest femur torque, N m: how hard the
    /// legs work to hold the body.
    mean_peak_femur_torque_nm: f64,
}

/// A trial's report and what its ground-truth CSV shows.
fn trial(course: &str, gait: &str) -> (Value, Truth) {
    trial_with(course, gait, &[])
}

/// `trial` with more trial arguments (e.g. `--randomize SEED`).
fn trial_with(course: &str, gait: &str, extra: &[&str]) -> (Value, Truth) {
    let csv = std::env::temp_dir().join(format!("{}.csv", common::unique_namespace("truth")));
    let mut args = vec!["--truth-csv", csv.to_str().unwrap()];
    args.extend_from_slice(extra);
    let (report, _) = common::run_trial(course, gait, &args);
    let text = std::fs::read_to_string(&csv).expect("the truth CSV");
    std::fs::remove_file(&csv).unwrap();
    let truth = truth(&text);
    // The README's figures come from here (`-- --nocapture`).
    eprintln!(
        "{gait}: {report}; below five feet {:.3} of ticks, mean peak femur torque {:.3} N m",
        truth.below_five_feet, truth.mean_peak_femur_torque_nm
    );
    (report, truth)
}

fn truth(csv: &str) -> Truth {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let column = |name: &str| header.iter().position(|&c| c == name).unwrap();
    let time = column("time_s");
    let legs = ["LF", "LM", "LR", "RF", "RM", "RR"];
    let contacts: Vec<usize> = legs
        .iter()
        .map(|l| column(&format!("{l}_contact")))
        .collect();
    let torques: Vec<usize> = legs
        .iter()
        .map(|l| column(&format!("{l}_femur_torque_nm")))
        .collect();
    let (mut ticks, mut short, mut torque_sum) = (0u32, 0u32, 0.0);
    for line in lines {
        let fields: Vec<&str> = line.split(',').collect();
        if fields[time].parse::<f64>().unwrap() < 2.0 {
            continue;
        }
        ticks += 1;
        if contacts.iter().filter(|&&i| fields[i] == "1").count() < 5 {
            short += 1;
        }
        torque_sum += torques
            .iter()
            .map(|&i| fields[i].parse::<f64>().unwrap().abs())
            .fold(0.0, f64::max);
    }
    assert!(ticks > 0, "no ticks after the stand-up");
    Truth {
        below_five_feet: f64::from(short) / f64::from(ticks),
        mean_peak_femur_torque_nm: torque_sum / f64::from(ticks),
    }
}

fn f(report: &Value, key: &str) -> f64 {
    report[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} in {report}"))
}

/// The adaptive gait crossed safely: the goal line, no body on the
/// terrain. (Not "never fewer than five feet down", as this said until the
/// judge counted a foot as down only when the terrain pushes on it: before,
/// a foot within rapier's 2 cm of speculative contact counted, and the
/// adaptive gait's middle feet, unloaded after a shift, looked down. Its
/// support is compared with the regular gait's where both are run.)
fn assert_adaptive_crossed(report: &Value) {
    assert_eq!(report["success"], true, "{report}");
    assert_eq!(f(report, "body_contact_s"), 0.0, "{report}");
}

#[test]
fn incline_the_adaptive_gait_climbs_it_the_regular_gait_stalls_on_the_ramp() {
    // Measured (2863ead, the pipeline delay on): adaptive crosses 0.90 m
    // at 78 s of 110, five feet down always, peak femur torque 0.43 of
    // stall. Regular stalls at x = 0.63 m (the ramp's top is at 0.71 m)
    // until the time limit, with fewer than five feet down in 41 % of the
    // ticks (three at worst) and peak femur torque 0.72.
    let (adaptive, adaptive_truth) = trial(INCLINE, "adaptive");
    assert_adaptive_crossed(&adaptive);
    let (regular, regular_truth) = trial(INCLINE, "regular");
    assert_eq!(regular["success"], false, "{regular}");
    assert!(f(&regular, "distance_m") < 0.71, "{regular}");
    assert!(
        regular_truth.below_five_feet > adaptive_truth.below_five_feet,
        "{regular}: {} vs {}",
        regular_truth.below_five_feet,
        adaptive_truth.below_five_feet
    );
}

#[test]
fn stairs_the_adaptive_gait_climbs_them_the_regular_gait_stops_at_the_first_step() {
    // Measured (2863ead): adaptive crosses 0.65 m at 42 s of 80, five
    // feet down always. Regular stops at x = 0.24 m, its body short of the first
    // riser (x = 0.30 m), and stays there until the time limit.
    let (adaptive, _) = trial(STAIRS, "adaptive");
    assert_adaptive_crossed(&adaptive);
    let (regular, _) = trial(STAIRS, "regular");
    assert_eq!(regular["success"], false, "{regular}");
    assert!(f(&regular, "distance_m") < 0.3, "{regular}");
}

/// The worlds the blocks claim is judged over: the nominal one and three
/// randomised ones (`--randomize`: mass, centre of mass, friction, servo
/// compliance and backlash, calibration). On blocks a single world decides
/// too little: which foot meets which edge changes with a few millimetres.
const BLOCK_WORLDS: [Option<u64>; 4] = [None, Some(1), Some(2), Some(3)];

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0u32), |(s, n), v| (s + v, n + 1));
    sum / f64::from(n)
}

#[test]
fn blocks_both_gaits_cross_but_the_regular_gait_tilts_more_on_fewer_feet_under_more_load() {
    // The regular gait crosses these blocks too, honestly (as it crosses
    // the whole built-in course): blocks at most 4 cm high are within the
    // give of its stance. What is worse is measured, world by world and
    // on the mean over the worlds. Measured (2863ead, the bus's pipeline
    // delay on): adaptive five feet down always, tilt 4.5-5.7 deg (mean
    // 4.87), mean peak femur torque 0.365-0.421 N m (mean 0.393). Regular
    // below five feet in 1.3-7.1 % of the ticks (three or four at worst),
    // tilt 7.6-8.8 deg (mean 8.09), 0.440-0.554 N m (mean 0.496).
    let course = blocks();
    let run = |gait: &str| -> Vec<(Value, Truth)> {
        BLOCK_WORLDS
            .iter()
            .map(|seed| match seed {
                Some(seed) => trial_with(&course, gait, &["--randomize", &seed.to_string()]),
                None => trial(&course, gait),
            })
            .collect()
    };
    let adaptive = run("adaptive");
    let regular = run("regular");
    for ((a, a_truth), (r, r_truth)) in adaptive.iter().zip(&regular) {
        assert_adaptive_crossed(a);
        assert_eq!(r["success"], true, "{r}");
        // Fewer feet: the open-loop gait stands on fewer than five feet
        // in more of its ticks than the sensing gait, in every world.
        assert!(
            r_truth.below_five_feet > a_truth.below_five_feet,
            "{r}: {} vs {}",
            r_truth.below_five_feet,
            a_truth.below_five_feet
        );
    }
    let tilt = |runs: &[(Value, Truth)]| mean(runs.iter().map(|(r, _)| f(r, "max_tilt_deg")));
    let load =
        |runs: &[(Value, Truth)]| mean(runs.iter().map(|(_, t)| t.mean_peak_femur_torque_nm));
    let (adaptive_tilt, regular_tilt) = (tilt(&adaptive), tilt(&regular));
    eprintln!("mean max tilt: adaptive {adaptive_tilt:.2}, regular {regular_tilt:.2} deg");
    assert!(
        regular_tilt > adaptive_tilt + 2.0,
        "{regular_tilt} vs {adaptive_tilt} deg"
    );
    let (adaptive_load, regular_load) = (load(&adaptive), load(&regular));
    eprintln!("mean peak femur torque: adaptive {adaptive_load:.3}, regular {regular_load:.3} N m");
    assert!(
        regular_load > 1.2 * adaptive_load,
        "{regular_load} vs {adaptive_load} N m"
    );
}

//! `hexapod-contact`: the contact detector process. Reads the servo state and
//! the gait's phases, publishes a contact state every tick and the
//! calibration (with history, so processes that start later get it).

mod detector;

use clap::Parser;
use detector::{Detector, DetectorConfig};
use hexapod_shared::ipc::{self, Ipc, Woken};
use hexapod_shared::messages::{ContactCalibration, ContactState, GaitState, ServoState};
use hexapod_shared::robot::RobotModel;
use hexapod_shared::services::ServiceNames;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Emulates a foot contact sensor from the femur servo's position error.
#[derive(Debug, Parser)]
#[command(name = "hexapod-contact", version)]
struct Args {
    /// Robot file whose keys override the PhantomX defaults.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Contact when the femur error exceeds this times e_thr (paper: 1.0).
    #[arg(long, default_value_t = DetectorConfig::default().threshold_factor)]
    threshold_factor: f64,
}

fn main() -> ExitCode {
    match run(&Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("hexapod-contact: error: {message}");
            ExitCode::from(2)
        }
    }
}

fn run(args: &Args) -> Result<(), String> {
    if !(args.threshold_factor.is_finite() && args.threshold_factor > 0.0) {
        return Err(format!(
            "--threshold-factor must be > 0, got {}",
            args.threshold_factor
        ));
    }
    let robot = match &args.robot {
        Some(path) => RobotModel::load(path).map_err(|e| e.to_string())?,
        None => RobotModel::default(),
    };
    let shutdown = ipc::shutdown_flag().map_err(|e| e.to_string())?;
    let ipc = Ipc::open("contact", ServiceNames::from_env()?).map_err(|e| e.to_string())?;
    let n = &ipc.names;
    let e = |e: ipc::IpcError| e.to_string();
    let states = ipc.subscriber::<ServoState>(&n.servo_state()).map_err(e)?;
    let state_event = ipc
        .listener(&ServiceNames::event_of(&n.servo_state()))
        .map_err(e)?;
    let gaits = ipc.subscriber::<GaitState>(&n.gait_state()).map_err(e)?;
    let contacts = ipc
        .publisher::<ContactState>(&n.contact_state())
        .map_err(e)?;
    let contact_event = ipc
        .notifier(&ServiceNames::event_of(&n.contact_state()))
        .map_err(e)?;
    let calibrations = ipc
        .publisher::<ContactCalibration>(&n.contact_calibration())
        .map_err(e)?;
    let config = DetectorConfig {
        threshold_factor: args.threshold_factor,
        ..DetectorConfig::default()
    };
    let mut detector = Detector::new(robot, config, None);
    let mut gait: Option<GaitState> = None;
    let mut last_tick = None;
    eprintln!("hexapod-contact: ready, namespace {}", n.namespace());
    while !shutdown.load(Ordering::Relaxed) {
        if ipc::wait_event(&state_event, Duration::from_millis(100)).map_err(e)?
            == Woken::Interrupted
        {
            break;
        }
        if let Some(g) = ipc::latest(&gaits).map_err(e)? {
            gait = Some(g);
        }
        let Some(state) = ipc::latest(&states).map_err(e)? else {
            continue;
        };
        if last_tick == Some(state.tick) {
            continue;
        }
        last_tick = Some(state.tick);
        let (contact, calibration) = detector.update(&state, gait.as_ref());
        if let Some(c) = calibration {
            ipc::publish(&calibrations, c).map_err(e)?;
            eprintln!(
                "hexapod-contact: calibrated at tick {}: e_thr = {:.2} units (per leg {:?})",
                c.tick, c.mean_error_units, c.default_error_units
            );
        }
        ipc::publish(&contacts, contact).map_err(e)?;
        contact_event.notify().map_err(|err| format!("{err:?}"))?;
    }
    eprintln!("hexapod-contact: stopped");
    Ok(())
}

//! `hexapod-gait`: the gait planner process. On every servo state it sends
//! the 18 goals and the next read list, its gait state, and levelling
//! requests after each landing.

mod peer_wait;
mod planner;
mod walk_inbox;

use clap::Parser;
use hexapod_ipc::messages::{BodyTarget, ContactCalibration, GaitKind, GaitMode, JointCommand};
use hexapod_ipc::node::Ipc;
use hexapod_ipc::service::{BoxError, TickLoop, main_of};
use hexapod_ipc::topics::{
    BODY_TARGET, CONTACT_CALIBRATION, CONTACT_STATE, GAIT_STATE, JOINT_COMMAND, LEVEL_REQUEST,
    Process, SERVO_STATE, ServiceNames, WALK_COMMAND, WALK_STATUS,
};
use hexapod_ipc::wire::WireEnum;
use hexapod_model::robot::RobotModel;
use peer_wait::{LOCKSTEP_PEER_WAIT, PeerChange, PeerWait};
use planner::{GaitConfig, Planner, PlannerEvent};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;
use walk_inbox::{Received, WalkInbox};

/// Plans the gait: the pentapod LF-RR-LM-RF-LR-RM, the ripple or the tripod.
#[derive(Debug, Parser)]
#[command(name = "hexapod-gait", version)]
struct Args {
    /// adaptive (the paper's pentapod: contact sensing and levelling),
    /// regular (its open-loop baseline), ripple (two legs at a time),
    /// tripod (three), auto (chooses from the reads and the ground) or
    /// regular-tripod (the open-loop tripod baseline).
    #[arg(long, default_value = "adaptive")]
    gait: GaitKind,
    /// Robot file whose keys override the PhantomX defaults.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Forward travel of each foot per cycle, metres.
    #[arg(long)]
    stride_m: Option<f64>,
    /// Hold the commanded heading from leg odometry (turn the body back
    /// against the yaw the stance feet show).
    #[arg(long)]
    heading_hold: bool,
    /// Turn added per metre walked, deg, counter-clockwise positive: the
    /// robot file's `trim.yaw_deg_per_m`, overridden (a robot that pulls
    /// to the right wants a positive trim).
    #[arg(long, allow_hyphen_values = true)]
    yaw_trim_deg_per_m: Option<f64>,
}

/// Longest wait for the contact detector's answer to a state.
const CONTACT_WAIT: Duration = Duration::from_millis(20);
/// Longest wait for the leveller's answer to a request.
const LEVEL_WAIT: Duration = Duration::from_millis(50);

/// Takes every walk command that has arrived into the inbox (one that
/// makes no sense is logged and ignored); how many it took.
fn receive_walk_commands(
    commands: &hexapod_ipc::node::Input<hexapod_ipc::messages::WalkCommand>,
    inbox: &mut WalkInbox,
    now_tick: u64,
) -> Result<usize, BoxError> {
    let mut accepted = 0;
    while let Some(command) = commands.next()? {
        match command.checked() {
            Ok(c) => match inbox.receive(c, now_tick) {
                Received::Held => accepted += 1,
                Received::Displaced(dropped) => {
                    accepted += 1;
                    eprintln!(
                        "hexapod-gait: walk command {} dropped: too many held for later ticks",
                        dropped.seq
                    );
                }
                Received::TooFarAhead => eprintln!(
                    "hexapod-gait: walk command {} ignored: stamped for tick {}, more than {} ticks after tick {now_tick} (another count of ticks)",
                    c.seq,
                    c.at_tick,
                    walk_inbox::MAX_AHEAD_TICKS
                ),
            },
            Err(e) => eprintln!("hexapod-gait: ignored: {e}"),
        }
    }
    Ok(accepted)
}

/// Logs a peer going silent in lockstep, or answering again.
fn log_peer(name: &str, change: Option<PeerChange>, tick: u64) {
    match change {
        Some(PeerChange::Silent) => eprintln!(
            "hexapod-gait: no answer from the {name} in {} s at tick {tick}: waiting for it as in real time until it answers",
            LOCKSTEP_PEER_WAIT.as_secs_f64()
        ),
        Some(PeerChange::AnswersAgain) => {
            eprintln!("hexapod-gait: the {name} answers again at tick {tick}")
        }
        None => {}
    }
}

fn main() -> ExitCode {
    main_of("hexapod-gait", || run(&Args::parse()))
}

/// Landings and stance readings only when debugging (`HEXAPOD_DEBUG`), the
/// first five refused foot targets, everything else always.
fn worth_logging(event: &PlannerEvent, debug: bool) -> bool {
    match event {
        PlannerEvent::Landed { .. } | PlannerEvent::StanceFelt { .. } => debug,
        PlannerEvent::Unreachable { count, .. } => *count <= 5,
        _ => true,
    }
}

fn run(args: &Args) -> Result<(), BoxError> {
    let mut robot = RobotModel::load_given(args.robot.as_deref())?;
    if let Some(trim) = args.yaw_trim_deg_per_m {
        hexapod_model::robot::Trim::validate_yaw(trim)
            .map_err(|e| format!("--yaw-trim-deg-per-m: {}", e.problem))?;
        robot.trim.yaw_deg_per_m = trim;
    }
    let mut config = GaitConfig::new(args.gait);
    if let Some(stride) = args.stride_m {
        if !(stride.is_finite() && (0.0..=0.15).contains(&stride)) {
            return Err(format!("--stride-m must be within 0..0.15 m, got {stride}").into());
        }
        config.stride_m = stride;
    }
    let ipc = Ipc::open("gait", ServiceNames::from_env()?)?;
    let states = ipc.input(&SERVO_STATE)?;
    let contacts = ipc.input(&CONTACT_STATE)?;
    let calibrations = ipc.input(&CONTACT_CALIBRATION)?;
    let targets = ipc.input(&BODY_TARGET)?;
    let commands = ipc.output(&JOINT_COMMAND)?;
    let gait_states = ipc.output(&GAIT_STATE)?;
    let requests = ipc.output(&LEVEL_REQUEST)?;
    let walk_commands = ipc.input(&WALK_COMMAND)?;
    let walk_status = ipc.output(&WALK_STATUS)?;

    let new_planner = |robot: RobotModel| {
        let mut p = Planner::new(robot, config);
        p.odometry.heading_hold = args.heading_hold;
        p
    };
    let mut planner = new_planner(robot);
    let mut contact_wait = PeerWait::new(CONTACT_WAIT);
    let mut level_wait = PeerWait::new(LEVEL_WAIT);
    // In real time an operator's late command is simply late.
    let mut operator_wait = PeerWait::new(Duration::ZERO);
    let mut walk_inbox = WalkInbox::default();
    let mut last_walk_mode = None;
    let mut calibration: Option<ContactCalibration> = None;
    let mut target: Option<BodyTarget> = None;
    let debug = std::env::var_os("HEXAPOD_DEBUG").is_some();
    eprintln!(
        "hexapod-gait: {} gait, stride {} m, yaw trim {} deg/m, namespace {}",
        config.kind,
        config.stride_m,
        planner.robot().trim.yaw_deg_per_m,
        ipc.names.namespace()
    );
    TickLoop::new(&ipc, Process::Gait)?.run(&states, |arrival| {
        let state = arrival.sample;
        // The servo side's clock decides how long the peers are waited for.
        let clock = state.clock.get().ok();
        if let Some(last) = arrival.restarted_after {
            // The servo side restarted (a new simulator or bus master): its
            // robot is not where this planner left it. Start over from it.
            eprintln!(
                "hexapod-gait: the servo side restarted (tick {} after {last}); starting over",
                state.tick
            );
            planner = new_planner(planner.robot().clone());
            calibration = None;
            walk_inbox.restart();
        }
        let contact = if planner::senses(config.kind) {
            let contact = contacts.wait_for(contact_wait.deadline(clock), |c| c.tick == state.tick)?;
            log_peer(
                "contact detector",
                contact_wait.answered(contact.is_some(), clock),
                state.tick,
            );
            contact
        } else {
            None
        };
        if let Some(c) = calibrations.latest()? {
            if calibration.is_none() {
                eprintln!(
                    "hexapod-gait: calibration received: e_thr = {:.2} units",
                    c.mean_error_units
                );
            }
            calibration = Some(c);
        }
        if let Some(t) = targets.latest()? {
            target = Some(t);
        }
        // Walk commands: those stamped for this tick or earlier, after
        // waiting (lockstep only) for one the operator promised for it.
        let mut received = receive_walk_commands(&walk_commands, &mut walk_inbox, state.tick)?;
        if walk_inbox.awaits(state.tick) {
            let deadline = operator_wait.deadline(clock);
            while walk_inbox.awaits(state.tick) {
                let now = std::time::Instant::now();
                if now >= deadline {
                    break;
                }
                // A stray signal cuts the wait short: wait on to the
                // deadline (at most a second; a stop is seen at the tick's end).
                walk_commands.wait(deadline - now)?;
                received += receive_walk_commands(&walk_commands, &mut walk_inbox, state.tick)?;
            }
            if walk_inbox.awaits(state.tick) {
                log_peer("operator", operator_wait.answered(false, clock), state.tick);
                // Not waited for again until it promises anew.
                walk_inbox.forget_promise();
            }
        }
        if received > 0 {
            // An operator that went silent is waited for again once it sends.
            log_peer("operator", operator_wait.answered(true, clock), state.tick);
        }
        for c in walk_inbox.due(state.tick) {
            // Logged when the mode changes (an operator may send a new
            // velocity every half second).
            if last_walk_mode != Some(c.mode.raw()) {
                eprintln!(
                    "hexapod-gait: walk command {}: {} vx {:.3} m/s, vy {:.3} m/s, yaw rate {:.3} rad/s",
                    c.seq,
                    c.mode.get().map_or("?", |m| m.label()),
                    c.vx_m_s,
                    c.vy_m_s,
                    c.yaw_rate_rad_s
                );
                last_walk_mode = Some(c.mode.raw());
            }
            planner.steering.receive(c);
        }
        let mut out = planner.tick(
            &state,
            contact.as_ref(),
            calibration.as_ref(),
            target.as_ref(),
        );
        if let Some(request) = out.level_request {
            requests.send(request)?;
            // Give the leveller a moment: an answer within the tick starts
            // the body shift at once (paced gaits), else it is there next tick.
            let answer = targets.wait_for(level_wait.deadline(clock), |t| {
                t.request_id == request.request_id
            })?;
            log_peer(
                "leveller",
                level_wait.answered(answer.is_some(), clock),
                state.tick,
            );
            if let Some(a) = &answer
                && let Some(now) = planner.level_answered(state.tick, contact.as_ref(), a)
            {
                let mut events = std::mem::take(&mut out.events);
                events.extend(now.events.iter().cloned());
                out = planner::Output { events, ..now };
            }
            target = answer.or(target);
        }
        for event in out.events.iter().filter(|ev| worth_logging(ev, debug)) {
            eprintln!("hexapod-gait: {event}");
        }
        gait_states.send(out.gait_state)?;
        let mode = out.gait_state.mode().unwrap_or(GaitMode::Walking);
        walk_status.send(planner.walk_status(state.tick, mode))?;
        let mut command = JointCommand::new(state.tick, out.goals_rad, &out.reads);
        command.relax_mask = out.relax_mask;
        command.torque_limit_units = out.torque_limit_units;
        commands.send(command)?;
        Ok(())
    })?;
    eprintln!(
        "hexapod-gait: stopped after {} leg cycles ({} unreachable foot targets refused, {} body shifts cut short, {} ticks a lowering leg held for want of a contact state, {} held on a suspect contact, {} feet seen slipping; {} standing feet pressed until loaded, {} presses given up, {} middle feet pressed before the one across lifted, {} moves evening the standing feet's loads; heading estimated {:.2} deg, held to {:.2} deg)",
        planner.steps(),
        planner.unreachable,
        planner.clipped_shifts,
        planner.blind_ticks,
        planner.suspect_holds,
        planner.odometry.slips,
        planner.stance_presses().0,
        planner.stance_presses().1,
        planner.pre_presses(),
        planner.load_evening_moves(),
        planner.odometry.estimated_heading_rad.to_degrees(),
        planner.odometry.target_heading_rad.to_degrees()
    );
    Ok(())
}

//! `hexapod-teleop`: drive the hexapod from a terminal. Arrows walk
//! forward, back and sideways, `a`/`d` turn, space stops, `s` sits, `u`
//! stands, `q` or Esc quits; the commanded and achieved velocities of the
//! gait's walk status are shown. Without a terminal on stdin (or with
//! `--script`) it reads script lines instead (see `drive::parse_line`) and
//! prints the gait's walk status as JSON lines: that is how tests drive it.
//! With `--gamepad /dev/input/jsN` a gamepad drives it (see `gamepad`).

mod drive;
mod gamepad;

use clap::Parser;
use crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use crossterm::{cursor, execute, terminal};
use drive::{Action, Drive, Line, Steps};
use hexapod_ipc::messages::{GaitMode, WalkStatus};
use hexapod_ipc::node::{Input, Ipc, Output};
use hexapod_ipc::service::{BoxError, main_of};
use hexapod_ipc::topics::{ServiceNames, WALK_COMMAND, WALK_STATUS};
use hexapod_ipc::wire::WireEnum;
use std::io::{BufRead, IsTerminal, Write};
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(Debug, Parser)]
#[command(name = "hexapod-teleop", version)]
struct Args {
    /// Read script lines from stdin even on a terminal.
    #[arg(long)]
    script: bool,
    /// Speed change per arrow key, m/s.
    #[arg(long, default_value_t = Steps::default().speed_m_s)]
    speed_step_m_s: f64,
    /// Turn rate change per `a`/`d`, rad/s.
    #[arg(long, default_value_t = Steps::default().yaw_rate_rad_s)]
    turn_step_rad_s: f64,
    /// Longest wait of a script's `until` or `ticks`, seconds of wall time.
    #[arg(long, default_value_t = 300.0)]
    timeout_s: f64,
    /// Drive from a gamepad: its Linux joystick device (e.g. /dev/input/js0).
    #[arg(long, value_name = "DEVICE")]
    gamepad: Option<std::path::PathBuf>,
    /// Gamepad axes for forward, left and turn (joydev numbers).
    #[arg(long, value_delimiter = ',', default_value = "1,0,3")]
    pad_axes: Vec<u8>,
    /// Gamepad buttons for stop, sit and stand (joydev numbers).
    #[arg(long, value_delimiter = ',', default_value = "1,2,0")]
    pad_buttons: Vec<u8>,
    /// Speed at full stick deflection, m/s.
    #[arg(long, default_value_t = gamepad::PadLimits::default().speed_m_s)]
    pad_speed_m_s: f64,
    /// Turn rate at full stick deflection, rad/s.
    #[arg(long, default_value_t = gamepad::PadLimits::default().yaw_rate_rad_s)]
    pad_yaw_rate_rad_s: f64,
}

/// The command is sent again this often, so a restarted gait gets it.
const RESEND: Duration = Duration::from_millis(500);

fn main() -> ExitCode {
    main_of("hexapod-teleop", || run(&Args::parse()))
}

fn run(args: &Args) -> Result<(), BoxError> {
    for (name, value) in [
        ("--speed-step-m-s", args.speed_step_m_s),
        ("--turn-step-rad-s", args.turn_step_rad_s),
        ("--timeout-s", args.timeout_s),
        ("--pad-speed-m-s", args.pad_speed_m_s),
        ("--pad-yaw-rate-rad-s", args.pad_yaw_rate_rad_s),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(format!("{name} must be a finite number > 0, got {value}").into());
        }
    }
    let ipc = Ipc::open("teleop", ServiceNames::from_env()?)?;
    let ports = Ports {
        commands: ipc.output(&WALK_COMMAND)?,
        status: ipc.input(&WALK_STATUS)?,
    };
    let drive = Drive::new(Steps {
        speed_m_s: args.speed_step_m_s,
        yaw_rate_rad_s: args.turn_step_rad_s,
    });
    if let Some(device) = &args.gamepad {
        let pad = gamepad::Gamepad::new(
            gamepad::PadLayout::from_lists(&args.pad_axes, &args.pad_buttons)?,
            gamepad::PadLimits {
                speed_m_s: args.pad_speed_m_s,
                yaw_rate_rad_s: args.pad_yaw_rate_rad_s,
                ..gamepad::PadLimits::default()
            },
        );
        drive_by_gamepad(&ports, drive, pad, device)
    } else if args.script || !std::io::stdin().is_terminal() {
        script(&ports, drive, Duration::from_secs_f64(args.timeout_s))
    } else {
        interactive(&ports, drive)
    }
}

struct Ports {
    commands: Output<hexapod_ipc::messages::WalkCommand>,
    status: Input<WalkStatus>,
}

impl Ports {
    fn send(&self, drive: &Drive) -> Result<(), BoxError> {
        self.commands.send(drive.command()?)?;
        Ok(())
    }

    /// Sends the command again once `RESEND` has passed since `sent`, so a
    /// restarted gait gets it (nothing before the first command).
    fn resend_if_due(&self, drive: &Drive, sent: &mut Instant) -> Result<(), BoxError> {
        if sent.elapsed() > RESEND && drive.seq > 0 {
            self.send(drive)?;
            *sent = Instant::now();
        }
        Ok(())
    }
}

fn status_json(status: &WalkStatus) -> String {
    serde_json::to_string(status).expect("a walk status serialises")
}

/// Script lines from stdin; the walk status as JSON on stdout after each
/// wait.
fn script(ports: &Ports, mut drive: Drive, timeout: Duration) -> Result<(), BoxError> {
    let mut latest: Option<WalkStatus> = None;
    let mut out = std::io::stdout().lock();
    for (number, line) in std::io::stdin().lock().lines().enumerate() {
        let line = line?;
        let parsed = drive::parse_line(&line).map_err(|e| format!("line {}: {e}", number + 1))?;
        match parsed {
            Line::Nothing => {}
            Line::Do(action) => {
                if !drive.apply(action) {
                    break;
                }
                ports.send(&drive)?;
                writeln!(out, "sent {}", serde_json::to_string(&drive.command()?)?)?;
            }
            Line::Until(label) => {
                let mode = GaitMode::from_label(&label).ok_or_else(|| {
                    format!(
                        "line {}: unknown gait mode {label:?}: expected {}",
                        number + 1,
                        GaitMode::labels()
                    )
                })?;
                let status = wait(ports, &drive, &mut latest, timeout, |s| {
                    // The mode reached under this script's last command.
                    s.mode() == Ok(mode) && (drive.seq == 0 || s.command_seq == drive.seq)
                })
                .map_err(|e| format!("line {}: until {label}: {e}", number + 1))?;
                writeln!(out, "status {}", status_json(&status))?;
            }
            Line::Ticks(n) => {
                let from = latest.map_or(0, |s| s.tick);
                let status = wait(ports, &drive, &mut latest, timeout, |s| s.tick >= from + n)
                    .map_err(|e| format!("line {}: ticks {n}: {e}", number + 1))?;
                writeln!(out, "status {}", status_json(&status))?;
            }
        }
        out.flush()?;
    }
    Ok(())
}

/// Waits for a walk status that satisfies `done`, sending the command again
/// every half second.
fn wait(
    ports: &Ports,
    drive: &Drive,
    latest: &mut Option<WalkStatus>,
    timeout: Duration,
    done: impl Fn(&WalkStatus) -> bool,
) -> Result<WalkStatus, BoxError> {
    let deadline = Instant::now() + timeout;
    let mut sent = Instant::now();
    loop {
        while let Some(s) = ports.status.next()? {
            *latest = Some(s);
            if done(&s) {
                return Ok(s);
            }
        }
        if Instant::now() > deadline {
            let seen = latest.map_or("no walk status yet".to_string(), |s| status_json(&s));
            return Err(format!("not reached within {timeout:?}; last: {seen}").into());
        }
        ports.resend_if_due(drive, &mut sent)?;
        ports.status.wait(Duration::from_millis(100))?;
    }
}

/// Reads the gamepad's events on a thread of its own (a read blocks until
/// the pad changes) and hands them over.
fn pad_events(
    device: &std::path::Path,
) -> Result<std::sync::mpsc::Receiver<Result<gamepad::PadEvent, String>>, BoxError> {
    use std::io::Read;
    let mut file = std::fs::File::open(device).map_err(|e| {
        format!(
            "cannot open gamepad {}: {e} (a Linux joystick device, e.g. /dev/input/js0; is the pad plugged in, and may this user read it?)",
            device.display()
        )
    })?;
    let (tx, rx) = std::sync::mpsc::channel();
    let name = device.display().to_string();
    std::thread::spawn(move || {
        let mut bytes = [0u8; gamepad::EVENT_BYTES];
        loop {
            let event = match file.read_exact(&mut bytes) {
                Ok(()) => gamepad::parse_event(&bytes).map_err(|e| format!("gamepad {name}: {e}")),
                Err(e) => Err(format!("gamepad {name}: disconnected ({e})")),
            };
            let end = event.is_err();
            if tx.send(event).is_err() || end {
                return;
            }
        }
    });
    Ok(rx)
}

/// Sticks and buttons to walk commands: a button acts at once; the sticks
/// are looked at after each event (or 100 ms without one) and sent when
/// they ask for something new. The
/// robot is stopped when the pad goes away or on Ctrl-C / SIGTERM. Prints
/// `sent {command}` for each command, as the script mode does.
fn drive_by_gamepad(
    ports: &Ports,
    mut drive: Drive,
    mut pad: gamepad::Gamepad,
    device: &std::path::Path,
) -> Result<(), BoxError> {
    use std::sync::atomic::Ordering;
    use std::sync::mpsc::RecvTimeoutError;
    let events = pad_events(device)?;
    let shutdown = hexapod_ipc::node::shutdown_flag()?;
    println!(
        "hexapod-teleop: gamepad {}: left stick walks, right stick turns, buttons stop / sit / stand (namespace {})",
        device.display(),
        ServiceNames::from_env()?.namespace()
    );
    let mut out = std::io::stdout();
    let mut act = |drive: &mut Drive, action: Action| -> Result<(), BoxError> {
        drive.apply(action);
        ports.send(drive)?;
        writeln!(out, "sent {}", serde_json::to_string(&drive.command()?)?)?;
        out.flush()?;
        Ok(())
    };
    let mut sticks = pad.stick_action();
    let mut sent = Instant::now();
    let ended = loop {
        if shutdown.load(Ordering::Relaxed) {
            break Ok(());
        }
        match events.recv_timeout(Duration::from_millis(100)) {
            Ok(Ok(event)) => {
                if let Some(action) = pad.event(&event) {
                    act(&mut drive, action)?;
                    sent = Instant::now();
                }
            }
            Ok(Err(e)) => break Err(e),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break Err("gamepad reader ended".into()),
        }
        let now = pad.stick_action();
        if now != sticks {
            sticks = now;
            // A stick let go stops the walk; it does not undo a sit.
            if now != Action::Stop || drive.mode == hexapod_ipc::messages::WalkMode::Walk {
                act(&mut drive, now)?;
                sent = Instant::now();
            }
        }
        ports.resend_if_due(&drive, &mut sent)?;
    };
    if drive.mode == hexapod_ipc::messages::WalkMode::Walk {
        act(&mut drive, Action::Stop)?;
    }
    ended.map_err(Into::into)
}

/// Leaves raw mode however the loop ends.
struct RawMode;

impl Drop for RawMode {
    fn drop(&mut self) {
        let _ = terminal::disable_raw_mode();
        println!();
    }
}

fn action_of(key: KeyEvent) -> Option<Action> {
    if key.kind == KeyEventKind::Release {
        return None;
    }
    Some(match key.code {
        KeyCode::Char('c') if key.modifiers.contains(KeyModifiers::CONTROL) => Action::Quit,
        KeyCode::Up => Action::Faster,
        KeyCode::Down => Action::Slower,
        KeyCode::Left => Action::Left,
        KeyCode::Right => Action::Right,
        KeyCode::Char('a') => Action::TurnLeft,
        KeyCode::Char('d') => Action::TurnRight,
        KeyCode::Char(' ') => Action::Stop,
        KeyCode::Char('s') => Action::Sit,
        KeyCode::Char('u') => Action::Stand,
        KeyCode::Char('q') | KeyCode::Esc => Action::Quit,
        _ => return None,
    })
}

fn interactive(ports: &Ports, mut drive: Drive) -> Result<(), BoxError> {
    println!(
        "hexapod-teleop: arrows walk, a/d turn, space stops, s sits, u stands, q quits (namespace {})",
        ServiceNames::from_env()?.namespace()
    );
    terminal::enable_raw_mode()?;
    let _raw = RawMode;
    let mut latest: Option<WalkStatus> = None;
    let mut sent = Instant::now();
    loop {
        if event::poll(Duration::from_millis(100))?
            && let Event::Key(key) = event::read()?
            && let Some(action) = action_of(key)
        {
            if !drive.apply(action) {
                return Ok(());
            }
            ports.send(&drive)?;
            sent = Instant::now();
        }
        ports.resend_if_due(&drive, &mut sent)?;
        if let Some(s) = ports.status.latest()? {
            latest = Some(s);
        }
        draw(&drive, latest.as_ref())?;
    }
}

fn draw(drive: &Drive, status: Option<&WalkStatus>) -> Result<(), BoxError> {
    let asked = format!(
        "asked {} vx {:+.3} vy {:+.3} m/s yaw {:+.3} rad/s",
        drive.mode.label(),
        drive.vx_m_s,
        drive.vy_m_s,
        drive.yaw_rate_rad_s
    );
    let gait = match status {
        Some(s) => format!(
            "| gait {}: in force vx {:+.3} vy {:+.3} yaw {:+.3} | achieved vx {:+.3} vy {:+.3} yaw {:+.3} | heading {:+.1} deg",
            s.mode().map_or("?", |m| m.label()),
            s.commanded_vx_m_s,
            s.commanded_vy_m_s,
            s.commanded_yaw_rate_rad_s,
            s.achieved_vx_m_s,
            s.achieved_vy_m_s,
            s.achieved_yaw_rate_rad_s,
            s.estimated_heading_rad.to_degrees()
        ),
        None => "| no gait walk status yet".to_string(),
    };
    let mut out = std::io::stdout();
    execute!(
        out,
        cursor::MoveToColumn(0),
        terminal::Clear(terminal::ClearType::CurrentLine)
    )?;
    write!(out, "{asked} {gait}")?;
    out.flush()?;
    Ok(())
}

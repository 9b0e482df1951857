//! `hexapod-teleop`: drive the hexapod from a terminal. Arrows walk
//! forward, back and sideways, `a`/`d` turn, space stops, `s` sits, `u`
//! stands, `q` or Esc quits; the commanded and achieved velocities of the
//! gait's walk status are shown. Without a terminal on stdin (or with
//! `--script`) it reads script lines instead (see `drive::parse_line`) and
//! prints the gait's walk status as JSON lines: that is how tests drive it.

mod drive;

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
    if args.script || !std::io::stdin().is_terminal() {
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
        if sent.elapsed() > RESEND && drive.seq > 0 {
            ports.send(drive)?;
            sent = Instant::now();
        }
        ports.status.wait(Duration::from_millis(100))?;
    }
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
        if sent.elapsed() > RESEND && drive.seq > 0 {
            ports.send(&drive)?;
            sent = Instant::now();
        }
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

//! What the operator asks for, as keys or script lines turn it into walk
//! commands: no IPC, no terminal, so it can be tested alone.

use hexapod_ipc::messages::{WalkCommand, WalkCommandError, WalkMode};

/// Velocity change per key press.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steps {
    pub speed_m_s: f64,
    pub yaw_rate_rad_s: f64,
}

impl Default for Steps {
    /// A fifth of the default pentapod's pace (about 1.2 cm/s) per press,
    /// and 0.02 rad/s (a 90 deg turn in about a minute and a quarter).
    fn default() -> Self {
        Self {
            speed_m_s: 0.0025,
            yaw_rate_rad_s: 0.02,
        }
    }
}

/// One thing the operator does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    Faster,
    Slower,
    Left,
    Right,
    TurnLeft,
    TurnRight,
    Stop,
    Sit,
    Stand,
    /// A velocity given outright (scripts).
    Walk {
        vx: f64,
        vy: f64,
        yaw_rate: f64,
    },
    Quit,
}

/// A script line: an action, a wait, or nothing (blank or `#` comment).
#[derive(Debug, Clone, PartialEq)]
pub enum Line {
    Do(Action),
    /// Wait until the gait reports this mode (its label: walking,
    /// standing, sitting, ...).
    Until(String),
    /// Wait for this many ticks of walk status.
    Ticks(u64),
    Nothing,
}

/// The command being sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    pub steps: Steps,
    pub vx_m_s: f64,
    pub vy_m_s: f64,
    pub yaw_rate_rad_s: f64,
    pub mode: WalkMode,
    pub seq: u64,
}

impl Drive {
    pub fn new(steps: Steps) -> Self {
        Self {
            steps,
            vx_m_s: 0.0,
            vy_m_s: 0.0,
            yaw_rate_rad_s: 0.0,
            mode: WalkMode::Stop,
            seq: 0,
        }
    }

    /// Applies an action; false for `Quit`.
    pub fn apply(&mut self, action: Action) -> bool {
        let s = self.steps;
        let walk = |d: &mut Drive| d.mode = WalkMode::Walk;
        match action {
            Action::Faster => {
                self.vx_m_s += s.speed_m_s;
                walk(self)
            }
            Action::Slower => {
                self.vx_m_s -= s.speed_m_s;
                walk(self)
            }
            Action::Left => {
                self.vy_m_s += s.speed_m_s;
                walk(self)
            }
            Action::Right => {
                self.vy_m_s -= s.speed_m_s;
                walk(self)
            }
            Action::TurnLeft => {
                self.yaw_rate_rad_s += s.yaw_rate_rad_s;
                walk(self)
            }
            Action::TurnRight => {
                self.yaw_rate_rad_s -= s.yaw_rate_rad_s;
                walk(self)
            }
            Action::Walk { vx, vy, yaw_rate } => {
                self.vx_m_s = vx;
                self.vy_m_s = vy;
                self.yaw_rate_rad_s = yaw_rate;
                walk(self)
            }
            Action::Stop | Action::Sit | Action::Stand => {
                self.vx_m_s = 0.0;
                self.vy_m_s = 0.0;
                self.yaw_rate_rad_s = 0.0;
                self.mode = match action {
                    Action::Sit => WalkMode::Sit,
                    Action::Stand => WalkMode::Stand,
                    _ => WalkMode::Stop,
                };
            }
            Action::Quit => return false,
        }
        self.seq += 1;
        true
    }

    /// The walk command for the current state.
    pub fn command(&self) -> Result<WalkCommand, WalkCommandError> {
        match self.mode {
            WalkMode::Walk => WalkCommand::walk(
                self.seq,
                self.vx_m_s as f32,
                self.vy_m_s as f32,
                self.yaw_rate_rad_s as f32,
            ),
            mode => Ok(WalkCommand::mode_only(self.seq, mode)),
        }
    }
}

/// A script line: `forward`, `back`, `left`, `right`, `turn-left`,
/// `turn-right`, `stop`, `sit`, `stand`, `walk VX VY YAW_RATE`,
/// `until MODE`, `ticks N`, `quit`.
pub fn parse_line(line: &str) -> Result<Line, String> {
    let line = line.split('#').next().unwrap_or("").trim();
    let mut words = line.split_whitespace();
    let Some(word) = words.next() else {
        return Ok(Line::Nothing);
    };
    let rest: Vec<&str> = words.collect();
    let no_args = |action: Action| {
        if rest.is_empty() {
            Ok(Line::Do(action))
        } else {
            Err(format!(
                "{word:?} takes no arguments, got {:?}",
                rest.join(" ")
            ))
        }
    };
    let number = |text: &str, what: &str| -> Result<f64, String> {
        text.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{word}: {what} must be a finite number, got {text:?}"))
    };
    match word {
        "forward" => no_args(Action::Faster),
        "back" => no_args(Action::Slower),
        "left" => no_args(Action::Left),
        "right" => no_args(Action::Right),
        "turn-left" => no_args(Action::TurnLeft),
        "turn-right" => no_args(Action::TurnRight),
        "stop" => no_args(Action::Stop),
        "sit" => no_args(Action::Sit),
        "stand" => no_args(Action::Stand),
        "quit" => no_args(Action::Quit),
        "walk" => match rest.as_slice() {
            [vx, vy, w] => Ok(Line::Do(Action::Walk {
                vx: number(vx, "vx (m/s)")?,
                vy: number(vy, "vy (m/s)")?,
                yaw_rate: number(w, "the yaw rate (rad/s)")?,
            })),
            _ => Err(format!(
                "walk takes VX VY YAW_RATE (m/s, m/s, rad/s), got {:?}",
                rest.join(" ")
            )),
        },
        "until" => match rest.as_slice() {
            [mode] => Ok(Line::Until(mode.to_string())),
            _ => Err("until takes one gait mode (walking, standing, sitting)".into()),
        },
        "ticks" => match rest.as_slice() {
            [n] => n
                .parse::<u64>()
                .map(Line::Ticks)
                .map_err(|_| format!("ticks takes a whole number, got {n:?}")),
            _ => Err("ticks takes a whole number of ticks".into()),
        },
        other => Err(format!(
            "unknown command {other:?} (forward, back, left, right, turn-left, turn-right, stop, sit, stand, walk VX VY W, until MODE, ticks N, quit)"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_add_up_and_stop_zeroes_everything() {
        let mut d = Drive::new(Steps::default());
        assert!(d.apply(Action::Faster));
        assert!(d.apply(Action::Faster));
        assert!(d.apply(Action::Left));
        assert!(d.apply(Action::TurnRight));
        assert!((d.vx_m_s - 0.005).abs() < 1e-12);
        assert!((d.vy_m_s - 0.0025).abs() < 1e-12);
        assert!((d.yaw_rate_rad_s + 0.02).abs() < 1e-12);
        let c = d.command().unwrap();
        assert_eq!((c.seq, c.mode()), (4, Ok(WalkMode::Walk)));
        d.apply(Action::Sit);
        let c = d.command().unwrap();
        assert_eq!(c.mode(), Ok(WalkMode::Sit));
        assert_eq!((c.vx_m_s, c.vy_m_s, c.yaw_rate_rad_s), (0.0, 0.0, 0.0));
        assert!(!d.apply(Action::Quit));
    }

    #[test]
    fn script_lines_parse_and_bad_ones_say_why() {
        assert_eq!(parse_line("  # a comment"), Ok(Line::Nothing));
        assert_eq!(parse_line("sit"), Ok(Line::Do(Action::Sit)));
        assert_eq!(
            parse_line("walk 0.01 -0.002 0.05 # slowly"),
            Ok(Line::Do(Action::Walk {
                vx: 0.01,
                vy: -0.002,
                yaw_rate: 0.05
            }))
        );
        assert_eq!(
            parse_line("until sitting"),
            Ok(Line::Until("sitting".into()))
        );
        assert_eq!(parse_line("ticks 90"), Ok(Line::Ticks(90)));
        let e = parse_line("walk 0.01 NaN 0").unwrap_err();
        assert!(e.contains("vy (m/s) must be a finite number"), "{e}");
        assert!(parse_line("walk 1").unwrap_err().contains("VX VY YAW_RATE"));
        assert!(
            parse_line("jump")
                .unwrap_err()
                .contains("unknown command \"jump\"")
        );
        assert!(
            parse_line("sit now")
                .unwrap_err()
                .contains("takes no arguments")
        );
    }
}

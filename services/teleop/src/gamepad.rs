//! A gamepad as the Linux joystick interface (`/dev/input/jsN`, the kernel's
//! joydev driver) delivers it: 8-byte events, the sticks turned into walk
//! velocities and three buttons into stop, sit and stand. No IPC and no
//! device here, so it can be tested alone.
//!
//! Why joydev and not gilrs: gilrs's Linux backend links libudev, a system
//! library (and its pkg-config file) a fresh machine with only the Rust
//! toolchain lacks, so the workspace would no longer build there. joydev is
//! part of every Linux kernel and needs nothing but the device file.

use crate::drive::Action;

/// One event as `struct js_event` of `linux/joystick.h` holds it: time in
/// ms (u32), value (i16), type (u8), number (u8), in the machine's byte
/// order (little-endian on the x86 and ARM boards a PhantomX is driven from).
pub const EVENT_BYTES: usize = 8;

/// `JS_EVENT_BUTTON`, `JS_EVENT_AXIS` and `JS_EVENT_INIT` of `linux/joystick.h`.
const JS_EVENT_BUTTON: u8 = 0x01;
const JS_EVENT_AXIS: u8 = 0x02;
const JS_EVENT_INIT: u8 = 0x80;

/// Full deflection of an axis.
const AXIS_FULL_SCALE: f64 = 32767.0;

/// The most axes and buttons a pad may report (joydev numbers them from 0).
const MAX_CONTROLS: usize = 32;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    Button,
    Axis,
}

/// A decoded joydev event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PadEvent {
    pub time_ms: u32,
    pub value: i16,
    pub control: Control,
    pub number: u8,
    /// The driver's report of the state at open, not a change.
    pub init: bool,
}

/// Decodes one event; an unknown type is an error (not a joydev device,
/// or the stream is out of step).
pub fn parse_event(bytes: &[u8; EVENT_BYTES]) -> Result<PadEvent, String> {
    let kind = bytes[6];
    let control = match kind & !JS_EVENT_INIT {
        JS_EVENT_BUTTON => Control::Button,
        JS_EVENT_AXIS => Control::Axis,
        other => {
            return Err(format!(
                "not a joystick event: type 0x{other:02x} (expected 0x01 button or 0x02 axis)"
            ));
        }
    };
    Ok(PadEvent {
        time_ms: u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]),
        value: i16::from_le_bytes([bytes[4], bytes[5]]),
        control,
        number: bytes[7],
        init: kind & JS_EVENT_INIT != 0,
    })
}

/// Which axis and button does what. The default is the layout the xpad
/// and hid-sony drivers give Xbox and PlayStation pads: left stick axes 0
/// (x) and 1 (y), right stick x axis 3; buttons 0 (A / cross) stand,
/// 1 (B / circle) stop, 2 (X / triangle) sit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PadLayout {
    /// Stick pushed away from the operator (negative values): forward.
    pub forward_axis: u8,
    /// Pushed left (negative values): to the left.
    pub left_axis: u8,
    /// Pushed left (negative values): turn left (counter-clockwise).
    pub turn_axis: u8,
    pub stop_button: u8,
    pub sit_button: u8,
    pub stand_button: u8,
}

impl Default for PadLayout {
    fn default() -> Self {
        Self {
            forward_axis: 1,
            left_axis: 0,
            turn_axis: 3,
            stop_button: 1,
            sit_button: 2,
            stand_button: 0,
        }
    }
}

impl PadLayout {
    /// From `FORWARD,LEFT,TURN` axes and `STOP,SIT,STAND` buttons.
    pub fn from_lists(axes: &[u8], buttons: &[u8]) -> Result<Self, String> {
        let (&[forward_axis, left_axis, turn_axis], &[stop_button, sit_button, stand_button]) =
            (axes, buttons)
        else {
            return Err(format!(
                "a pad layout takes three axes (forward, left, turn) and three buttons (stop, sit, stand), got {axes:?} and {buttons:?}"
            ));
        };
        let layout = Self {
            forward_axis,
            left_axis,
            turn_axis,
            stop_button,
            sit_button,
            stand_button,
        };
        if let Some(n) = axes
            .iter()
            .chain(buttons)
            .find(|&&n| usize::from(n) >= MAX_CONTROLS)
        {
            return Err(format!(
                "pad control {n} out of range: joydev numbers at most {MAX_CONTROLS} axes and buttons from 0"
            ));
        }
        Ok(layout)
    }
}

/// Full stick deflection's velocity, and the centre ignored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PadLimits {
    pub speed_m_s: f64,
    pub yaw_rate_rad_s: f64,
    /// Fraction of full deflection read as centred: sticks rest a few
    /// percent off centre, and a robot should stand still when let go.
    pub dead_zone: f64,
}

impl Default for PadLimits {
    /// 2 cm/s, about the adaptive pentapod's pace on flat ground, and
    /// 0.1 rad/s (a 90 deg turn in 16 s).
    fn default() -> Self {
        Self {
            speed_m_s: 0.02,
            yaw_rate_rad_s: 0.1,
            dead_zone: 0.15,
        }
    }
}

/// The pad's state, from its events.
#[derive(Debug, Clone)]
pub struct Gamepad {
    layout: PadLayout,
    limits: PadLimits,
    axes: [i16; MAX_CONTROLS],
}

impl Gamepad {
    pub fn new(layout: PadLayout, limits: PadLimits) -> Self {
        Self {
            layout,
            limits,
            axes: [0; MAX_CONTROLS],
        }
    }

    /// Takes an event: a button pressed (not at open) is an action at
    /// once; a stick moved changes `stick_action`.
    pub fn event(&mut self, event: &PadEvent) -> Option<Action> {
        let n = usize::from(event.number);
        match event.control {
            Control::Axis => {
                if let Some(axis) = self.axes.get_mut(n) {
                    *axis = event.value;
                }
                None
            }
            Control::Button if event.value == 0 || event.init => None,
            Control::Button => {
                let l = self.layout;
                match event.number {
                    b if b == l.stop_button => Some(Action::Stop),
                    b if b == l.sit_button => Some(Action::Sit),
                    b if b == l.stand_button => Some(Action::Stand),
                    _ => None,
                }
            }
        }
    }

    /// One axis as a fraction of full deflection, its sign turned so that
    /// pushed away or left is positive, the dead zone taken out.
    fn deflection(&self, axis: u8) -> f64 {
        let raw = -f64::from(self.axes[usize::from(axis)]) / AXIS_FULL_SCALE;
        let dz = self.limits.dead_zone;
        let magnitude = ((raw.abs() - dz) / (1.0 - dz)).clamp(0.0, 1.0);
        magnitude.copysign(raw)
    }

    /// What the sticks ask for: a walk at their velocity, or a stop with
    /// every stick in its dead zone.
    pub fn stick_action(&self) -> Action {
        let l = self.layout;
        let (forward, left, turn) = (
            self.deflection(l.forward_axis),
            self.deflection(l.left_axis),
            self.deflection(l.turn_axis),
        );
        if forward == 0.0 && left == 0.0 && turn == 0.0 {
            return Action::Stop;
        }
        Action::Walk {
            vx: forward * self.limits.speed_m_s,
            vy: left * self.limits.speed_m_s,
            yaw_rate: turn * self.limits.yaw_rate_rad_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Encodes an event as the driver writes it (for tests and replays).
    fn encode_event(event: &PadEvent) -> [u8; EVENT_BYTES] {
        let mut bytes = [0u8; EVENT_BYTES];
        bytes[..4].copy_from_slice(&event.time_ms.to_le_bytes());
        bytes[4..6].copy_from_slice(&event.value.to_le_bytes());
        bytes[6] = match event.control {
            Control::Button => JS_EVENT_BUTTON,
            Control::Axis => JS_EVENT_AXIS,
        } | if event.init { JS_EVENT_INIT } else { 0 };
        bytes[7] = event.number;
        bytes
    }

    #[test]
    fn events_decode_as_linux_joystick_h_lays_them_out() {
        // Axis 1 at -16384 at 1000 ms: time 0x000003e8, value 0xc000,
        // type 0x02, number 1.
        let bytes = [0xe8, 0x03, 0x00, 0x00, 0x00, 0xc0, 0x02, 0x01];
        let event = parse_event(&bytes).unwrap();
        assert_eq!(
            event,
            PadEvent {
                time_ms: 1000,
                value: -16384,
                control: Control::Axis,
                number: 1,
                init: false
            }
        );
        assert_eq!(encode_event(&event), bytes);
        // Button 2 pressed, as reported at open (0x80 | 0x01).
        let init = parse_event(&[0, 0, 0, 0, 1, 0, 0x81, 2]).unwrap();
        assert!(init.init && init.control == Control::Button && init.value == 1);
        assert!(parse_event(&[0, 0, 0, 0, 0, 0, 0x04, 0]).is_err());
    }

    fn axis(number: u8, value: i16) -> PadEvent {
        PadEvent {
            time_ms: 0,
            value,
            control: Control::Axis,
            number,
            init: false,
        }
    }

    fn button(number: u8, value: i16, init: bool) -> PadEvent {
        PadEvent {
            time_ms: 0,
            value,
            control: Control::Button,
            number,
            init,
        }
    }

    fn walks(pad: &Gamepad, vx: f64, vy: f64, yaw_rate: f64) {
        let Action::Walk {
            vx: x,
            vy: y,
            yaw_rate: w,
        } = pad.stick_action()
        else {
            panic!("{:?}", pad.stick_action())
        };
        assert!(
            (x - vx).abs() < 1e-12 && (y - vy).abs() < 1e-12 && (w - yaw_rate).abs() < 1e-12,
            "{x} {y} {w}"
        );
    }

    #[test]
    fn sticks_give_velocities_past_the_dead_zone() {
        let mut pad = Gamepad::new(PadLayout::default(), PadLimits::default());
        assert_eq!(pad.stick_action(), Action::Stop);
        // Left stick fully away: 2 cm/s forward.
        pad.event(&axis(1, -32767));
        walks(&pad, 0.02, 0.0, 0.0);
        // Right stick half right: deflection (0.5 - 0.15) / 0.85 = 0.4118
        // of 0.1 rad/s clockwise.
        pad.event(&axis(3, 16384));
        let Action::Walk { yaw_rate, .. } = pad.stick_action() else {
            panic!("a walk")
        };
        let expected = -(16384.0 / 32767.0 - 0.15) / 0.85 * 0.1;
        assert!((yaw_rate - expected).abs() < 1e-12, "{yaw_rate}");
        // Let go, all but a rest 10 % off centre: a stop.
        pad.event(&axis(1, 3276));
        pad.event(&axis(3, -3276));
        assert_eq!(pad.stick_action(), Action::Stop);
        // Left stick left: walks left (positive y).
        pad.event(&axis(0, -32767));
        walks(&pad, 0.0, 0.02, 0.0);
    }

    #[test]
    fn buttons_act_when_pressed_not_when_released_or_reported_at_open() {
        let mut pad = Gamepad::new(PadLayout::default(), PadLimits::default());
        assert_eq!(pad.event(&button(2, 1, true)), None);
        assert_eq!(pad.event(&button(2, 1, false)), Some(Action::Sit));
        assert_eq!(pad.event(&button(2, 0, false)), None);
        assert_eq!(pad.event(&button(0, 1, false)), Some(Action::Stand));
        assert_eq!(pad.event(&button(1, 1, false)), Some(Action::Stop));
        assert_eq!(pad.event(&button(7, 1, false)), None);
    }

    #[test]
    fn a_layout_needs_three_axes_and_three_buttons_in_range() {
        assert_eq!(
            PadLayout::from_lists(&[1, 0, 3], &[1, 2, 0]).unwrap(),
            PadLayout::default()
        );
        assert!(PadLayout::from_lists(&[1, 0], &[1, 2, 0]).is_err());
        assert!(PadLayout::from_lists(&[1, 0, 40], &[1, 2, 0]).is_err());
    }
}

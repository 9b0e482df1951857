//! The live terminal view.

use crate::Inputs;
use crate::foxglove_channels::FoxgloveChannels;
use hexapod_ipc::messages::{
    BodyTarget, ContactCalibration, ContactState, GaitState, NEVER, ServiceStats, ServoReading,
    ServoState, SimTruth,
};
use hexapod_ipc::node::Input;
use hexapod_ipc::topics::Process;
use hexapod_model::ax12::ServoParams;
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, joint_index};
use nalgebra::{Quaternion, UnitQuaternion};
use std::collections::VecDeque;
use std::fmt::Write;
use std::time::{Duration, Instant};

/// Seen within this long: alive.
const ALIVE: Duration = Duration::from_secs(1);

pub struct Screen {
    namespace: String,
    /// The robot file's supply and temperature limits (warn, stop).
    limits: ServoParams,
    servo: Option<(Instant, ServoState)>,
    truth: Option<(Instant, SimTruth)>,
    contact: Option<(Instant, ContactState)>,
    calibration: Option<ContactCalibration>,
    gait: Option<(Instant, GaitState)>,
    target: Option<BodyTarget>,
    stats: Vec<(&'static str, Option<(Instant, ServiceStats)>)>,
    /// Arrival times of servo states over the last second (tick rate).
    ticks: VecDeque<Instant>,
}

fn drain<T: Copy + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static>(
    input: &Input<T>,
) -> Result<Vec<T>, String> {
    let mut out = Vec::new();
    while let Some(sample) = input.next().map_err(|e| e.to_string())? {
        out.push(sample);
    }
    Ok(out)
}

/// Lowest voltage (V) and highest temperature (C) of the servos ever read.
pub fn health_of(servos: &[ServoReading]) -> Option<(f64, u8)> {
    let read: Vec<&ServoReading> = servos
        .iter()
        .filter(|r| r.last_read_tick != NEVER)
        .collect();
    let volts = read.iter().map(|r| r.voltage_v()).reduce(f64::min)?;
    let temperature_c = read.iter().map(|r| r.temperature_c).max()?;
    Some((volts, temperature_c))
}

impl Screen {
    pub fn new(namespace: &str, limits: ServoParams) -> Screen {
        Screen {
            namespace: namespace.to_string(),
            limits,
            servo: None,
            truth: None,
            contact: None,
            calibration: None,
            gait: None,
            target: None,
            stats: Process::ALL.iter().map(|p| (p.name(), None)).collect(),
            ticks: VecDeque::new(),
        }
    }

    /// Takes whatever arrived, passing every sample on to the Foxglove
    /// channels (live server and recording) in order of arrival per topic.
    /// Truth, contact and gait go first, so that a servo tick's frames and
    /// contacts use the newest of them.
    pub fn take(
        &mut self,
        inputs: &Inputs,
        mut out: Option<&mut FoxgloveChannels>,
    ) -> Result<(), String> {
        let now = Instant::now();
        for t in drain(&inputs.truth)? {
            if let Some(o) = out.as_deref_mut() {
                o.truth(&t);
            }
            self.truth = Some((now, t));
        }
        for c in drain(&inputs.contact)? {
            if let Some(o) = out.as_deref_mut() {
                o.contact(&c);
            }
            self.contact = Some((now, c));
        }
        for c in drain(&inputs.calibration)? {
            if let Some(o) = out.as_deref_mut() {
                o.calibration(&c);
            }
            self.calibration = Some(c);
        }
        for g in drain(&inputs.gait)? {
            if let Some(o) = out.as_deref_mut() {
                o.gait(&g);
            }
            self.gait = Some((now, g));
        }
        for r in drain(&inputs.level_request)? {
            if let Some(o) = out.as_deref_mut() {
                o.level_request(&r);
            }
        }
        for t in drain(&inputs.body_target)? {
            if let Some(o) = out.as_deref_mut() {
                o.body_target(&t);
            }
            self.target = Some(t);
        }
        for c in drain(&inputs.command)? {
            if let Some(o) = out.as_deref_mut() {
                o.command(&c);
            }
        }
        for s in drain(&inputs.servo)? {
            if let Some(o) = out.as_deref_mut() {
                o.servo_state(&s);
            }
            self.ticks.push_back(now);
            self.servo = Some((now, s));
        }
        while self
            .ticks
            .front()
            .is_some_and(|t| now.duration_since(*t) > Duration::from_secs(1))
        {
            self.ticks.pop_front();
        }
        for (index, ((_, input), (_, slot))) in
            inputs.stats.iter().zip(self.stats.iter_mut()).enumerate()
        {
            for s in drain(input)? {
                if let Some(o) = out.as_deref_mut() {
                    o.stats(index, &s);
                }
                *slot = Some((now, s));
            }
        }
        Ok(())
    }

    /// All 18 servos' lowest voltage and highest temperature as last read,
    /// against the robot file's warning and stop levels.
    fn health_line(&self, state: &ServoState) -> String {
        let Some((volts, temperature_c)) = health_of(&state.servos) else {
            return "health: no servo read yet".to_string();
        };
        let l = &self.limits;
        let verdict = if volts < l.min_voltage_v || temperature_c >= l.max_temperature_c {
            "STOP: the gait rests the body"
        } else if volts < l.warn_voltage_v {
            "LOW SUPPLY: charge the battery"
        } else {
            "ok"
        };
        format!(
            "health: supply min {volts:.1} V (warn < {:.1}, stop < {:.1}), temperature max {temperature_c} C (stop >= {}): {verdict}",
            l.warn_voltage_v, l.min_voltage_v, l.max_temperature_c
        )
    }

    pub fn render(&self) -> String {
        let now = Instant::now();
        let alive = |at: Option<Instant>| at.is_some_and(|t| now.duration_since(t) < ALIVE);
        let mut out = String::from("\x1b[H\x1b[2J");
        let _ = writeln!(
            out,
            "hexapod-monitor  namespace {}   {} ticks/s",
            self.namespace,
            self.ticks.len()
        );
        let _ = writeln!(
            out,
            "\nservice   alive  tick       cycle us  max us   late ticks"
        );
        for (name, stats) in &self.stats {
            match stats {
                Some((at, s)) => {
                    let _ = writeln!(
                        out,
                        "{name:<9} {:<6} {:<10} {:<9} {:<8} {}",
                        if alive(Some(*at)) { "yes" } else { "NO" },
                        s.tick,
                        s.last_cycle_us,
                        s.max_cycle_us,
                        s.late_ticks
                    );
                }
                None => {
                    let _ = writeln!(out, "{name:<9} -");
                }
            }
        }
        if let Some((_, g)) = &self.gait {
            let _ = writeln!(
                out,
                "\ngait: {:?}, {} leg cycles, gait {:?}",
                g.mode, g.steps, g.gait
            );
        }
        let threshold = self.contact.map(|(_, c)| c.threshold_units);
        let _ = writeln!(
            out,
            "e_thr {}",
            self.calibration
                .map_or("not calibrated".to_string(), |c| format!(
                    "{:.2} units",
                    c.mean_error_units
                ))
        );
        if let Some((_, s)) = &self.servo {
            let _ = writeln!(out, "{}", self.health_line(s));
        }
        let _ = writeln!(
            out,
            "\nleg  phase      femur err (age)  threshold  contact  elevation  min V  max C"
        );
        for leg in LegId::ALL {
            let phase = self.gait.map_or("-".to_string(), |(_, g)| {
                format!("{:?}", g.phases[leg.index()])
            });
            // The error as last read, and how many ticks ago: with two
            // reads a tick most femurs are stale most of the time.
            let error = self.servo.map_or("-".to_string(), |(_, s)| {
                let femur = s.servos[joint_index(leg, JointKind::Femur)];
                match femur.age_ticks(s.tick) {
                    Some(age) => format!("{:>4} ({age:>3}t)", femur.error_units()),
                    None => "never read".to_string(),
                }
            });
            let contact = self.contact.map_or("-", |(_, c)| {
                let l = c.legs[leg.index()];
                match (l.watching.get(), l.in_contact.get()) {
                    (true, true) => "CONTACT",
                    (true, false) => "feeling",
                    _ => "",
                }
            });
            let elevation = self
                .gait
                .map_or(0.0, |(_, g)| g.leg_elevation_m[leg.index()]);
            let health = self.servo.map_or("-".to_string(), |(_, s)| {
                let leg_servos = &s.servos[leg.index() * 3..leg.index() * 3 + 3];
                match health_of(leg_servos) {
                    Some((volts, temperature_c)) => format!("{volts:>5.1}  {temperature_c:>5}"),
                    None => "never read".to_string(),
                }
            });
            let _ = writeln!(
                out,
                "{leg:<4} {phase:<10} {error:<16} {:<10} {contact:<8} {:+.3} m   {health}",
                threshold.map_or("-".to_string(), |t| format!("{t:.2}")),
                elevation
            );
        }
        if let Some(t) = &self.target {
            let [a, b, _] = t.plane_abc;
            let _ = writeln!(
                out,
                "\nmeasured: foothold plane slope {:+.1} deg along x, {:+.1} deg along y (body levelled to it)",
                f64::from(a).atan().to_degrees(),
                f64::from(b).atan().to_degrees()
            );
        }
        if let Some((at, t)) = &self.truth {
            let [x, y, z, w] = t.body_orientation_xyzw;
            let (roll, pitch, yaw) =
                UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).euler_angles();
            let _ = writeln!(
                out,
                "true (sim{}): body at ({:.3}, {:.3}, {:.3}) m, roll {:+.1} pitch {:+.1} yaw {:+.1} deg, feet down {}, body contact {}",
                if alive(Some(*at)) { "" } else { ", stale" },
                t.body_position_m[0],
                t.body_position_m[1],
                t.body_position_m[2],
                roll.to_degrees(),
                pitch.to_degrees(),
                yaw.to_degrees(),
                t.foot_contact.iter().filter(|c| c.get()).count(),
                t.body_contact.get()
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_ipc::messages::{ServoClock, ServoSource};
    use hexapod_model::legs::NUM_JOINTS;

    fn state(voltage_dv: u8, temperature_c: u8) -> ServoState {
        let reading = ServoReading::read_at(3, 512, 512, 0, 120, 30);
        let mut servos = [reading; NUM_JOINTS];
        servos[7].voltage_dv = voltage_dv;
        servos[11].temperature_c = temperature_c;
        // Never read: its zeros count for nothing.
        servos[0].last_read_tick = NEVER;
        servos[0].voltage_dv = 0;
        ServoState {
            tick: 3,
            time_s: 0.1,
            command_tick: 2,
            source: ServoSource::BusMaster.into(),
            clock: ServoClock::RealTime.into(),
            reads_this_tick: 2,
            servos,
        }
    }

    #[test]
    fn the_health_line_shows_the_lowest_voltage_and_highest_temperature_against_the_limits() {
        let screen = Screen::new("t", ServoParams::default());
        let line = screen.health_line(&state(118, 41));
        assert!(line.contains("supply min 11.8 V"), "{line}");
        assert!(line.contains("temperature max 41 C"), "{line}");
        assert!(line.ends_with(": ok"), "{line}");
        assert!(
            screen
                .health_line(&state(95, 41))
                .ends_with("charge the battery")
        );
        assert!(screen.health_line(&state(55, 41)).contains("STOP"));
        assert!(screen.health_line(&state(120, 70)).contains("STOP"));
        assert_eq!(
            health_of(&state(120, 30).servos[..3]),
            Some((12.0, 30)),
            "LF's servos"
        );
    }
}

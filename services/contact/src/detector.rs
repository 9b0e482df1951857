//! The tactile sensor emulated from servo feedback (paper section IV-A).
//!
//! Calibration (eq. 1): while the gait says it is calibrating, every leg is
//! in stance and the goals in force are those of the default stance (within
//! [`STANCE_TOLERANCE_UNITS`]), every fresh femur reading adds to its leg's
//! mean error; e_thr is the mean of the six. A gait asking for calibration
//! in any other posture is refused (and told in an event), so e_thr is
//! always the default stance's. Detection: while a leg is in its down phase,
//! contact is declared when its femur error exceeds `factor * e_thr`.
//!
//! The paper's Fig. 5 effect: the error also moves while the leg is lowered
//! in free air. Changing from the forward swing to lowering jerks it (7 units
//! at the first reading in our simulator, more than e_thr), and a leg moving
//! down lags its goal by a steady amount that depends on the speed, the leg's
//! inertia and gravity (a spring-damper model predicts b/k of the goal's
//! speed; the simulated leg lags less, gravity helping it down). So the
//! detector ignores the first readings of each down phase and then learns the
//! free-air error of this descent from its own readings: a lag proportional to
//! the goal's step per tick plus an offset (`expected_free_error`). Contact is
//! declared when the error exceeds that expectation by more than the
//! threshold. With the real bus the present position is read right after a
//! goal step and the free-air lag reaches 8 to 18 units, growing and
//! shrinking with the step as the leg's geometry changes; a fixed baseline
//! (the lowest error seen) fired early there. A hard ceiling on the raw
//! error, the compliance slope (full torque), stops a leg whatever the model.
//!
//! A descent the detector joined late (it was restarted while the leg was
//! going down) has no free-air readings of its own to learn from, and its
//! foot may already stand: learning the lag of a loaded femur as "free air"
//! once made a leg push the body 3 cm up. Such a descent is judged against
//! a fixed prior instead (`JOINED_LATE_LAG_PER_STEP`).
//!
//! The detector is pure: it prints nothing and reads no environment; what
//! `main` may log comes back as [`DetectorEvent`]s.

use hexapod_ipc::messages::{
    ContactCalibration, ContactState, GaitMode, GaitState, LegContact, LegPhase, NEVER, ServoState,
};
use hexapod_model::ax12;
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_JOINTS, NUM_LEGS, joint_index};
use hexapod_model::robot::RobotModel;
use std::fmt;

/// Largest difference between a goal in force and the default stance's
/// that still counts as the default stance: a unit of rounding either way.
pub const STANCE_TOLERANCE_UNITS: u16 = 2;

/// The free-air lag a descent joined late is judged against, per unit of
/// the goal's step per tick. Learned lags are 0.98 in the direct sim (read
/// 0.7 ms after the goal write) and up to about 1.1 through the bus (8-18
/// units at 16-unit steps); a foot already standing shows 2.5 (15-17 units
/// at 6-7-unit steps, measured after a detector restart). 1.5 keeps both
/// sides of that gap by a margin of the threshold or more.
const JOINED_LATE_LAG_PER_STEP: f64 = 1.5;

/// The most a free femur trails the goal it had, beyond the part of this
/// tick's step it cannot have travelled yet, in multiples of the threshold
/// (e_thr, a standing leg's load): a femur trailing by more carries more
/// than two standing legs' share, so it is touching. A descent that meets
/// the ground within its first readings learned that load as its free-air
/// lag and went on to the 32-unit ceiling, full stall (blocks, world 13:
/// RF on a block top from its third reading, 25 units at a 15-unit step,
/// stopped at 35; landing torque 0.59 of stall). Through the bus free
/// femurs trailed by at most 6.1 units (5622 readings, the first of a
/// descent included), the PhantomX's e_thr is 2.4-2.8.
const FREE_LAG_CAP_THRESHOLDS: f64 = 2.0;

/// The free lag a descent's readings are judged by before its first free
/// one, beyond the untravelled step, in thresholds.
const FIRST_FREE_LAG_THRESHOLDS: f64 = 1.0;

/// How far a free femur's error scatters above its lag, per unit of the
/// goal's step per tick. Measured through the bus at 16 ms (18 trials on
/// flat ground, 1115 free-air readings at fast steps of 12-16 units; the
/// first 6 trials' 366 gave the same): the error minus the step has median
/// -2 units and 95th percentile +2, so 4 units,
/// about a quarter of the step, separate a typical reading from the top of
/// the spread, and one reading in 80 descents went 3 units over the step and
/// fired in the air (2.7-3.5 cm above the ground: the leg then stood on
/// nothing and the body tipped 4 deg onto four legs). At the small steps
/// near the ground (6-8 units) the margin is 1.5-2 units, under e_thr
/// (about 2.4), so it changes nothing there, where a contact's first
/// reading shows only 3-6 units over the step; at fast steps a contact's
/// error grows by the whole step each tick, so a margin of 4 units costs
/// at most a part of a tick.
const SPEED_NOISE_PER_STEP: f64 = 0.25;

/// Under a goal that has stood still since the last reading, a free femur
/// closes on it: the AX-12A's drive is a spring of 9.2 N m/rad against
/// about 0.24 N m s/rad of back-EMF damping, a time constant of about 26 ms,
/// so a tick later it trails by about 0.3 of what it did (through the bus
/// at 1 ms: 11 -> 5 units, and 26 -> 3). A blocked femur holds its
/// deflection, and a touching one settles on the deflection of its load.
/// A reading that closed to this fraction of the last one or less is still
/// on its way and confirms nothing.
const HELD_GOAL_CLOSING_RATIO: f64 = 0.6;

/// The smallest excess over the expected free-air error that counts as a
/// contact: the threshold, or the speed's scatter where that is larger.
fn contact_margin_units(threshold_units: f64, goal_step_units: f64, per_step: f64) -> f64 {
    threshold_units.max(per_step * goal_step_units.max(0.0))
}

/// What the detector reports for the log.
#[derive(Debug, Clone, PartialEq)]
pub enum DetectorEvent {
    /// The gait asks for calibration, but not in the default stance with
    /// every leg down: no calibration until it is (once per request).
    NotInStance {
        tick: u64,
        /// The joint furthest from its default stance goal, and by how much.
        joint: usize,
        off_units: u16,
    },
    /// A watched leg's reading against its free-air expectation: a detail
    /// for debugging.
    Reading {
        tick: u64,
        leg: LegId,
        goal_units: u16,
        present_units: u16,
        goal_step_units: f64,
        expected_units: f64,
        sampled_after_goal_us: u32,
        /// The tick of this descent's reading before, if any.
        read_before_tick: Option<u64>,
    },
}

impl fmt::Display for DetectorEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DetectorEvent::NotInStance {
                tick,
                joint,
                off_units,
            } => write!(
                f,
                "asked to calibrate at tick {tick} out of the default stance \
                 (joint {joint} {off_units} units off, or a leg not in stance): waiting for it"
            ),
            DetectorEvent::Reading {
                tick,
                leg,
                goal_units,
                present_units,
                goal_step_units,
                expected_units,
                sampled_after_goal_us,
                read_before_tick,
            } => {
                write!(
                    f,
                    "tick {tick} {leg}: goal {goal_units} present {present_units} \
                     step {goal_step_units} expected {expected_units:.2} \
                     sampled {sampled_after_goal_us} us"
                )?;
                match read_before_tick {
                    Some(before) => write!(f, ", read before at tick {before}"),
                    None => write!(f, ", first reading"),
                }
            }
        }
    }
}

/// One tick's result.
#[derive(Debug, Clone)]
pub struct DetectorOutput {
    pub contact: ContactState,
    /// The new calibration, when one completed in this tick.
    pub calibration: Option<ContactCalibration>,
    pub events: Vec<DetectorEvent>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorConfig {
    /// Contact when the error exceeds this times e_thr.
    pub threshold_factor: f64,
    /// Fresh femur readings per leg that make a calibration.
    pub calibration_samples: u32,
    /// Readings of a down phase ignored (the jerk of the phase change).
    pub ignored_readings: u32,
    /// Contact whatever the baseline once the raw error passes this fraction
    /// of the compliance slope, i.e. of full torque (servo safety).
    pub max_error_slope_fraction: f64,
    /// The threshold is at least this times the goal's step per tick: a
    /// femur moving in free air scatters about its lag in proportion to its
    /// speed (see [`SPEED_NOISE_PER_STEP`]).
    pub speed_noise_per_step: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            threshold_factor: 1.0,
            calibration_samples: 4,
            ignored_readings: 2,
            max_error_slope_fraction: 1.0,
            speed_noise_per_step: SPEED_NOISE_PER_STEP,
        }
    }
}

#[derive(Debug, Clone, Default)]
struct LegTrack {
    watching: bool,
    in_contact: bool,
    contact_tick: u64,
    readings: u32,
    error_units: f32,
    error_fresh: bool,
    foot_body_m: [f32; 3],
    /// Goal of the previous tick (for the goal's step per tick).
    previous_goal_units: Option<u16>,
    /// The goal in force at this down phase's last femur reading, the
    /// error read, and its state's tick.
    last_read: Option<(u16, f64, u64)>,
    /// This down phase had begun before the detector saw the walk.
    joined_late: bool,
    /// Free-air readings of this down phase after the ignored ones:
    /// (error, goal step since the previous tick), both in units.
    free_air: Vec<(f64, f64)>,
    /// Watching, not in contact, and the last reading was over a margin
    /// set by the speed's scatter: the next one confirms the contact or
    /// clears it.
    suspect: bool,
    /// The suspect reading's error, its state's tick, whether it was
    /// judged against the first-reading guess rather than learned lag, and
    /// whether it was read after unread ticks. Either needs a contact's
    /// signature to be confirmed.
    suspect_error: f64,
    suspect_tick: u64,
    suspect_on_guess: bool,
    suspect_after_gap: bool,
}

/// The error a leg moving in free air shows now, from this down phase's
/// earlier free-air readings: a lag proportional to the goal's step per tick
/// (coefficient: the median ratio of the readings with a step of at least one
/// unit) plus the lowest remaining offset, never below 0. Without moving
/// readings it is the lowest error seen, never below 0.
fn expected_free_error(free_air: &[(f64, f64)], goal_step_units: f64) -> f64 {
    let mut ratios: Vec<f64> = free_air
        .iter()
        .filter(|(_, step)| step.abs() >= 1.0)
        .map(|(e, step)| e / step)
        .collect();
    ratios.sort_by(f64::total_cmp);
    let lag_per_step = ratios.get(ratios.len() / 2).copied().unwrap_or(0.0);
    let offset = free_air
        .iter()
        .map(|(e, step)| e - lag_per_step * step)
        .fold(f64::INFINITY, f64::min);
    let offset = if offset.is_finite() {
        offset.max(0.0)
    } else {
        0.0
    };
    offset + lag_per_step * goal_step_units
}

/// The part of this tick's goal step a free femur cannot have followed yet
/// when it was sampled `sampled_after_goal_us` after the goal write: the
/// servo starts towards a new goal only once it has it, so a read taken
/// right after the write (the bus's first read, 0.7 ms in) still shows the
/// whole step as error, and one taken at the tick's end shows none of it.
/// A learned lag from the first readings of a descent, while the leg is
/// still speeding up, can be smaller than this, and a contact would be
/// declared in the air. `None` when the sampling moment is unknown (a
/// servo side that does not stamp its reads sends 0).
fn unmoved_step_units(goal_step_units: f64, sampled_after_goal_us: u32) -> Option<f64> {
    if sampled_after_goal_us == 0 {
        return None;
    }
    let elapsed = f64::from(sampled_after_goal_us) * 1e-6 / hexapod_model::TICK_S;
    Some(goal_step_units.max(0.0) * (1.0 - elapsed).clamp(0.0, 1.0))
}

pub struct Detector {
    robot: RobotModel,
    config: DetectorConfig,
    calibration: Option<ContactCalibration>,
    calibration_sums: [f64; NUM_LEGS],
    calibration_counts: [u32; NUM_LEGS],
    /// Goals of the default stance, joint units.
    stance_units: [u16; NUM_JOINTS],
    /// A calibration request out of the default stance was reported.
    refusal_reported: bool,
    /// A gait state has been seen: a leg found going down in the first one
    /// began its descent before this detector started.
    seen_gait: bool,
    legs: [LegTrack; NUM_LEGS],
    events: Vec<DetectorEvent>,
}

impl Detector {
    pub fn new(
        robot: RobotModel,
        config: DetectorConfig,
        calibration: Option<ContactCalibration>,
    ) -> Self {
        let stance_units = std::array::from_fn(|j| {
            ax12::rad_to_units(robot.stance_angles(LegId::ALL[j / 3])[j % 3])
        });
        Self {
            robot,
            config,
            calibration,
            calibration_sums: [0.0; NUM_LEGS],
            calibration_counts: [0; NUM_LEGS],
            stance_units,
            refusal_reported: false,
            seen_gait: false,
            legs: std::array::from_fn(|_| LegTrack::default()),
            events: Vec::new(),
        }
    }

    /// Threshold in use, if calibrated.
    pub fn threshold_units(&self) -> Option<f64> {
        self.calibration
            .map(|c| f64::from(c.mean_error_units) * self.config.threshold_factor)
    }

    /// Processes one servo state with the gait's latest state: the contact
    /// state of this tick and, when calibration completes in this tick, the
    /// new calibration.
    pub fn update(&mut self, state: &ServoState, gait: Option<&GaitState>) -> DetectorOutput {
        let asked = gait.is_some_and(|g| g.mode == GaitMode::Calibrating);
        let calibrating = asked && self.in_default_stance(state, gait);
        let new_calibration = if calibrating {
            self.calibrate(state)
        } else {
            None
        };
        if !calibrating {
            self.calibration_counts = [0; NUM_LEGS];
            self.calibration_sums = [0.0; NUM_LEGS];
        }
        if !asked {
            self.refusal_reported = false;
        }
        let joining = gait.is_some() && !self.seen_gait;
        self.seen_gait |= gait.is_some();
        for leg in LegId::ALL {
            let down = gait.is_some_and(|g| g.phases[leg.index()] == LegPhase::Down);
            self.track(leg, state, down, joining);
        }
        let contact = ContactState {
            tick: state.tick,
            calibrated: self.calibration.is_some().into(),
            threshold_units: self.threshold_units().unwrap_or(f64::NAN) as f32,
            legs: std::array::from_fn(|i| {
                let t = &self.legs[i];
                LegContact {
                    contact_tick: t.contact_tick,
                    femur_error_units: t.error_units,
                    foot_body_m: t.foot_body_m,
                    watching: t.watching.into(),
                    in_contact: t.in_contact.into(),
                    error_fresh: t.error_fresh.into(),
                    suspect: t.suspect.into(),
                }
            }),
        };
        DetectorOutput {
            contact,
            calibration: new_calibration,
            events: std::mem::take(&mut self.events),
        }
    }

    /// Every leg in stance and every goal in force that of the default
    /// stance. The first refusal of a request is reported.
    fn in_default_stance(&mut self, state: &ServoState, gait: Option<&GaitState>) -> bool {
        let all_stance = gait.is_some_and(|g| g.phases.iter().all(|&p| p == LegPhase::Stance));
        let (joint, off_units) = state
            .servos
            .iter()
            .zip(&self.stance_units)
            .map(|(s, &stance)| s.goal_units.abs_diff(stance))
            .enumerate()
            .max_by_key(|&(_, off)| off)
            .unwrap_or((0, 0));
        let in_stance = all_stance && off_units <= STANCE_TOLERANCE_UNITS;
        if !in_stance && !self.refusal_reported {
            self.refusal_reported = true;
            self.events.push(DetectorEvent::NotInStance {
                tick: state.tick,
                joint,
                off_units,
            });
        }
        in_stance
    }

    fn calibrate(&mut self, state: &ServoState) -> Option<ContactCalibration> {
        for leg in LegId::ALL {
            let femur = &state.servos[joint_index(leg, JointKind::Femur)];
            if femur.fresh.get() {
                self.calibration_sums[leg.index()] += f64::from(femur.error_units());
                self.calibration_counts[leg.index()] += 1;
            }
        }
        let enough = self
            .calibration_counts
            .iter()
            .all(|&n| n >= self.config.calibration_samples);
        if !enough {
            return None;
        }
        let defaults: [f32; NUM_LEGS] = std::array::from_fn(|i| {
            (self.calibration_sums[i] / f64::from(self.calibration_counts[i])) as f32
        });
        let mean = defaults.iter().map(|&e| f64::from(e)).sum::<f64>() / NUM_LEGS as f64;
        let calibration = ContactCalibration {
            tick: state.tick,
            default_error_units: defaults,
            mean_error_units: mean as f32,
            threshold_factor: self.config.threshold_factor as f32,
        };
        self.calibration = Some(calibration);
        self.calibration_counts = [0; NUM_LEGS];
        self.calibration_sums = [0.0; NUM_LEGS];
        Some(calibration)
    }

    /// `joining`: this is the first gait state the detector sees.
    fn track(&mut self, leg: LegId, state: &ServoState, down: bool, joining: bool) {
        let threshold = self.threshold_units();
        let config = self.config;
        let ceiling =
            config.max_error_slope_fraction * f64::from(self.robot.servo.compliance_slope_units);
        let femur = state.servos[joint_index(leg, JointKind::Femur)];
        let foot = self.foot_from_present(leg, state);
        let t = &mut self.legs[leg.index()];
        if down && !t.watching {
            // A new down phase.
            *t = LegTrack {
                watching: true,
                joined_late: joining,
                contact_tick: NEVER,
                previous_goal_units: t.previous_goal_units,
                ..LegTrack::default()
            };
        } else if !down {
            t.watching = false;
            t.suspect = false;
        }
        let goal_step = t
            .previous_goal_units
            .map_or(0.0, |g| f64::from(femur.goal_units) - f64::from(g));
        t.previous_goal_units = Some(femur.goal_units);
        t.error_fresh = femur.fresh.get();
        if !femur.fresh.get() {
            return;
        }
        let error = f64::from(femur.error_units());
        t.error_units = error as f32;
        if !t.watching || t.in_contact {
            return;
        }
        // The error the femur had under this same goal, if the goal has not
        // moved since the last reading (the gait holds a suspect, or its
        // answer missed a tick and the servo side kept the goal in force).
        let held_from = t
            .last_read
            .filter(|&(goal, _, _)| goal == femur.goal_units)
            .map(|(_, before, _)| before);
        // The femur went unread for a tick or more of this descent (replies
        // lost, or a servo side that stalled): the error has had more than
        // one tick's goal steps to grow in, which no lag model of one tick
        // accounts for. Through the bus on a stalling host, a free RR read
        // 45 units behind after two unread ticks of 15-30-unit steps, over
        // the ceiling, and "landed" 2 cm in the air, where no press of the
        // stance could load it (a flat walk on four feet in a third of
        // its ticks). Such a reading is only a suspect: the gait holds the
        // goal, and the next reading has closed on it (free) or not.
        let read_before_tick = t.last_read.map(|(_, _, tick)| tick);
        let after_gap = read_before_tick.is_some_and(|last| state.tick > last + 1);
        t.last_read = Some((femur.goal_units, error, state.tick));
        t.readings += 1;
        // A descent joined late is past its jerk, or its foot stands.
        if t.readings <= config.ignored_readings && !t.joined_late {
            return;
        }
        let Some(threshold) = threshold else {
            return;
        };
        let unmoved = unmoved_step_units(goal_step, femur.sampled_after_goal_us);
        let guessed = !t.joined_late && t.free_air.is_empty() && unmoved.is_some();
        let learned = if t.joined_late {
            JOINED_LATE_LAG_PER_STEP * goal_step.max(0.0)
        } else if let Some(unmoved) = unmoved.filter(|_| guessed) {
            // No free reading of this descent yet: a free femur trails the
            // step it cannot have travelled by about a threshold. (Taking
            // the reading itself for free lag, a descent that met a block
            // top at once needed its error past the cap and the margin
            // both, and a second reading to confirm: blocks, world 1, RF
            // read 24, 25, 28 at 15-unit steps and stopped at 31.) A femur
            // that lags more (a weaker servo) is over it while free, so a
            // reading over it is only a suspect, confirmed as below.
            unmoved + FIRST_FREE_LAG_THRESHOLDS * threshold
        } else if t.free_air.is_empty() {
            error.max(0.0)
        } else {
            expected_free_error(&t.free_air, goal_step)
        };
        // Without the sampling moment there is no untravelled step to bound
        // the free lag by.
        let free_at_most =
            unmoved.map_or(f64::INFINITY, |u| u + FREE_LAG_CAP_THRESHOLDS * threshold);
        let expected = learned.min(free_at_most).max(unmoved.unwrap_or(0.0));
        self.events.push(DetectorEvent::Reading {
            tick: state.tick,
            leg,
            goal_units: femur.goal_units,
            present_units: femur.present_units,
            goal_step_units: goal_step,
            expected_units: expected,
            sampled_after_goal_us: femur.sampled_after_goal_us,
            read_before_tick,
        });
        let margin = contact_margin_units(threshold, goal_step, config.speed_noise_per_step);
        // A femur still closing fast on a goal that stood still proves
        // nothing yet: a free one closes towards the goal, a touching one
        // towards the deflection of its load, and one reading cannot tell
        // them apart. Through the bus at 1 ms a free LM read 11 units
        // behind a 15-unit step, then 5 behind the same goal a tick later
        // (the gait's answer had missed the tick), and was taken for a
        // contact 13 mm above the ground; RR, a suspect at 26 units after a
        // lost tick doubled its step, read 3 under the held goal and was
        // confirmed. Both times the tripod stood on two feet when the other
        // tripod lifted (tests/via_bus_tripod.rs on CI). Such a reading
        // makes the leg a suspect, which the gait holds: the next one has
        // closed on the goal (free air) or settled on a load (contact).
        // Clearing the suspect at once instead cost the ripple on rough
        // ground its fourth foot in 14 of 20 worlds (7 before).
        let closing = held_from.is_some_and(|before| error <= HELD_GOAL_CLOSING_RATIO * before);
        let over = error - expected > margin;
        // Over a margin the speed's scatter set (a fast step): through the
        // bus one free reading in a few hundred goes 4 units over its step
        // and fired 3.5 cm above the ground, where the leg then stood on
        // nothing. The gait holds a suspect leg, so waiting for a second
        // reading pushes no further; a contact shows again under the held
        // goal (or grows by a step under the one still on its way), a
        // scatter does not.
        let scatter_margin = margin > threshold;
        // A suspect judged against the guess (or read after a gap, whose
        // error had unread ticks to grow in) is confirmed only by a reading
        // that shows a contact's signature: grown by a threshold under the
        // goals still on their way (a free femur's lag holds steady at a
        // steady speed: turn, world 10, its weaker servos read 23-25 at
        // 15-unit steps, over the guess, and "landed" 3 cm in the air 9
        // times of 95 when any second reading over it confirmed), or still
        // over after a tick under the held goal (a free femur catches up
        // with it, a blocked one does not). The gait holds the goals in
        // force at the suspect's state; the first state whose command is
        // newer was read after a tick under them.
        // A reading after a gap confirms nothing: its error is inflated
        // by the unread ticks, and it starts the suspect over.
        let confirmed = t.suspect
            && !after_gap
            && (!(t.suspect_on_guess || t.suspect_after_gap)
                || state.command_tick != NEVER && state.command_tick > t.suspect_tick
                || error - t.suspect_error >= threshold);
        let over_ceiling = error > ceiling;
        // Until a suspect read after a gap has its proof, no reading is a
        // contact at once, over the ceiling neither: through the bus at
        // 16 ms the hold comes a tick late, and the femur still trails
        // goals that went on. (A true contact then lands two or three
        // ticks after the gap reading.)
        let awaiting_gap_proof = t.suspect && t.suspect_after_gap && !confirmed;
        let at_once = !scatter_margin && !guessed && !after_gap && !awaiting_gap_proof;
        let ceiling_contact = over_ceiling && !after_gap && !awaiting_gap_proof;
        if ceiling_contact || (over && !closing && (confirmed || at_once)) {
            t.in_contact = true;
            t.suspect = false;
            t.contact_tick = state.tick;
            t.foot_body_m = foot;
        } else if over || over_ceiling {
            if !t.suspect || after_gap {
                t.suspect_error = error;
                t.suspect_tick = state.tick;
                t.suspect_on_guess = guessed;
                t.suspect_after_gap = after_gap;
            }
            t.suspect = true;
        } else {
            t.suspect = false;
            t.free_air.push((error, goal_step));
        }
    }

    /// Foot position by forward kinematics from the last present angles.
    fn foot_from_present(&self, leg: LegId, state: &ServoState) -> [f32; 3] {
        let angles: [f64; 3] = std::array::from_fn(|j| {
            ax12::units_to_rad(state.servos[leg.index() * 3 + j].present_units)
        });
        let p = self.robot.leg_geometry(leg).forward(&angles);
        [p.x as f32, p.y as f32, p.z as f32]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_ipc::messages::{GaitKind, ServoReading, ServoSource};
    use hexapod_ipc::wire::Flag;
    use hexapod_model::legs::NUM_JOINTS;

    fn state(tick: u64, femur: [(u16, u16, bool); NUM_LEGS]) -> ServoState {
        let reading = ServoReading {
            fresh: Flag::FALSE,
            ..ServoReading::read_at(0, 512, 512, 0, 120, 30)
        };
        let mut servos = [reading; NUM_JOINTS];
        for (leg, (goal, present, fresh)) in femur.iter().enumerate() {
            let s = &mut servos[leg * 3 + 1];
            s.goal_units = *goal;
            s.present_units = *present;
            s.fresh = (*fresh).into();
        }
        ServoState {
            tick,
            time_s: tick as f64 * hexapod_model::TICK_S,
            command_tick: tick.saturating_sub(1),
            source: ServoSource::Simulator.into(),
            clock: hexapod_ipc::messages::ServoClock::Lockstep.into(),
            reads_this_tick: 2,
            servos,
        }
    }

    /// `state` with `leg`'s femur sampled `us` after its goal write.
    fn state_sampled(
        tick: u64,
        femur: [(u16, u16, bool); NUM_LEGS],
        leg: LegId,
        us: u32,
    ) -> ServoState {
        let mut s = state(tick, femur);
        s.servos[joint_index(leg, JointKind::Femur)].sampled_after_goal_us = us;
        s
    }

    fn gait(mode: GaitMode, down: Option<LegId>) -> GaitState {
        let mut phases = [LegPhase::Stance.into(); NUM_LEGS];
        if let Some(leg) = down {
            phases[leg.index()] = LegPhase::Down.into();
        }
        GaitState {
            tick: 0,
            steps: 0,
            leg_elevation_m: [0.0; NUM_LEGS],
            phases,
            active_leg: down.map_or(255, |l| l as u8),
            mode: mode.into(),
            gait: GaitKind::Adaptive.into(),
        }
    }

    /// A calibrating tick's state: every goal that of the default stance
    /// plus `offset_units`, the femurs `errors` below their goals, two femurs
    /// read a tick in turn (like the bus).
    fn stance_state(
        tick: u64,
        errors: [u16; NUM_LEGS],
        offset_units: [i32; NUM_JOINTS],
    ) -> ServoState {
        let d = Detector::new(RobotModel::default(), DetectorConfig::default(), None);
        let mut s = state(tick, [(512, 512, false); NUM_LEGS]);
        for (j, servo) in s.servos.iter_mut().enumerate() {
            servo.goal_units = (i32::from(d.stance_units[j]) + offset_units[j]) as u16;
            servo.present_units = servo.goal_units;
        }
        for leg in LegId::ALL {
            let femur = &mut s.servos[joint_index(leg, JointKind::Femur)];
            femur.present_units = femur.goal_units - errors[leg.index()];
            femur.fresh = (leg.index() / 2 == (tick as usize) % 3).into();
        }
        s
    }

    /// Runs `ticks` calibrating ticks; the calibration made, if any, and the
    /// events.
    fn calibrate_for(
        d: &mut Detector,
        ticks: u64,
        g: &GaitState,
        offset_units: [i32; NUM_JOINTS],
    ) -> (Option<ContactCalibration>, Vec<DetectorEvent>) {
        let mut calibration = None;
        let mut events = Vec::new();
        for tick in 0..ticks {
            let out = d.update(
                &stance_state(tick, [2, 3, 2, 3, 2, 3], offset_units),
                Some(g),
            );
            calibration = calibration.or(out.calibration);
            events.extend(out.events);
        }
        (calibration, events)
    }

    #[test]
    fn calibration_is_the_mean_default_femur_error() {
        let mut d = Detector::new(RobotModel::default(), DetectorConfig::default(), None);
        // Within a unit of rounding of the stance is the stance.
        let mut rounding = [0; NUM_JOINTS];
        rounding[4] = 1;
        rounding[9] = -2;
        let (calibration, events) =
            calibrate_for(&mut d, 12, &gait(GaitMode::Calibrating, None), rounding);
        let c = calibration.expect("calibrated within 12 ticks");
        assert_eq!(c.default_error_units, [2.0, 3.0, 2.0, 3.0, 2.0, 3.0]);
        assert!((c.mean_error_units - 2.5).abs() < 1e-6);
        assert!(events.is_empty(), "{events:?}");
        assert!(d.threshold_units().is_some());
    }

    #[test]
    fn no_calibration_out_of_the_default_stance() {
        let mut d = Detector::new(RobotModel::default(), DetectorConfig::default(), None);
        // LM's femur goal 3 units off the stance (a leg slightly lifted).
        let mut lifted = [0; NUM_JOINTS];
        lifted[joint_index(LegId::LM, JointKind::Femur)] = 3;
        let (calibration, events) =
            calibrate_for(&mut d, 30, &gait(GaitMode::Calibrating, None), lifted);
        assert!(calibration.is_none());
        assert!(d.threshold_units().is_none());
        // Told once, with the joint that is off.
        assert_eq!(
            events,
            [DetectorEvent::NotInStance {
                tick: 0,
                joint: joint_index(LegId::LM, JointKind::Femur),
                off_units: 3
            }]
        );
    }

    #[test]
    fn no_calibration_while_a_leg_is_not_in_stance() {
        let mut d = Detector::new(RobotModel::default(), DetectorConfig::default(), None);
        // Goals at the stance, but the gait says RF is being lowered.
        let (calibration, events) = calibrate_for(
            &mut d,
            30,
            &gait(GaitMode::Calibrating, Some(LegId::RF)),
            [0; NUM_JOINTS],
        );
        assert!(calibration.is_none());
        assert!(matches!(events[..], [DetectorEvent::NotInStance { .. }]));
    }

    #[test]
    fn no_calibration_unless_the_gait_asks_for_one() {
        let mut d = Detector::new(RobotModel::default(), DetectorConfig::default(), None);
        let (calibration, events) =
            calibrate_for(&mut d, 30, &gait(GaitMode::Walking, None), [0; NUM_JOINTS]);
        assert!(calibration.is_none() && events.is_empty());
    }

    /// A calibrated detector that has not seen the walk yet (a restarted
    /// one: it has its saved calibration).
    fn restarted() -> Detector {
        let calibration = ContactCalibration {
            tick: 0,
            default_error_units: [2.5; NUM_LEGS],
            mean_error_units: 2.5,
            threshold_factor: 1.0,
        };
        Detector::new(
            RobotModel::default(),
            DetectorConfig::default(),
            Some(calibration),
        )
    }

    /// A calibrated detector that has seen the walk at tick 0, all six legs
    /// standing: the descents that follow begin under its eyes.
    fn calibrated() -> Detector {
        let mut d = restarted();
        let idle = [(512, 512, false); NUM_LEGS];
        d.update(&state(0, idle), Some(&gait(GaitMode::Walking, None)));
        d
    }

    #[test]
    fn a_descent_joined_late_on_a_standing_foot_is_a_contact_at_once() {
        // Measured after a detector restart: the foot had touched before it,
        // and the femur lifting the body showed 15-17 units of error at goal
        // steps of 6-7 units. Learned as free air, this never fired.
        let mut d = restarted();
        let g = gait(GaitMode::Walking, Some(LegId::RF));
        let mut femurs = [(512, 512, false); NUM_LEGS];
        femurs[LegId::RF.index()] = (449, 449, false);
        d.update(&state(1, femurs), Some(&g));
        femurs[LegId::RF.index()] = (455, 440, true);
        let c = d.update(&state(2, femurs), Some(&g)).contact;
        assert!(c.legs[LegId::RF.index()].in_contact.get());
        assert_eq!(c.legs[LegId::RF.index()].contact_tick, 2);
    }

    #[test]
    fn a_descent_joined_late_in_free_air_goes_on_until_its_contact() {
        // Joined while lowering fast (16-unit steps, lag 1.1 x the step as
        // through the bus), then the small steps near the ground.
        let mut d = restarted();
        let g = gait(GaitMode::Walking, Some(LegId::LM));
        let mut femurs = [(512, 512, false); NUM_LEGS];
        let mut goal = 300u16;
        femurs[LegId::LM.index()] = (goal, goal, false);
        d.update(&state(1, femurs), Some(&g));
        let steps_lags = [(16u16, 18u16), (16, 17), (16, 18), (6, 8), (6, 6), (6, 6)];
        for (i, &(step, lag)) in steps_lags.iter().enumerate() {
            let tick = 2 + i as u64;
            goal += step;
            femurs[LegId::LM.index()] = (goal, goal - lag, true);
            let c = d.update(&state(tick, femurs), Some(&g)).contact;
            assert!(
                !c.legs[LegId::LM.index()].in_contact.get(),
                "free-air lag taken for contact at tick {tick}"
            );
        }
        // The foot meets the ground: 1.5 x 6 + 2.5 = 11.5 units passed.
        goal += 6;
        femurs[LegId::LM.index()] = (goal, goal - 13, true);
        let c = d.update(&state(8, femurs), Some(&g)).contact;
        assert!(c.legs[LegId::LM.index()].in_contact.get());
    }

    #[test]
    fn contact_when_the_error_exceeds_the_threshold_while_lowering() {
        let mut d = calibrated();
        let g = gait(GaitMode::Walking, Some(LegId::RM));
        let idle = (512, 512, false);
        let mut femurs = [idle; NUM_LEGS];
        // Goal held still (no lag): two ignored readings, then the error
        // rises from 0 to 3 units, past e_thr = 2.5 above the lowest.
        for (tick, error) in [(1u64, 4u16), (2, 1), (3, 0), (4, 1), (5, 2), (6, 3)] {
            femurs[LegId::RM.index()] = (600, 600 - error, true);
            let c = d.update(&state(tick, femurs), Some(&g)).contact;
            let leg = c.legs[LegId::RM.index()];
            assert!(leg.watching.get());
            assert_eq!(leg.in_contact.get(), tick == 6, "tick {tick}");
            if leg.in_contact.get() {
                assert_eq!(leg.contact_tick, 6);
            }
        }
    }

    #[test]
    fn lowering_lag_and_the_first_jerk_are_not_a_contact() {
        let mut d = calibrated();
        let g = gait(GaitMode::Walking, Some(LegId::LF));
        let mut femurs = [(512, 512, false); NUM_LEGS];
        // A jerk of 7 units at the start, then a steady lag of 4 units while
        // the goal moves 6 units a tick: free air, no contact.
        for (tick, lag) in [
            (1u64, 7u16),
            (2, 5),
            (3, 4),
            (4, 4),
            (5, 3),
            (6, 4),
            (7, 4),
            (8, 4),
        ] {
            let goal = 400 + 6 * tick as u16;
            femurs[LegId::LF.index()] = (goal, goal - lag, true);
            let c = d.update(&state(tick, femurs), Some(&g)).contact;
            assert!(
                !c.legs[0].in_contact.get(),
                "lag taken for contact at tick {tick}"
            );
        }
        // The foot meets the ground: the error climbs above the lag the
        // free-air readings predict for this step (2/3 x 6 = 4 units) by
        // more than e_thr (2.5).
        femurs[LegId::LF.index()] = (454, 447, true);
        let c = d.update(&state(9, femurs), Some(&g)).contact;
        assert!(c.legs[0].in_contact.get());
    }

    #[test]
    fn a_leg_that_lands_early_is_stopped_by_the_ceiling() {
        let mut d = calibrated();
        let g = gait(GaitMode::Walking, Some(LegId::LF));
        let mut femurs = [(512, 512, false); NUM_LEGS];
        // Already loaded when the baseline is taken: the raw error passes
        // the 32-unit slope (full torque) at the fourth reading.
        for (tick, error) in [(1u64, 1u16), (2, 4), (3, 31), (4, 33)] {
            femurs[LegId::LF.index()] = (500, 500 - error, true);
            let c = d.update(&state(tick, femurs), Some(&g)).contact;
            assert_eq!(c.legs[0].in_contact.get(), tick == 4, "tick {tick}");
        }
    }

    /// RR lowering at 15-unit steps about 15 units behind, then two ticks
    /// unread while the goal went on (a stalled servo side), then read 45
    /// units behind, over the 32-unit ceiling (measured through the bus at
    /// 1 ms with the simulator stalled 60 ms in every 300), then read at
    /// `after` (goal, present), under commands `command_lag_ticks` behind
    /// the state (1 at 1 ms, 2 at 16 ms). RR's contact states from the gap
    /// reading (tick 10) on.
    fn a_descent_read_after_a_gap(after: &[(u16, u16)], command_lag_ticks: u64) -> Vec<LegContact> {
        let mut readings = vec![
            (206u16, 192u16, true),
            (221, 206, true),
            (236, 220, true),
            (251, 235, true),
            (266, 250, true),
            (281, 263, true),
            (295, 282, true),
            (303, 282, false),
            (311, 282, false),
            (341, 296, true),
        ];
        readings.extend(after.iter().map(|&(goal, present)| (goal, present, true)));
        let mut seen = descent(LegId::RR, &readings, 120, |tick| {
            tick.saturating_sub(command_lag_ticks)
        });
        seen.split_off(9)
    }

    #[test]
    fn over_the_ceiling_after_unread_ticks_is_a_suspect_the_held_goal_clears() {
        // Before: a contact at once, 2 cm above the ground. A free femur
        // catches up with the held goal: 16 behind it, then 2 (as
        // measured: 16, then -3); still closing fast proves nothing yet.
        let seen = a_descent_read_after_a_gap(&[(341, 325), (341, 339)], 1);
        assert!(seen.iter().all(|c| !c.in_contact.get()), "{seen:?}");
        assert!(seen[0].suspect.get() && seen[1].suspect.get(), "{seen:?}");
        assert!(!seen[2].suspect.get(), "{seen:?}");
    }

    #[test]
    fn over_the_ceiling_after_unread_ticks_and_still_under_the_held_goal_is_a_contact() {
        // A femur on the ground does not catch up. Over the ceiling, it
        // still waits for the reading after the hold came in (tick 11's
        // command answers tick 10's state): contact at tick 12.
        let seen = a_descent_read_after_a_gap(&[(341, 297), (341, 297)], 1);
        assert!(
            seen[..2]
                .iter()
                .all(|c| !c.in_contact.get() && c.suspect.get()),
            "{seen:?}"
        );
        assert!(seen[2].in_contact.get(), "{seen:?}");
        assert_eq!(seen[2].contact_tick, 12);
    }

    #[test]
    fn a_suspect_read_after_a_gap_is_confirmed_by_a_reading_under_the_hold() {
        // Under the ceiling and short of the held goal: the reading of the
        // tick the hold came in (command 10 answers the gap reading's
        // state) proves nothing yet; the next one does.
        let seen = a_descent_read_after_a_gap(&[(341, 315), (341, 315)], 1);
        assert!(
            !seen[1].in_contact.get() && seen[1].suspect.get(),
            "{seen:?}"
        );
        assert!(seen[2].in_contact.get(), "{seen:?}");
        assert_eq!(seen[2].contact_tick, 12);
    }

    #[test]
    fn at_16_ms_a_reading_over_the_ceiling_before_the_hold_waits_for_it() {
        // 36 behind a goal that went on (a contact at once by the ceiling
        // before), then caught up with the held goal: free.
        let seen = a_descent_read_after_a_gap(&[(356, 320), (356, 354)], 2);
        assert!(seen.iter().all(|c| !c.in_contact.get()), "{seen:?}");
        assert!(seen[1].suspect.get() && !seen[2].suspect.get(), "{seen:?}");
    }

    #[test]
    fn a_suspect_of_the_speeds_scatter_then_a_gap_is_no_contact_yet() {
        // RR's fast descent as in
        // `a_fast_descent_scattering_about_its_lag_is_not_a_contact`, a
        // suspect 7 units over its step at tick 7, then two ticks unread
        // and a reading 41 behind: before, the old suspect confirmed it.
        let readings = [
            (243u16, 236u16, true),
            (258, 249, true),
            (273, 262, true),
            (287, 271, true),
            (301, 289, true),
            (317, 298, true),
            (333, 310, true),
            (349, 310, false),
            (365, 310, false),
            (381, 340, true),
        ];
        let seen = descent(LegId::RR, &readings, 117, |tick| tick.saturating_sub(1));
        assert!(seen[6].suspect.get(), "{seen:?}");
        assert!(seen.iter().all(|c| !c.in_contact.get()), "{seen:?}");
        assert!(seen[9].suspect.get(), "{seen:?}");
    }

    #[test]
    fn a_suspect_read_after_a_gap_waits_for_the_late_hold_at_16_ms() {
        // The hold reaches the servos a tick late: the next reading is
        // under a goal that went on by a small step near the ground, 5
        // units over it (a contact at once before). Then the held goal:
        // caught up (free), or still short of it (a contact).
        let free = a_descent_read_after_a_gap(&[(347, 336), (347, 346)], 2);
        assert!(free.iter().all(|c| !c.in_contact.get()), "{free:?}");
        assert!(free[1].suspect.get() && !free[2].suspect.get(), "{free:?}");
        let blocked = a_descent_read_after_a_gap(&[(347, 336), (347, 337), (347, 337)], 2);
        assert!(
            blocked[..3].iter().all(|c| !c.in_contact.get()),
            "{blocked:?}"
        );
        assert!(blocked[3].in_contact.get(), "{blocked:?}");
        assert_eq!(blocked[3].contact_tick, 13);
    }

    #[test]
    fn a_lag_growing_with_the_goal_step_is_not_a_contact() {
        // Through the bus: present read right after each goal step, the lag
        // 1.25 x the step, the step growing from 6 to 10 units a tick.
        let mut d = calibrated();
        let g = gait(GaitMode::Walking, Some(LegId::RR));
        let mut femurs = [(512, 512, false); NUM_LEGS];
        let mut goal = 300u16;
        for tick in 1..12u64 {
            let step = (5 + tick / 2).min(10) as u16;
            goal += step;
            let lag = (f64::from(step) * 1.25).round() as u16;
            femurs[LegId::RR.index()] = (goal, goal - lag, true);
            let c = d.update(&state(tick, femurs), Some(&g)).contact;
            assert!(
                !c.legs[LegId::RR.index()].in_contact.get(),
                "growing lag taken for contact at tick {tick}"
            );
        }
    }

    #[test]
    fn a_fast_descent_scattering_about_its_lag_is_not_a_contact() {
        // Measured through the bus at 16 ms (RR's first descent, read 117 us
        // after each goal write): 14-16-unit steps, the error 11, 16, 12, 19
        // units. The last is 3 units over its step, more than e_thr (2.5)
        // but inside the speed's scatter (a quarter of 16 = 4 units): it
        // fired 3 cm above the ground before the margin.
        let mut d = calibrated();
        let g = gait(GaitMode::Walking, Some(LegId::RR));
        let mut femurs = [(512, 512, false); NUM_LEGS];
        let readings = [
            (243u16, 236u16),
            (258, 249),
            (273, 262),
            (287, 271),
            (301, 289),
            (317, 298),
        ];
        for (i, &(goal, present)) in readings.iter().enumerate() {
            let tick = 1 + i as u64;
            femurs[LegId::RR.index()] = (goal, present, true);
            let s = state_sampled(tick, femurs, LegId::RR, 117);
            let c = d.update(&s, Some(&g)).contact;
            assert!(
                !c.legs[LegId::RR.index()].in_contact.get(),
                "free-air scatter taken for contact at tick {tick}"
            );
        }
        // The foot meets the ground: the femur stops while the goal goes on,
        // 7 units over the step. Over a margin the speed set, that is a
        // suspect: the gait holds the goal, and the femur, on the ground,
        // stays short of it.
        femurs[LegId::RR.index()] = (333, 310, true);
        let s = state_sampled(7, femurs, LegId::RR, 117);
        let c = d.update(&s, Some(&g)).contact;
        assert!(!c.legs[LegId::RR.index()].in_contact.get());
        assert!(c.legs[LegId::RR.index()].suspect.get());
        femurs[LegId::RR.index()] = (333, 311, true);
        let s = state_sampled(8, femurs, LegId::RR, 117);
        let c = d.update(&s, Some(&g)).contact;
        assert!(c.legs[LegId::RR.index()].in_contact.get());
        assert!(!c.legs[LegId::RR.index()].suspect.get());
        assert_eq!(c.legs[LegId::RR.index()].contact_tick, 8);
    }

    #[test]
    fn one_reading_over_the_speeds_scatter_is_a_suspect_that_the_next_clears() {
        // Measured through the bus at 16 ms (LR, read 109-202 us after each
        // goal write): 273/260 then 287/269, 4 units over a 14-unit step,
        // declared a contact 3.5 cm above the ground before suspects. The
        // next reading is back inside the scatter.
        let mut d = calibrated();
        let g = gait(GaitMode::Walking, Some(LegId::LR));
        let lr = LegId::LR.index();
        let mut femurs = [(512, 512, false); NUM_LEGS];
        let readings = [
            (243u16, 232u16, false),
            (258, 246, false),
            (273, 260, false),
            (287, 269, true),
            (302, 289, false),
            (317, 303, false),
        ];
        for (i, &(goal, present, suspect)) in readings.iter().enumerate() {
            let tick = 1 + i as u64;
            femurs[lr] = (goal, present, true);
            let s = state_sampled(tick, femurs, LegId::LR, 150);
            let c = d.update(&s, Some(&g)).contact;
            assert!(!c.legs[lr].in_contact.get(), "contact at tick {tick}");
            assert_eq!(c.legs[lr].suspect.get(), suspect, "tick {tick}");
        }
    }

    #[test]
    fn near_the_ground_a_reading_over_the_threshold_is_a_contact_at_once() {
        // 6-unit steps: the margin is e_thr, no scatter to confirm against.
        let mut d = calibrated();
        let g = gait(GaitMode::Walking, Some(LegId::LF));
        let mut femurs = [(512, 512, false); NUM_LEGS];
        for tick in 1..6u64 {
            let goal = 400 + 6 * tick as u16;
            femurs[LegId::LF.index()] = (goal, goal - 4, true);
            d.update(&state(tick, femurs), Some(&g));
        }
        femurs[LegId::LF.index()] = (436, 427, true);
        let c = d.update(&state(6, femurs), Some(&g)).contact;
        assert!(c.legs[0].in_contact.get());
        assert!(!c.legs[0].suspect.get());
    }

    /// `leg`'s contact state after each reading of a descent by a
    /// calibrated detector: (goal, present, fresh) at ticks 1, 2, ..., each
    /// read `us` after its goal write, under the command `command_tick(tick)`
    /// answered.
    fn descent(
        leg: LegId,
        readings: &[(u16, u16, bool)],
        us: u32,
        command_tick: impl Fn(u64) -> u64,
    ) -> Vec<LegContact> {
        let mut d = calibrated();
        let g = gait(GaitMode::Walking, Some(leg));
        let mut femurs = [(512, 512, false); NUM_LEGS];
        let mut seen = Vec::new();
        for (i, &reading) in readings.iter().enumerate() {
            let tick = 1 + i as u64;
            femurs[leg.index()] = reading;
            let mut s = state_sampled(tick, femurs, leg, us);
            s.command_tick = command_tick(tick);
            seen.push(d.update(&s, Some(&g)).contact.legs[leg.index()]);
        }
        seen
    }

    /// RF's contact states over a descent read at every tick (`descent`).
    fn rf_descent(
        readings: &[(u16, u16)],
        us: u32,
        command_tick: impl Fn(u64) -> u64,
    ) -> Vec<LegContact> {
        let fresh: Vec<_> = readings.iter().map(|&(g, p)| (g, p, true)).collect();
        descent(LegId::RF, &fresh, us, command_tick)
    }

    /// The bus's pipeline: the command in force answers the state two ticks
    /// back, so no reading of a descent is taken under a hold it caused.
    fn two_ticks_late(tick: u64) -> u64 {
        tick.saturating_sub(2)
    }

    /// A descent at 15-unit steps read through the bus at 1 ms (LM, the
    /// tripod on flat ground: 11-14 units behind), then `next` (in most
    /// uses a tick in which the goal stood still: the gait's answer missed
    /// the tick), then `after`.
    fn a_descent_with_a_stopped_goal(next: (u16, u16), after: &[(u16, u16)]) -> Vec<LegContact> {
        let mut readings = vec![
            (301, 288),
            (316, 302),
            (331, 318),
            (346, 334),
            (361, 350),
            (376, 363),
            (391, 377),
            (406, 395),
            next,
        ];
        readings.extend_from_slice(after);
        rf_descent(&readings, 120, |tick| tick.saturating_sub(1))
    }

    #[test]
    fn a_femur_closing_on_a_goal_that_stood_still_is_no_contact() {
        // Measured: 5 units behind the goal that had stood still for a
        // tick, after 11 behind it moving; declared a contact 13 mm above
        // the ground before. It is a suspect (held by the gait) until a
        // reading shows where it settles: closed on the goal, or on its way
        // again at the lag of a free femur.
        for after in [[(406, 405), (421, 409)], [(421, 409), (436, 423)]] {
            let seen = a_descent_with_a_stopped_goal((406, 401), &after);
            assert!(seen.iter().all(|c| !c.in_contact.get()), "{seen:?}");
            assert!(seen[8].suspect.get(), "{seen:?}");
            assert!(
                !seen[9].suspect.get() && !seen[10].suspect.get(),
                "{seen:?}"
            );
        }
    }

    #[test]
    fn a_femur_holding_its_error_under_a_goal_that_stood_still_is_a_contact() {
        // The foot met the ground during the tick the goal stood still.
        let seen = a_descent_with_a_stopped_goal((406, 397), &[]);
        assert!(!seen[7].in_contact.get());
        assert!(seen[8].in_contact.get(), "{seen:?}");
    }

    #[test]
    fn a_touching_femur_settles_on_its_load_under_the_held_goal() {
        // A suspect 20 units behind a 15-unit step, closing under the goal
        // the gait held towards a load's deflection (about twice e_thr): 9
        // a tick later proves nothing, 6 after that is a contact.
        let seen = a_descent_with_a_stopped_goal((421, 401), &[(421, 412), (421, 415)]);
        assert!(
            !seen[8].in_contact.get() && seen[8].suspect.get(),
            "{seen:?}"
        );
        assert!(
            !seen[9].in_contact.get() && seen[9].suspect.get(),
            "{seen:?}"
        );
        assert!(seen[10].in_contact.get(), "{seen:?}");
    }

    #[test]
    fn a_suspect_that_closes_on_the_held_goal_is_cleared() {
        // Measured through the bus at 1 ms on a loaded host (RR, read 2.2 ms
        // after each goal write): a tick lost, the next step doubled, the
        // femur 26 units behind a 15-unit step (a suspect), then 3 behind
        // the goal the gait held; confirmed before, 8 mm above the ground.
        let readings = [
            (264, 251),
            (279, 266),
            (294, 281),
            (309, 295),
            (324, 311),
            (339, 325),
            (355, 342),
            (384, 359),
            (399, 373),
            (399, 396),
            (399, 398),
        ];
        let seen = rf_descent(&readings, 2200, |tick| tick.saturating_sub(1));
        assert!(seen.iter().all(|c| !c.in_contact.get()), "{seen:?}");
        assert!(seen[8].suspect.get() && seen[9].suspect.get(), "{seen:?}");
        assert!(!seen[10].suspect.get(), "{seen:?}");
    }

    #[test]
    fn a_descent_loaded_from_its_first_readings_stops_long_before_stall() {
        // Measured (direct simulator, blocks, world 13): RF met a block top
        // before its descent's third reading, 25 units at 15-unit steps read
        // 0.7 ms after the goal write. Learned as its free lag, the error
        // grew 25, 25, 28, 30, 32, 35 and stopped only at the ceiling.
        let readings = [(343, 330), (358, 336), (373, 348), (388, 363), (403, 375)];
        let seen = rf_descent(&readings, 700, two_ticks_late);
        let contact_at = seen
            .iter()
            .position(|l| l.in_contact.get())
            .map(|i| (1 + i as u64, seen[i].femur_error_units));
        // A suspect at the third reading (over the guess), not confirmed by
        // the fourth (no growth), a contact at the fifth: 28 units, not 35.
        assert_eq!(contact_at, Some((5, 28.0)));
    }

    #[test]
    fn a_first_reading_over_the_guess_is_confirmed_by_its_growth() {
        // Measured (direct simulator, blocks, world 1): RF on a block top
        // from its descent's start, read 24, 25, 28, 31 at 15-unit steps,
        // 0.7 ms after the goal write; judged against its own first reading
        // it stopped at 31. Against the guess (the untravelled step plus a
        // threshold, 14.7 + 2.5) 24 is a suspect, 25 grew by 1 (not
        // confirmed), 28 by 4 (a contact).
        let readings = [
            (346, 330),
            (361, 340),
            (376, 352),
            (392, 367),
            (407, 379),
            (422, 391),
        ];
        let seen = rf_descent(&readings, 700, two_ticks_late);
        let flags: Vec<(bool, bool)> = seen
            .iter()
            .map(|l| (l.suspect.get(), l.in_contact.get()))
            .collect();
        assert_eq!(
            flags[..5],
            [
                (false, false),
                (false, false),
                (true, false),
                (true, false),
                (false, true)
            ]
        );
        assert_eq!(seen[4].femur_error_units, 28.0);
    }

    #[test]
    fn a_free_femur_lagging_over_the_guess_is_no_contact() {
        // A weaker servo (turn, world 10) trails its 15-unit steps by 23-25
        // units in free air, over the guess: a suspect, never confirmed
        // while its lag holds steady, and cleared once, a tick under the
        // held goal, it has caught up.
        let readings = [
            (346, 330),
            (361, 338),
            (376, 352),
            (391, 367),
            (406, 382),
            (376, 375),
            (376, 375),
        ];
        // Two ticks late through the fifth reading, the held goal's command
        // (answering tick 3) in force at the sixth, a newer one at the
        // seventh.
        let commands = [0, 0, 1, 2, 3, 3, 6];
        let seen = rf_descent(&readings, 700, |tick| commands[tick as usize - 1]);
        for (i, l) in seen.iter().enumerate() {
            assert!(!l.in_contact.get(), "contact at tick {}", i + 1);
        }
        assert!(seen[2].suspect.get());
        assert!(!seen[6].suspect.get());
    }

    #[test]
    fn a_free_first_reading_at_the_top_of_its_scatter_is_no_contact() {
        // Through the bus a descent's first counted reading trailed its
        // untravelled step by up to 6 units in free air (15-unit steps).
        let readings = [(343, 330), (358, 344), (373, 352), (388, 374), (403, 389)];
        let seen = rf_descent(&readings, 150, |tick| tick - 1);
        for (i, l) in seen.iter().enumerate() {
            assert!(!l.in_contact.get(), "contact at tick {}", i + 1);
            assert!(!l.suspect.get(), "suspect at tick {}", i + 1);
        }
    }

    #[test]
    fn the_contact_margin_is_the_threshold_or_the_speeds_scatter() {
        // 16-unit steps: a quarter is 4 units, over e_thr 2.4.
        assert!((contact_margin_units(2.4, 16.0, 0.25) - 4.0).abs() < 1e-12);
        // 7-unit steps (near the ground): 1.75 units, so e_thr holds.
        assert!((contact_margin_units(2.4, 7.0, 0.25) - 2.4).abs() < 1e-12);
        // A goal held or moving up: the threshold alone.
        assert!((contact_margin_units(2.4, -16.0, 0.25) - 2.4).abs() < 1e-12);
    }

    #[test]
    fn a_read_right_after_the_goal_write_still_shows_the_whole_step() {
        // 700 us into a 33 ms tick: 1 - 0.7/33 = 0.97879 of a 6-unit step.
        assert!((unmoved_step_units(6.0, 700).unwrap() - 5.872_727).abs() < 1e-5);
        // Half a tick in: half the step; at or past the tick's end: none.
        assert!((unmoved_step_units(6.0, 16_500).unwrap() - 3.0).abs() < 1e-9);
        assert_eq!(unmoved_step_units(6.0, 40_000), Some(0.0));
        // Unknown moment, or a goal moving up: nothing expected from it.
        assert_eq!(unmoved_step_units(6.0, 0), None);
        assert_eq!(unmoved_step_units(-6.0, 700), Some(0.0));
    }

    #[test]
    fn legs_not_lowering_are_never_in_contact() {
        let mut d = calibrated();
        let g = gait(GaitMode::Walking, None);
        let femurs = [(600, 590, true); NUM_LEGS];
        let c = d.update(&state(1, femurs), Some(&g)).contact;
        assert!(
            c.legs
                .iter()
                .all(|l| !l.in_contact.get() && !l.watching.get())
        );
    }
}

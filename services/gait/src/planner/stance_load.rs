//! Standing feet that carry nothing, found by their femurs and pressed
//! down until they do: the paper's tactile sense applied to the stance.
//!
//! Five position-controlled legs on rigid ground are statically
//! indeterminate. A foot commanded a millimetre high (a unit of goal
//! rounding, the compliance margin, a foothold taken at a threshold) stands
//! on nothing, and when a leg lifts, the body tips towards it and the foot
//! across from it rises. Counted honestly (main f970abf, flat ground, the
//! nominal world) the pentapod stood on four feet in 21 % of its ticks: LM
//! carried nothing through all of RM's swing. The femur shows it: in the
//! same walk read at every tick, stance femurs carrying 2 N or more lagged
//! their goals by 2-9 units, feet carrying nothing by -3 to 0.
//!
//! So while a lone leg lifts, swings forward and goes down, a standing
//! femur is read in the spare slot of the read list, the feet farthest
//! from the swing foot first, round after round: a foot read loaded early
//! in a swing can lose its load later in it. (A group of legs in the air,
//! the ripple's or the tripod's, is felt the same way: with 18 reads a
//! tick every standing femur is read anyway.) A femur asked for is not
//! asked for again until its reading has come (the servo side's pipeline
//! delivers it a tick or two later), or until it is plain that it will not
//! (`ASK_EXPIRES_TICKS`). Swinging forward and down the
//! standing legs hold still in the body frame, and their error is load.
//! Lifting, they carry the last landing's body shift (the pentapod's lift
//! starts as the body moves): a femur whose goal moved is judged with the
//! lag that step may leave, a reading that is light only without that
//! allowance is read again rather than taken for loaded, and a press goes
//! into the feet the shift holds in the world. (Lifting is when it counts:
//! in the nominal flat walk LM lost its load at RM's lift-off and stood on
//! nothing for its first five ticks.)
//!
//! A foot read unloaded is lowered by `PRESS_STEP_M` (two of them while
//! its error is below 0 under goals that include the last step) at each
//! fresh reading that still shows it unloaded, read every tick meanwhile,
//! until its femur shows load or it has gone `MAX_PRESS_M` down since it
//! landed. One foot at a time: another read unloaded meanwhile is read
//! again later. The leveller fits its plane through the pressed footholds
//! after the next landing.

use super::pattern::{Pattern, members};
use super::{CarriedShift, Planner, PlannerEvent, Stage};
use hexapod_ipc::messages::{ContactCalibration, ServoState};
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_LEGS, joint_index};
use nalgebra::Vector3;

/// A standing femur whose error is at most this share of its leg's error
/// in the default stance carries (next to) nothing: 1 unit or less at the
/// PhantomX's 2.5-3.25. Read at every tick on flat ground, 0 N feet read
/// -3 to 0 and 0-1 N feet mostly 1-2; on the blocks, a fifth of the
/// readings of feet carrying nothing were 1 (0.25, which stopped at 0,
/// missed them).
pub(super) const UNLOADED_SHARE: f64 = 0.4;

/// Pressing stops once the error is this share of the default stance's
/// (2 units at the PhantomX's): the foot carries a newton or more.
pub(super) const LOADED_SHARE: f64 = 0.5;

/// Lowering per fresh unloaded reading: about 2 units of femur at the
/// stance, under the 3 units of a loaded femur, so one step loads a foot
/// that was just clear of the ground without stalling it.
pub(super) const PRESS_STEP_M: f64 = 0.001;

/// The most a foot is pressed down between two of its landings: a foot
/// that has not felt the ground in a centimetre has none under it (an edge,
/// a hole), and pressing on would only tip the body.
pub(super) const MAX_PRESS_M: f64 = 0.01;

/// How many ticks after the state whose answer asked for a standing femur
/// its reading may take to come before it is asked for again. The servo
/// side reads it in the tick that applies that answer: the next tick, or
/// the one after under the bus's pipeline delay at 16 ms. A reading not
/// there by then was never taken: a tick whose second read did not fit
/// before its deadline (the bus master skips a read whose worst case would
/// overrun the tick), a reply lost on the line, a read list the servo side
/// cut short. Waited for until the next swing, as before, five such ticks
/// left every standing femur asked for and none read, and the stance went
/// unfelt for the rest of the swing: through the bus at 16 ms, rough
/// ground, randomised world 1, 11 swings of 100 had no standing femur read
/// for 16-29 ticks, LF standing on nothing through all of RR's swing (17
/// ticks on four feet). (A reading that comes after all, a tick late behind
/// a command that missed its tick, is taken as any other.)
pub(super) const ASK_EXPIRES_TICKS: u64 = 3;

/// How far the middle foot across from a lifting middle leg is pressed
/// as the lift begins (see `pre_press_across`).
pub(super) const PRE_PRESS_M: f64 = 0.002;

/// Whose load is being watched, and how far each foot has been pressed.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct StanceLoad {
    /// The foot being pressed (its femur is read every tick).
    pub pressing: Option<LegId>,
    /// Pressed since each leg's last landing, metres.
    pub pressed_m: [f64; NUM_LEGS],
    /// Each femur's goal in force at the last tick (how far it moved).
    pub femur_goal_units: [Option<u16>; NUM_LEGS],
    /// Tick of the last press step's command: a reading under older goals
    /// (the bus applies a command a tick late at 16 ms) has not felt it.
    pub pressed_at_tick: u64,
    /// Standing femurs read during this round (each gets its turn).
    pub probed: [bool; NUM_LEGS],
    /// Standing femurs asked for whose reading has not come yet: the tick
    /// of the state whose answer asked (see `ASK_EXPIRES_TICKS`).
    pub awaited: [Option<u64>; NUM_LEGS],
    /// The tick of the state being answered.
    pub now_tick: u64,
    /// Feet pressed until loaded, and presses given up at `MAX_PRESS_M`
    /// or out of reach (for the log).
    pub presses: u64,
    pub presses_given_up: u64,
    /// Middle feet pressed as the one across lifted (`pre_press_across`).
    pub pre_presses: u64,
}

impl StanceLoad {
    /// Whether leg `i`'s femur was asked for and its reading may still come.
    fn is_awaited(&self, i: usize) -> bool {
        self.awaited[i].is_some_and(|asked| self.now_tick < asked + ASK_EXPIRES_TICKS)
    }
}

impl Planner {
    /// Whether this tick's stage lets the standing feet be felt: a sensing
    /// gait with its swing legs lifting, swinging forward or going down.
    /// (The ripple's and tripod's too: at 18 reads every standing femur is
    /// read at every tick, and a foot the group's lift left light is
    /// pressed while the group is in the air. With the eased lift
    /// (`swing::LIFT_EASE_M`), ripple at 18 reads, rough worlds 1-20:
    /// ticks on three feet 150 -> 18, worlds with any 14 -> 7.)
    pub(super) fn stance_is_felt(&self) -> bool {
        self.senses()
            && self.to_stance.is_none()
            && matches!(
                self.stage,
                Stage::Up { .. } | Stage::Forward { .. } | Stage::Down { .. }
            )
    }

    /// The standing femur to read in the spare slot this tick: the foot
    /// being pressed, else the next one not read yet this round and not
    /// already asked for, farthest from the swing foot first (going down it
    /// takes the swing tibia's slot: the tibia's reading only places the
    /// foot for the log).
    pub(super) fn stance_probe_read(&self) -> Option<u8> {
        self.stance_probe_leg()
            .map(|l| joint_index(l, JointKind::Femur) as u8)
    }

    fn stance_probe_leg(&self) -> Option<LegId> {
        if !self.stance_is_felt() {
            return None;
        }
        if let Some(leg) = self.stance_load.pressing {
            return Some(leg);
        }
        let swing_foot = members(&self.swing).next().map(|l| self.feet[l.index()])?;
        let distance = |l: &LegId| horizontal_distance(&self.feet[l.index()], &swing_foot);
        LegId::ALL
            .into_iter()
            .filter(|l| {
                let i = l.index();
                !self.swing[i] && !self.stance_load.probed[i] && !self.stance_load.is_awaited(i)
            })
            .max_by(|a, b| distance(a).total_cmp(&distance(b)))
    }

    /// This tick's read list asks for `stance_probe_read`'s femur: its
    /// reading comes a tick or two later (the servo side's pipeline), and
    /// meanwhile the spare slot goes to the next foot. (Asked again until it
    /// came, each foot was read twice in a row: half the slots wasted.)
    pub(super) fn stance_probe_asked(&mut self) {
        if let Some(leg) = self.stance_probe_leg()
            && self.stance_load.pressing != Some(leg)
        {
            self.stance_load.awaited[leg.index()] = Some(self.stance_load.now_tick);
        }
    }

    /// Reads the standing femurs of this tick's state: presses an unloaded
    /// foot one step, or ends its press. Called before the stage runs.
    pub(super) fn feel_stance(
        &mut self,
        state: &ServoState,
        calibration: Option<&ContactCalibration>,
    ) {
        let previous_goals = self.stance_load.femur_goal_units;
        self.stance_load.now_tick = state.tick;
        for leg in LegId::ALL {
            let femur = state.servos[joint_index(leg, JointKind::Femur)];
            self.stance_load.femur_goal_units[leg.index()] = Some(femur.goal_units);
        }
        if !self.stance_is_felt() {
            self.stance_load.pressing = None;
            return;
        }
        let Some(calibration) = calibration else {
            return;
        };
        let swing = self.swing;
        for leg in LegId::ALL.into_iter().filter(|l| !swing[l.index()]) {
            let i = leg.index();
            let femur = state.servos[joint_index(leg, JointKind::Femur)];
            if !femur.fresh.get() {
                continue;
            }
            self.stance_load.probed[i] = true;
            self.stance_load.awaited[i] = None;
            let error = f64::from(femur.error_units());
            // Lifting, the standing legs carry the last landing's body
            // shift: a femur whose goal moved this tick may lag it by as
            // much, and its error reads up to that much too low going one
            // way, too high the other. (Swinging forward and down they
            // hold still but for their own presses of a unit or two.)
            let lifting = matches!(self.stage, Stage::Up { .. });
            let goal_step = previous_goals[i]
                .filter(|_| lifting)
                .map_or(0.0, |g| f64::from(femur.goal_units) - f64::from(g));
            let (reads_low_by, reads_high_by) = ((-goal_step).max(0.0), goal_step.max(0.0));
            let default = f64::from(calibration.default_error_units[i]).max(1.0);
            let pressing = self.stance_load.pressing == Some(leg);
            // A reading under goals older than the last press step has not
            // felt it: it may still end the press (the foot was loaded
            // before it), and it presses on, but by one step only, so a
            // foot is at most one step past the reading that finds it
            // loaded. (Waiting for a reading under the new goals, at the
            // bus's tick of lag, pressed a millimetre every second tick:
            // a foot 7 mm high stood on nothing for 14 ticks.)
            let stale = pressing && state.command_tick < self.stance_load.pressed_at_tick;
            let action = if pressing && error - reads_high_by >= LOADED_SHARE * default {
                self.stance_load.pressing = None;
                self.stance_load.presses += 1;
                "loaded: press ends"
            } else {
                let unloaded = error + reads_low_by <= UNLOADED_SHARE * default;
                // A foot given up on waits for its next landing.
                let free = self.stance_load.pressing.is_none()
                    && self.stance_load.pressed_m[i] + PRESS_STEP_M <= MAX_PRESS_M + 1e-9;
                if (pressing || (unloaded && free)) && error + reads_low_by < LOADED_SHARE * default
                {
                    // Well clear of the ground (an error under 0): two steps,
                    // which reach the ground in half the ticks (at friction 0.8,
                    // flat ground, nominal world: fewer than five feet in 27 %
                    // of the ticks against 31 % with one).
                    let steps = if error + reads_low_by < 0.0 && !stale {
                        2.0
                    } else {
                        1.0
                    };
                    if self.press(leg, state.tick, steps) {
                        "pressed"
                    } else {
                        "no room to press: given up"
                    }
                } else if unloaded {
                    // Another foot is being pressed: this one is read again
                    // (friction 0.8, flat: 35 % -> 31 % of the ticks below
                    // five feet; it used to wait for the next swing).
                    self.stance_load.probed[i] = false;
                    if self.stance_load.pressing.is_some() {
                        "unloaded, another pressed: read again"
                    } else {
                        "unloaded, given up until it lands"
                    }
                } else if error <= UNLOADED_SHARE * default {
                    // It would be unloaded but for the lag its moving goal
                    // may leave: unknown, not loaded. Read again once the
                    // goals hold still (blocks, nominal world: LF read -1
                    // as RR lifted, was taken for loaded and stood on
                    // nothing through the whole swing, 24 ticks).
                    self.stance_load.probed[i] = false;
                    "light under a moving goal: read again"
                } else {
                    "loaded"
                }
            };
            self.events.push(PlannerEvent::StanceFelt {
                tick: state.tick,
                leg,
                femur_error_units: error,
                pressed_m: self.stance_load.pressed_m[i],
                action,
            });
        }
        // Every standing femur has had its turn: round again. A foot read
        // loaded early in a swing may lose its load later in it, as the
        // swing foot goes down or the body settles (blocks, nominal world:
        // 171 of 364 ticks below five feet had a foot last read loaded).
        if LegId::ALL.into_iter().all(|l| {
            let i = l.index();
            swing[i] || self.stance_load.probed[i] || self.stance_load.is_awaited(i)
        }) {
            self.stance_load.probed = [false; NUM_LEGS];
        }
    }

    /// Lowers standing `leg`'s foot `step_m` (true) if that keeps it within
    /// its `MAX_PRESS_M` since landing, above the deepest a foot may go and
    /// within reach; counts it against that centimetre and leaves the foot
    /// out of this step's odometry fit (its goal moved while it stood).
    /// A carried shift's held feet are the caller's to lower.
    fn lower_standing_foot(&mut self, leg: LegId, step_m: f64) -> bool {
        let i = leg.index();
        let next = self.feet[i] - Vector3::new(0.0, 0.0, step_m);
        let floor = self.stance[i].z - self.config.max_depth_m;
        let within = self.stance_load.pressed_m[i] + step_m <= MAX_PRESS_M + 1e-9
            && next.z >= floor
            && self.robot.leg_geometry(leg).inverse(&next).is_ok();
        if within {
            self.feet[i] = next;
            self.stance_load.pressed_m[i] += step_m;
            self.odometry.pressed_mask |= 1 << i;
        }
        within
    }

    /// Lowers `leg`'s foot a press step (true), or gives up on it.
    fn press(&mut self, leg: LegId, tick: u64, steps: f64) -> bool {
        let i = leg.index();
        let room = MAX_PRESS_M - self.stance_load.pressed_m[i];
        let step_m = (steps * PRESS_STEP_M).min(room.max(PRESS_STEP_M));
        let within = self.lower_standing_foot(leg, step_m);
        if within {
            // Lifting, the standing feet follow the carried shift: the
            // press goes into the feet it holds in the world.
            if let Stage::Up { carry: Some(c), .. } = &mut self.stage {
                c.feet[i].z -= step_m;
            }
            self.stance_load.pressing = Some(leg);
            self.stance_load.pressed_at_tick = tick;
        } else {
            self.stance_load.pressing = None;
            self.stance_load.presses_given_up += 1;
        }
        within
    }

    /// The pentapod's lone middle leg beginning its lift: the middle foot
    /// across from it goes `PRE_PRESS_M` down with the lift's first tick
    /// (a tick before it only where the lift does not carry a shift), in
    /// the feet a carried shift holds too. A rigid body on five equal springs hands the lifted
    /// load on as a plane over the feet that carries it at the lifted
    /// foot: for RM's lift LM gets -0.18 of it, LF and LR about nothing,
    /// RF and RR 0.60 each. And the middle feet stand lightest, under
    /// their share (the stand check: 2.2 N against 3.7 for the corners):
    /// over eleven flat worlds the most common foot to let go below five feet
    /// was the middle one across from a middle leg's lift (191 of 518
    /// ticks), in the first ticks of it, before a reading shows it light
    /// at two reads a tick. Pressed as the lift begins, it stays down. The
    /// N=20 benchmark at 2 reads against cdc5da8: on flat ground the trials
    /// that kept five feet throughout went from 2 to 6, ticks below five
    /// feet 3.5 -> 2.2 % at the same median speed (the nominal world 2.07
    /// -> 2.04 cm/s); fewer such ticks on every other terrain but the turn
    /// course (the same); trials over half of stall 8 -> 7 off flat ground;
    /// the stairs' trials on two feet for a moment 8 -> 2, the blocks'
    /// 12 -> 13, one rough world now; the heaviest landing 0.454 -> 0.499.
    /// (A reading of this foot under the pressed goal that the femur has
    /// not yet followed could show the press as load and be taken for
    /// loaded. Measured on flat worlds 1-20, the ground truth at the tick
    /// of each first reading of the pre-pressed foot: 380 read loaded
    /// carried 0.5 N or more, 32 read loaded carried less, all but one of
    /// them 0.1-0.5 N (touching, so still support), 28 read light and were
    /// pressed. So the blind spot is small, and left alone.) Pressing every foot
    /// the lift unloads by its share instead (up to 3 mm): on flat ground
    /// 1 trial on five feet throughout, and on the blocks a landing at
    /// 0.77 of stall.
    pub(super) fn pre_press_across(&mut self, carry: Option<&mut CarriedShift>) {
        if self.pattern != Pattern::Pentapod || !self.senses() || self.to_stance.is_some() {
            return;
        }
        let across = {
            let mut lifting = members(&self.swing);
            match (lifting.next(), lifting.next()) {
                (Some(LegId::LM), None) => LegId::RM,
                (Some(LegId::RM), None) => LegId::LM,
                _ => return,
            }
        };
        if !self.lower_standing_foot(across, PRE_PRESS_M) {
            return;
        }
        // (`press` finds the carried shift in the stage; this lift's stage
        // is not made yet.)
        if let Some(c) = carry {
            c.feet[across.index()].z -= PRE_PRESS_M;
        }
        self.stance_load.pre_presses += 1;
    }

    /// A new swing: every standing femur gets its turn again.
    pub(super) fn new_swing_for_stance_load(&mut self) {
        self.stance_load.probed = [false; NUM_LEGS];
        self.stance_load.awaited = [None; NUM_LEGS];
        self.stance_load.pressing = None;
    }

    /// `leg` has landed: its foot may be pressed afresh.
    pub(super) fn landed_for_stance_load(&mut self, leg: LegId) {
        self.stance_load.pressed_m[leg.index()] = 0.0;
    }
}

fn horizontal_distance(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.xy() - b.xy()).norm()
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::super::*;
    use super::*;

    /// A calibrated adaptive planner with LF swinging forward.
    fn swinging_forward() -> Planner {
        let robot = RobotModel::default();
        let mut p = Planner::new(robot, GaitConfig::new(GaitKind::Adaptive));
        p.swing = pattern::set_of(&[LegId::LF]);
        p.stage = Stage::Forward {
            from: p.feet,
            ticks: 4,
            done: 0,
        };
        p
    }

    /// A state at the planner's feet with `errors` on the femurs read,
    /// under goals that include the last press.
    fn femurs_read(p: &Planner, errors: &[(LegId, i32)]) -> ServoState {
        let mut s = femurs_read_at(p, p.stance_load.pressed_at_tick + 1, errors);
        s.command_tick = s.tick - 1;
        s
    }

    /// A planner of `kind` whose group `group_pos` has just begun to lift.
    fn lifting(kind: GaitKind, group_pos: usize) -> Planner {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(kind));
        p.group_pos = group_pos;
        p.stage = p.begin_up();
        p
    }

    #[test]
    fn a_lone_middle_leg_lifting_presses_the_middle_foot_across_first() {
        let stance = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Adaptive)).feet;
        // The pentapod's third group is LM, its sixth RM.
        for (group_pos, across) in [(2, LegId::RM), (5, LegId::LM)] {
            let p = lifting(GaitKind::Adaptive, group_pos);
            for leg in LegId::ALL {
                let i = leg.index();
                let dz = stance[i].z - p.feet[i].z;
                if leg == across {
                    assert!((dz - PRE_PRESS_M).abs() < 1e-12, "{leg}: {dz}");
                    assert!((p.stance_load.pressed_m[i] - PRE_PRESS_M).abs() < 1e-12);
                    assert_ne!(p.odometry.pressed_mask & (1 << i), 0);
                } else if !p.swing[i] {
                    assert_eq!(dz, 0.0, "{leg}");
                }
            }
            assert_eq!(p.pre_presses(), 1);
            // Only the press is made: the foot is not held for readings.
            assert_eq!(p.stance_load.pressing, None);
        }
    }

    #[test]
    fn corner_lifts_groups_open_loop_gaits_and_a_foot_out_of_press_room_are_not_pressed() {
        // LF, a corner leg; the ripple's pair; the open-loop pentapod.
        for (kind, group_pos) in [
            (GaitKind::Adaptive, 0),
            (GaitKind::Ripple, 1),
            (GaitKind::Regular, 2),
        ] {
            let p = lifting(kind, group_pos);
            assert_eq!(p.pre_presses(), 0, "{kind:?}");
            assert_eq!(p.stance_load.pressed_m, [0.0; NUM_LEGS], "{kind:?}");
        }
        // RM already pressed 9 mm since its landing: 2 more would pass the
        // centimetre a foot may be pressed.
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Adaptive));
        p.stance_load.pressed_m[LegId::RM.index()] = 0.009;
        let before = p.feet[LegId::RM.index()];
        p.group_pos = 2;
        p.stage = p.begin_up();
        assert_eq!(p.feet[LegId::RM.index()], before);
        assert_eq!(p.pre_presses(), 0);
    }

    #[test]
    fn the_spare_read_goes_to_the_standing_foot_farthest_from_the_swing_foot() {
        let mut p = swinging_forward();
        // From LF, RR is farthest (the diagonal), then RM.
        assert_eq!(
            p.stance_probe_read(),
            Some(joint_index(LegId::RR, JointKind::Femur) as u8)
        );
        p.feel_stance(&femurs_read(&p, &[(LegId::RR, 3)]), Some(&calibration()));
        assert_eq!(
            p.stance_probe_read(),
            Some(joint_index(LegId::RM, JointKind::Femur) as u8)
        );
        // Going down, the probes go on where they were.
        p.stage = Stage::Down {
            since_tick: 0,
            landed: [false; NUM_LEGS],
        };
        assert_eq!(
            p.stance_probe_read(),
            Some(joint_index(LegId::RM, JointKind::Femur) as u8)
        );
        // Asked for, a femur is not asked for again before its reading
        // comes: the next farthest is (LR, beside RR across the body).
        p.stance_probe_asked();
        assert_eq!(
            p.stance_probe_read(),
            Some(joint_index(LegId::LR, JointKind::Femur) as u8)
        );
        // Every standing femur read: the next round starts, farthest first.
        p.feel_stance(
            &femurs_read(
                &p,
                &[
                    (LegId::RM, 3),
                    (LegId::LR, 3),
                    (LegId::LM, 3),
                    (LegId::RF, 3),
                ],
            ),
            Some(&calibration()),
        );
        assert_eq!(p.stance_load.probed, [false; NUM_LEGS]);
        assert_eq!(
            p.stance_probe_read(),
            Some(joint_index(LegId::RR, JointKind::Femur) as u8)
        );
        // A foot being pressed is read right after the swing femur.
        p.stance_load.pressing = Some(LegId::RM);
        assert_eq!(
            p.swing_reads()[..2],
            [
                joint_index(LegId::LF, JointKind::Femur) as u8,
                joint_index(LegId::RM, JointKind::Femur) as u8
            ]
        );
    }

    #[test]
    fn a_standing_femur_whose_reading_never_comes_is_asked_for_again() {
        // Through the bus at 16 ms a tick whose second read does not fit
        // before its deadline reads the swing femur alone, and the standing
        // femur asked for is never read. Waited for until the next swing,
        // five such ticks left none to ask for, and the stance went unfelt.
        let mut p = swinging_forward();
        let rr = joint_index(LegId::RR, JointKind::Femur) as u8;
        let mut asked = Vec::new();
        for tick in 1..=8 {
            p.feel_stance(&femurs_read_at(&p, tick, &[]), Some(&calibration()));
            let probe = p.stance_probe_read();
            assert!(probe.is_some(), "tick {tick}: no standing femur to ask for");
            p.stance_probe_asked();
            asked.push(probe.unwrap());
        }
        // RR, farthest from LF, first; unread three ticks on, asked again.
        assert_eq!(asked[0], rr);
        assert_ne!(asked[1], rr);
        assert_ne!(asked[2], rr);
        assert_eq!(asked[3], rr);
        // A reading that comes in time (the tick after the next, under the
        // pipeline delay) ends the wait: it is not asked for again this
        // round.
        let mut p = swinging_forward();
        p.feel_stance(&femurs_read_at(&p, 1, &[]), Some(&calibration()));
        p.stance_probe_asked();
        p.feel_stance(&femurs_read_at(&p, 2, &[]), Some(&calibration()));
        p.stance_probe_asked();
        p.feel_stance(
            &femurs_read_at(&p, 3, &[(LegId::RR, 3)]),
            Some(&calibration()),
        );
        for tick in 4..=6 {
            assert_ne!(p.stance_probe_read(), Some(rr), "tick {tick}");
            p.stance_probe_asked();
            p.feel_stance(&femurs_read_at(&p, tick, &[]), Some(&calibration()));
        }
    }

    #[test]
    fn an_unloaded_standing_foot_goes_down_a_step_per_reading_until_its_femur_shows_load() {
        let mut p = swinging_forward();
        let rr = LegId::RR.index();
        let z0 = p.feet[rr].z;
        // Calibrated at 2 units: 0.8 or less is unloaded, 1 or more loaded.
        p.feel_stance(&femurs_read(&p, &[(LegId::RR, 0)]), Some(&calibration()));
        assert_eq!(p.stance_load.pressing, Some(LegId::RR));
        assert!((p.feet[rr].z - (z0 - PRESS_STEP_M)).abs() < 1e-12);
        // Leg odometry leaves the pressed foot out of its next fit.
        assert_eq!(p.odometry.pressed_mask, 1 << rr);
        // Not read this tick: it waits.
        p.feel_stance(&femurs_read(&p, &[]), Some(&calibration()));
        assert!((p.feet[rr].z - (z0 - PRESS_STEP_M)).abs() < 1e-12);
        // Read under goals older than the press, well clear of the ground:
        // one step on, not two (it has not felt the last one).
        let mut stale = femurs_read(&p, &[(LegId::RR, -2)]);
        stale.command_tick = p.stance_load.pressed_at_tick - 1;
        p.feel_stance(&stale, Some(&calibration()));
        assert!((p.feet[rr].z - (z0 - 2.0 * PRESS_STEP_M)).abs() < 1e-12);
        // Still light: another step (being pressed, under the loaded share).
        p.feel_stance(&femurs_read(&p, &[(LegId::RR, 0)]), Some(&calibration()));
        assert!((p.feet[rr].z - (z0 - 3.0 * PRESS_STEP_M)).abs() < 1e-12);
        // Loaded, even under older goals: the press ends where it is.
        let mut stale = femurs_read(&p, &[(LegId::RR, 1)]);
        stale.command_tick = p.stance_load.pressed_at_tick - 1;
        p.feel_stance(&stale, Some(&calibration()));
        assert_eq!(p.stance_load.pressing, None);
        assert_eq!(p.stance_load.presses, 1);
        assert!((p.feet[rr].z - (z0 - 3.0 * PRESS_STEP_M)).abs() < 1e-12);
        // A loaded foot read later is left alone; the swing leg never pressed.
        p.feel_stance(
            &femurs_read(&p, &[(LegId::RR, 3), (LegId::LF, -20)]),
            Some(&calibration()),
        );
        assert_eq!(p.stance_load.pressing, None);
        assert!((p.feet[LegId::LF.index()].z - p.stance[0].z).abs() < 1e-12);
    }

    #[test]
    fn a_foot_well_clear_of_the_ground_goes_down_two_steps_and_one_read_meanwhile_waits() {
        let mut p = swinging_forward();
        let (rr, rm) = (LegId::RR.index(), LegId::RM.index());
        let (z_rr, z_rm) = (p.feet[rr].z, p.feet[rm].z);
        // RR at -2 units: two steps. RM, read unloaded while RR is pressed,
        // stays where it is and is read again.
        p.feel_stance(&femurs_read(&p, &[(LegId::RR, -2)]), Some(&calibration()));
        assert!((p.feet[rr].z - (z_rr - 2.0 * PRESS_STEP_M)).abs() < 1e-12);
        p.feel_stance(&femurs_read(&p, &[(LegId::RM, 0)]), Some(&calibration()));
        assert_eq!(p.feet[rm].z, z_rm);
        assert!(!p.stance_load.probed[rm]);
        // RR loaded: RM's turn when it is read again.
        p.feel_stance(&femurs_read(&p, &[(LegId::RR, 2)]), Some(&calibration()));
        p.stance_load.probed[rr] = true;
        assert_eq!(
            p.stance_probe_read(),
            Some(joint_index(LegId::RM, JointKind::Femur) as u8)
        );
        p.feel_stance(&femurs_read(&p, &[(LegId::RM, 0)]), Some(&calibration()));
        assert!((p.feet[rm].z - (z_rm - PRESS_STEP_M)).abs() < 1e-12);
    }

    #[test]
    fn a_foot_that_finds_no_ground_within_a_centimetre_is_given_up() {
        let mut p = swinging_forward();
        let rr = LegId::RR.index();
        let z0 = p.feet[rr].z;
        for _ in 0..20 {
            p.feel_stance(&femurs_read(&p, &[(LegId::RR, -2)]), Some(&calibration()));
        }
        assert!((p.feet[rr].z - (z0 - MAX_PRESS_M)).abs() < 1e-9);
        assert_eq!(p.stance_load.presses_given_up, 1);
        // Landing again lets it be pressed afresh.
        p.landed_for_stance_load(LegId::RR);
        assert_eq!(p.stance_load.pressed_m[rr], 0.0);
    }

    #[test]
    fn only_one_foot_is_pressed_at_a_time_and_none_by_the_open_loop_gait() {
        let mut p = swinging_forward();
        p.feel_stance(
            &femurs_read(&p, &[(LegId::RR, 0), (LegId::RM, 0)]),
            Some(&calibration()),
        );
        let pressed: Vec<LegId> = LegId::ALL
            .into_iter()
            .filter(|l| p.stance_load.pressed_m[l.index()] > 0.0)
            .collect();
        assert_eq!(pressed.len(), 1);
    }

    #[test]
    fn lifting_a_femur_the_body_shift_moves_is_judged_with_its_lag_and_pressed_in_the_shift() {
        let mut p = swinging_forward();
        let rm = LegId::RM.index();
        let carry = CarriedShift {
            feet: p.feet,
            rotation: UnitQuaternion::identity(),
            origin: Vector3::new(0.01, 0.0, 0.0),
            ticks: 4,
            lift_delay: 0,
            stopped: false,
        };
        p.stage = Stage::Up {
            from: p.feet,
            ticks: 4,
            done: 1,
            carry: Some(Box::new(carry)),
        };
        assert!(p.stance_probe_read().is_some());
        let mut before = femurs_read(&p, &[]);
        p.feel_stance(&before, Some(&calibration()));
        // RM's goal stepped 3 units down since: a reading of 0 may be 3
        // units of lag on a loaded femur, and it is left alone.
        let femur = joint_index(LegId::RM, JointKind::Femur);
        let mut moved = femurs_read(&p, &[(LegId::RM, 0)]);
        moved.servos[femur].goal_units = before.servos[femur].goal_units - 3;
        moved.servos[femur].present_units = moved.servos[femur].goal_units;
        let feet = p.feet;
        p.feel_stance(&moved, Some(&calibration()));
        assert_eq!(p.feet, feet);
        // Light only without that allowance: not known to be loaded either,
        // so it is read again.
        assert!(!p.stance_load.probed[rm]);
        // Read -3 at the same goal step: unloaded however it lagged. The
        // press goes into the feet the shift holds, too.
        before.servos[femur].goal_units = moved.servos[femur].goal_units;
        p.feel_stance(&before, Some(&calibration()));
        moved.servos[femur].goal_units -= 3;
        moved.servos[femur].present_units = moved.servos[femur].goal_units + 3;
        p.feel_stance(&moved, Some(&calibration()));
        assert!((p.feet[rm].z - (feet[rm].z - PRESS_STEP_M)).abs() < 1e-12);
        let Stage::Up { carry: Some(c), .. } = &p.stage else {
            panic!("still lifting");
        };
        assert!((c.feet[rm].z - (feet[rm].z - PRESS_STEP_M)).abs() < 1e-12);
    }

    #[test]
    fn a_ripple_foot_its_pair_lifted_off_is_pressed() {
        // LF and RR lift together; RM, read light as they go, is pressed.
        let robot = RobotModel::default();
        let mut p = Planner::new(robot, GaitConfig::new(GaitKind::Ripple));
        p.swing = pattern::set_of(&[LegId::LF, LegId::RR]);
        p.stage = Stage::Up {
            from: p.feet,
            ticks: 6,
            done: 1,
            carry: None,
        };
        assert!(p.stance_is_felt());
        let (rm, rr) = (LegId::RM.index(), LegId::RR.index());
        let feet = p.feet;
        // RR, lifting, reads as light as RM: it is not pressed.
        p.feel_stance(
            &femurs_read(
                &p,
                &[
                    (LegId::LM, 3),
                    (LegId::LR, 3),
                    (LegId::RM, 0),
                    (LegId::RR, 0),
                ],
            ),
            Some(&calibration()),
        );
        assert_eq!(p.stance_load.pressing, Some(LegId::RM));
        assert!((p.feet[rm].z - (feet[rm].z - PRESS_STEP_M)).abs() < 1e-12);
        assert_eq!(p.feet[rr], feet[rr]);
        assert_eq!(p.stance_load.pressed_m[rr], 0.0);
        // The foot pressed is read right after the pair's femurs, ahead of
        // the standing femurs before it in the list (LM, LR, RF).
        assert_eq!(
            p.swing_reads()[..3],
            [
                joint_index(LegId::LF, JointKind::Femur) as u8,
                joint_index(LegId::RR, JointKind::Femur) as u8,
                joint_index(LegId::RM, JointKind::Femur) as u8
            ]
        );
    }

    #[test]
    fn the_open_loop_gait_presses_no_foot() {
        let robot = RobotModel::default();
        let mut regular = Planner::new(robot, GaitConfig::new(GaitKind::Regular));
        regular.swing = pattern::set_of(&[LegId::LF]);
        regular.stage = Stage::Forward {
            from: regular.feet,
            ticks: 4,
            done: 0,
        };
        let z0 = regular.feet[LegId::RR.index()].z;
        regular.feel_stance(
            &femurs_read(&regular, &[(LegId::RR, 0)]),
            Some(&calibration()),
        );
        assert_eq!(regular.stance_probe_read(), None);
        assert_eq!(regular.feet[LegId::RR.index()].z, z0);
    }
}

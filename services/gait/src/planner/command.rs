//! Walk commands: the velocity an operator asks for becomes, at each step
//! boundary, the body motion of one leg cycle (a step vector and a turn),
//! scaled down to what the legs can reach; stop, sit and stand hold the
//! feet where they are and move the body straight down or up.
//!
//! With no command ever received the gait walks straight ahead at its
//! default pace: a stride of `stride_m` per cycle and no turn, exactly as
//! before commands existed.

use super::{Planner, Stage, Step};
use hexapod_ipc::messages::{GaitMode, NEVER, WalkCommand, WalkMode, WalkStatus};
use hexapod_model::TICK_S;
use hexapod_model::legs::{LegId, NUM_LEGS};
use nalgebra::{Rotation3, UnitQuaternion, Vector2, Vector3};

/// The body motion of one whole leg cycle (every leg stepping once), in the
/// body frame: each swing foot is placed half of it ahead of its stance
/// point, and the pentapod's body makes a sixth of it per step (the
/// leveller's pose a twelfth of it ahead of the feet's centroid, see
/// `Pattern::lead_fraction`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleMotion {
    pub step_m: Vector2<f64>,
    pub turn_rad: f64,
}

impl CycleMotion {
    /// Where a swing foot goes (x and y) for stance point `stance`: half the
    /// cycle's motion ahead, so that it ends the cycle as far behind.
    pub fn aim(&self, stance: &Vector3<f64>) -> Vector3<f64> {
        let turned = Rotation3::from_axis_angle(&Vector3::z_axis(), self.turn_rad / 2.0) * stance;
        turned + Vector3::new(self.step_m.x, self.step_m.y, 0.0) / 2.0
    }

    /// Longest distance any stance foot travels in the body frame over one
    /// cycle: from its aim to as far behind.
    fn longest_foot_travel_m(&self, stance: &[Vector3<f64>; NUM_LEGS]) -> f64 {
        let back = CycleMotion {
            step_m: -self.step_m,
            turn_rad: -self.turn_rad,
        };
        stance
            .iter()
            .map(|s| (self.aim(s) - back.aim(s)).norm())
            .fold(0.0, f64::max)
    }

    /// This motion, scaled down uniformly so that no foot travels further
    /// than `max_travel_m` in a cycle.
    pub fn within_reach(self, stance: &[Vector3<f64>; NUM_LEGS], max_travel_m: f64) -> Self {
        let travel = self.longest_foot_travel_m(stance);
        if travel <= max_travel_m + 1e-9 || travel <= 0.0 {
            return self;
        }
        // The travel grows about linearly with a uniform scale; a few
        // rounds make it exact to well under a millimetre.
        let mut scaled = self;
        for _ in 0..4 {
            let t = scaled.longest_foot_travel_m(stance);
            if t <= max_travel_m + 1e-9 {
                break;
            }
            let k = max_travel_m / t;
            scaled = CycleMotion {
                step_m: scaled.step_m * k,
                turn_rad: scaled.turn_rad * k,
            };
        }
        scaled
    }
}

/// `motion` with the trim's turn for its forward travel added: a turn
/// like any commanded one, so the swing aims, the body shifts and heading
/// hold's target all have it. Forward and signed: a coxa off its
/// calibration turns its foot's stance path, and the turn that gives the
/// body follows the path's direction (backwards the other way); sideways
/// travel turns the body by another amount, which no straight walk
/// measures.
fn trimmed(motion: CycleMotion, yaw_trim_rad_per_m: f64) -> CycleMotion {
    CycleMotion {
        turn_rad: motion.turn_rad + yaw_trim_rad_per_m * motion.step_m.x,
        ..motion
    }
}

/// The commands received and what is in force.
#[derive(Debug, Clone)]
pub struct Steering {
    /// The latest valid command (applied at the next step boundary).
    latest: Option<WalkCommand>,
    /// The command applied at the last boundary.
    in_force: Option<WalkCommand>,
    /// The cycle motion in force.
    pub motion: CycleMotion,
    /// The velocity that motion stands for (after scaling), body frame.
    pub velocity: (f64, f64, f64),
    /// Ticks of the last leg steps, smoothed: turns velocities into motions.
    step_ticks: f64,
    /// Tick of the last step boundary.
    boundary_tick: Option<u64>,
    /// The tick being planned.
    pub(super) now_tick: u64,
    /// Turn added per metre of the body's travel (the robot file's
    /// `trim.yaw_deg_per_m`, see `hexapod_model::robot::Trim`).
    yaw_trim_rad_per_m: f64,
}

/// Sitting, the lowest foot is this far below the coxa plane: the 4 cm
/// body plate's underside 3 cm above the ground, clear of it even with the
/// servos' compliance (the health stop's rest goes down to 1 cm).
const SIT_FOOT_DEPTH_M: f64 = 0.05;

/// Smoothing of the measured step duration (fraction of a new step taken).
const STEP_TIME_SMOOTHING: f64 = 0.3;

impl Steering {
    /// The default walk: `stride_m` straight ahead a cycle, with the trim's
    /// turn, kept within the reach of the feet at `stance` as a commanded
    /// walk is (a trimmed walk turns, and its feet travel further).
    pub fn new(
        stride_m: f64,
        nominal_step_ticks: f64,
        yaw_trim_rad_per_m: f64,
        stance: &[Vector3<f64>; NUM_LEGS],
    ) -> Self {
        let straight = CycleMotion {
            step_m: Vector2::new(stride_m, 0.0),
            turn_rad: 0.0,
        };
        let mut steering = Self {
            latest: None,
            in_force: None,
            motion: straight,
            velocity: (0.0, 0.0, 0.0),
            step_ticks: nominal_step_ticks,
            boundary_tick: None,
            now_tick: 0,
            yaw_trim_rad_per_m,
        };
        steering.set_motion(trimmed(straight, yaw_trim_rad_per_m).within_reach(stance, stride_m));
        steering
    }

    /// Puts `motion` in force, and the velocity it stands for at the pace
    /// of the last steps.
    fn set_motion(&mut self, motion: CycleMotion) {
        let cycle_s = self.cycle_s();
        self.motion = motion;
        self.velocity = (
            motion.step_m.x / cycle_s,
            motion.step_m.y / cycle_s,
            motion.turn_rad / cycle_s,
        );
    }

    /// A command received; one already applied (same `seq`) changes nothing.
    pub fn receive(&mut self, command: WalkCommand) {
        self.latest = Some(command);
    }

    /// The `seq` of the command in force, or [`NEVER`].
    pub fn seq_in_force(&self) -> u64 {
        self.in_force.map_or(NEVER, |c| c.seq)
    }

    /// Duration of one leg cycle at the pace of the last steps.
    pub fn cycle_s(&self) -> f64 {
        self.step_ticks * TICK_S * NUM_LEGS as f64
    }

    /// What the latest command asks for: `None` while none came (walk on
    /// at the default pace).
    fn wanted(&self) -> Option<WalkMode> {
        let c = self.latest?;
        Some(match c.mode() {
            Ok(WalkMode::Walk) if c.vx_m_s == 0.0 && c.vy_m_s == 0.0 && c.yaw_rate_rad_s == 0.0 => {
                WalkMode::Stop
            }
            Ok(mode) => mode,
            // `receive` takes checked commands only.
            Err(_) => WalkMode::Stop,
        })
    }
}

impl Planner {
    /// A step has ended: the latest command takes effect. Returns the stage
    /// to hold in when it asks to stop, sit or stand.
    pub(super) fn at_step_boundary(&mut self) -> Option<Stage> {
        let now = self.steering.now_tick;
        if let Some(last) = self.steering.boundary_tick {
            let ticks = now.saturating_sub(last) as f64;
            let s = &mut self.steering;
            s.step_ticks += STEP_TIME_SMOOTHING * (ticks - s.step_ticks);
        }
        self.steering.boundary_tick = Some(now);
        let command = self.steering.latest?;
        self.steering.in_force = Some(command);
        match self.steering.wanted()? {
            WalkMode::Walk => {
                self.apply_velocity(&command);
                None
            }
            WalkMode::Stop | WalkMode::Sit | WalkMode::Stand => Some(Stage::Still {
                lowered_m: 0.0,
                settled: false,
            }),
        }
    }

    /// Whether the next step boundary will hold the walk (a stop, sit or
    /// stand is wanted), without making it one.
    pub(super) fn boundary_would_stop(&self) -> bool {
        matches!(
            self.steering.wanted(),
            Some(WalkMode::Stop | WalkMode::Sit | WalkMode::Stand)
        )
    }

    /// Standing in the default stance, ready: the first boundary, where a
    /// command already received takes effect (a stop before the first step).
    pub(super) fn start_walking(&mut self) -> Stage {
        self.at_step_boundary()
            .unwrap_or_else(|| self.restart_pattern())
    }

    /// The cycle motion for a commanded velocity, within the legs' reach.
    fn apply_velocity(&mut self, command: &WalkCommand) {
        let cycle_s = self.steering.cycle_s();
        let wanted = CycleMotion {
            step_m: Vector2::new(f64::from(command.vx_m_s), f64::from(command.vy_m_s)) * cycle_s,
            turn_rad: f64::from(command.yaw_rate_rad_s) * cycle_s,
        };
        let motion = trimmed(wanted, self.steering.yaw_trim_rad_per_m)
            .within_reach(&self.stance, self.config.stride_m);
        self.steering.set_motion(motion);
    }

    /// Standing still, every foot down: a sit lowers the body
    /// `rest_step_m` a tick until its lowest foot is `SIT_FOOT_DEPTH_M`
    /// below it (or a foot reaches a limit), a stand or a walk raises it
    /// back first; a walk then starts the next leg's step.
    pub(super) fn still(&mut self, lowered_m: f64, settled: bool) -> Step {
        let wanted = self.steering.wanted();
        self.steering.in_force = self.steering.latest;
        let sit = wanted == Some(WalkMode::Sit);
        let cfg = self.config;
        let dz = if sit {
            let lowest_z = self.feet.iter().map(|f| f.z).fold(f64::INFINITY, f64::min);
            (-lowest_z - SIT_FOOT_DEPTH_M).clamp(0.0, cfg.rest_step_m)
        } else {
            -lowered_m.min(cfg.rest_step_m)
        };
        if dz.abs() > 1e-12 && !(sit && settled) {
            let moved: [Vector3<f64>; NUM_LEGS] =
                std::array::from_fn(|i| self.feet[i] + Vector3::new(0.0, 0.0, dz));
            let reachable = LegId::ALL.iter().all(|&l| {
                self.robot
                    .leg_geometry(l)
                    .inverse(&moved[l.index()])
                    .is_ok()
            });
            if reachable {
                self.feet = moved;
                return Step::to(Stage::Still {
                    lowered_m: lowered_m + dz,
                    settled: false,
                });
            }
            if sit {
                // A foot at its limit: the body sits this high.
                return Step::to(Stage::Still {
                    lowered_m,
                    settled: true,
                });
            }
        }
        match wanted {
            Some(WalkMode::Walk) if lowered_m.abs() < 1e-9 => {
                if let Some(command) = self.steering.latest {
                    self.apply_velocity(&command);
                }
                self.steering.boundary_tick = Some(self.steering.now_tick);
                Step::to(self.begin_up())
            }
            _ => Step::to(Stage::Still {
                lowered_m,
                settled: sit,
            }),
        }
    }

    /// The body's turn in this step: its group's share of the cycle's
    /// turn (a sixth for the pentapod, a third for the ripple, half for
    /// the tripod, as the open-loop gaits' shifts take it). With heading
    /// hold, plus its correction.
    pub(super) fn step_turn(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.step_turn_rad())
            * self.heading_correction()
    }

    /// The commanded part of `step_turn`, radians.
    pub(super) fn step_turn_rad(&self) -> f64 {
        self.steering.motion.turn_rad / self.pattern.groups().len() as f64
    }

    /// What the walk commands come to this tick, for the operator.
    pub fn walk_status(&self, tick: u64, mode: GaitMode) -> WalkStatus {
        let (cx, cy, cw) = self.steering.velocity;
        let (ax, ay, aw) = self.odometry.achieved_velocity();
        let walking = mode == GaitMode::Walking;
        WalkStatus {
            tick,
            command_seq: self.steering.seq_in_force(),
            commanded_vx_m_s: if walking { cx as f32 } else { 0.0 },
            commanded_vy_m_s: if walking { cy as f32 } else { 0.0 },
            commanded_yaw_rate_rad_s: if walking { cw as f32 } else { 0.0 },
            achieved_vx_m_s: ax as f32,
            achieved_vy_m_s: ay as f32,
            achieved_yaw_rate_rad_s: aw as f32,
            target_heading_rad: self.odometry.target_heading_rad as f32,
            estimated_heading_rad: self.odometry.estimated_heading_rad as f32,
            slipped_mask: self.odometry.slipped_mask,
            mode: mode.into(),
        }
    }

    /// Mode while still: sitting once the body is down (or going down).
    pub(super) fn still_mode(&self, lowered_m: f64) -> GaitMode {
        if lowered_m > 1e-9 || self.steering.wanted() == Some(WalkMode::Sit) {
            GaitMode::Sitting
        } else {
            GaitMode::Standing
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::*;
    use super::*;

    fn planner() -> Planner {
        Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Adaptive))
    }

    fn stance(p: &Planner) -> [Vector3<f64>; NUM_LEGS] {
        p.stance
    }

    #[test]
    fn with_no_command_a_foot_aims_half_a_stride_ahead_of_its_stance() {
        let p = planner();
        let s = p.stance[LegId::LF.index()];
        let aim = p.steering.motion.aim(&s);
        assert!((aim - (s + Vector3::new(p.config.stride_m / 2.0, 0.0, 0.0))).norm() < 1e-12);
        assert_eq!(p.steering.seq_in_force(), NEVER);
    }

    #[test]
    fn a_turn_places_each_foot_on_its_stance_circle_turned_by_half_the_cycle_turn() {
        let m = CycleMotion {
            step_m: Vector2::zeros(),
            turn_rad: 0.2,
        };
        // (0.2, 0.15) turned by 0.1 rad: (0.2 cos - 0.15 sin, 0.2 sin + 0.15 cos).
        let aim = m.aim(&Vector3::new(0.2, 0.15, -0.1));
        let (c, s) = (0.1f64.cos(), 0.1f64.sin());
        assert!((aim.x - (0.2 * c - 0.15 * s)).abs() < 1e-12);
        assert!((aim.y - (0.2 * s + 0.15 * c)).abs() < 1e-12);
        assert!((aim.z + 0.1).abs() < 1e-12);
        // Each group's step turns the body by its share of it: the
        // pentapod's six a cycle a sixth, the ripple's three a third, the
        // tripod's two half (each foot lands half the cycle's turn ahead
        // and must end it as far behind).
        for (kind, share) in [
            (GaitKind::Adaptive, 6.0),
            (GaitKind::Ripple, 3.0),
            (GaitKind::Tripod, 2.0),
        ] {
            let mut p = Planner::new(RobotModel::default(), GaitConfig::new(kind));
            p.steering.motion = m;
            assert!((p.step_turn_rad() - 0.2 / share).abs() < 1e-12, "{kind:?}");
            assert!(
                (p.step_turn().angle() - 0.2 / share).abs() < 1e-12,
                "{kind:?}"
            );
        }
    }

    #[test]
    fn a_motion_beyond_reach_is_scaled_down_to_the_longest_stride() {
        let p = planner();
        let fast = CycleMotion {
            step_m: Vector2::new(0.3, 0.1),
            turn_rad: 0.5,
        };
        let scaled = fast.within_reach(&stance(&p), 0.09);
        let travel = scaled.longest_foot_travel_m(&stance(&p));
        assert!((travel - 0.09).abs() < 1e-4, "{travel}");
        // Uniformly: the direction and the turn's share are kept.
        let k = scaled.step_m.x / 0.3;
        assert!((scaled.step_m.y - 0.1 * k).abs() < 1e-9);
        assert!((scaled.turn_rad - 0.5 * k).abs() < 1e-9);
        // A pure 9 cm step is just within reach.
        let straight = CycleMotion {
            step_m: Vector2::new(0.09, 0.0),
            turn_rad: 0.0,
        };
        assert_eq!(straight.within_reach(&stance(&p), 0.09), straight);
    }

    /// A planner whose robot file asks for a trim of `deg_per_m`.
    fn trimmed_planner(deg_per_m: f64) -> Planner {
        let mut robot = RobotModel::default();
        robot.trim.yaw_deg_per_m = deg_per_m;
        Planner::new(robot, GaitConfig::new(GaitKind::Adaptive))
    }

    #[test]
    fn a_trim_turns_the_default_walk_by_its_rate_times_the_stride() {
        // 2 deg/m over a 9 cm stride: 0.18 deg a cycle, 0.03 deg a step,
        // the stride scaled down 0.9 % so that the turning feet stay within
        // their reach.
        let p = trimmed_planner(2.0);
        let m = p.steering.motion;
        assert_eq!(m.step_m.y, 0.0);
        let stride = p.config.stride_m;
        assert!(
            m.step_m.x < stride && m.step_m.x > 0.99 * stride,
            "{}",
            m.step_m.x
        );
        assert!((m.turn_rad - 2f64.to_radians() * m.step_m.x).abs() < 1e-12);
        assert!(m.longest_foot_travel_m(&p.stance) <= stride + 1e-9);
        assert!((p.step_turn_rad() - m.turn_rad / 6.0).abs() < 1e-15);
        assert!((p.step_turn_rad() - 0.03f64.to_radians()).abs() < 0.01 * 0.03f64.to_radians());
        // Counter-clockwise for a positive trim, and reported with the
        // velocity in force; none without one, the stride whole.
        assert!(p.step_turn_rad() > 0.0);
        assert!((p.steering.velocity.2 - m.turn_rad / p.steering.cycle_s()).abs() < 1e-15);
        let untrimmed = planner();
        assert_eq!(untrimmed.steering.motion.turn_rad, 0.0);
        assert_eq!(untrimmed.steering.motion.step_m.x, stride);
        assert_eq!(untrimmed.steering.velocity.2, 0.0);
    }

    #[test]
    fn a_trim_follows_the_forward_travel_backwards_and_leaves_sideways_steps_alone() {
        let mut p = trimmed_planner(2.0);
        p.steering
            .receive(WalkCommand::walk(1, -0.005, 0.0, 0.0).unwrap());
        assert!(p.at_step_boundary().is_none());
        let m = p.steering.motion;
        assert!(m.step_m.x < 0.0);
        // Backwards the calibration turns the body the other way: so does
        // the trim.
        assert!((m.turn_rad - 2f64.to_radians() * m.step_m.x).abs() < 1e-12);
        assert!(m.turn_rad < 0.0);
        p.steering
            .receive(WalkCommand::walk(2, 0.0, 0.005, 0.0).unwrap());
        assert!(p.at_step_boundary().is_none());
        assert_eq!(p.steering.motion.turn_rad, 0.0);
    }

    #[test]
    fn a_trim_adds_to_a_commanded_turn_for_the_travel_and_not_to_a_turn_in_place() {
        let mut p = trimmed_planner(-1.5);
        p.steering
            .receive(WalkCommand::walk(1, 0.003, 0.004, 0.01).unwrap());
        assert!(p.at_step_boundary().is_none());
        let cycle_s = p.steering.cycle_s();
        // 5 mm/s over the cycle, within reach: -1.5 deg per metre of its
        // forward part.
        let travel_m = 0.005 * cycle_s;
        let m = p.steering.motion;
        assert!((m.step_m.norm() - travel_m).abs() < 1e-9);
        let expected = 0.01 * cycle_s - 1.5f64.to_radians() * 0.003 * cycle_s;
        // (The command carries f32: 0.01 rad/s is 2e-10 off.)
        assert!(
            (m.turn_rad - expected).abs() < 1e-7,
            "{} vs {expected}",
            m.turn_rad
        );
        // Turning on the spot travels nowhere: the trim adds nothing.
        p.steering
            .receive(WalkCommand::walk(2, 0.0, 0.0, 0.01).unwrap());
        assert!(p.at_step_boundary().is_none());
        assert!((p.steering.motion.turn_rad - 0.01 * p.steering.cycle_s()).abs() < 1e-7);
    }

    #[test]
    fn a_velocity_takes_effect_at_the_step_boundary_scaled_by_the_cycle_time() {
        let mut p = planner();
        p.steering
            .receive(WalkCommand::walk(1, 0.0, 0.005, 0.0).unwrap());
        // Not before the boundary.
        assert_eq!(p.steering.motion.step_m.y, 0.0);
        assert!(p.at_step_boundary().is_none());
        let cycle_s = p.steering.cycle_s();
        assert!((p.steering.motion.step_m.y - 0.005 * cycle_s).abs() < 1e-9);
        assert_eq!(p.steering.motion.step_m.x, 0.0);
        assert!((p.steering.velocity.1 - 0.005).abs() < 1e-9);
        assert_eq!(p.steering.seq_in_force(), 1);
    }

    #[test]
    fn stop_holds_the_feet_and_a_walk_starts_the_next_step() {
        let mut p = planner();
        p.steering
            .receive(WalkCommand::mode_only(1, WalkMode::Stop));
        let stage = p.at_step_boundary().expect("a stop holds");
        assert_eq!(
            stage,
            Stage::Still {
                lowered_m: 0.0,
                settled: false
            }
        );
        let feet = p.feet;
        let step = p.still(0.0, false);
        assert_eq!(p.feet, feet);
        assert!(matches!(step.next, Stage::Still { .. }));
        assert_eq!(p.still_mode(0.0), GaitMode::Standing);
        p.steering
            .receive(WalkCommand::walk(2, 0.01, 0.0, 0.0).unwrap());
        let step = p.still(0.0, false);
        assert!(matches!(step.next, Stage::Up { done: 0, .. }));
    }

    #[test]
    fn sit_lowers_the_body_feet_in_place_and_stand_raises_it_back() {
        let mut p = planner();
        let start = p.feet;
        p.steering.receive(WalkCommand::mode_only(1, WalkMode::Sit));
        let mut stage = p.at_step_boundary().unwrap();
        let mut ticks = 0;
        while let Stage::Still { lowered_m, settled } = stage {
            if settled || ticks > 200 {
                break;
            }
            stage = p.still(lowered_m, settled).next;
            ticks += 1;
        }
        let Stage::Still { lowered_m, .. } = stage else {
            panic!("{stage:?}")
        };
        assert_eq!(p.still_mode(lowered_m), GaitMode::Sitting);
        // 1 mm a tick, feet raised in the body frame, x and y kept.
        let lowest = p.feet.iter().map(|f| f.z).fold(f64::INFINITY, f64::min);
        assert!(lowered_m > 0.03, "sat {lowered_m} m in {ticks} ticks");
        assert!((-lowest - SIT_FOOT_DEPTH_M).abs() < 1e-9, "{lowest}");
        for (f, s) in p.feet.iter().zip(&start) {
            assert!((f.x - s.x).abs() < 1e-12 && (f.y - s.y).abs() < 1e-12);
            assert!((f.z - s.z - lowered_m).abs() < 1e-9);
        }
        p.steering
            .receive(WalkCommand::mode_only(2, WalkMode::Stand));
        let mut stage = Stage::Still {
            lowered_m,
            settled: true,
        };
        for _ in 0..200 {
            let Stage::Still { lowered_m, settled } = stage else {
                break;
            };
            stage = p.still(lowered_m, settled).next;
        }
        assert_eq!(
            stage,
            Stage::Still {
                lowered_m: 0.0,
                settled: false
            }
        );
        for (f, s) in p.feet.iter().zip(&start) {
            assert!((f - s).norm() < 1e-9);
        }
    }
}

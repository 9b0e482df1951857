//! Standing: the stand-up from whatever posture the servos report, and the
//! calibration of the contact detector (paper eq. 1) in the default stance.

use super::{Goals, Planner, PlannerEvent, Stage, Step, smooth};
use hexapod_ipc::messages::{ContactCalibration, NEVER, ServoState};
use hexapod_model::TICK_S;
use hexapod_model::ax12;
use hexapod_model::legs::NUM_JOINTS;

/// Fewest ticks a stand-up takes, however close the posture is.
const MIN_STAND_UP_TICKS: u32 = 10;

impl Planner {
    /// First tick with no goals in force: plans a joint-space move from the
    /// posture found to the default stance, never faster than the start-up
    /// speed, and makes its first step.
    pub(super) fn begin_stand_up(&mut self, state: &ServoState) -> Step {
        let from: [f64; NUM_JOINTS] = std::array::from_fn(|j| {
            let s = &state.servos[j];
            let units = if s.last_read_tick == NEVER {
                s.goal_units
            } else {
                s.present_units
            };
            ax12::units_to_rad(units)
        });
        let stance = self.stance_angles();
        let max_delta = from
            .iter()
            .zip(&stance)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let ticks = ((max_delta / (self.config.startup_speed_rad_s * TICK_S)).ceil() as u32)
            .max(MIN_STAND_UP_TICKS);
        self.angles = from;
        self.stand_up(state.tick, from, ticks, 0)
    }

    /// One tick of the stand-up. At its end all six feet stand at their
    /// default stance: the adaptive gait calibrates there, the regular gait
    /// walks at once.
    pub(super) fn stand_up(
        &mut self,
        tick: u64,
        from: [f64; NUM_JOINTS],
        ticks: u32,
        done: u32,
    ) -> Step {
        let s = smooth(f64::from(done + 1) / f64::from(ticks));
        let stance = self.stance_angles();
        for j in 0..NUM_JOINTS {
            self.angles[j] = from[j] + (stance[j] - from[j]) * s;
        }
        let next = if done + 1 >= ticks {
            self.feet = self.stance;
            self.in_default_stance(tick)
        } else {
            Stage::StandUp {
                from,
                ticks,
                done: done + 1,
            }
        };
        Step {
            goals: Goals::StandingUp,
            ..Step::to(next)
        }
    }

    /// All six feet stand at their default stance: the adaptive gait asks for
    /// a calibration here (the only place it does), the regular gait walks.
    pub(super) fn in_default_stance(&mut self, tick: u64) -> Stage {
        if self.senses() {
            self.events.push(PlannerEvent::Calibrating { tick });
            Stage::Calibrate { since_tick: tick }
        } else {
            self.start_walking()
        }
    }

    /// Holds the default stance until the contact detector publishes a
    /// calibration made after `since_tick`, then walks.
    pub(super) fn calibrate(
        &mut self,
        tick: u64,
        since_tick: u64,
        calibration: Option<&ContactCalibration>,
    ) -> Step {
        match calibration.filter(|c| c.tick >= since_tick) {
            Some(c) => {
                self.events.push(PlannerEvent::Calibrated {
                    tick,
                    mean_error_units: c.mean_error_units,
                });
                Step::to(self.start_walking())
            }
            None => Step::to(Stage::Calibrate { since_tick }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::super::*;
    use hexapod_model::TICK_S;

    #[test]
    fn start_up_moves_smoothly_from_any_posture_to_the_stance() {
        let robot = RobotModel::default();
        let mut planner = Planner::new(robot.clone(), GaitConfig::new(GaitKind::Adaptive));
        // A crouched, twisted posture.
        let posture: [f64; NUM_JOINTS] = std::array::from_fn(|j| [0.4, -1.2, 2.3][j % 3]);
        let mut previous = posture;
        let mut tick = 0;
        loop {
            let out = planner.tick(&state_with(tick, &posture), None, None, None);
            for (j, goal) in out.goals_rad.iter().enumerate() {
                let step = (f64::from(*goal) - previous[j]).abs();
                assert!(
                    step <= 0.8 * TICK_S * 1.6,
                    "joint {j} jumps {step} rad at tick {tick}"
                );
                previous[j] = f64::from(*goal);
            }
            if out.gait_state.mode != GaitMode::Starting {
                break;
            }
            tick += 1;
            assert!(tick < 200, "start-up never ends");
        }
        for leg in LegId::ALL {
            let stance = robot.stance_angles(leg);
            for j in 0..3 {
                assert!((previous[leg.index() * 3 + j] - stance[j]).abs() < 1e-6);
            }
        }
        // Then it calibrates: the six femurs are read, two per tick in turn.
        let out = planner.tick(&state_with(tick + 1, &previous), None, None, None);
        assert_eq!(out.gait_state.mode, GaitMode::Calibrating);
        assert_eq!(out.reads.len(), 6);
    }

    #[test]
    fn the_last_stand_up_tick_reaches_the_stance_and_asks_for_calibration() {
        let robot = RobotModel::default();
        let mut planner = Planner::new(robot.clone(), GaitConfig::new(GaitKind::Adaptive));
        let stance = stance_angles(&robot);
        let step = planner.stand_up(40, stance, 10, 9);
        assert_eq!(step.goals, Goals::StandingUp);
        assert_eq!(step.next, Stage::Calibrate { since_tick: 40 });
        assert_eq!(planner.feet, planner.stance);
        assert!(matches!(
            planner.events[..],
            [PlannerEvent::Calibrating { tick: 40 }]
        ));
        // Not yet at the end: the stand-up goes on.
        let step = planner.stand_up(40, stance, 10, 3);
        assert!(matches!(step.next, Stage::StandUp { done: 4, .. }));
    }

    #[test]
    fn the_regular_gait_walks_at_once_after_standing_up() {
        let robot = RobotModel::default();
        let mut planner = Planner::new(robot.clone(), GaitConfig::new(GaitKind::Regular));
        let step = planner.stand_up(12, stance_angles(&robot), 10, 9);
        assert!(matches!(step.next, Stage::Up { done: 0, .. }));
    }

    #[test]
    fn calibrating_with_one_read_a_tick_reads_every_femur() {
        // A servo side that reads one servo a tick (the bus master when its
        // second read does not fit, here every tick), a tick late: the
        // list's rotation by two alone would read LF, LR and RM only, and
        // the detector, which needs all six, would never calibrate.
        let robot = RobotModel::default();
        let stance = stance_angles(&robot);
        let mut planner = Planner::new(robot, GaitConfig::new(GaitKind::Adaptive));
        planner.stage = Stage::Calibrate { since_tick: 0 };
        let mut lists: Vec<Vec<u8>> = Vec::new();
        let mut read = std::collections::BTreeSet::new();
        for tick in 1..=40u64 {
            let mut state = state_with(tick, &stance);
            for servo in state.servos.iter_mut() {
                servo.fresh = false.into();
            }
            if tick >= 3 {
                let first = lists[tick as usize - 3][0];
                state.servos[usize::from(first)].fresh = true.into();
                read.insert(first);
            }
            let out = planner.tick(&state, None, None, None);
            assert_eq!(out.gait_state.mode, GaitMode::Calibrating);
            lists.push(out.reads.clone());
        }
        let femurs: std::collections::BTreeSet<u8> = LegId::ALL
            .iter()
            .map(|&l| joint_index(l, JointKind::Femur) as u8)
            .collect();
        assert_eq!(read, femurs);
    }

    #[test]
    fn calibration_waits_for_one_made_after_it_was_asked_for() {
        let robot = RobotModel::default();
        let mut planner = Planner::new(robot, GaitConfig::new(GaitKind::Adaptive));
        // An old calibration (tick 1000 before the request at 1200) does not do.
        let old = calibration();
        let step = planner.calibrate(1201, 1200, Some(&old));
        assert_eq!(step.next, Stage::Calibrate { since_tick: 1200 });
        let step = planner.calibrate(1201, 1200, None);
        assert_eq!(step.next, Stage::Calibrate { since_tick: 1200 });
        assert!(planner.events.is_empty());
        // A new one starts the walk with the first leg of the order.
        let new = ContactCalibration {
            tick: 1205,
            ..calibration()
        };
        let step = planner.calibrate(1206, 1200, Some(&new));
        assert!(matches!(step.next, Stage::Up { done: 0, .. }));
        assert_eq!(planner.swing_leg(), LegId::LF);
        assert!(matches!(
            planner.events[..],
            [PlannerEvent::Calibrated { tick: 1206, .. }]
        ));
    }
}

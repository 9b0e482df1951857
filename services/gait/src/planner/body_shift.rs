//! The body shift after a landing: the adaptive gait waits for the
//! leveller's new body pose (paper eqs. 2-8), then every stance foot is moved
//! in the body frame over a few ticks so that the body reaches that pose with
//! the feet kept where they stand.

use super::{CarriedShift, Planner, Stage, Step, smooth};
use hexapod_ipc::messages::BodyTarget;
use hexapod_model::legs::{LegId, NUM_LEGS};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Landings this close to the expected ground count as smooth ground.
pub(super) const SMOOTH_GROUND_M: f64 = 0.01;

impl Planner {
    /// Waits for the leveller's answer to `request_id`; after
    /// `level_timeout_ticks` the cycle ends without levelling. Gaits paced
    /// by the servos' speed start the shift on the tick the answer comes
    /// and, when `may_carry` (the detector keeps its calibration), lift
    /// the next swing legs while it goes on.
    pub(super) fn await_level(
        &mut self,
        tick: u64,
        request_id: u64,
        waited: u32,
        target: Option<&BodyTarget>,
        may_carry: bool,
    ) -> Step {
        if let Some(t) = target.filter(|t| t.request_id == request_id) {
            let r = Matrix3::from_fn(|i, j| f64::from(t.rotation[i][j]));
            let rotation =
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
            let translation = Vector3::new(
                f64::from(t.translation_m[0]),
                f64::from(t.translation_m[1]),
                f64::from(t.translation_m[2]),
            );
            // Ahead of the feet's centroid along the step (see
            // `Pattern::lead_fraction`), in the levelled frame.
            let step_m = self.steering.motion.step_m;
            let lead = Vector3::new(step_m.x, step_m.y, 0.0) * self.pattern.lead_fraction();
            // The commanded turn about the levelled body's vertical.
            let turn = self.step_turn();
            let stage = self.begin_shift(rotation * turn, r * (translation + lead));
            if !super::pattern::paced_by_servo_speed(self.config.kind) {
                return Step::to(stage);
            }
            // Paced gaits: the shift's first tick is this one, the answer
            // came with it.
            match stage {
                Stage::Shift {
                    feet,
                    rotation,
                    origin,
                    ticks,
                    done: _,
                } if may_carry && !self.boundary_would_stop() && self.may_carry_shift() => {
                    self.next_carry = Some(CarriedShift {
                        feet,
                        rotation,
                        origin,
                        ticks,
                        lift_delay: 0,
                        stopped: false,
                    });
                    match self.finish_cycle() {
                        Stage::Up {
                            from,
                            ticks,
                            done: 0,
                            carry,
                        } => self.up(tick, &from, ticks, 0, carry),
                        // Not reached: a cycle that walks on lifts next.
                        other => {
                            self.next_carry = None;
                            Step::to(other)
                        }
                    }
                }
                other => self.shift_stage(other),
            }
        } else if waited + 1 >= self.config.level_timeout_ticks {
            Step::to(self.finish_cycle())
        } else {
            Step::to(Stage::AwaitLevel {
                request_id,
                waited: waited + 1,
            })
        }
    }

    /// Whether the next lift may go with the body shift: always for the
    /// pentapod (five legs carry it), for the multi-leg gaits only where
    /// the last landings met the ground within `SMOOTH_GROUND_M` of where
    /// the standing feet expected it (on three legs over rough ground the
    /// tripod's femurs reached 0.72 of stall).
    pub(super) fn may_carry_shift(&self) -> bool {
        self.pattern == super::Pattern::Pentapod || self.chooser.surprise_m() < SMOOTH_GROUND_M
    }

    /// A body move to `rotation` about, and `origin` from, the current body
    /// frame, from the feet as they stand now.
    /// Paced gaits take as few ticks as keep the joints below
    /// `shift_speed_fraction` of the no-load speed.
    pub(super) fn begin_shift(&self, rotation: UnitQuaternion<f64>, origin: Vector3<f64>) -> Stage {
        let to = std::array::from_fn(|i| rotation.inverse() * (self.feet[i] - origin));
        Stage::Shift {
            feet: self.feet,
            rotation,
            origin,
            ticks: self.shift_ticks(&self.feet, &to),
            done: 0,
        }
    }

    /// One tick of `stage` if it is a body shift; any other stage is the
    /// next as it stands.
    pub(super) fn shift_stage(&mut self, stage: Stage) -> Step {
        match stage {
            Stage::Shift {
                feet,
                rotation,
                origin,
                ticks,
                done,
            } => self.shift(&feet, rotation, origin, ticks, done),
            other => Step::to(other),
        }
    }

    /// One tick of the body move: the feet, fixed in the world, are expressed
    /// in the body frame part way along it. A pose some foot cannot follow
    /// ends the shift where it is.
    pub(super) fn shift(
        &mut self,
        feet: &[Vector3<f64>; NUM_LEGS],
        rotation: UnitQuaternion<f64>,
        origin: Vector3<f64>,
        ticks: u32,
        done: u32,
    ) -> Step {
        let s = smooth(f64::from(done + 1) / f64::from(ticks));
        let r_s = UnitQuaternion::identity().slerp(&rotation, s);
        let o_s = origin * s;
        let moved: [Vector3<f64>; NUM_LEGS] =
            std::array::from_fn(|i| r_s.inverse() * (feet[i] - o_s));
        let reachable = LegId::ALL.iter().all(|&l| {
            self.robot
                .leg_geometry(l)
                .inverse(&moved[l.index()])
                .is_ok()
        });
        if !reachable {
            self.clipped_shifts += 1;
            return Step::to(self.finish_cycle());
        }
        self.feet = moved;
        Step::to(if done + 1 >= ticks {
            self.finish_cycle()
        } else {
            Stage::Shift {
                feet: *feet,
                rotation,
                origin,
                ticks,
                done: done + 1,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::*;
    use hexapod_model::levelling::level;

    fn planner() -> Planner {
        Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Auto))
    }

    /// The leveller's answer for the planner's feet as they stand.
    fn target_for(p: &Planner, request_id: u64) -> BodyTarget {
        BodyTarget::from_levelled(&level(&p.feet, 0.1).unwrap(), request_id)
    }

    #[test]
    fn the_answer_to_the_request_starts_the_shift_other_answers_do_not() {
        let mut p = planner();
        p.feet[0].z += 0.02;
        let other = target_for(&p, 6);
        let step = p.await_level(0, 7, 3, Some(&other), false);
        assert_eq!(
            step.next,
            Stage::AwaitLevel {
                request_id: 7,
                waited: 4
            }
        );
        let answer = target_for(&p, 7);
        let feet = p.feet;
        let step = p.await_level(0, 7, 4, Some(&answer), false);
        // Its first tick of the shift at once.
        assert!(matches!(step.next, Stage::Shift { done: 1, .. }));
        assert_ne!(p.feet, feet);
    }

    /// Over level ground in the stance the leveller's answer is no move;
    /// the pentapod's body goes a twelfth of the cycle's step ahead of it
    /// (7.5 mm of the 9 cm stride), so that it makes the whole stride a
    /// cycle; the tripod's aim needs no lead.
    #[test]
    fn the_pentapod_leads_the_feet_centroid_by_half_a_step() {
        for (kind, lead_m) in [(GaitKind::Adaptive, 0.09 / 12.0), (GaitKind::Tripod, 0.0)] {
            let mut p = Planner::new(RobotModel::default(), GaitConfig::new(kind));
            let answer = target_for(&p, 7);
            let centred = Vector3::from(answer.translation_m.map(f64::from));
            assert!(centred.x.abs() < 1e-6, "{centred}");
            let step = p.await_level(0, 7, 0, Some(&answer), false);
            let Stage::Shift { origin, .. } = step.next else {
                panic!("{:?}", step.next);
            };
            let expected = centred + Vector3::new(lead_m, 0.0, 0.0);
            assert!(
                (origin - expected).norm() < 1e-6,
                "{kind:?}: {origin} vs {expected}"
            );
        }
    }

    #[test]
    fn without_an_answer_the_cycle_ends_after_the_timeout() {
        let mut p = planner();
        let last = p.config.level_timeout_ticks - 1;
        let step = p.await_level(0, 7, last, None, true);
        assert!(matches!(step.next, Stage::Up { done: 0, .. }));
        assert_eq!(p.steps(), 1);
        assert_eq!(p.swing_leg(), LegId::GAIT_ORDER[1]);
    }

    #[test]
    fn a_shift_moves_every_foot_back_by_the_body_move_then_ends_the_cycle() {
        let mut p = planner();
        let feet = p.feet;
        let origin = Vector3::new(0.015, 0.0, 0.0);
        let stage = p.begin_shift(UnitQuaternion::identity(), origin);
        assert!(matches!(stage, Stage::Shift { done: 0, .. }));
        let last = p.config.shift_ticks - 1;
        let step = p.shift(&feet, UnitQuaternion::identity(), origin, last + 1, last);
        for (moved, before) in p.feet.iter().zip(&feet) {
            assert!((moved - (before - origin)).norm() < 1e-12);
        }
        assert!(matches!(step.next, Stage::Up { .. }));
        assert_eq!(p.steps(), 1);
    }

    #[test]
    fn a_shift_no_foot_can_follow_is_cut_short() {
        let mut p = planner();
        let feet = p.feet;
        // Half a metre sideways: out of every leg's reach.
        let origin = Vector3::new(0.0, 0.5, 0.0);
        let step = p.shift(&feet, UnitQuaternion::identity(), origin, 4, 0);
        assert_eq!(p.feet, feet, "feet stay where they stand");
        assert_eq!(p.clipped_shifts, 1);
        assert!(matches!(step.next, Stage::Up { .. }));
    }
}

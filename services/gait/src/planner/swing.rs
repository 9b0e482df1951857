//! The swing: the leg lifts above its foothold, then moves forward at that
//! height to its stance point plus half a stride (or to its stance point
//! itself while stepping back to the default stance).

use super::{Planner, Stage, Step, smooth};
use hexapod_model::legs::LegId;
use nalgebra::Vector3;

impl Planner {
    /// Lifts the swing leg `lift_m` above `from` over `up_ticks`.
    pub(super) fn up(&mut self, leg: LegId, from: Vector3<f64>, done: u32) -> Step {
        let cfg = self.config;
        let s = smooth(f64::from(done + 1) / f64::from(cfg.up_ticks));
        self.move_swing_foot(leg, from + Vector3::new(0.0, 0.0, cfg.lift_m * s));
        Step::to(if done + 1 >= cfg.up_ticks {
            Stage::Forward {
                from: self.feet[leg.index()],
                done: 0,
            }
        } else {
            Stage::Up {
                from,
                done: done + 1,
            }
        })
    }

    /// Moves the lifted leg to its aim over `forward_ticks`, keeping its
    /// height; then it is lowered from `tick` on.
    pub(super) fn forward(&mut self, tick: u64, leg: LegId, from: Vector3<f64>, done: u32) -> Step {
        let cfg = self.config;
        let s = smooth(f64::from(done + 1) / f64::from(cfg.forward_ticks));
        let aim = self.swing_aim(leg);
        let to = Vector3::new(aim.x, aim.y, from.z);
        self.move_swing_foot(leg, from + (to - from) * s);
        Step::to(if done + 1 >= cfg.forward_ticks {
            Stage::Down { since_tick: tick }
        } else {
            Stage::Forward {
                from,
                done: done + 1,
            }
        })
    }

    /// Where the swing leg's foot goes (only its x and y count).
    fn swing_aim(&self, leg: LegId) -> Vector3<f64> {
        let stance = self.stance[leg.index()];
        if self.to_stance.is_some() {
            stance
        } else {
            self.steering.motion.aim(&stance)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::*;

    fn planner() -> Planner {
        Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Adaptive))
    }

    #[test]
    fn up_lifts_the_foot_and_then_swings_it_forward() {
        let mut p = planner();
        let config = p.config;
        let from = p.stance[LegId::LF.index()];
        let step = p.up(LegId::LF, from, 0);
        assert_eq!(step.next, Stage::Up { from, done: 1 });
        assert!(p.feet[0].z > from.z && p.feet[0].z < from.z + config.lift_m);
        let step = p.up(LegId::LF, from, config.up_ticks - 1);
        let top = from + Vector3::new(0.0, 0.0, config.lift_m);
        assert!((p.feet[0] - top).norm() < 1e-9);
        assert_eq!(step.next, Stage::Forward { from: top, done: 0 });
    }

    #[test]
    fn forward_reaches_half_a_stride_ahead_of_the_stance_then_lowers() {
        let mut p = planner();
        let config = p.config;
        let from = p.stance[LegId::RR.index()] + Vector3::new(-0.04, 0.0, 0.045);
        let step = p.forward(77, LegId::RR, from, 0);
        assert_eq!(step.next, Stage::Forward { from, done: 1 });
        let step = p.forward(80, LegId::RR, from, config.forward_ticks - 1);
        assert_eq!(step.next, Stage::Down { since_tick: 80 });
        let foot = p.feet[LegId::RR.index()];
        let stance = p.stance[LegId::RR.index()];
        assert!((foot.x - (stance.x + config.stride_m / 2.0)).abs() < 1e-9);
        assert!((foot.y - stance.y).abs() < 1e-9);
        assert!((foot.z - from.z).abs() < 1e-9, "height kept");
    }

    #[test]
    fn stepping_to_stance_aims_at_the_stance_point_itself() {
        let mut p = planner();
        p.to_stance = Some([false; NUM_LEGS]);
        let stance = p.stance[LegId::LM.index()];
        let from = stance + Vector3::new(0.03, 0.01, 0.045);
        p.forward(5, LegId::LM, from, p.config.forward_ticks - 1);
        let foot = p.feet[LegId::LM.index()];
        assert!((foot.x - stance.x).abs() < 1e-9 && (foot.y - stance.y).abs() < 1e-9);
    }
}

//! The pace of the moves: gaits paced by the servos' speed take as few
//! ticks for a move as keep every joint below a fraction of the AX-12A's
//! no-load speed (59 rpm) along it; the paper's baseline keeps its fixed
//! tick counts. Paced swings (up, forward) go at a constant speed, which
//! the servo follows at nearly full duty: a smoothstep would ask 1.5 times
//! the mean speed at its middle and take half as long again. Body shifts,
//! carried by the standing legs, keep the smoothstep.

use super::pattern::{self, LegSet};
use super::{CarriedShift, Planner};
use hexapod_model::kinematics::LegAngles;
use hexapod_model::legs::{LegId, NUM_LEGS};
use hexapod_model::{GRAVITY_M_S2, TICK_S};
use nalgebra::Vector3;

/// Longest a paced move may take (a move that needs more is not sped up
/// further: its joint steps are then below the limit anyway).
const MAX_MOVE_TICKS: u32 = 30;

/// How far inside the standing feet's polygon a multi-leg gait's carried
/// shift keeps the zero-moment point (`Planner::tipping_bound_shift_ticks`):
/// at 1 cm the tripod kept three feet where it had stood on two, at 5.2
/// cm/s on flat ground against 5.5 (1.5 cm: speeds within 0.11 cm/s, but
/// the ripple on rough ground on two feet for 3 ticks; a fixed 1.5 m/s^2
/// bound instead: 4.2 cm/s).
const ZMP_KEEP_INSIDE_M: f64 = 0.01;

/// The smoothstep `s = 3 t^2 - 2 t^3` (`super::smooth`) over a unit move
/// in unit time: `s'' = 6 - 12 t`, largest at its ends.
const SMOOTHSTEP_PEAK_ACCEL: f64 = 6.0;

impl Planner {
    /// Ticks for the swing legs to go from `from` to `to` along the
    /// smoothstep path, or `fixed_ticks` for the unpaced baseline.
    pub(super) fn swing_ticks(
        &self,
        from: &[Vector3<f64>; NUM_LEGS],
        to: &[Vector3<f64>; NUM_LEGS],
        fixed_ticks: u32,
    ) -> u32 {
        if !pattern::paced_by_servo_speed(self.config.kind) {
            return fixed_ticks;
        }
        let legs: Vec<LegId> = pattern::members(&self.swing).collect();
        self.move_ticks(&legs, from, to, self.config.swing_speed_fraction, |s| s)
    }

    /// Ticks for a body shift that takes every foot from `from` to `to`.
    pub(super) fn shift_ticks(
        &self,
        from: &[Vector3<f64>; NUM_LEGS],
        to: &[Vector3<f64>; NUM_LEGS],
    ) -> u32 {
        if !pattern::paced_by_servo_speed(self.config.kind) {
            return self.config.shift_ticks;
        }
        self.move_ticks(
            &LegId::ALL,
            from,
            to,
            self.config.shift_speed_fraction,
            super::smooth,
        )
    }

    /// Progress along a swing move after `done + 1` of its `ticks`:
    /// constant speed when paced, else the baseline's smoothstep.
    pub(super) fn swing_progress(&self, done: u32, ticks: u32) -> f64 {
        let t = f64::from(done + 1) / f64::from(ticks);
        if pattern::paced_by_servo_speed(self.config.kind) {
            t.clamp(0.0, 1.0)
        } else {
            super::smooth(t)
        }
    }

    /// Whether every swing leg's joints moved from the feet `before` to
    /// the feet now within `swing_speed_fraction` of the no-load speed.
    pub(super) fn swing_within_pace(&self, before: &[Vector3<f64>; NUM_LEGS]) -> bool {
        let limit_rad = self.pace_limit_rad(self.config.swing_speed_fraction);
        pattern::members(&self.swing).all(|leg| {
            let geometry = self.robot.leg_geometry(leg);
            let i = leg.index();
            match (
                geometry.inverse(&before[i]),
                geometry.inverse(&self.feet[i]),
            ) {
                (Ok(a), Ok(b)) => step_within(&a, &b, limit_rad),
                _ => false,
            }
        })
    }

    /// Ticks, `ticks` or more, for the pentapod's swing legs to lift by
    /// `lift` while the standing legs carry the body shift `carry` (which
    /// then takes at least as long): the lifting foot rises from where it
    /// stands in the world, so in the body frame it also goes back with the
    /// shift, and the two motions together must keep to the swing's pace.
    /// The lift is checked as `up` makes it (`lift_progress`: an eased
    /// lift's first two ticks rise little and the rest faster).
    pub(super) fn carried_lift_ticks(
        &self,
        carry: &CarriedShift,
        ticks: u32,
        lift: Vector3<f64>,
    ) -> u32 {
        let limit_rad = self.pace_limit_rad(self.config.swing_speed_fraction);
        (ticks.max(1)..=MAX_MOVE_TICKS)
            .find(|&n| {
                let shift_ticks = carry.ticks.max(n);
                pattern::members(&self.swing).all(|leg| {
                    let geometry = self.robot.leg_geometry(leg);
                    path_within(limit_rad, shift_ticks, |k| {
                        // After k ticks: the lift as `up` makes it, eased
                        // in or not.
                        let s = k
                            .checked_sub(1)
                            .map_or(0.0, |done| self.lift_progress(done, n));
                        let foot = carry.feet_after(k.min(shift_ticks))[leg.index()] + lift * s;
                        geometry.inverse(&foot).ok()
                    })
                })
            })
            .unwrap_or(MAX_MOVE_TICKS)
    }

    /// Ticks, at least, for a shift `carry` that a multi-leg group lifts
    /// into at once. On the feet left standing the body's acceleration `a`
    /// moves the zero-moment point `h a / g` away from under the body's
    /// centre (h the stance's nominal body height), and the smoothstep asks
    /// its peak `6 d / T^2` (d the move, T its time) just as the group
    /// lifts: a tripod's 3.5 cm in 4 ticks asked 12 m/s^2, the servos gave
    /// 4, the centre of pressure went 3-4 cm back and the front foot let
    /// go. So the shift takes long enough for the point to stay
    /// `ZMP_KEEP_INSIDE_M` inside the standing feet's polygon at the shift's
    /// start and end, where it accelerates and where it slows (the
    /// acceleration falls to nothing half way). A group lifts only onto a
    /// polygon `MIN_SUPPORT_MARGIN_M` (3 cm) wide at both ends, so the room
    /// is 2 cm or more; the floor of half the keep only bounds the time.
    /// At most `MAX_MOVE_TICKS`, which a move of 8 cm or more on the
    /// narrowest room would need. The pentapod's lifting foot follows its
    /// own path (`carried_lift_ticks`), and its five standing feet leave it
    /// a wider polygon.
    pub(super) fn tipping_bound_shift_ticks(&self, carry: &CarriedShift, swing: &LegSet) -> u32 {
        let start_margin_m = pattern::support_margin_m(&self.feet, swing);
        let end_margin_m = pattern::support_margin_m(&carry.feet_after(carry.ticks), swing);
        let room_m =
            (start_margin_m.min(end_margin_m) - ZMP_KEEP_INSIDE_M).max(ZMP_KEEP_INSIDE_M / 2.0);
        let height_m = self.robot.stance.body_height_m;
        let max_accel_m_s2 = room_m * GRAVITY_M_S2 / height_m;
        let move_m = carry.origin.xy().norm();
        let time_s = (SMOOTHSTEP_PEAK_ACCEL * move_m / max_accel_m_s2).sqrt();
        ((time_s / TICK_S).ceil() as u32).clamp(1, MAX_MOVE_TICKS)
    }

    /// The fewest ticks (at least `min_move_ticks`) in which no joint of
    /// `legs` turns faster than `fraction` of the no-load speed between two
    /// ticks of the path from `from` to `to` with progress `profile`.
    /// Points without a joint solution are left out (the planner does not
    /// command them).
    fn move_ticks(
        &self,
        legs: &[LegId],
        from: &[Vector3<f64>; NUM_LEGS],
        to: &[Vector3<f64>; NUM_LEGS],
        fraction: f64,
        profile: fn(f64) -> f64,
    ) -> u32 {
        let limit_rad = self.pace_limit_rad(fraction);
        let min = self.config.min_move_ticks.max(1);
        (min..=MAX_MOVE_TICKS)
            .find(|&n| {
                legs.iter().all(|&leg| {
                    let geometry = self.robot.leg_geometry(leg);
                    let i = leg.index();
                    path_within(limit_rad, n, |k| {
                        let s = profile(f64::from(k) / f64::from(n));
                        geometry.inverse(&(from[i] + (to[i] - from[i]) * s)).ok()
                    })
                })
            })
            .unwrap_or(MAX_MOVE_TICKS)
    }

    /// The most a joint may turn in a tick at `fraction` of the no-load
    /// speed.
    fn pace_limit_rad(&self, fraction: f64) -> f64 {
        fraction * self.robot.servo.no_load_speed_rad_s() * TICK_S
    }
}

/// Whether no joint turns by more than `limit_rad` from `a` to `b`.
fn step_within(a: &LegAngles, b: &LegAngles, limit_rad: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= limit_rad)
}

/// Whether the path of joint angles `at(0..=ticks)` keeps every tick's
/// step within `limit_rad`; points without a joint solution (`None`) are
/// left out (the planner does not command them).
fn path_within(limit_rad: f64, ticks: u32, at: impl Fn(u32) -> Option<LegAngles>) -> bool {
    (1..=ticks).all(|k| match (at(k - 1), at(k)) {
        (Some(a), Some(b)) => step_within(&a, &b, limit_rad),
        _ => true,
    })
}

#[cfg(test)]
mod tests {
    use super::super::*;
    use hexapod_model::TICK_S;
    use nalgebra::UnitQuaternion;

    #[test]
    fn a_paced_move_keeps_every_joint_under_the_speed_limit_with_the_fewest_ticks() {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Tripod));
        p.swing = pattern::set_of(&[LegId::LF, LegId::LR, LegId::RM]);
        let from = p.feet;
        let to: [Vector3<f64>; NUM_LEGS] =
            std::array::from_fn(|i| from[i] + Vector3::new(0.04, 0.0, 0.02));
        let n = p.swing_ticks(&from, &to, 99);
        let limit = 0.85 * p.robot.servo.no_load_speed_rad_s() * TICK_S;
        let worst = |n: u32| {
            let mut worst: f64 = 0.0;
            for leg in pattern::members(&p.swing) {
                let g = p.robot.leg_geometry(leg);
                let i = leg.index();
                let at = |k: u32| {
                    g.inverse(&(from[i] + (to[i] - from[i]) * (f64::from(k) / f64::from(n))))
                        .unwrap()
                };
                for k in 1..=n {
                    let (a, b) = (at(k - 1), at(k));
                    for j in 0..3 {
                        worst = worst.max((a[j] - b[j]).abs());
                    }
                }
            }
            worst
        };
        assert!(worst(n) <= limit, "{n} ticks: {}", worst(n));
        assert!(worst(n - 1) > limit, "{} ticks would do", n - 1);
        assert!((2..10).contains(&n), "{n}");
    }

    /// The pentapod's LF lifts 4.5 cm while the body shifts 1.5 cm forward
    /// under it: the foot's path in the body frame is the lift plus the
    /// shift's move back, and the fewest ticks that keep every joint of it
    /// under the pace are one more than the lift's own (5).
    #[test]
    fn a_lift_carried_with_a_shift_is_paced_on_both_motions() {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Adaptive));
        p.swing = pattern::set_of(&[LegId::LF]);
        let lift = Vector3::new(0.0, 0.0, p.config.lift_m);
        // LF 2.5 cm behind its stance point as it lifts.
        p.feet[0].x -= 0.025;
        let to = std::array::from_fn(|i| p.feet[i] + lift);
        let alone = p.swing_ticks(&p.feet, &to, 99);
        let carry = CarriedShift {
            feet: p.feet,
            rotation: UnitQuaternion::identity(),
            origin: Vector3::new(0.015, 0.0, 0.0),
            ticks: 4,
            lift_delay: 0,
            stopped: false,
        };
        let limit = 0.85 * p.robot.servo.no_load_speed_rad_s() * TICK_S;
        let worst = |n: u32| {
            let g = p.robot.leg_geometry(LegId::LF);
            let m = carry.ticks.max(n);
            let at = |k: u32| {
                let s = (f64::from(k) / f64::from(n)).min(1.0);
                g.inverse(&(carry.feet_after(k.min(m))[0] + lift * s))
                    .unwrap()
            };
            (1..=m)
                .map(|k| {
                    let (a, b) = (at(k - 1), at(k));
                    (0..3).map(|j| (a[j] - b[j]).abs()).fold(0.0, f64::max)
                })
                .fold(0.0, f64::max)
        };
        let n = p.carried_lift_ticks(&carry, alone, lift);
        assert!(worst(n) <= limit, "{n} ticks: {}", worst(n));
        assert!(n > alone, "the lift's own {alone} ticks would do");
        assert!(worst(alone) > limit && worst(n - 1) > limit);
        // Without a shift it is the lift's own pace.
        let still = CarriedShift {
            origin: Vector3::zeros(),
            ..carry
        };
        assert_eq!(p.carried_lift_ticks(&still, alone, lift), alone);
    }

    /// Three standing feet whose polygon's nearest edge is the front one,
    /// 6 cm ahead of the body's centre (the centre is 0.236 m from the two
    /// long edges); the body 0.1 m above them. A shift 2 cm back into
    /// which the group lifts may accelerate the body (6 - 1) cm x g / 0.1
    /// m = 4.905 m/s^2: the smoothstep's 6 x 0.02 / T^2 asks that at T =
    /// 0.156 s, 4.74 ticks, so 5. Shifted 2 cm forward instead, the body
    /// ends 4 cm from the front edge: (4 - 1) cm x g / 0.1 m = 2.943
    /// m/s^2, T = sqrt(6 x 0.02 / 2.943) = 0.202 s, 6.12 ticks, so 7. With
    /// 1.2 cm of margin the room is clamped to half a centimetre (0.49
    /// m/s^2): a 3 cm shift back takes sqrt(6 x 0.03 / 0.4905) = 0.606 s,
    /// 18.4 ticks, so 19.
    #[test]
    fn a_carried_shift_is_slow_enough_not_to_tip_the_feet_left() {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Tripod));
        assert_eq!(p.robot.stance.body_height_m, 0.1);
        let swing = pattern::set_of(&[LegId::LM, LegId::RF, LegId::RR]);
        let front = |p: &mut Planner, x: f64| {
            p.feet[LegId::LF.index()] = Vector3::new(x, 0.3, -0.1);
            p.feet[LegId::RM.index()] = Vector3::new(x, -0.3, -0.1);
            p.feet[LegId::LR.index()] = Vector3::new(-0.5, 0.0, -0.1);
        };
        front(&mut p, 0.06);
        let carry = |p: &Planner, back_m: f64| CarriedShift {
            feet: p.feet,
            rotation: UnitQuaternion::identity(),
            origin: Vector3::new(-back_m, 0.0, 0.0),
            ticks: 4,
            lift_delay: 0,
            stopped: false,
        };
        assert!((pattern::support_margin_m(&p.feet, &swing) - 0.06).abs() < 1e-12);
        assert_eq!(p.tipping_bound_shift_ticks(&carry(&p, 0.02), &swing), 5);
        assert_eq!(p.tipping_bound_shift_ticks(&carry(&p, -0.02), &swing), 7);
        front(&mut p, 0.012);
        assert_eq!(p.tipping_bound_shift_ticks(&carry(&p, 0.03), &swing), 19);
        // No move, no acceleration.
        assert_eq!(p.tipping_bound_shift_ticks(&carry(&p, 0.0), &swing), 1);
    }

    #[test]
    fn the_papers_baseline_keeps_its_fixed_ticks() {
        let mut p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Regular));
        p.swing = pattern::set_of(&[LegId::LF]);
        let from = p.feet;
        let mut to = from;
        to[0].x += 0.09;
        assert_eq!(p.swing_ticks(&from, &to, 4), 4);
        assert_eq!(p.shift_ticks(&from, &to), p.config.shift_ticks);
    }

    #[test]
    fn a_small_move_takes_the_fewest_ticks() {
        let p = Planner::new(RobotModel::default(), GaitConfig::new(GaitKind::Auto));
        let from = p.feet;
        let to: [Vector3<f64>; NUM_LEGS] =
            std::array::from_fn(|i| from[i] - Vector3::new(0.001, 0.0, 0.0));
        assert_eq!(p.shift_ticks(&from, &to), p.config.min_move_ticks);
    }
}

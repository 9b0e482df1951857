//! Which legs swing together: the swing groups of each gait, whether a gait
//! feels for the ground, where its swing feet aim, and the support check
//! made before a group is lifted.
//!
//! - pentapod: LF-RR-LM-RF-LR-RM one at a time (the paper's order);
//! - ripple: two legs in opposite corners (LF+RR, LM+RM, RF+LR): four feet
//!   always stand;
//! - tripod: LF-LR-RM, then RF-RR-LM: three feet stand.
//!
//! The body shift after a landing (the leveller's answer) centres the body
//! over all six feet, plus a `lead` along the step, so the feet of a gait
//! with `g` groups settle, in the body frame, between a landing at `aim`
//! ahead of the stance point and a lift-off behind it; the body advances
//! `2 (aim + lead) / (g + 1)` per group (see [`Pattern::aim_m`] and
//! [`Pattern::lead_fraction`]).

use hexapod_ipc::messages::GaitKind;
use hexapod_model::legs::{LegId, NUM_LEGS};
use nalgebra::{Vector2, Vector3};

/// A set of legs, indexed by `LegId::index`.
pub type LegSet = [bool; NUM_LEGS];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pattern {
    Pentapod,
    Ripple,
    Tripod,
}

const PENTAPOD: [&[LegId]; 6] = [
    &[LegId::LF],
    &[LegId::RR],
    &[LegId::LM],
    &[LegId::RF],
    &[LegId::LR],
    &[LegId::RM],
];
const RIPPLE: [&[LegId]; 3] = [
    &[LegId::LF, LegId::RR],
    &[LegId::LM, LegId::RM],
    &[LegId::RF, LegId::LR],
];
const TRIPOD: [&[LegId]; 2] = [
    &[LegId::LF, LegId::LR, LegId::RM],
    &[LegId::RF, LegId::RR, LegId::LM],
];

impl Pattern {
    /// The swing groups in their order; the legs of a group swing together.
    pub fn groups(self) -> &'static [&'static [LegId]] {
        match self {
            Pattern::Pentapod => &PENTAPOD,
            Pattern::Ripple => &RIPPLE,
            Pattern::Tripod => &TRIPOD,
        }
    }

    /// Feet on the ground while a group swings.
    pub fn min_support(self) -> usize {
        NUM_LEGS - self.groups()[0].len()
    }

    /// How far ahead of its stance point a sensing gait's swing foot
    /// lands, for a cycle `stride_m` long. The leveller centres the body
    /// over the six feet after each landing, so with `g` groups and no
    /// lead the feet settle between `aim` ahead and `aim (g - 1) / (g + 1)`
    /// behind, and the body advances `2 aim / (g + 1)` per group. The
    /// pentapod aims half a stride ahead and leads by a twelfth (below):
    /// its feet range half a stride either side and the body makes a sixth
    /// of the stride a step. The multi-leg gaits aim 6 cm ahead with no
    /// lead, which keeps the rearmost foot 3 cm (ripple) and 2 cm (tripod)
    /// behind for 3 and 4 cm a group. The open-loop gaits do not centre:
    /// they aim half a stride ahead and move the body a group's share of
    /// the stride.
    pub fn aim_m(self, stride_m: f64) -> f64 {
        match self {
            Pattern::Pentapod => stride_m / 2.0,
            Pattern::Ripple | Pattern::Tripod => stride_m * 2.0 / 3.0,
        }
    }

    /// How far ahead of the feet's centroid the leveller's body pose is
    /// put, as a fraction of the cycle's step vector. Centred on all six
    /// feet, the pentapod's body advanced 2/7 of the aim a step, 6/7 of the
    /// stride a cycle (flat ground, nominal: 7.6 cm of 9 per cycle, so 6/7
    /// of the commanded speed), and after each shift it stood 6.4 mm behind
    /// the centroid of the five feet that carry it through the next swing.
    /// Half a step ahead (1/12 of the cycle's motion) it stands over that
    /// centroid along the step, and the body makes the whole stride a
    /// cycle. The multi-leg gaits' aims were chosen for their pace without
    /// a lead (a lead there would take their rear feet further back than
    /// the pentapod's).
    pub fn lead_fraction(self) -> f64 {
        match self {
            Pattern::Pentapod => 1.0 / 12.0,
            Pattern::Ripple | Pattern::Tripod => 0.0,
        }
    }

    /// The pattern a gait starts with (auto starts as the pentapod and
    /// chooses at each cycle's end).
    pub fn of(kind: GaitKind) -> Pattern {
        match kind {
            GaitKind::Adaptive | GaitKind::Regular | GaitKind::Auto => Pattern::Pentapod,
            GaitKind::Ripple => Pattern::Ripple,
            GaitKind::Tripod | GaitKind::RegularTripod => Pattern::Tripod,
        }
    }

    /// Every pattern a gait may walk with (auto switches among all three).
    pub fn all_of(kind: GaitKind) -> &'static [Pattern] {
        match kind {
            GaitKind::Auto => &[Pattern::Pentapod, Pattern::Ripple, Pattern::Tripod],
            GaitKind::Adaptive | GaitKind::Regular => &[Pattern::Pentapod],
            GaitKind::Ripple => &[Pattern::Ripple],
            GaitKind::Tripod | GaitKind::RegularTripod => &[Pattern::Tripod],
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Pattern::Pentapod => "pentapod",
            Pattern::Ripple => "ripple",
            Pattern::Tripod => "tripod",
        }
    }
}

/// The legs that may be in the air together with `leg` in a gait of this
/// kind: its partners in a swing group of any pattern the gait may walk
/// with (none for the pentapod).
pub fn swing_partners(kind: GaitKind, leg: LegId) -> LegSet {
    let mut partners = [false; NUM_LEGS];
    for pattern in Pattern::all_of(kind) {
        for group in pattern.groups().iter().filter(|g| g.contains(&leg)) {
            for &other in group.iter().filter(|&&l| l != leg) {
                partners[other.index()] = true;
            }
        }
    }
    partners
}

/// Whether a gait feels for the ground and levels (every gait but the
/// open-loop baselines).
pub fn senses(kind: GaitKind) -> bool {
    !matches!(kind, GaitKind::Regular | GaitKind::RegularTripod)
}

/// The paper's open-loop pentapod keeps its own pace (3 ticks up, 4
/// forward, 2.5 mm steps down, 4 of body shift); every other gait swings
/// as fast as the servos allow and lowers fast while far above the ground.
/// (The adaptive pentapod kept the paper's pace too until issue 11's
/// speed target: paced, its mean femur load on the paper-claim blocks
/// rises, see the README's "Faster gaits".)
pub fn paced_by_servo_speed(kind: GaitKind) -> bool {
    !matches!(kind, GaitKind::Regular)
}

pub fn set_of(legs: &[LegId]) -> LegSet {
    let mut set = [false; NUM_LEGS];
    for leg in legs {
        set[leg.index()] = true;
    }
    set
}

pub fn members(set: &LegSet) -> impl Iterator<Item = LegId> + '_ {
    LegId::ALL.into_iter().filter(|l| set[l.index()])
}

/// Signed distance (m) from the body's vertical axis (x = y = 0 of the body
/// frame) to the edge of the support polygon of the feet not in `lifted`:
/// positive inside. Fewer than three supporting feet: minus infinity.
pub fn support_margin_m(feet: &[Vector3<f64>; NUM_LEGS], lifted: &LegSet) -> f64 {
    let points: Vec<Vector2<f64>> = LegId::ALL
        .iter()
        .filter(|l| !lifted[l.index()])
        .map(|l| feet[l.index()].xy())
        .collect();
    let hull = convex_hull(&points);
    if hull.len() < 3 {
        return f64::NEG_INFINITY;
    }
    // Counter-clockwise hull: the origin's distance to the left of each edge.
    (0..hull.len())
        .map(|i| {
            let a = hull[i];
            let b = hull[(i + 1) % hull.len()];
            let edge = b - a;
            (edge.x * (-a.y) - edge.y * (-a.x)) / edge.norm()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Andrew's monotone chain, counter-clockwise, collinear points dropped.
fn convex_hull(points: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let mut p: Vec<Vector2<f64>> = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    if p.len() < 3 {
        return p;
    }
    let cross = |o: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut hull: Vec<Vector2<f64>> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vector2<f64>>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_model::robot::RobotModel;

    #[test]
    fn every_pattern_swings_each_leg_exactly_once_per_cycle() {
        for pattern in [Pattern::Pentapod, Pattern::Ripple, Pattern::Tripod] {
            let mut count = [0; NUM_LEGS];
            for group in pattern.groups() {
                for leg in *group {
                    count[leg.index()] += 1;
                }
                assert_eq!(group.len(), pattern.groups()[0].len());
            }
            assert_eq!(count, [1; NUM_LEGS], "{pattern:?}");
        }
        let order: Vec<LegId> = Pattern::Pentapod.groups().iter().map(|g| g[0]).collect();
        assert_eq!(order, LegId::GAIT_ORDER);
        assert_eq!(Pattern::Tripod.min_support(), 3);
        assert_eq!(Pattern::Ripple.min_support(), 4);
        assert_eq!(Pattern::Pentapod.min_support(), 5);
    }

    #[test]
    fn tripods_alternate_sides_and_ripple_pairs_are_opposite_corners() {
        for group in Pattern::Tripod.groups() {
            let left = group.iter().filter(|l| l.name().starts_with('L')).count();
            // Two on one side, one on the other, never two neighbours.
            assert!(left == 1 || left == 2, "{group:?}");
        }
        let robot = RobotModel::default();
        for group in Pattern::Ripple.groups() {
            let a = robot.stance_foot(group[0]);
            let b = robot.stance_foot(group[1]);
            // Opposite through the body centre.
            assert!((a + b).xy().norm() < 1e-9, "{group:?}");
        }
    }

    #[test]
    fn kinds_map_to_patterns_and_sensing() {
        assert_eq!(Pattern::of(GaitKind::Adaptive), Pattern::Pentapod);
        assert_eq!(Pattern::of(GaitKind::RegularTripod), Pattern::Tripod);
        assert_eq!(Pattern::of(GaitKind::Ripple), Pattern::Ripple);
        assert!(senses(GaitKind::Tripod) && senses(GaitKind::Auto));
        assert!(!senses(GaitKind::Regular) && !senses(GaitKind::RegularTripod));
        assert!(!paced_by_servo_speed(GaitKind::Regular));
        assert!(paced_by_servo_speed(GaitKind::Adaptive));
        assert!(paced_by_servo_speed(GaitKind::Auto));
    }

    #[test]
    fn support_margin_of_a_hand_made_triangle() {
        // Feet at (1, 0), (-1, 1), (-1, -1): the origin is 1 m from the edge
        // x = -1 and 1/sqrt(5)... from the slanted edges: distance of the
        // origin to the line through (1,0) and (-1,1) is |0 + 2*0 - 1| / sqrt(5).
        let mut feet = [Vector3::zeros(); NUM_LEGS];
        feet[0] = Vector3::new(1.0, 0.0, 0.0);
        feet[1] = Vector3::new(-1.0, 1.0, 0.0);
        feet[2] = Vector3::new(-1.0, -1.0, 0.0);
        let lifted = [false, false, false, true, true, true];
        let m = support_margin_m(&feet, &lifted);
        assert!((m - 1.0 / 5f64.sqrt()).abs() < 1e-12, "{m}");
        // Shifted so the origin lies outside: negative.
        for f in feet.iter_mut().take(3) {
            f.x += 2.0;
        }
        assert!((support_margin_m(&feet, &lifted) + 1.0).abs() < 1e-12);
        // Two feet are no polygon.
        let lifted = [false, false, true, true, true, true];
        assert_eq!(support_margin_m(&feet, &lifted), f64::NEG_INFINITY);
    }

    #[test]
    fn the_default_stance_supports_every_group_with_margin() {
        let robot = RobotModel::default();
        let feet = std::array::from_fn(|i| robot.stance_foot(LegId::ALL[i]));
        for pattern in [Pattern::Pentapod, Pattern::Ripple, Pattern::Tripod] {
            for group in pattern.groups() {
                let m = support_margin_m(&feet, &set_of(group));
                assert!(m > 0.05, "{pattern:?} {group:?}: {m}");
            }
        }
    }
}

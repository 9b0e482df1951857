//! Landing loads, from ground truth: how hard each foot is put down.
//!
//! A touchdown is a foot's truth contact coming on after the foot was in
//! the air for at least `MIN_AIR_TICKS` (a swing, not a contact flickering
//! under a standing foot). Its landing torque is the largest femur torque
//! of that leg, as a fraction of stall, over the touchdown tick and the
//! `WINDOW_TICKS` after it (0.53 s): the leg keeps lowering until the
//! contact detector declares the contact (a few readings later; the gear
//! first crosses its play, so the femur takes load only then), and the
//! body is then shifted onto the new foothold over 4 ticks. A late
//! declaration, or a foot driven on into the ground, peaks inside it.

use hexapod_ipc::messages::SimTruth;
use hexapod_model::kinematics::JointKind;
use hexapod_model::legs::{LegId, NUM_LEGS, joint_index};

/// Ticks in the air that make the next contact a touchdown (0.1 s).
pub const MIN_AIR_TICKS: u32 = 3;
/// Ticks after the touchdown whose femur torque still counts (0.53 s).
pub const WINDOW_TICKS: u32 = 16;

pub struct Landings {
    stall_torque_nm: f64,
    air_ticks: [u32; NUM_LEGS],
    /// Per leg: ticks still to watch and the peak so far.
    open: [Option<(u32, f64)>; NUM_LEGS],
    torques_frac: Vec<f64>,
}

impl Landings {
    pub fn new(stall_torque_nm: f64) -> Self {
        Self {
            stall_torque_nm,
            air_ticks: [0; NUM_LEGS],
            open: [None; NUM_LEGS],
            torques_frac: Vec::new(),
        }
    }

    /// One tick of truth (after the robot stood up).
    pub fn observe(&mut self, truth: &SimTruth) {
        for leg in LegId::ALL {
            let i = leg.index();
            let torque_frac = f64::from(truth.servo_torque_nm[joint_index(leg, JointKind::Femur)])
                .abs()
                / self.stall_torque_nm;
            if let Some((left, peak)) = self.open[i].as_mut() {
                *peak = peak.max(torque_frac);
                *left -= 1;
                if *left == 0 {
                    self.torques_frac.push(*peak);
                    self.open[i] = None;
                }
            }
            if truth.foot_contact[i].get() {
                if self.air_ticks[i] >= MIN_AIR_TICKS && self.open[i].is_none() {
                    self.open[i] = Some((WINDOW_TICKS, torque_frac));
                }
                self.air_ticks[i] = 0;
            } else {
                self.air_ticks[i] = self.air_ticks[i].saturating_add(1);
            }
        }
    }

    /// Every landing's torque, as fractions of stall; a landing whose
    /// window the trial's end cut short counts with its peak so far.
    pub fn torques_frac(&self) -> Vec<f64> {
        let mut all = self.torques_frac.clone();
        all.extend(self.open.iter().flatten().map(|&(_, peak)| peak));
        all
    }
}

/// The q-quantile (0..=1) by the nearest-rank method; None if empty.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = (q * sorted.len() as f64).ceil().max(1.0) as usize;
    Some(sorted[rank.min(sorted.len()) - 1])
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_ipc::wire::Flag;

    fn truth(contact: [bool; NUM_LEGS], femur_torque_nm: f32) -> SimTruth {
        let mut t = SimTruth {
            foot_contact: contact.map(Flag::from),
            ..SimTruth::at_rest(0)
        };
        for leg in LegId::ALL {
            t.servo_torque_nm[joint_index(leg, JointKind::Femur)] = femur_torque_nm;
        }
        t
    }

    #[test]
    fn a_swing_then_contact_records_the_peak_of_its_window() {
        let mut l = Landings::new(1.5);
        let all_down = [true; NUM_LEGS];
        let mut lf_up = all_down;
        lf_up[0] = false;
        l.observe(&truth(all_down, 0.3));
        for _ in 0..MIN_AIR_TICKS {
            l.observe(&truth(lf_up, 0.0));
        }
        // Touchdown at 0.15 N m, then 0.6 N m, then easing off.
        let window = [0.15, 0.6, 0.45]
            .into_iter()
            .chain(std::iter::repeat(0.3))
            .take(WINDOW_TICKS as usize + 1);
        for torque in window {
            l.observe(&truth(all_down, torque));
        }
        let torques = l.torques_frac();
        assert_eq!(torques.len(), 1, "{torques:?}");
        assert!((torques[0] - 0.4).abs() < 1e-6, "0.6 / 1.5: {torques:?}");
        // A torque after the window does not count.
        l.observe(&truth(all_down, 1.5));
        assert_eq!(l.torques_frac().len(), 1);
        assert!((l.torques_frac()[0] - 0.4).abs() < 1e-6);
    }

    #[test]
    fn a_flicker_of_contact_is_no_landing() {
        let mut l = Landings::new(1.5);
        let all_down = [true; NUM_LEGS];
        let mut lf_up = all_down;
        lf_up[0] = false;
        for _ in 0..10 {
            l.observe(&truth(lf_up, 0.2));
            l.observe(&truth(all_down, 0.2));
        }
        assert!(l.torques_frac().is_empty());
    }

    #[test]
    fn quantiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.95), Some(19.0));
        assert_eq!(quantile(&v, 0.5), Some(10.0));
        assert_eq!(quantile(&v, 1.0), Some(20.0));
        assert_eq!(quantile(&[3.0], 0.95), Some(3.0));
        assert_eq!(quantile(&[], 0.5), None);
    }
}

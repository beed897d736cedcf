//! Inverse kinematics for a level dish: 5 DOF, so the target is the dish centre plus "level"
//! (zero pitch and roll); the yaw follows from the position.
//!
//! Seeds come from the arm's planar geometry (both elbow branches, facing the target and facing
//! away over the base), then the Interbotix seeds (all zeros, waist -120 and +120 deg). Each seed
//! is refined by `k`'s Jacobian solver on the URDF chain with x/y rotation constrained, and every
//! result is checked by forward kinematics before it is returned. A target no seed reaches gets a
//! reason: out of reach, or the joint that would leave its limits.

use crate::model::{ArmModel, JOINT_NAMES, Joints, pitch_roll_rad};
use k::InverseKinematicsSolver;
use k::nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;
use std::f64::consts::PI;

/// Largest accepted distance between the target and the FK of a solution (m).
pub const IK_POSITION_TOLERANCE_M: f64 = 1e-4;
/// Largest accepted pitch or roll of the dish in a solution (rad).
pub const IK_LEVEL_TOLERANCE_RAD: f64 = 1e-3;

/// Why a dish position cannot be reached with the dish level.
#[derive(Debug, Clone, PartialEq, Serialize, thiserror::Error)]
#[serde(tag = "reason", rename_all = "snake_case")]
#[non_exhaustive]
pub enum Unreachable {
    /// The target has a non-finite coordinate.
    #[error("target has a non-finite coordinate")]
    NonFinite,
    /// The wrist would have to be farther from (or nearer to) the shoulder than the links allow.
    #[error(
        "out of reach: the wrist would be {needed_m:.3} m from the shoulder axis; with the dish \
         level it can be {min_m:.3}..{max_m:.3} m"
    )]
    OutOfReach {
        /// Wrist-to-shoulder distance the target needs (m).
        needed_m: f64,
        /// Shortest possible (m).
        min_m: f64,
        /// Longest possible (m).
        max_m: f64,
    },
    /// Every geometric solution puts a joint outside its limits.
    #[error(
        "joint limit: `{joint}` would be {value_rad:.3} rad, outside [{lower_rad:.3}, {upper_rad:.3}]"
    )]
    JointLimit {
        /// The joint.
        joint: &'static str,
        /// The angle it would need (rad).
        value_rad: f64,
        /// Its lower limit (rad).
        lower_rad: f64,
        /// Its upper limit (rad).
        upper_rad: f64,
    },
    /// No seed converged (should not happen inside the workspace).
    #[error("no IK seed converged (best position error {error_m:.4} m)")]
    NotConverged {
        /// The smallest position error any seed reached (m).
        error_m: f64,
    },
    /// Reachable, but the dish or the arm would hit something.
    #[error("collision: {0}")]
    Collision(crate::clearance::Collision),
}

fn wrap(a: f64) -> f64 {
    let w = a.sin().atan2(a.cos());
    if w <= -PI { w + 2.0 * PI } else { w }
}

/// One geometric candidate: joints, and the first joint outside its limits if any.
struct Candidate {
    q: [f64; 5],
    violation: Option<Unreachable>,
}

impl ArmModel {
    /// Geometric solutions for a level dish at `p` (base frame), with their limit violations;
    /// or why there is none.
    fn geometric(&self, p: &Point3<f64>) -> Result<Vec<Candidate>, Unreachable> {
        let g = self.geometry;
        let (wx, wy, wz) = g.wrist_to_dish;
        let rho2 = p.x * p.x + p.y * p.y;
        let l1 = g.upper.0.hypot(g.upper.1);
        let l2 = g.fore.0.hypot(g.fore.1);
        let (min_m, max_m) = ((l1 - l2).abs(), l1 + l2);
        if rho2 < wy * wy {
            return Err(Unreachable::OutOfReach {
                needed_m: 0.0,
                min_m,
                max_m,
            });
        }
        let a1 = g.upper.1.atan2(g.upper.0);
        let a2 = g.fore.1.atan2(g.fore.0);
        let mut out = Vec::with_capacity(4);
        let mut needed = f64::INFINITY;
        // Dish radial coordinate in the arm plane: in front of the waist, or behind it (the arm
        // reaching back over its base).
        for r_dish in [(rho2 - wy * wy).sqrt(), -(rho2 - wy * wy).sqrt()] {
            let waist = p.y.atan2(p.x) - wy.atan2(r_dish);
            let (dx, dz) = (r_dish - wx, p.z - wz - g.shoulder_z);
            let d = dx.hypot(dz);
            if (d - max_m).abs() < (needed - max_m).abs() {
                needed = d;
            }
            let c = (d * d - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
            if !(-1.0..=1.0).contains(&c) {
                continue;
            }
            for gamma in [-c.acos(), c.acos()] {
                let theta1 = dz.atan2(dx) - (l2 * gamma.sin()).atan2(l1 + l2 * gamma.cos());
                let shoulder = a1 - theta1;
                let elbow = a2 - a1 - gamma;
                let q = [
                    wrap(waist),
                    wrap(shoulder),
                    wrap(elbow),
                    wrap(-(shoulder + elbow)),
                    0.0,
                ];
                let violation = self.first_violation(&q);
                out.push(Candidate { q, violation });
            }
        }
        if out.is_empty() {
            return Err(Unreachable::OutOfReach {
                needed_m: needed,
                min_m,
                max_m,
            });
        }
        // Candidates within limits first, so they are refined first.
        out.sort_by_key(|c| c.violation.is_some());
        Ok(out)
    }

    fn first_violation(&self, q: &[f64; 5]) -> Option<Unreachable> {
        JOINT_NAMES
            .iter()
            .zip(self.limits())
            .zip(q)
            .find(|((_, l), v)| !l.contains(**v))
            .map(|((name, l), &v)| Unreachable::JointLimit {
                joint: name,
                value_rad: v,
                lower_rad: l.lower_rad,
                upper_rad: l.upper_rad,
            })
    }

    /// Refines `seed` towards a level dish at `p`; returns the joints if FK confirms them.
    fn refine(&mut self, p: &Point3<f64>, seed: &[f64; 5]) -> Result<Joints, f64> {
        self.chain.set_joint_positions_clamped(seed);
        let target = Isometry3::from_parts(
            Translation3::from(p.coords),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), seed[0]),
        );
        let constraints = k::Constraints {
            rotation_z: false,
            ..Default::default()
        };
        let solver = k::JacobianIkSolver::new(1e-6, 1e-5, 1.0, 30);
        let solved = solver.solve_with_constraints(&self.chain, &target, &constraints);
        let fk = self.read_fk();
        let err = (fk.base_from_dish.translation.vector - p.coords).norm();
        let (pitch, roll) = pitch_roll_rad(&fk.base_from_dish.rotation);
        let mut q = [0.0; 5];
        for (o, v) in q.iter_mut().zip(self.chain.joint_positions()) {
            *o = v;
        }
        let q = Joints(q);
        let ok = solved.is_ok()
            && err < IK_POSITION_TOLERANCE_M
            && pitch.abs() < IK_LEVEL_TOLERANCE_RAD
            && roll.abs() < IK_LEVEL_TOLERANCE_RAD
            && self.check_limits(&q).is_ok();
        if ok { Ok(q) } else { Err(err) }
    }

    /// Every distinct level-dish solution for the dish centre at `p_in_base` (base frame),
    /// nearest to `reference` first (largest joint difference).
    pub fn ik_all(
        &mut self,
        p_in_base: &Point3<f64>,
        reference: &Joints,
    ) -> Result<Vec<Joints>, Unreachable> {
        if !p_in_base.coords.iter().all(|v| v.is_finite()) {
            return Err(Unreachable::NonFinite);
        }
        let candidates = self.geometric(p_in_base)?;
        let mut solutions: Vec<Joints> = Vec::new();
        let mut best_err = f64::INFINITY;
        let push = |q: Joints, sols: &mut Vec<Joints>| {
            if sols.iter().all(|s| s.max_abs_diff(&q) > 1e-3) {
                sols.push(q);
            }
        };
        for c in candidates.iter().filter(|c| c.violation.is_none()) {
            match self.refine(p_in_base, &c.q) {
                Ok(q) => push(q, &mut solutions),
                Err(e) => best_err = best_err.min(e),
            }
        }
        if solutions.is_empty() {
            // The generic seeds the vendor's IK uses, in case the geometric ones were not enough.
            let yaw = p_in_base.y.atan2(p_in_base.x);
            for w in [0.0, yaw, -2.0 * PI / 3.0, 2.0 * PI / 3.0] {
                match self.refine(p_in_base, &[w, 0.0, 0.0, 0.0, 0.0]) {
                    Ok(q) => push(q, &mut solutions),
                    Err(e) => best_err = best_err.min(e),
                }
            }
        }
        if solutions.is_empty() {
            return Err(candidates
                .into_iter()
                .find_map(|c| c.violation)
                .unwrap_or(Unreachable::NotConverged { error_m: best_err }));
        }
        solutions.sort_by(|a, b| {
            a.max_abs_diff(reference)
                .total_cmp(&b.max_abs_diff(reference))
        });
        Ok(solutions)
    }

    /// The level-dish solution for `p_in_base` nearest to `reference`.
    pub fn ik(
        &mut self,
        p_in_base: &Point3<f64>,
        reference: &Joints,
    ) -> Result<Joints, Unreachable> {
        let mut all = self.ik_all(p_in_base, reference)?;
        Ok(all.swap_remove(0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn ik_of_home_is_home() {
        let mut m = ArmModel::wx200([0.0; 3]).unwrap();
        let q = m
            .ik(&Point3::new(0.408575, 0.0, 0.31065), &Joints::HOME)
            .unwrap();
        assert!(q.max_abs_diff(&Joints::HOME) < 1e-6, "{q:?}");
    }

    #[test]
    fn round_trip_1000_seeded_reachable_targets_within_1mm() {
        // Targets are FK of random level poses within limits, so each is reachable by
        // construction; IK must find some solution whose FK lands within 1 mm.
        let mut m = ArmModel::wx200([0.06, 0.0, 0.0]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(860);
        let limits = *m.limits();
        let mut tried = 0;
        while tried < 1000 {
            let mut q = [0.0; 5];
            for (v, l) in q.iter_mut().zip(&limits).take(3) {
                *v = rng.random_range(l.lower_rad..l.upper_rad);
            }
            q[3] = -(q[1] + q[2]);
            if !limits[3].contains(q[3]) {
                continue;
            }
            tried += 1;
            let target = m.fk(&Joints(q)).unwrap().base_from_dish.translation.vector;
            let target = Point3::from(target);
            let sol = m
                .ik(&target, &Joints::HOME)
                .unwrap_or_else(|e| panic!("target {target} from {q:?}: {e}"));
            let got = m.fk(&sol).unwrap().base_from_dish;
            let err = (got.translation.vector - target.coords).norm();
            assert!(err < 1e-3, "target {target}: error {err} m");
            let (pitch, roll) = pitch_roll_rad(&got.rotation);
            assert!(pitch.abs() < 1e-3 && roll.abs() < 1e-3);
        }
    }

    #[test]
    fn beyond_reach_gets_a_reason() {
        let mut m = ArmModel::wx200([0.06, 0.0, 0.0]).unwrap();
        let err = m
            .ik(&Point3::new(1.0, 0.0, 0.2), &Joints::HOME)
            .unwrap_err();
        assert!(matches!(err, Unreachable::OutOfReach { .. }), "{err}");
        let err = m
            .ik(&Point3::new(f64::NAN, 0.0, 0.2), &Joints::HOME)
            .unwrap_err();
        assert_eq!(err, Unreachable::NonFinite);
    }

    #[test]
    fn deep_below_the_base_hits_a_joint_limit() {
        // Close to the base and far below it: geometrically reachable, but the shoulder would
        // have to swing beyond its limits.
        let mut m = ArmModel::wx200([0.06, 0.0, 0.0]).unwrap();
        let err = m
            .ik(&Point3::new(0.05, 0.0, -0.25), &Joints::HOME)
            .unwrap_err();
        assert!(matches!(err, Unreachable::JointLimit { .. }), "{err}");
    }
}

//! Motion timing for a joint move, the way the servos run it: a time-based trapezoid (Dynamixel
//! drive mode bit 2) with one total time and one acceleration time shared by every joint, so all
//! joints start and stop together and the arm moves along a straight line in joint space.
//!
//! The duration is the shortest one that keeps every joint under its velocity limit (URDF limit
//! times a safety fraction) and its acceleration limit, rounded up to the servos' 1 ms profile
//! resolution, and never shorter than a configured minimum.

use crate::model::{JointLimit, Joints};
use crate::{ArmError, Result};
use serde::Serialize;

/// Velocity and acceleration limits for planned moves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MotionLimits {
    /// Per-joint velocity limits (rad/s), already scaled down from the URDF's.
    pub velocity_rad_s: [f64; 5],
    /// Acceleration limit for every joint (rad/s^2).
    pub accel_rad_s2: f64,
    /// Shortest move duration (s).
    pub min_duration_s: f64,
}

impl MotionLimits {
    /// Limits from the URDF joint limits scaled by `velocity_fraction` (0, 1].
    pub fn from_urdf(
        limits: &[JointLimit; 5],
        velocity_fraction: f64,
        accel_rad_s2: f64,
        min_duration_s: f64,
    ) -> Result<Self> {
        let bad = |field: &str, reason: String| ArmError::InvalidValue {
            field: field.into(),
            reason,
        };
        if !(velocity_fraction > 0.0 && velocity_fraction <= 1.0) {
            return Err(bad(
                "velocity_fraction",
                format!("must be in (0, 1], got {velocity_fraction}"),
            ));
        }
        if !(accel_rad_s2.is_finite() && accel_rad_s2 > 0.0) {
            return Err(bad(
                "accel_rad_s2",
                format!("must be positive, got {accel_rad_s2}"),
            ));
        }
        if !(min_duration_s.is_finite() && (0.0..=30.0).contains(&min_duration_s)) {
            return Err(bad(
                "min_move_s",
                format!("must be in [0, 30] s, got {min_duration_s}"),
            ));
        }
        let mut v = [0.0; 5];
        for (o, l) in v.iter_mut().zip(limits) {
            *o = l.velocity_rad_s * velocity_fraction;
        }
        Ok(Self {
            velocity_rad_s: v,
            accel_rad_s2,
            min_duration_s,
        })
    }
}

/// A timed joint move, as the servos' time-based profile would run it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Move {
    /// Start joints (rad).
    pub from: Joints,
    /// End joints (rad).
    pub to: Joints,
    /// Total move time (s); a whole number of milliseconds (the servos' Profile Velocity).
    pub duration_s: f64,
    /// Acceleration (and deceleration) time (s); whole milliseconds, at most half the duration
    /// (the servos' Profile Acceleration).
    pub accel_s: f64,
}

/// Largest joint servo profile time (ms) the Profile Velocity register holds.
const MAX_PROFILE_MS: u64 = 32_737;

impl Move {
    /// Times the move `from -> to` under `limits`.
    pub fn plan(from: Joints, to: Joints, limits: &MotionLimits) -> Result<Move> {
        // Per-joint minimum cruise time (travel / velocity) and minimum accel-area (travel / accel).
        let mut d_v: f64 = 0.0;
        let mut d_a: f64 = 0.0;
        for ((a, b), v) in from.0.iter().zip(&to.0).zip(&limits.velocity_rad_s) {
            let travel = (b - a).abs();
            if !travel.is_finite() {
                return Err(ArmError::InvalidValue {
                    field: "joints".into(),
                    reason: "non-finite joint angle in a move".into(),
                });
            }
            d_v = d_v.max(travel / v);
            d_a = d_a.max(travel / limits.accel_rad_s2);
        }
        // With a shared total time T and accel time ta, joint j peaks at travel/(T - ta) and
        // accelerates at travel/((T - ta) ta). The shortest T: a trapezoid with ta = d_a/d_v when
        // d_a <= d_v^2, else a triangle with T = 2 sqrt(d_a).
        let t_min = if d_v == 0.0 {
            0.0
        } else if d_a <= d_v * d_v {
            d_v + d_a / d_v
        } else {
            2.0 * d_a.sqrt()
        };
        let t = t_min.max(limits.min_duration_s);
        let mut t_ms = (t * 1000.0 - 1e-9).ceil().max(1.0) as u64;
        loop {
            if t_ms > MAX_PROFILE_MS {
                return Err(ArmError::InvalidValue {
                    field: "move".into(),
                    reason: format!(
                        "needs {t_ms} ms, more than the servos' {MAX_PROFILE_MS} ms profile limit"
                    ),
                });
            }
            // The gentlest profile for this T: the longest accel time the velocity limit allows.
            let t_s = t_ms as f64 / 1000.0;
            let ta = (t_s - d_v).min(t_s / 2.0);
            let ta_ms = ((ta * 1000.0 - 1e-9).ceil() as u64)
                .min(t_ms / 2)
                .max(u64::from(t_ms > 1));
            let ta_s = ta_ms as f64 / 1000.0;
            let cruise = t_s - ta_s;
            let feasible = d_v == 0.0 || (cruise >= d_v - 1e-12 && cruise * ta_s >= d_a - 1e-12);
            if feasible {
                return Ok(Move {
                    from,
                    to,
                    duration_s: t_s,
                    accel_s: ta_s,
                });
            }
            t_ms += 1;
        }
    }

    /// Fraction of the way along the move at time `t` (s) from its start, in [0, 1].
    pub fn progress(&self, t_s: f64) -> f64 {
        let (tt, ta) = (self.duration_s, self.accel_s);
        if tt <= 0.0 || t_s >= tt {
            return 1.0;
        }
        if t_s <= 0.0 {
            return 0.0;
        }
        if ta <= 0.0 {
            return t_s / tt;
        }
        let vp = 1.0 / (tt - ta);
        let a = vp / ta;
        if t_s < ta {
            0.5 * a * t_s * t_s
        } else if t_s <= tt - ta {
            0.5 * a * ta * ta + vp * (t_s - ta)
        } else {
            let r = tt - t_s;
            1.0 - 0.5 * a * r * r
        }
    }

    /// Joints at time `t` (s) from the move's start.
    pub fn joints_at(&self, t_s: f64) -> Joints {
        self.from.lerp(&self.to, self.progress(t_s))
    }

    /// Joint-space samples along the path, start and end included, no more than `max_step_rad`
    /// apart in any joint. The path shape does not depend on the timing.
    pub fn path(&self, max_step_rad: f64) -> impl Iterator<Item = Joints> + '_ {
        let travel = self.from.max_abs_diff(&self.to);
        let n = ((travel / max_step_rad.max(1e-6)).ceil() as usize).max(1);
        (0..=n).map(move |i| self.from.lerp(&self.to, i as f64 / n as f64))
    }

    /// Peak velocity of each joint (rad/s).
    pub fn peak_velocity_rad_s(&self) -> [f64; 5] {
        let mut v = [0.0; 5];
        let cruise = self.duration_s - self.accel_s;
        if cruise > 0.0 {
            for (o, (a, b)) in v.iter_mut().zip(self.from.0.iter().zip(&self.to.0)) {
                *o = (b - a).abs() / cruise;
            }
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> MotionLimits {
        MotionLimits {
            velocity_rad_s: [1.0, 0.5, 1.0, 1.0, 1.0],
            accel_rad_s2: 2.0,
            min_duration_s: 0.0,
        }
    }

    #[test]
    fn trapezoid_by_hand() -> Result<()> {
        // Waist travels 2 rad at <= 1 rad/s, <= 2 rad/s^2: d_v = 2, d_a = 1 <= 4, so
        // T = 2 + 1/2 = 2.5 s and ta = 0.5 s (peak 1 rad/s, accel 2 rad/s^2).
        let m = Move::plan(Joints::HOME, Joints([2.0, 0.0, 0.0, 0.0, 0.0]), &limits())?;
        assert_eq!((m.duration_s, m.accel_s), (2.5, 0.5));
        assert!((m.peak_velocity_rad_s()[0] - 1.0).abs() < 1e-12);
        assert!((m.progress(1.25) - 0.5).abs() < 1e-12);
        assert_eq!(m.progress(0.0), 0.0);
        assert_eq!(m.progress(2.5), 1.0);
        // At ta: area of the accel ramp = 0.5 * 1 * 0.5 = 0.25 rad of 2 -> 0.125.
        assert!((m.progress(0.5) - 0.125).abs() < 1e-12);
        Ok(())
    }

    #[test]
    fn slowest_joint_sets_the_pace() -> Result<()> {
        // Shoulder at 0.5 rad/s moving 1 rad dominates the waist moving 1.5 rad at 1 rad/s.
        let m = Move::plan(Joints::HOME, Joints([1.5, 1.0, 0.0, 0.0, 0.0]), &limits())?;
        // d_v = max(1.5, 2) = 2, d_a = max(0.75, 0.5) = 0.75 -> T = 2 + 0.375 = 2.375 s.
        assert_eq!(m.duration_s, 2.375);
        let v = m.peak_velocity_rad_s();
        assert!(v[1] <= 0.5 + 1e-9 && v[0] <= 1.0 + 1e-9);
        Ok(())
    }

    #[test]
    fn short_moves_are_triangles_and_minimum_applies() -> Result<()> {
        // 0.02 rad: d_a = 0.01 > d_v^2 = 0.0004 -> triangle, T = 2 sqrt(0.01) = 0.2 s.
        let m = Move::plan(Joints::HOME, Joints([0.02, 0.0, 0.0, 0.0, 0.0]), &limits())?;
        assert_eq!((m.duration_s, m.accel_s), (0.2, 0.1));
        let mut l = limits();
        l.min_duration_s = 1.5;
        let m = Move::plan(Joints::HOME, Joints([0.02, 0.0, 0.0, 0.0, 0.0]), &l)?;
        assert_eq!((m.duration_s, m.accel_s), (1.5, 0.75));
        let still = Move::plan(Joints::HOME, Joints::HOME, &limits())?;
        assert_eq!(still.joints_at(0.3), Joints::HOME);
        Ok(())
    }

    #[test]
    fn limits_hold_after_millisecond_rounding() -> Result<()> {
        let l = limits();
        for k in 1..200 {
            let travel = k as f64 * 0.0137;
            let m = Move::plan(Joints::HOME, Joints([travel, 0.0, 0.0, 0.0, 0.0]), &l)?;
            let cruise = m.duration_s - m.accel_s;
            assert!(m.accel_s <= m.duration_s / 2.0 + 1e-12);
            assert!(travel / cruise <= 1.0 + 1e-9, "velocity at {travel}");
            assert!(
                travel / (cruise * m.accel_s) <= 2.0 + 1e-9,
                "accel at {travel}"
            );
        }
        Ok(())
    }

    #[test]
    fn path_steps_are_bounded_and_end_exactly() -> Result<()> {
        let to = Joints([1.0, -0.3, 0.2, 0.1, 0.0]);
        let m = Move::plan(Joints::HOME, to, &limits())?;
        let pts: Vec<_> = m.path(0.02).collect();
        assert_eq!(pts.len(), 51);
        assert_eq!(pts.last(), Some(&to));
        for w in pts.windows(2) {
            assert!(w[0].max_abs_diff(&w[1]) <= 0.02 + 1e-12);
        }
        Ok(())
    }
}

//! The paper's window filters: the boundary filter, the distance band and the stable-pose filter,
//! with their parameters in one [`LabelRules`] value.

use crate::bins::axis_clearance_rad;
use crate::frames::Vec3;
use crate::{LabelError, Result};

/// Open distance interval `(min_m, max_m)` a window's mean distance must fall in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceBand {
    /// Lower bound, exclusive (m).
    pub min_m: f64,
    /// Upper bound, exclusive (m).
    pub max_m: f64,
}

impl DistanceBand {
    /// The paper's band, (0.1, 0.65) m.
    pub const PAPER: DistanceBand = DistanceBand {
        min_m: 0.1,
        max_m: 0.65,
    };

    /// A band, checked: finite, non-negative, `min < max`.
    pub fn new(min_m: f64, max_m: f64) -> Result<Self> {
        if !(min_m.is_finite() && max_m.is_finite() && min_m >= 0.0 && min_m < max_m) {
            return Err(LabelError::InvalidRule {
                field: "distance_band",
                reason: format!("need 0 <= min < max, got ({min_m}, {max_m})"),
            });
        }
        Ok(Self { min_m, max_m })
    }

    /// True when `d` lies strictly inside the band (both limits exclusive, as in the paper).
    pub fn contains(&self, d_m: f64) -> bool {
        d_m > self.min_m && d_m < self.max_m
    }

    /// Which of `slices` equal slices of the band `d` falls in (0-based), if it is inside.
    pub fn slice_of(&self, d_m: f64, slices: usize) -> Option<usize> {
        let slices = slices.max(1);
        if !self.contains(d_m) {
            return None;
        }
        let f = (d_m - self.min_m) / (self.max_m - self.min_m);
        Some(((f * slices as f64) as usize).min(slices - 1))
    }
}

/// The stable-pose rule: every two source positions within `window_ns` before a window's last
/// sample lie less than `tolerance_m` apart, and the history really covers `window_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StablePose {
    /// How far back the source must have been still (ns); the paper's 7 s.
    pub window_ns: u64,
    /// Largest allowed distance between any two positions in that span (m), exclusive; 5 cm.
    pub tolerance_m: f64,
}

impl StablePose {
    /// The paper's rule: less than 5 cm of movement over at least 7 s.
    pub const PAPER: StablePose = StablePose {
        window_ns: 7_000_000_000,
        tolerance_m: 0.05,
    };

    /// Whether the source was still over the span ending at sample `end` of a pose series.
    ///
    /// `times_ns` must be sorted ascending and as long as `positions`. A series that does not
    /// reach back `window_ns` before `times_ns[end]` is not stable: the source was not seen
    /// still for long enough.
    pub fn is_stable(&self, times_ns: &[u64], positions: &[Vec3], end: usize) -> Result<bool> {
        if times_ns.len() != positions.len() {
            return Err(LabelError::LengthMismatch {
                times: times_ns.len(),
                positions: positions.len(),
            });
        }
        let (Some(&t_end), Some(_)) = (times_ns.get(end), positions.get(end)) else {
            return Err(LabelError::IndexOutOfRange {
                index: end,
                len: times_ns.len(),
            });
        };
        let Some(t_start) = t_end.checked_sub(self.window_ns) else {
            return Ok(false);
        };
        if times_ns.first().is_none_or(|&t0| t0 > t_start) {
            return Ok(false);
        }
        // First sample inside [t_start, t_end].
        let begin = times_ns[..=end].partition_point(|&t| t < t_start);
        let span = &positions[begin..=end];
        if span.iter().any(|p| !p.is_finite()) {
            return Ok(false);
        }
        // The bounding box decides almost every window without the all-pairs test: a side as
        // long as the tolerance holds two points at least that far apart, and a diagonal
        // shorter than it bounds every pair. The margins keep rounding on the exact test's side.
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in span {
            for (k, v) in [p.x, p.y, p.z].into_iter().enumerate() {
                lo[k] = lo[k].min(v);
                hi[k] = hi[k].max(v);
            }
        }
        let side: [f64; 3] = std::array::from_fn(|k| (hi[k] - lo[k]).max(0.0));
        let tol = self.tolerance_m;
        if side.iter().any(|&d| d >= tol * (1.0 + 1e-9)) {
            return Ok(false);
        }
        if (side[0] * side[0] + side[1] * side[1] + side[2] * side[2]).sqrt() < tol * (1.0 - 1e-9) {
            return Ok(true);
        }
        for (i, a) in span.iter().enumerate() {
            for b in &span[i + 1..] {
                if a.distance(*b) >= tol {
                    return Ok(false);
                }
            }
        }
        Ok(true)
    }
}

/// All labeling rules in one place; the dataset manifest records these values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelRules {
    /// Windows whose bearing is this close to a local axis or closer are dropped (rad); 10 deg.
    pub boundary_rad: f64,
    /// Mean-distance band for single-array windows.
    pub distance_band: DistanceBand,
    /// Stable-pose rule for single-array windows.
    pub stable_pose: StablePose,
}

impl Default for LabelRules {
    fn default() -> Self {
        Self {
            boundary_rad: 10f64.to_radians(),
            distance_band: DistanceBand::PAPER,
            stable_pose: StablePose::PAPER,
        }
    }
}

impl LabelRules {
    /// Rules with a boundary margin in degrees, checked to lie in [0, 45).
    pub fn with_boundary_deg(mut self, deg: f64) -> Result<Self> {
        if !(deg.is_finite() && (0.0..45.0).contains(&deg)) {
            return Err(LabelError::InvalidRule {
                field: "boundary_deg",
                reason: format!("need 0 <= deg < 45, got {deg}"),
            });
        }
        self.boundary_rad = deg.to_radians();
        Ok(self)
    }

    /// The boundary filter: keep a bearing only if it is *more* than `boundary_rad` from both
    /// local axes.
    pub fn passes_boundary(&self, bearing_rad: f64) -> bool {
        bearing_rad.is_finite() && axis_clearance_rad(bearing_rad) > self.boundary_rad
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The bounding-box shortcuts agree with the plain all-pairs test, also for spans
        /// whose diameter sits right at the tolerance.
        #[test]
        fn stability_equals_the_all_pairs_test(
            base in prop::collection::vec((0.0..0.04f64, 0.0..0.04f64, 0.0..0.03f64), 70..90),
            scale in prop::sample::select(vec![0.5, 1.0, 1.2, 1.25, 1.3, 2.0]),
        ) {
            let positions: Vec<Vec3> = base.iter().map(|&(x, y, z)| Vec3::new(x * scale, y * scale, z * scale)).collect();
            let times: Vec<u64> = (0..positions.len() as u64).map(|i| i * 100_000_000).collect();
            let end = positions.len() - 1;
            let rule = StablePose::PAPER;
            let begin = times.partition_point(|&t| t + rule.window_ns < times[end]);
            let span = &positions[begin..];
            let naive = times[0] + rule.window_ns <= times[end]
                && span.iter().enumerate().all(|(i, a)| span[i + 1..].iter().all(|b| a.distance(*b) < rule.tolerance_m));
            prop_assert_eq!(rule.is_stable(&times, &positions, end).ok(), Some(naive));
        }
    }

    #[test]
    fn boundary_filter_on_both_sides_of_10_degrees() {
        let rules = LabelRules::default();
        let pass = |d: f64| rules.passes_boundary(d.to_radians());
        // Around every axis: 10.5 deg away passes, 9.5 deg away does not.
        for axis in [0.0, 90.0, 180.0, -90.0, -180.0] {
            for side in [-1.0, 1.0] {
                assert!(pass(axis + side * 10.5), "axis {axis} side {side} at 10.5");
                assert!(!pass(axis + side * 9.5), "axis {axis} side {side} at 9.5");
            }
        }
        assert!(
            !pass(10.0),
            "exactly 10 deg is excluded: the rule is 'more than'"
        );
        assert!(pass(45.0));
        assert!(!rules.passes_boundary(f64::NAN));
    }

    #[test]
    fn distance_band_is_open() {
        let b = DistanceBand::PAPER;
        assert!(!b.contains(0.1));
        assert!(b.contains(0.100001));
        assert!(b.contains(0.649999));
        assert!(!b.contains(0.65));
        assert!(!b.contains(f64::NAN));
        assert!(DistanceBand::new(0.5, 0.2).is_err());
        assert!(DistanceBand::new(-0.1, 0.2).is_err());
    }

    fn series(n: usize, step_ns: u64, pos: impl Fn(usize) -> Vec3) -> (Vec<u64>, Vec<Vec3>) {
        (
            (0..n).map(|i| i as u64 * step_ns).collect(),
            (0..n).map(pos).collect(),
        )
    }

    #[test]
    fn stable_needs_seven_seconds_of_history() -> Result<()> {
        let rule = StablePose::PAPER;
        let (t, p) = series(100, 100_000_000, |_| Vec3::new(0.5, 0.5, 0.2));
        // Sample 69 is at 6.9 s: the history does not reach 7 s back.
        assert!(!rule.is_stable(&t, &p, 69)?);
        // Sample 70 is at 7.0 s: history starts exactly at t - 7 s.
        assert!(rule.is_stable(&t, &p, 70)?);
        Ok(())
    }

    #[test]
    fn stable_rejects_movement_of_five_cm_or_more_inside_the_span() -> Result<()> {
        let rule = StablePose::PAPER;
        // Source jumps 4.9 cm at 2 s: still stable. Jumps 5.0 cm: not.
        let jump = |d: f64| {
            series(100, 100_000_000, move |i| {
                Vec3::new(0.5 + if i >= 20 { d } else { 0.0 }, 0.5, 0.2)
            })
        };
        let (t, p) = jump(0.049);
        assert!(rule.is_stable(&t, &p, 80)?);
        let (t, p) = jump(0.05);
        assert!(!rule.is_stable(&t, &p, 80)?);
        // At 9.9 s the span starts at 2.9 s, after the jump: the move no longer counts.
        assert!(rule.is_stable(&t, &p, 99)?);
        Ok(())
    }

    #[test]
    fn stable_bad_input_is_an_error() {
        let rule = StablePose::PAPER;
        assert!(matches!(
            rule.is_stable(&[0, 1], &[Vec3::default()], 0),
            Err(LabelError::LengthMismatch { .. })
        ));
        assert!(matches!(
            rule.is_stable(&[0], &[Vec3::default()], 3),
            Err(LabelError::IndexOutOfRange { .. })
        ));
    }
}

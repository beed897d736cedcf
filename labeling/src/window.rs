//! Labels of one window of samples for one array.

use crate::bins::{DirectionBin, bearing_rad};
use crate::frames::{ArrayPose, Vec3};
use crate::{LabelError, Result};

/// The labels of one window for one array.
///
/// Bearing and bin come from the window's **mean local source position**; the distance target
/// from its **last sample**; the mean distance (what the distance band filters on) is the mean of
/// the per-sample distances. So a target can fall outside the band that selected its window, as
/// in the paper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowLabel {
    /// Mean source position in the array frame (m).
    pub mean_local: Vec3,
    /// Bearing of `mean_local` (rad, (-pi, pi]).
    pub bearing_rad: f64,
    /// Quadrant of `bearing_rad`; `None` exactly on an axis.
    pub bin: Option<DirectionBin>,
    /// Distance at the last sample: the regression target (m).
    pub target_distance_m: f64,
    /// Mean of the samples' distances (m).
    pub mean_distance_m: f64,
    /// Source position at the last sample, array frame (m).
    pub last_local: Vec3,
}

impl WindowLabel {
    /// Labels a window from its source positions in `bed`, oldest first.
    pub fn from_samples(array: &ArrayPose, positions_in_bed: &[Vec3]) -> Result<Self> {
        let Some(&last) = positions_in_bed.last() else {
            return Err(LabelError::EmptyWindow);
        };
        let n = positions_in_bed.len() as f64;
        let (sum_local, sum_dist) = positions_in_bed
            .iter()
            .fold((Vec3::default(), 0.0), |(sl, sd), &p| {
                (sl + array.local_from_bed(p), sd + array.distance_m(p))
            });
        let mean_local = sum_local * (1.0 / n);
        let bearing = bearing_rad(mean_local);
        Ok(Self {
            mean_local,
            bearing_rad: bearing,
            bin: DirectionBin::from_bearing(bearing),
            target_distance_m: array.distance_m(last),
            mean_distance_m: sum_dist / n,
            last_local: array.local_from_bed(last),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bearing_from_mean_distance_target_from_last() {
        let a = ArrayPose::new(0, Vec3::new(0.0, 0.0, 0.0), 0.0);
        // Two samples: (0.3, 0.1, 0) and (0.3, 0.3, 0). Mean (0.3, 0.2): bearing atan2(0.2, 0.3).
        let w =
            WindowLabel::from_samples(&a, &[Vec3::new(0.3, 0.1, 0.0), Vec3::new(0.3, 0.3, 0.0)])
                .unwrap();
        assert!((w.bearing_rad - 0.2f64.atan2(0.3)).abs() < 1e-12);
        assert_eq!(w.bin, Some(DirectionBin::FrontLeft));
        assert!((w.target_distance_m - (0.18f64).sqrt()).abs() < 1e-12);
        let mean_d = ((0.1f64).sqrt() + (0.18f64).sqrt()) / 2.0;
        assert!((w.mean_distance_m - mean_d).abs() < 1e-12);
    }

    #[test]
    fn distance_is_three_dimensional() {
        let a = ArrayPose::new(0, Vec3::new(1.0, 1.0, 0.1), 1.0);
        let w = WindowLabel::from_samples(&a, &[Vec3::new(1.3, 1.4, 0.1 + 1.2)]).unwrap();
        assert!((w.target_distance_m - 1.3).abs() < 1e-12); // 0.3-0.4-1.2 is a 1.3 triangle
    }

    #[test]
    fn empty_window_is_an_error() {
        let a = ArrayPose::new(0, Vec3::default(), 0.0);
        assert_eq!(
            WindowLabel::from_samples(&a, &[]),
            Err(LabelError::EmptyWindow)
        );
    }
}

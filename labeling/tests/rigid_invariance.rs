//! Labels are properties of the array-source pair, not of where the pair stands in the testbed:
//! moving both by one rigid yaw + translation must leave bearing, bin and distance unchanged.

// Test helpers may panic: a failed fixture is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use scensory_labeling::{
    ArrayPose, DirectionBin, LabelRules, Vec3, WindowLabel, axis_clearance_rad,
};
use std::f64::consts::PI;

fn vec3(r: f64) -> impl Strategy<Value = Vec3> {
    (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| Vec3::new(x, y, z))
}

fn moved(p: Vec3, yaw: f64, t: Vec3) -> Vec3 {
    p.rotated_z(yaw) + t
}

fn wrap(a: f64) -> f64 {
    let w = a.sin().atan2(a.cos());
    if w <= -PI { PI } else { w }
}

proptest! {
    #[test]
    fn rigid_motion_leaves_labels_unchanged(
        centre in vec3(1.0),
        array_yaw in -PI..PI,
        sources in prop::collection::vec(vec3(1.5), 1..8),
        yaw in -PI..PI,
        shift in vec3(2.0),
    ) {
        let array = ArrayPose::new(3, centre, array_yaw);
        let array_moved = ArrayPose::new(3, moved(centre, yaw, shift), wrap(array_yaw + yaw));
        let sources_moved: Vec<Vec3> = sources.iter().map(|&p| moved(p, yaw, shift)).collect();

        let a = WindowLabel::from_samples(&array, &sources).unwrap();
        let b = WindowLabel::from_samples(&array_moved, &sources_moved).unwrap();

        prop_assert!((a.target_distance_m - b.target_distance_m).abs() < 1e-9);
        prop_assert!((a.mean_distance_m - b.mean_distance_m).abs() < 1e-9);
        prop_assert!(a.mean_local.distance(b.mean_local) < 1e-9);
        // Compare bearings on the circle; (-pi, pi] wraps at the back axis.
        prop_assert!(wrap(a.bearing_rad - b.bearing_rad).abs() < 1e-9);
        // Bins agree wherever the bearing is not within rounding of an axis.
        if axis_clearance_rad(a.bearing_rad) > 1e-6 {
            prop_assert_eq!(a.bin, b.bin);
            let rules = LabelRules::default();
            prop_assert_eq!(rules.passes_boundary(a.bearing_rad), rules.passes_boundary(b.bearing_rad));
        }
    }

    #[test]
    fn every_off_axis_bearing_has_the_bin_of_its_quadrant(phi in -PI..PI) {
        prop_assume!(axis_clearance_rad(phi) > 1e-9);
        let bin = DirectionBin::from_bearing(phi).unwrap();
        // The bin's centre is within 45 deg of the bearing.
        prop_assert!(wrap(bin.centre_rad() - phi).abs() < PI / 4.0 + 1e-9);
    }
}

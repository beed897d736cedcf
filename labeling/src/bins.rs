//! Bearing, the four direction bins and their numbering, and the distance of a bearing from the
//! bin boundaries (the local axes).

use crate::frames::Vec3;
use std::f64::consts::{FRAC_PI_2, PI};

/// Bearing of a local point, `atan2(y', x')`, in (-pi, pi] (rad). The height is ignored.
pub fn bearing_rad(local: Vec3) -> f64 {
    let phi = local.y.atan2(local.x);
    // atan2(-0.0, x<0) is -pi; the convention is the half-open (-pi, pi].
    if phi <= -PI { PI } else { phi }
}

/// An angle wrapped into the same half-open (-pi, pi] (rad).
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}

/// Angular distance from a bearing to the nearest local axis (0, +-90, 180 deg), in [0, pi/4] (rad).
pub fn axis_clearance_rad(bearing_rad: f64) -> f64 {
    let r = bearing_rad.abs() % FRAC_PI_2;
    r.min(FRAC_PI_2 - r)
}

/// The four direction bins, numbered as the paper's mobile deployment uses them (bin centres at
/// 135, 45, -135 and -45 deg).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum DirectionBin {
    /// Bin 0: bearing in (90, 180) deg, behind the board and to its left.
    BackLeft = 0,
    /// Bin 1: bearing in (0, 90) deg, in front and to the left.
    FrontLeft = 1,
    /// Bin 2: bearing in (-180, -90) deg, behind and to the right.
    BackRight = 2,
    /// Bin 3: bearing in (-90, 0) deg, in front and to the right.
    FrontRight = 3,
}

impl DirectionBin {
    /// All bins in index order.
    pub const ALL: [DirectionBin; 4] = [
        DirectionBin::BackLeft,
        DirectionBin::FrontLeft,
        DirectionBin::BackRight,
        DirectionBin::FrontRight,
    ];

    /// The bin index, 0..=3.
    pub const fn index(self) -> u8 {
        self as u8
    }

    /// The bin with this index, if it is 0..=3.
    pub fn from_index(i: u8) -> Option<Self> {
        Self::ALL.get(usize::from(i)).copied()
    }

    /// The bin's centre bearing (rad).
    pub fn centre_rad(self) -> f64 {
        match self {
            DirectionBin::BackLeft => 0.75 * PI,
            DirectionBin::FrontLeft => 0.25 * PI,
            DirectionBin::BackRight => -0.75 * PI,
            DirectionBin::FrontRight => -0.25 * PI,
        }
    }

    /// A short name for tables: `back-left`, `front-left`, `back-right`, `front-right`.
    pub fn name(self) -> &'static str {
        match self {
            DirectionBin::BackLeft => "back-left",
            DirectionBin::FrontLeft => "front-left",
            DirectionBin::BackRight => "back-right",
            DirectionBin::FrontRight => "front-right",
        }
    }

    /// The quadrant a bearing lies in; `None` exactly on an axis (those windows never survive
    /// the boundary filter anyway).
    pub fn from_bearing(bearing_rad: f64) -> Option<Self> {
        if !bearing_rad.is_finite() {
            return None;
        }
        let phi = bearing_rad;
        if phi > FRAC_PI_2 && phi < PI {
            Some(DirectionBin::BackLeft)
        } else if phi > 0.0 && phi < FRAC_PI_2 {
            Some(DirectionBin::FrontLeft)
        } else if phi > -PI && phi < -FRAC_PI_2 {
            Some(DirectionBin::BackRight)
        } else if phi > -FRAC_PI_2 && phi < 0.0 {
            Some(DirectionBin::FrontRight)
        } else {
            None
        }
    }

    /// The quadrant of a local point (its bearing's bin).
    pub fn from_local(local: Vec3) -> Option<Self> {
        Self::from_bearing(bearing_rad(local))
    }
}

/// Multi-array direction bins: the same quadrant rule applied in the `bed` frame about an origin
/// (by default the testbed centre), with x forward and y left.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BedBins {
    /// The origin the bins are taken about, in `bed` (m).
    pub origin: Vec3,
}

impl BedBins {
    /// Bins about `origin`.
    pub const fn new(origin: Vec3) -> Self {
        Self { origin }
    }

    /// Bins about the centre of a testbed of the given size (m): `(lx/2, ly/2, 0)`.
    pub fn testbed_centre(size_m: [f64; 3]) -> Self {
        Self::new(Vec3::new(size_m[0] / 2.0, size_m[1] / 2.0, 0.0))
    }

    /// The source's position relative to the origin (frame axes are `bed`'s).
    pub fn relative(&self, p_in_bed: Vec3) -> Vec3 {
        p_in_bed - self.origin
    }

    /// Bearing of a `bed` point about the origin (rad).
    pub fn bearing_rad(&self, p_in_bed: Vec3) -> f64 {
        bearing_rad(self.relative(p_in_bed))
    }

    /// Bin of a `bed` point about the origin.
    pub fn bin(&self, p_in_bed: Vec3) -> Option<DirectionBin> {
        DirectionBin::from_bearing(self.bearing_rad(p_in_bed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ArrayPose;

    fn deg(d: f64) -> f64 {
        d.to_radians()
    }

    #[test]
    fn bearing_is_half_open_at_180() {
        assert_eq!(bearing_rad(Vec3::new(-1.0, 0.0, 0.0)), PI);
        assert_eq!(bearing_rad(Vec3::new(-1.0, -0.0, 0.0)), PI);
        assert!((bearing_rad(Vec3::new(1.0, 1.0, 5.0)) - deg(45.0)).abs() < 1e-12);
        assert!((bearing_rad(Vec3::new(-1.0, -1.0, 0.0)) + deg(135.0)).abs() < 1e-12);
    }

    #[test]
    fn wrap_angle_keeps_angles_in_the_half_open_circle() {
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.25) - 0.25).abs() < 1e-12);
    }

    #[test]
    fn every_bin_from_hand_picked_points() {
        // (x', y') -> bin, one point per quadrant, and the bin centres themselves.
        let cases = [
            ((-0.2, 0.1), DirectionBin::BackLeft),
            ((0.3, 0.05), DirectionBin::FrontLeft),
            ((-0.1, -0.4), DirectionBin::BackRight),
            ((0.2, -0.2), DirectionBin::FrontRight),
        ];
        for ((x, y), bin) in cases {
            assert_eq!(DirectionBin::from_local(Vec3::new(x, y, 0.0)), Some(bin));
        }
        for bin in DirectionBin::ALL {
            assert_eq!(DirectionBin::from_bearing(bin.centre_rad()), Some(bin));
            assert_eq!(DirectionBin::from_index(bin.index()), Some(bin));
        }
        assert_eq!(DirectionBin::from_index(4), None);
    }

    #[test]
    fn axes_belong_to_no_bin() {
        for d in [0.0, 90.0, 180.0, -90.0] {
            assert_eq!(DirectionBin::from_bearing(deg(d)), None, "{d} deg");
        }
        assert_eq!(DirectionBin::from_bearing(f64::NAN), None);
    }

    #[test]
    fn axis_clearance_by_hand() {
        let cases = [
            (0.0, 0.0),
            (10.0, 10.0),
            (45.0, 45.0),
            (80.0, 10.0),
            (100.0, 10.0),
            (135.0, 45.0),
            (179.0, 1.0),
            (180.0, 0.0),
            (-30.0, 30.0),
            (-95.0, 5.0),
            (-170.0, 10.0),
        ];
        for (b, c) in cases {
            assert!(
                (axis_clearance_rad(deg(b)) - deg(c)).abs() < 1e-9,
                "bearing {b}: got {} deg",
                axis_clearance_rad(deg(b)).to_degrees()
            );
        }
    }

    #[test]
    fn rotated_arrays_by_hand() {
        let c = Vec3::new(0.75, 0.5, 0.2);
        // yaw 0: bed directions are local directions.
        let a0 = ArrayPose::new(0, c, 0.0);
        // yaw 90: facing bed +y, so bed +x is to the right (bearing -90).
        let a90 = ArrayPose::new(1, c, deg(90.0));
        // yaw -135: facing south-west.
        let a135 = ArrayPose::new(2, c, deg(-135.0));
        let r = 0.3;
        let ne = c + Vec3::new(r, r, 0.0);
        let nw = c + Vec3::new(-r, r, 0.0);
        let east = c + Vec3::new(r, 0.0, 0.0);
        let west = c + Vec3::new(-r, 0.0, 0.0);
        let north = c + Vec3::new(0.0, r, 0.0);
        let south = c + Vec3::new(0.0, -r, 0.0);
        let bin = |a: &ArrayPose, p| DirectionBin::from_local(a.local_from_bed(p));
        assert_eq!(bin(&a0, ne), Some(DirectionBin::FrontLeft));
        assert_eq!(bin(&a0, nw), Some(DirectionBin::BackLeft));
        // Facing +y: north-east is in front (y) and to the right (x).
        assert_eq!(bin(&a90, ne), Some(DirectionBin::FrontRight));
        assert_eq!(bin(&a90, nw), Some(DirectionBin::FrontLeft));
        assert_eq!(
            bin(&a90, c + Vec3::new(r, -r, 0.0)),
            Some(DirectionBin::BackRight)
        );
        assert_eq!(
            bin(&a90, c + Vec3::new(-r, -r, 0.0)),
            Some(DirectionBin::BackLeft)
        );
        // Facing -135: west is 45 deg clockwise (front-right), south 45 deg counter-clockwise
        // (front-left), east 135 ccw (back-left), north 135 cw (back-right).
        assert_eq!(bin(&a135, west), Some(DirectionBin::FrontRight));
        assert_eq!(bin(&a135, south), Some(DirectionBin::FrontLeft));
        assert_eq!(bin(&a135, east), Some(DirectionBin::BackLeft));
        assert_eq!(bin(&a135, north), Some(DirectionBin::BackRight));
        let phi = bearing_rad(a135.local_from_bed(west));
        assert!((phi - deg(-45.0)).abs() < 1e-12);
    }

    #[test]
    fn bed_bins_about_the_testbed_centre() {
        let bins = BedBins::testbed_centre([1.5, 1.0, 0.6]);
        assert_eq!(bins.origin, Vec3::new(0.75, 0.5, 0.0));
        assert_eq!(
            bins.bin(Vec3::new(1.0, 0.9, 0.3)),
            Some(DirectionBin::FrontLeft)
        );
        assert_eq!(
            bins.bin(Vec3::new(0.2, 0.9, 0.3)),
            Some(DirectionBin::BackLeft)
        );
        assert_eq!(
            bins.bin(Vec3::new(0.2, 0.1, 0.3)),
            Some(DirectionBin::BackRight)
        );
        assert_eq!(
            bins.bin(Vec3::new(1.2, 0.1, 0.3)),
            Some(DirectionBin::FrontRight)
        );
        assert_eq!(bins.bin(Vec3::new(1.2, 0.5, 0.3)), None);
    }
}

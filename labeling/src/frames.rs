//! Points and array poses, and the transforms between the `bed` frame and an array's local frame.

use std::ops::{Add, Mul, Sub};

/// A point or vector in metres. Which frame it is in is said by the name that holds it
/// (`p_in_bed`, `local`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vec3 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}

impl Vec3 {
    /// A vector from its components (m).
    pub const fn new(x: f64, y: f64, z: f64) -> Self {
        Self { x, y, z }
    }

    /// From `[x, y, z]`.
    pub const fn from_array(a: [f64; 3]) -> Self {
        Self::new(a[0], a[1], a[2])
    }

    /// As `[x, y, z]`.
    pub const fn to_array(self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }

    /// Euclidean length (m).
    pub fn norm(self) -> f64 {
        (self.x * self.x + self.y * self.y + self.z * self.z).sqrt()
    }

    /// Euclidean distance to `other` (m).
    pub fn distance(self, other: Vec3) -> f64 {
        (self - other).norm()
    }

    /// True when every component is finite.
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }

    /// This vector turned by `yaw_rad` about +z.
    pub fn rotated_z(self, yaw_rad: f64) -> Vec3 {
        let (s, c) = yaw_rad.sin_cos();
        Vec3::new(c * self.x - s * self.y, s * self.x + c * self.y, self.z)
    }
}

impl Add for Vec3 {
    type Output = Vec3;
    fn add(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}

impl Sub for Vec3 {
    type Output = Vec3;
    fn sub(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}

impl Mul<f64> for Vec3 {
    type Output = Vec3;
    fn mul(self, k: f64) -> Vec3 {
        Vec3::new(self.x * k, self.y * k, self.z * k)
    }
}

/// Where a sensor array sits in `bed`: its centre and the yaw of its facing direction (the board
/// normal, local +x) about `bed` +z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArrayPose {
    /// Array id (0..=5 on the standard rig).
    pub id: u8,
    /// Array centre in `bed` (m).
    pub position: Vec3,
    /// Yaw of local +x from `bed` +x, counter-clockwise (rad).
    pub yaw_rad: f64,
}

impl ArrayPose {
    /// A pose from its id, centre (m) and yaw (rad).
    pub const fn new(id: u8, position: Vec3, yaw_rad: f64) -> Self {
        Self {
            id,
            position,
            yaw_rad,
        }
    }

    /// `p' = R(yaw)^T (p - c)`: a `bed` point in this array's local frame (the paper's
    /// `R(theta_s)` is this global-to-local rotation).
    pub fn local_from_bed(&self, p_in_bed: Vec3) -> Vec3 {
        (p_in_bed - self.position).rotated_z(-self.yaw_rad)
    }

    /// The inverse of [`Self::local_from_bed`].
    pub fn bed_from_local(&self, p_local: Vec3) -> Vec3 {
        p_local.rotated_z(self.yaw_rad) + self.position
    }

    /// 3-D distance from the array centre to a `bed` point (m).
    pub fn distance_m(&self, p_in_bed: Vec3) -> f64 {
        self.position.distance(p_in_bed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn close(a: Vec3, b: Vec3) -> bool {
        a.distance(b) < 1e-12
    }

    #[test]
    fn local_frame_of_an_unrotated_array_is_a_translation() {
        let a = ArrayPose::new(0, Vec3::new(1.0, 0.5, 0.2), 0.0);
        assert!(close(
            a.local_from_bed(Vec3::new(1.3, 0.4, 0.25)),
            Vec3::new(0.3, -0.1, 0.05)
        ));
    }

    #[test]
    fn yaw_90_turns_bed_y_into_local_x() {
        // Facing +y: a point further along +y is in front; a point at -x (bed) is to its left.
        let a = ArrayPose::new(1, Vec3::new(0.0, 0.0, 0.0), FRAC_PI_2);
        assert!(close(
            a.local_from_bed(Vec3::new(0.0, 0.2, 0.0)),
            Vec3::new(0.2, 0.0, 0.0)
        ));
        assert!(close(
            a.local_from_bed(Vec3::new(-0.3, 0.0, 0.1)),
            Vec3::new(0.0, 0.3, 0.1)
        ));
    }

    #[test]
    fn bed_and_local_round_trip() {
        let a = ArrayPose::new(2, Vec3::new(0.4, 0.7, 0.15), -2.356);
        let p = Vec3::new(0.11, 0.92, 0.31);
        assert!(close(a.bed_from_local(a.local_from_bed(p)), p));
    }
}

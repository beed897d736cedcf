//! What a single source point would be labelled for each array, and the coverage cells a
//! waypoint planner balances (each array's four bins and slices of its distance band, and the
//! testbed's four quadrants that the multi-array labels use).

use crate::bins::{BedBins, DirectionBin, bearing_rad};
use crate::filters::LabelRules;
use crate::frames::{ArrayPose, Vec3};

/// The labels a source held still at one point gets from one array.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointLabel {
    /// The array's id.
    pub array_id: u8,
    /// The point in the array frame (m).
    pub local: Vec3,
    /// Its bearing (rad).
    pub bearing_rad: f64,
    /// Its quadrant (`None` exactly on an axis).
    pub bin: Option<DirectionBin>,
    /// 3-D distance (m).
    pub distance_m: f64,
    /// Whether the bearing passes the boundary filter.
    pub clear_of_boundary: bool,
    /// Whether the distance lies in the band.
    pub in_band: bool,
}

impl PointLabel {
    /// Labels `p_in_bed` for `array` under `rules`.
    pub fn new(array: &ArrayPose, p_in_bed: Vec3, rules: &LabelRules) -> Self {
        let local = array.local_from_bed(p_in_bed);
        let bearing = bearing_rad(local);
        let distance = array.distance_m(p_in_bed);
        Self {
            array_id: array.id,
            local,
            bearing_rad: bearing,
            bin: DirectionBin::from_bearing(bearing),
            distance_m: distance,
            clear_of_boundary: rules.passes_boundary(bearing),
            in_band: rules.distance_band.contains(distance),
        }
    }

    /// The bin this point counts for in a dataset: `Some` only if it survives both the boundary
    /// filter and the distance band.
    pub fn usable_bin(&self) -> Option<DirectionBin> {
        if self.clear_of_boundary && self.in_band {
            self.bin
        } else {
            None
        }
    }
}

/// Coverage cells over a set of arrays: per array, its four bins and `distance_slices` equal
/// slices of the distance band, then (with [`Coverage::with_bed_bins`]) the four multi-array
/// bins about the testbed. A point fills a cell only if it would survive the filters (the
/// boundary filter in both frames, the band for an array's cells).
#[derive(Debug, Clone, PartialEq)]
pub struct Coverage {
    arrays: Vec<ArrayPose>,
    rules: LabelRules,
    distance_slices: usize,
    bed: Option<BedBins>,
}

/// Waypoints keep this far from bin boundaries (deg): the dataset's 10 deg plus a margin for
/// the arm's 5-8 mm accuracy, so a planned bin survives the boundary filter.
pub const PLANNING_BOUNDARY_DEG: f64 = 12.0;
/// Equal slices of the distance band a waypoint planner balances.
pub const PLANNING_DISTANCE_SLICES: usize = 5;

impl Coverage {
    /// The coverage waypoint planners balance: the paper's band, a boundary margin of
    /// [`PLANNING_BOUNDARY_DEG`], [`PLANNING_DISTANCE_SLICES`] slices and the multi-array bins
    /// `bed`.
    pub fn for_planning(arrays: Vec<ArrayPose>, bed: BedBins) -> Self {
        let rules = LabelRules {
            boundary_rad: PLANNING_BOUNDARY_DEG.to_radians(),
            ..LabelRules::default()
        };
        Self::new(arrays, rules, PLANNING_DISTANCE_SLICES).with_bed_bins(bed)
    }

    /// Coverage over `arrays`; `rules.boundary_rad` may be set wider than the dataset's so
    /// waypoints keep a margin from bin boundaries. At least one distance slice is used.
    pub fn new(arrays: Vec<ArrayPose>, rules: LabelRules, distance_slices: usize) -> Self {
        Self {
            arrays,
            rules,
            distance_slices: distance_slices.max(1),
            bed: None,
        }
    }

    /// The same cells and the four multi-array bins about `bed` after them.
    pub fn with_bed_bins(self, bed: BedBins) -> Self {
        Self {
            bed: Some(bed),
            ..self
        }
    }

    /// The multi-array bins, if they are cells.
    pub fn bed_bins(&self) -> Option<&BedBins> {
        self.bed.as_ref()
    }

    /// The arrays, in the order cells are numbered.
    pub fn arrays(&self) -> &[ArrayPose] {
        &self.arrays
    }

    /// The rules cells are judged by.
    pub fn rules(&self) -> &LabelRules {
        &self.rules
    }

    /// Number of distance slices per array.
    pub fn distance_slices(&self) -> usize {
        self.distance_slices
    }

    fn cells_per_array(&self) -> usize {
        DirectionBin::ALL.len() + self.distance_slices
    }

    /// Total number of cells.
    pub fn cell_count(&self) -> usize {
        self.arrays.len() * self.cells_per_array()
            + if self.bed.is_some() {
                DirectionBin::ALL.len()
            } else {
                0
            }
    }

    /// Cell index of an array's bin.
    pub fn bin_cell(&self, array_index: usize, bin: DirectionBin) -> usize {
        array_index * self.cells_per_array() + usize::from(bin.index())
    }

    /// Cell index of an array's distance slice.
    pub fn slice_cell(&self, array_index: usize, slice: usize) -> usize {
        array_index * self.cells_per_array() + DirectionBin::ALL.len() + slice
    }

    /// Cell index of a multi-array bin (meaningful with [`Coverage::with_bed_bins`]).
    pub fn bed_cell(&self, bin: DirectionBin) -> usize {
        self.arrays.len() * self.cells_per_array() + usize::from(bin.index())
    }

    /// The cells that share an even share, in this order: each array's bins, then its slices
    /// (array by array), then the testbed's bins (with [`Coverage::with_bed_bins`]).
    pub fn families(&self) -> Vec<Vec<usize>> {
        let mut out = Vec::with_capacity(2 * self.arrays.len() + 1);
        for ai in 0..self.arrays.len() {
            out.push(
                DirectionBin::ALL
                    .iter()
                    .map(|b| self.bin_cell(ai, *b))
                    .collect(),
            );
            out.push(
                (0..self.distance_slices)
                    .map(|s| self.slice_cell(ai, s))
                    .collect(),
            );
        }
        if self.bed.is_some() {
            out.push(
                DirectionBin::ALL
                    .iter()
                    .map(|b| self.bed_cell(*b))
                    .collect(),
            );
        }
        out
    }

    /// How many of `count` waypoints each cell should get if coverage were perfectly even: a
    /// quarter for each bin, an equal share for each distance slice.
    pub fn targets(&self, count: usize) -> Vec<f64> {
        let n = count as f64;
        let array_cells = self.arrays.len() * self.cells_per_array();
        (0..self.cell_count())
            .map(|c| {
                if c >= array_cells || c % self.cells_per_array() < DirectionBin::ALL.len() {
                    n / DirectionBin::ALL.len() as f64
                } else {
                    n / self.distance_slices as f64
                }
            })
            .collect()
    }

    /// Which distance slice `d` falls in, if it is inside the band.
    pub fn slice_of(&self, d_m: f64) -> Option<usize> {
        self.rules.distance_band.slice_of(d_m, self.distance_slices)
    }

    /// Labels of `p_in_bed` for every array, in array order.
    pub fn labels(&self, p_in_bed: Vec3) -> impl Iterator<Item = PointLabel> + '_ {
        self.arrays
            .iter()
            .map(move |a| PointLabel::new(a, p_in_bed, &self.rules))
    }

    /// Appends to `out` the cells a waypoint at `p_in_bed` fills.
    pub fn cells(&self, p_in_bed: Vec3, out: &mut Vec<usize>) {
        for (i, label) in self.labels(p_in_bed).enumerate() {
            if let Some(bin) = label.usable_bin() {
                out.push(self.bin_cell(i, bin));
            }
            if let Some(s) = self.slice_of(label.distance_m) {
                out.push(self.slice_cell(i, s));
            }
        }
        if let Some(bed) = &self.bed {
            let bearing = bed.bearing_rad(p_in_bed);
            if let Some(bin) =
                DirectionBin::from_bearing(bearing).filter(|_| self.rules.passes_boundary(bearing))
            {
                out.push(self.bed_cell(bin));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_of_a_point_by_hand() {
        let arrays = vec![
            ArrayPose::new(0, Vec3::new(0.0, 0.0, 0.0), 0.0),
            ArrayPose::new(1, Vec3::new(1.0, 0.0, 0.0), 0.0),
        ];
        let cov = Coverage::new(arrays, LabelRules::default(), 5);
        assert_eq!(cov.cell_count(), 18);
        // (0.2, 0.2, 0): array 0 sees it front-left at 0.283 m (slice 1 of 5 over 0.1..0.65);
        // array 1 sees it back-left at 0.825 m, outside the band: no cells.
        let mut out = Vec::new();
        cov.cells(Vec3::new(0.2, 0.2, 0.0), &mut out);
        assert_eq!(
            out,
            vec![
                cov.bin_cell(0, DirectionBin::FrontLeft),
                cov.slice_cell(0, 1)
            ]
        );
        assert_eq!(cov.slice_of(0.1), None);
        assert_eq!(cov.slice_of(0.64999), Some(4));

        // With the multi-array bins about (0.5, 0.5): the point lies at bearing -135 deg from
        // there (back-right, 45 deg from either boundary); (0.5, 0.6) at exactly 90 deg is on a
        // boundary and fills no bed cell.
        let cov = cov.with_bed_bins(BedBins::new(Vec3::new(0.5, 0.5, 0.0)));
        assert_eq!(cov.cell_count(), 22);
        assert_eq!(cov.bed_cell(DirectionBin::ALL[0]), 18);
        out.clear();
        cov.cells(Vec3::new(0.2, 0.2, 0.0), &mut out);
        let back_right = DirectionBin::from_bearing((-135.0f64).to_radians());
        assert_eq!(out.last().copied(), back_right.map(|b| cov.bed_cell(b)));
        assert_eq!(out.len(), 3);
        out.clear();
        cov.cells(Vec3::new(0.5, 0.6, 0.0), &mut out);
        assert!(out.iter().all(|&c| c < 18), "{out:?}");
        let t = cov.targets(8);
        assert_eq!((t[0], t[4], t[18], t[21]), (2.0, 1.6, 2.0, 2.0));
        let f = cov.families();
        assert_eq!(f.len(), 5);
        assert_eq!(
            (f[0].clone(), f[1].clone()),
            (vec![0, 1, 2, 3], vec![4, 5, 6, 7, 8])
        );
        assert_eq!(
            (f[2][0], f[3][4], f[4].clone()),
            (9, 17, vec![18, 19, 20, 21])
        );
    }
}

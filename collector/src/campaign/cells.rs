//! Coverage cells as plans and follow-ups report them: per array, its bins and band slices;
//! the testbed's bins. Counted in waypoints (a plan) or windows (a follow-up's balance).

use scensory_labeling::{Coverage, DirectionBin};
use serde::Serialize;

/// One array's cells: waypoints in a plan (`usize`), windows in a follow-up's balance (`f64`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArrayCells<T = usize> {
    /// The array's id.
    pub array_id: u8,
    /// Per bin 0..=3 (usable: clear of the boundaries, inside the band).
    pub bins: [T; 4],
    /// Per band slice.
    pub slices: Vec<T>,
}

impl<T: Copy + Default> ArrayCells<T> {
    /// Every array's cells of `coverage`, in the rig's order, from per-cell values.
    pub(crate) fn all(coverage: &Coverage, per_cell: &[T]) -> Vec<Self> {
        let at = |c: usize| per_cell.get(c).copied().unwrap_or_default();
        coverage
            .arrays()
            .iter()
            .enumerate()
            .map(|(ai, a)| ArrayCells {
                array_id: a.id,
                bins: DirectionBin::ALL.map(|b| at(coverage.bin_cell(ai, b))),
                slices: (0..coverage.distance_slices())
                    .map(|s| at(coverage.slice_cell(ai, s)))
                    .collect(),
            })
            .collect()
    }
}

/// The testbed bins' values (0..=3) from per-cell values of `coverage`.
pub(crate) fn testbed_bins<T: Copy + Default>(coverage: &Coverage, per_cell: &[T]) -> [T; 4] {
    DirectionBin::ALL.map(|b| {
        per_cell
            .get(coverage.bed_cell(b))
            .copied()
            .unwrap_or_default()
    })
}

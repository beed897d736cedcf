//! A dataset version's balance, from its manifest's window counts (`Manifest::coverage`):
//!
//! - `classes.png`: per species, its single-array and multi-array windows in each split;
//! - `bins.png`: per split and array, the single-array windows per direction bin and per
//!   slice of the distance band, and per split the multi-array windows per testbed bin.
//!
//! Each cell is shaded by its share of the largest in its column (`classes`) or row (`bins`),
//! so an even split is an even green and a thin class or bin stands out white.

use crate::Result;
use crate::draw::{CellTable, good_shade};
use scensory_dataset::Manifest;
use scensory_dataset::store::SpeciesCells;
use scensory_labeling::DirectionBin;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Draws the version's balance plots into `dir` (created); the files written, none for a
/// version built before windows were counted per cell.
pub fn plots(manifest: &Manifest, dir: &Path) -> Result<Vec<PathBuf>> {
    if manifest.coverage.is_empty() {
        return Ok(Vec::new());
    }
    std::fs::create_dir_all(dir).map_err(|error| crate::ReportError::Io {
        file: dir.to_path_buf(),
        error,
    })?;
    let name = format!("{}@v{}", manifest.name, manifest.version);
    let mut out = Vec::new();
    for (file, table) in [
        ("classes.png", classes(manifest, &name)),
        ("bins.png", bins(manifest, &name)),
    ] {
        let path = dir.join(file);
        table.draw(&path)?;
        out.push(path);
    }
    Ok(out)
}

/// The species (rows) by split and window kind (columns) table.
pub fn classes(manifest: &Manifest, name: &str) -> CellTable {
    let mut species: Vec<&str> = manifest
        .coverage
        .values()
        .flat_map(|by| by.keys().map(String::as_str))
        .collect();
    species.sort_unstable();
    species.dedup();
    let mut columns = Vec::new();
    let mut values: Vec<Vec<u64>> = vec![Vec::new(); species.len()];
    for (split, by) in &manifest.coverage {
        for (kind, count) in [
            ("single", single as fn(&SpeciesCells) -> u64),
            ("multi", multi),
        ] {
            columns.push(format!("{} {kind}", split.as_str()));
            for (row, s) in values.iter_mut().zip(&species) {
                row.push(by.get(*s).map_or(0, count));
            }
        }
    }
    let col_max: Vec<u64> = (0..columns.len())
        .map(|c| values.iter().map(|r| r[c]).max().unwrap_or(0))
        .collect();
    CellTable {
        title: format!("{name}: windows per species and split"),
        note: "shade: the share of the column's largest class (white: none)".into(),
        columns,
        rows: species.iter().map(|s| s.to_string()).collect(),
        cells: values
            .iter()
            .map(|r| r.iter().zip(&col_max).map(|(v, m)| cell(*v, *m)).collect())
            .collect(),
    }
}

/// The split-and-array (rows) by bin and band slice (columns) table.
pub fn bins(manifest: &Manifest, name: &str) -> CellTable {
    let slices = manifest
        .coverage
        .values()
        .flat_map(|by| by.values())
        .flat_map(|c| c.arrays.values().map(|a| a.slices.len()))
        .max()
        .unwrap_or(0);
    let mut columns: Vec<String> = DirectionBin::ALL
        .iter()
        .map(|b| b.name().to_string())
        .collect();
    columns.extend((1..=slices).map(|k| format!("slice {k}")));
    let mut rows = Vec::new();
    let mut cells = Vec::new();
    for (split, by) in &manifest.coverage {
        let mut all = SpeciesCells::default();
        for c in by.values() {
            all.add(c);
        }
        let mut row = |label: String, bins: &[u64], slice_counts: Option<&[u64]>| {
            let max = bins
                .iter()
                .chain(slice_counts.unwrap_or_default())
                .copied()
                .max()
                .unwrap_or(0);
            let mut r: Vec<_> = bins.iter().map(|v| cell(*v, max)).collect();
            r.extend((0..slices).map(|k| match slice_counts {
                Some(s) => cell(s.get(k).copied().unwrap_or(0), max),
                None => (String::new(), plotters::style::WHITE),
            }));
            rows.push(label);
            cells.push(r);
        };
        let per_array: BTreeMap<u8, _> = all.arrays.clone();
        for (id, a) in &per_array {
            row(
                format!("{} array {id}", split.as_str()),
                &a.bins,
                Some(&a.slices),
            );
        }
        row(
            format!("{} multi (testbed)", split.as_str()),
            &all.testbed_bins,
            None,
        );
    }
    CellTable {
        title: format!("{name}: windows per direction bin and distance slice"),
        note: "shade: the share of the row's largest cell (white: none); single-array rows by array, multi-array by testbed quadrant"
            .into(),
        columns,
        rows,
        cells,
    }
}

fn single(c: &SpeciesCells) -> u64 {
    c.arrays.values().map(|a| a.bins.iter().sum::<u64>()).sum()
}

fn multi(c: &SpeciesCells) -> u64 {
    c.testbed_bins.iter().sum()
}

/// A count written in, shaded by its share of `max`.
fn cell(v: u64, max: u64) -> (String, plotters::style::RGBColor) {
    let share = if max == 0 { 0.0 } else { v as f64 / max as f64 };
    (v.to_string(), good_shade(Some(share)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use scensory_dataset::store::ArrayWindows;

    fn cells(bins: [u64; 4], testbed: [u64; 4]) -> SpeciesCells {
        SpeciesCells {
            arrays: BTreeMap::from([(
                2,
                ArrayWindows {
                    bins,
                    slices: vec![1, 2],
                },
            )]),
            testbed_bins: testbed,
        }
    }

    fn manifest() -> Manifest {
        let mut m = Manifest::empty("demo", 1, scensory_dataset::BuildConfig::default());
        m.coverage = BTreeMap::from([
            (
                scensory_dataset::Split::Train,
                BTreeMap::from([
                    ("p513".to_string(), cells([4, 0, 2, 2], [1, 1, 1, 1])),
                    ("x510".to_string(), cells([2, 2, 2, 2], [0, 0, 3, 0])),
                ]),
            ),
            (
                scensory_dataset::Split::Test,
                BTreeMap::from([("x510".to_string(), cells([1, 0, 0, 0], [0, 0, 0, 0]))]),
            ),
        ]);
        m
    }

    #[test]
    fn classes_count_each_species_windows_per_split_by_hand() {
        let t = classes(&manifest(), "demo@v1");
        assert_eq!(t.rows, vec!["p513", "x510"]);
        assert_eq!(
            t.columns,
            vec!["train single", "train multi", "test single", "test multi"]
        );
        let text: Vec<Vec<&str>> = t
            .cells
            .iter()
            .map(|r| r.iter().map(|c| c.0.as_str()).collect())
            .collect();
        assert_eq!(
            text,
            vec![vec!["8", "4", "0", "0"], vec!["8", "3", "1", "0"]]
        );
    }

    #[test]
    fn bins_sum_the_species_per_split_and_array_by_hand() {
        let t = bins(&manifest(), "demo@v1");
        assert_eq!(
            t.rows,
            vec![
                "train array 2",
                "train multi (testbed)",
                "test array 2",
                "test multi (testbed)"
            ]
        );
        let text: Vec<String> = t.cells[0].iter().map(|c| c.0.clone()).collect();
        assert_eq!(text, vec!["6", "2", "4", "4", "2", "4"]);
        let testbed: Vec<String> = t.cells[1].iter().map(|c| c.0.clone()).collect();
        assert_eq!(testbed, vec!["1", "1", "4", "1", "", ""]);
        // The largest of its row is full green.
        assert_eq!(t.cells[0][0].1, good_shade(Some(1.0)));
    }
}

//! Planning a follow-up campaign from what a dataset version holds ([`Holdings`]): the
//! version's training and validation windows per species and coverage cell (its manifest's
//! `coverage`), counted in waypoints' worth, so that the campaign's stratified draw starts from
//! them and fills the cells the version is thin in. Test windows do not count: they train
//! nothing, and a build with the version as parent keeps every old trial's split.

use super::cells::{ArrayCells, testbed_bins};
use super::slots::TrialSlot;
use scensory_dataset::store::SpeciesCells;
use scensory_dataset::{Manifest, Split, TestSplit};
use scensory_labeling::{Coverage, DirectionBin};
use serde::Serialize;
use std::collections::BTreeMap;

/// A dataset version's training windows per species and coverage cell, and how many windows a
/// waypoint's dwell gave there.
#[derive(Debug, Clone, PartialEq)]
pub struct Holdings {
    /// `NAME@vN`.
    pub version: String,
    species: BTreeMap<String, Held>,
    test: TestSplit,
}

#[derive(Debug, Clone, PartialEq)]
struct Held {
    cells: SpeciesCells,
    per_waypoint: f64,
}

impl Holdings {
    /// What `m` holds. Refused for a version built before windows were counted per cell or
    /// waypoints per trial (rebuilding it counts them).
    pub fn from_manifest(m: &Manifest) -> Result<Self, String> {
        let id = m.id();
        let rebuild = |what: &str| {
            format!(
                "{id}: built before {what} were counted; rebuild it (scensory dataset build) to plan from it"
            )
        };
        if m.coverage.is_empty() {
            return Err(rebuild("windows per coverage cell"));
        }
        let mut visits: BTreeMap<&str, u64> = BTreeMap::new();
        for s in m.sources.iter().filter(|s| s.split != Split::Test) {
            *visits.entry(s.species.as_str()).or_default() += s.waypoints;
        }
        let mut cells: BTreeMap<String, SpeciesCells> = BTreeMap::new();
        for split in [Split::Train, Split::Validation] {
            for (species, c) in m.coverage.get(&split).into_iter().flatten() {
                cells.entry(species.clone()).or_default().add(c);
            }
        }
        let mut species = BTreeMap::new();
        for (name, cells) in cells {
            let v = visits.get(name.as_str()).copied().unwrap_or(0);
            if v == 0 {
                return Err(rebuild("the waypoints of its trials"));
            }
            let per_waypoint = windows_per_waypoint(&cells, v);
            species.insert(
                name,
                Held {
                    cells,
                    per_waypoint,
                },
            );
        }
        Ok(Self {
            version: id,
            species,
            test: m.config.split.test.clone(),
        })
    }

    /// Windows one waypoint's dwell gave `species` (`None`: the version has none of it).
    pub fn windows_per_waypoint(&self, species: &str) -> Option<f64> {
        self.species.get(species).map(|h| h.per_waypoint)
    }

    /// `species`' windows per cell of `coverage` (zeros where the version has none; an array
    /// the rig lacks is left out).
    pub(crate) fn windows(&self, species: &str, coverage: &Coverage) -> Vec<f64> {
        let mut out = vec![0.0; coverage.cell_count()];
        let Some(held) = self.species.get(species) else {
            return out;
        };
        let mut put = |cell: usize, n: u64| {
            if let Some(x) = out.get_mut(cell) {
                *x += n as f64;
            }
        };
        for (ai, a) in coverage.arrays().iter().enumerate() {
            let Some(w) = held.cells.arrays.get(&a.id) else {
                continue;
            };
            for (b, n) in DirectionBin::ALL.iter().zip(w.bins) {
                put(coverage.bin_cell(ai, *b), n);
            }
            for (s, n) in w.slices.iter().enumerate().take(coverage.distance_slices()) {
                put(coverage.slice_cell(ai, s), *n);
            }
        }
        if coverage.bed_bins().is_some() {
            for (b, n) in DirectionBin::ALL.iter().zip(held.cells.testbed_bins) {
                put(coverage.bed_cell(*b), n);
            }
        }
        out
    }

    /// `species`' windows per cell in waypoints' worth, rounded: what its tally starts from.
    pub(crate) fn prior(&self, species: &str, coverage: &Coverage) -> Vec<usize> {
        let per = self.windows_per_waypoint(species).unwrap_or(1.0).max(1.0);
        self.windows(species, coverage)
            .iter()
            .map(|w| (w / per).round() as usize)
            .collect()
    }

    /// What the version's test rule makes of the follow-up's trials, if any become test.
    pub(crate) fn test_note(&self, slots: &[TrialSlot]) -> Option<String> {
        match &self.test {
            TestSplit::Days { days } => {
                let n = slots.iter().filter(|s| days.contains(&s.day)).count();
                (n > 0).then(|| {
                    format!(
                        "{n} of this campaign's trials fall on days {days:?}, which {} holds out \
                         for test: a build with it as parent makes them test trials",
                        self.version
                    )
                })
            }
            TestSplit::Fraction { fraction } if *fraction > 0.0 => Some(format!(
                "{} draws test trials with probability {fraction}: about that share of this \
                 campaign's trials will be test in a build with it as parent",
                self.version
            )),
            TestSplit::Fraction { .. } | TestSplit::Trials { .. } => None,
        }
    }
}

/// Windows per waypoint: the multi-array windows per visit (every visit's dwell gives them,
/// as it gives each array it is usable for its single-array windows); without multi-array
/// windows, the single-array windows per visit and array.
fn windows_per_waypoint(cells: &SpeciesCells, visits: u64) -> f64 {
    let multi: u64 = cells.testbed_bins.iter().sum();
    let per = if multi > 0 {
        multi as f64 / visits as f64
    } else {
        let single: u64 = cells.arrays.values().flat_map(|a| a.bins).sum();
        single as f64 / (visits as f64 * cells.arrays.len().max(1) as f64)
    };
    per.max(1.0)
}

/// A follow-up's balance: per species (and in all), the version's windows per cell and what
/// they are expected to be after the campaign.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FillBalance {
    /// The version filled (`NAME@vN`).
    pub version: String,
    /// Per species, in the plan's species order.
    pub species: Vec<Filled>,
    /// All species together.
    pub campaign: Filled,
    /// What the version's test rule makes of the new trials, if any become test.
    pub test_note: Option<String>,
}

/// One species' windows before and expected after.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Filled {
    /// Species id, or `all`.
    pub species: String,
    /// Windows a waypoint gave this species in the version (absent for `all`, and for a
    /// species new to the version, whose waypoints count this many windows: the mean of the
    /// others).
    pub windows_per_waypoint: Option<f64>,
    /// The version's training and validation windows.
    pub before: WindowCells,
    /// With the campaign's waypoints added, each at the windows per waypoint.
    pub after: WindowCells,
}

/// Windows per cell, and the two figures that say how even they are.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WindowCells {
    /// Multi-array windows per testbed bin 0..=3.
    pub testbed_bins: [f64; 4],
    /// The largest testbed bin's share: the multi-array direction majority floor.
    pub largest_testbed_share: f64,
    /// The emptiest array cell against its even share (its array's bins, or slices, mean): 1
    /// is even, 0 an empty cell.
    pub emptiest_array_cell: f64,
    /// Per array, in the rig's order: single-array windows per bin and per band slice.
    pub arrays: Vec<ArrayCells<f64>>,
}

impl WindowCells {
    /// The cells of `coverage` from per-cell windows.
    pub(crate) fn new(coverage: &Coverage, per_cell: &[f64]) -> Self {
        let at = |c: usize| per_cell.get(c).copied().unwrap_or(0.0);
        let testbed_bins = testbed_bins(coverage, per_cell);
        let total: f64 = testbed_bins.iter().sum();
        let largest = testbed_bins.iter().copied().fold(0.0, f64::max);
        // `families` lists each array's two first, the testbed's last.
        let emptiest = coverage
            .families()
            .into_iter()
            .take(coverage.arrays().len() * 2)
            .filter_map(|f| {
                let mean = f.iter().map(|&c| at(c)).sum::<f64>() / f.len().max(1) as f64;
                (mean > 0.0).then(|| f.iter().map(|&c| at(c) / mean).fold(f64::MAX, f64::min))
            })
            .fold(f64::MAX, f64::min);
        Self {
            testbed_bins,
            largest_testbed_share: if total > 0.0 { largest / total } else { 0.0 },
            emptiest_array_cell: if emptiest == f64::MAX { 0.0 } else { emptiest },
            arrays: ArrayCells::all(coverage, per_cell),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::campaign::{Campaign, plan, plan_fill};
    use scensory_dataset::BuildConfig;
    use scensory_dataset::store::{ArrayWindows, Source};
    use scensory_labeling::{ArrayPose, BedBins, Vec3};

    fn source(species: &str, split: Split, waypoints: u64) -> Source {
        Source {
            waypoints,
            ..Source::unrecorded(&format!("{species}-{split}"), species, split)
        }
    }

    fn cells(testbed_bins: [u64; 4], array: Option<(u8, [u64; 4])>) -> SpeciesCells {
        SpeciesCells {
            arrays: array
                .map(|(id, bins)| {
                    (
                        id,
                        ArrayWindows {
                            bins,
                            slices: vec![10, 0, 0, 0, 0],
                        },
                    )
                })
                .into_iter()
                .collect(),
            testbed_bins,
        }
    }

    /// Species `a`: a training trial of 4 waypoints and a validation trial of 2, with 140
    /// multi-array windows between them (23.3 a waypoint); its test trial's 6 waypoints and
    /// 1000 windows count for nothing.
    fn version() -> Manifest {
        let mut m = Manifest::empty("fungi", 1, BuildConfig::default());
        m.config.split.test = TestSplit::Days { days: vec![2] };
        m.sources = vec![
            source("a", Split::Train, 4),
            source("a", Split::Validation, 2),
            source("a", Split::Test, 6),
        ];
        let of = |split, c| (split, BTreeMap::from([("a".to_string(), c)]));
        m.coverage = BTreeMap::from([
            of(
                Split::Train,
                cells([100, 0, 20, 0], Some((3, [40, 0, 0, 6]))),
            ),
            of(Split::Validation, cells([20, 0, 0, 0], None)),
            of(
                Split::Test,
                cells([1000, 1000, 0, 0], Some((3, [9, 9, 9, 9]))),
            ),
        ]);
        m
    }

    #[test]
    fn a_version_holds_its_training_windows_in_waypoints_worth() {
        let held = Holdings::from_manifest(&version()).unwrap();
        assert_eq!(held.version, "fungi@v1");
        let per = held.windows_per_waypoint("a").unwrap();
        assert!((per - 140.0 / 6.0).abs() < 1e-12, "{per}");
        assert_eq!(held.windows_per_waypoint("b"), None);

        // One array (id 3) and the testbed's bins: cells 0-3 its bins, 4-8 its slices, 9-12
        // the testbed's.
        let cov = Coverage::for_planning(
            vec![ArrayPose::new(3, Vec3::new(0.0, 0.0, 0.0), 0.0)],
            BedBins::new(Vec3::new(0.5, 0.5, 0.0)),
        );
        let w = held.windows("a", &cov);
        assert_eq!(w[..4], [40.0, 0.0, 0.0, 6.0]);
        assert_eq!(w[4..9], [10.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(w[9..], [120.0, 0.0, 20.0, 0.0]);
        // 40 / 23.3 = 1.71 -> 2, 6 / 23.3 -> 0, 120 / 23.3 = 5.14 -> 5, 20 / 23.3 -> 1.
        let prior = held.prior("a", &cov);
        assert_eq!(prior, vec![2, 0, 0, 0, 0, 0, 0, 0, 0, 5, 0, 1, 0]);
        assert_eq!(held.prior("b", &cov), vec![0; 13]);
    }

    #[test]
    fn a_version_without_its_counts_is_refused_with_the_way_out() {
        let mut m = version();
        m.coverage.clear();
        let e = Holdings::from_manifest(&m).unwrap_err();
        assert!(
            e.contains("fungi@v1: built before windows per coverage cell"),
            "{e}"
        );
        assert!(e.contains("rebuild it"), "{e}");
        let mut m = version();
        for s in &mut m.sources {
            s.waypoints = 0;
        }
        let e = Holdings::from_manifest(&m).unwrap_err();
        assert!(e.contains("the waypoints of its trials"), "{e}");
    }

    fn campaign() -> Campaign {
        let file =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/campaign.toml");
        Campaign::load(&file).unwrap()
    }

    /// Every species of the default campaign held in the back-left testbed quadrant only: its
    /// follow-up puts the fewest of its waypoints there, and the plan says so.
    #[test]
    fn a_follow_up_goes_where_the_version_is_thin() {
        let c = campaign();
        let plain = plan(&c).unwrap();
        let species = plain.balance.species.clone();
        let mut m = Manifest::empty("fungi", 1, BuildConfig::default());
        let mut train = BTreeMap::new();
        for s in &species {
            m.sources.push(source(s, Split::Train, 60));
            train.insert(s.clone(), cells([6000, 0, 0, 0], None));
        }
        m.coverage = BTreeMap::from([(Split::Train, train)]);
        let held = Holdings::from_manifest(&m).unwrap();
        let filled = plan_fill(&c, &held).unwrap();
        assert_eq!(filled, plan_fill(&c, &held).unwrap(), "seeded, to the bit");
        assert_ne!(filled.trials, plain.trials);
        let bl = DirectionBin::ALL
            .iter()
            .position(|b| b.name() == "back-left")
            .unwrap();
        for (s, counts) in species.iter().zip(&filled.coverage.species) {
            let q = counts.testbed_bins;
            assert!(
                q.iter().enumerate().all(|(i, n)| i == bl || *n > q[bl]),
                "{s}: {q:?} puts as many in back-left as elsewhere"
            );
        }
        let fill = filled.coverage.fill.as_ref().unwrap();
        assert_eq!(fill.version, "fungi@v1");
        assert_eq!(fill.species.len(), species.len());
        let all = &fill.campaign;
        assert_eq!(all.before.largest_testbed_share, 1.0);
        assert!(all.after.largest_testbed_share < 1.0);
        // 100 windows a waypoint: the expected after is the version plus the plan's waypoints.
        let first = &fill.species[0];
        assert_eq!(first.windows_per_waypoint, Some(100.0));
        let planned = filled.coverage.species[0].testbed_bins;
        for ((before, after), n) in first
            .before
            .testbed_bins
            .iter()
            .zip(first.after.testbed_bins)
            .zip(planned)
        {
            assert!((after - (before + 100.0 * n as f64)).abs() < 1e-9);
        }
        // The default rule draws test trials by fraction: the note says new ones can be test.
        let note = fill.test_note.as_deref().unwrap_or("");
        assert!(note.contains("probability 0.2"), "{note}");
    }

    #[test]
    fn a_fill_needs_the_stratified_generator() {
        let mut c = campaign();
        c.trial.generator = crate::campaign::Generator::Grid {
            waypoints: 4,
            spacing_m: 0.1,
            heights_m: vec![0.2],
        };
        let held = Holdings::from_manifest(&version()).unwrap();
        let e = plan_fill(&c, &held).unwrap_err().to_string();
        assert!(
            e.contains("trial.generator") && e.contains("stratified"),
            "{e}"
        );
    }
}

//! The build's guards: what makes a version one that `scensory train` refuses, or one whose
//! numbers would mean less than they seem, found before it is published. Each finding is a
//! warning with what to do; a strict build refuses the version instead.
//!
//! - a split without single-array windows (`train` refuses it);
//! - a species without training or validation windows (a model cannot learn it, or its
//!   validation says nothing about it);
//! - a species the test split lacks, or holds a single trial of (its test accuracy is then one
//!   recording's, not the species').

use crate::split::Split;
use crate::store::{Manifest, Table};
use std::collections::{BTreeMap, BTreeSet};

/// What to do about an empty split.
fn fix_empty(split: Split) -> &'static str {
    match split {
        Split::Train => "hold out fewer trials",
        Split::Validation => {
            "raise --validation-fraction, use --validate-by windows, or set trials to validation in --splits"
        }
        Split::Test => "name test trials (--test-days, --test-trials, --test-fraction)",
    }
}

/// Every guard's warnings for `manifest`, in a fixed order.
pub(super) fn guards(manifest: &Manifest) -> Vec<String> {
    let mut out = Vec::new();
    let classes = manifest.classes.get(&Table::WindowsSingle);
    let windows_of = |split: Split, species: &str| {
        classes
            .and_then(|c| c.get(&split))
            .and_then(|c| c.get(species))
            .copied()
            .unwrap_or(0)
    };
    let species: BTreeSet<&str> = manifest
        .sources
        .iter()
        .map(|s| s.species.as_str())
        .collect();
    for split in Split::ALL {
        if manifest.rows_of(Table::WindowsSingle, split) == 0 {
            out.push(format!(
                "no {split} windows in this version, so `scensory train` will refuse it: {}",
                fix_empty(split)
            ));
            continue;
        }
        if split == Split::Test {
            continue;
        }
        let absent: Vec<&str> = species
            .iter()
            .copied()
            .filter(|s| windows_of(split, s) == 0)
            .collect();
        if !absent.is_empty() {
            out.push(format!(
                "species {} {} no {split} windows: {}",
                absent.join(", "),
                if absent.len() == 1 { "has" } else { "have" },
                if split == Split::Train {
                    "a model cannot learn what it never sees; hold out fewer of its trials"
                } else {
                    "validation says nothing about it; use --validate-by windows or set one of its trials to validation in --splits"
                }
            ));
        }
    }
    if manifest.rows_of(Table::WindowsSingle, Split::Test) > 0 {
        let mut test_trials: BTreeMap<&str, usize> = species.iter().map(|s| (*s, 0)).collect();
        for s in manifest.sources.iter().filter(|s| s.split == Split::Test) {
            *test_trials.entry(s.species.as_str()).or_default() += 1;
        }
        let with = |k: usize| -> Vec<&str> {
            test_trials
                .iter()
                .filter(|(_, n)| **n == k)
                .map(|(s, _)| *s)
                .collect()
        };
        let fix = "hold out more of their trials (another --test-days, or --test-trials)";
        let (none, single) = (with(0), with(1));
        if !none.is_empty() {
            out.push(format!(
                "species {} {} no test trial: the test accuracy says nothing about {}; {fix}",
                none.join(", "),
                if none.len() == 1 { "has" } else { "have" },
                if none.len() == 1 { "it" } else { "them" }
            ));
        }
        if !single.is_empty() {
            out.push(format!(
                "the test split holds a single trial of species {}: a test accuracy there is one recording's, not the species'; {fix}",
                single.join(", ")
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::BuildConfig;
    use crate::store::Source;

    /// A version of `trials` (id, species, split, single-array windows), its counts summed.
    fn version(trials: &[(&str, &str, Split, u64)]) -> Manifest {
        let mut m = Manifest::empty("x", 1, BuildConfig::default());
        for &(id, species, split, n) in trials {
            *m.rows
                .entry(Table::WindowsSingle)
                .or_default()
                .entry(split)
                .or_default() += n;
            *m.classes
                .entry(Table::WindowsSingle)
                .or_default()
                .entry(split)
                .or_default()
                .entry(species.into())
                .or_default() += n;
            m.splits.insert(id.into(), split);
            m.sources.push(Source {
                windows_single: n,
                ..Source::unrecorded(id, species, split)
            });
        }
        m
    }

    use Split::{Test, Train, Validation};

    #[test]
    fn a_version_with_two_test_trials_of_each_species_in_every_split_passes() {
        let m = version(&[
            ("a1", "a", Train, 5),
            ("b1", "b", Train, 5),
            ("a2", "a", Validation, 5),
            ("b2", "b", Validation, 5),
            ("a3", "a", Test, 5),
            ("a4", "a", Test, 5),
            ("b3", "b", Test, 5),
            ("b4", "b", Test, 5),
        ]);
        assert_eq!(guards(&m), Vec::<String>::new());
    }

    #[test]
    fn each_guard_names_what_it_found() {
        // b never trains nor validates; a has one test trial, c none; no validation at all is
        // said once, not per species.
        let m = version(&[
            ("a1", "a", Train, 5),
            ("c1", "c", Train, 5),
            ("a2", "a", Validation, 5),
            ("a3", "a", Test, 5),
            ("b3", "b", Test, 5),
            ("b4", "b", Test, 5),
        ]);
        let w = guards(&m);
        assert_eq!(w.len(), 4, "{w:#?}");
        assert!(
            w[0].starts_with("species b has no train windows"),
            "{}",
            w[0]
        );
        assert!(
            w[1].starts_with("species b, c have no validation windows"),
            "{}",
            w[1]
        );
        assert!(w[2].starts_with("species c has no test trial"), "{}", w[2]);
        assert!(
            w[3].starts_with("the test split holds a single trial of species a:"),
            "{}",
            w[3]
        );
        let empty = version(&[
            ("a1", "a", Train, 5),
            ("a3", "a", Test, 5),
            ("a4", "a", Test, 5),
        ]);
        let w = guards(&empty);
        assert_eq!(w.len(), 1, "{w:#?}");
        assert!(
            w[0].starts_with(
                "no validation windows in this version, so `scensory train` will refuse it"
            ),
            "{}",
            w[0]
        );
    }
}

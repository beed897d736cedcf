//! Held-out splits (DESIGN section 7, step 5): whole trials for test, by list, day or seeded
//! fraction; validation inside the other trials, by a trial draw stratified by species or by
//! a window draw stratified by class. A trial's split is sticky: one inherited from a parent version or an edited
//! `splits.json` wins over the rule, so only new trials are assigned. A parent's split follows
//! the recording's content (its blake3), not its id: a trial recorded again under the same id
//! is new content, and the build needs to be told whether it keeps its old split
//! ([`ReRecorded`]). The rule itself is the parent's unless the build's configuration sets
//! one; flags set parts of it over either ([`RuleFlags`], recorded as a [`RuleOrigin`]).

use crate::{DatasetError, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;

/// A split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Fitting data.
    Train,
    /// Model selection.
    Validation,
    /// Held out; read once, for the final evaluation.
    Test,
}

impl Split {
    /// All three, in order.
    pub const ALL: [Split; 3] = [Split::Train, Split::Validation, Split::Test];

    /// `train`, `validation` or `test`: the hive partition value.
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How test trials are chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "by", rename_all = "snake_case", deny_unknown_fields)]
pub enum TestSplit {
    /// Each trial independently, with this probability (seeded by the trial id).
    Fraction {
        /// Probability of `test`.
        fraction: f64,
    },
    /// Every trial of these campaign days.
    Days {
        /// Days (1-based).
        days: Vec<u32>,
    },
    /// These trials.
    Trials {
        /// Trial ids.
        trials: Vec<String>,
    },
}

/// How validation is drawn from the non-test trials.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "by", rename_all = "snake_case", deny_unknown_fields)]
pub enum Validation {
    /// This fraction of each species' non-test trials, whole ([`SplitRule::validation_trials`]):
    /// no window of a validation trial is trained on. Drawn per species, since a trial-by-trial
    /// coin can leave a species with none (its model then has nothing to stop early on).
    Trials {
        /// Fraction per species.
        fraction: f64,
    },
    /// This fraction of each class's windows (species x direction bin) of the training trials,
    /// drawn by a seeded hash of the window id: the paper's protocol, without its leak into test.
    Windows {
        /// Fraction per class.
        fraction: f64,
    },
}

/// The split rule of a build.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SplitRule {
    /// Test trials.
    pub test: TestSplit,
    /// Validation.
    pub validation: Validation,
    /// Seed of every draw.
    pub seed: u64,
}

impl Default for SplitRule {
    fn default() -> Self {
        Self {
            test: TestSplit::Fraction { fraction: 0.2 },
            validation: Validation::Trials { fraction: 0.2 },
            seed: 0,
        }
    }
}

/// Parts of the split rule set on the command line, each over the build's base rule (the
/// parent's, or the configuration's).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RuleFlags {
    /// How test trials are chosen.
    pub test: Option<TestSplit>,
    /// Validation by windows (`true`) or by trials (`false`).
    pub validate_by_windows: Option<bool>,
    /// The validation fraction.
    pub validation_fraction: Option<f64>,
    /// The seed of the draws.
    pub seed: Option<u64>,
}

impl RuleFlags {
    /// `base` with the flags' parts over it.
    pub fn apply(&self, base: &SplitRule) -> SplitRule {
        let (Validation::Trials { fraction } | Validation::Windows { fraction }) = base.validation;
        let fraction = self.validation_fraction.unwrap_or(fraction);
        let by_windows = self
            .validate_by_windows
            .unwrap_or(matches!(base.validation, Validation::Windows { .. }));
        SplitRule {
            test: self.test.clone().unwrap_or_else(|| base.test.clone()),
            validation: if by_windows {
                Validation::Windows { fraction }
            } else {
                Validation::Trials { fraction }
            },
            seed: self.seed.unwrap_or(base.seed),
        }
    }

    /// The rule keys the flags set (`split.test`, `split.validation`, `split.seed`).
    pub fn keys(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.test.is_some() {
            out.push("split.test".to_string());
        }
        if self.validate_by_windows.is_some() || self.validation_fraction.is_some() {
            out.push("split.validation".to_string());
        }
        if self.seed.is_some() {
            out.push("split.seed".to_string());
        }
        out
    }
}

/// Which rule a version's split rule started from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RuleBase {
    /// The build's configuration (its `[split]`, or the defaults without a parent).
    #[default]
    Config,
    /// The parent version's rule.
    Parent,
}

/// Where a version's split rule came from: its base, and the keys flags set over it.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RuleOrigin {
    /// The rule it started from.
    pub base: RuleBase,
    /// Rule keys set by flags over the base (`split.test`, ...).
    #[serde(default)]
    pub flags: Vec<String>,
}

impl fmt::Display for RuleOrigin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self.base {
            RuleBase::Config => "the build's configuration",
            RuleBase::Parent => "inherited from the parent",
        })?;
        if !self.flags.is_empty() {
            write!(f, ", with {} set by flags", self.flags.join(", "))?;
        }
        Ok(())
    }
}

/// 64 bits from (seed, salt, id): portable and independent of which other ids exist.
pub fn hash(seed: u64, salt: &str, id: &str) -> u64 {
    let mut h = blake3::Hasher::new();
    h.update(&seed.to_le_bytes());
    h.update(salt.as_bytes());
    h.update(&[0]);
    h.update(id.as_bytes());
    let mut b = [0u8; 8];
    b.copy_from_slice(&h.finalize().as_bytes()[..8]);
    u64::from_le_bytes(b)
}

/// A uniform draw in [0, 1) from (seed, salt, id).
fn draw(seed: u64, salt: &str, id: &str) -> f64 {
    (hash(seed, salt, id) >> 11) as f64 / (1u64 << 53) as f64
}

/// Where a trial's split came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// The split rule (a trial new to this dataset).
    Rule,
    /// Inherited from the parent version.
    Parent,
    /// Set in the `--splits` file.
    SplitsFile,
    /// The parent's split of an earlier recording of the trial, kept by choice
    /// ([`ReRecorded::KeepSplit`]).
    KeptSplit,
}

/// A parent version's trial: its split and the blake3 of its recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Carried {
    /// The split in the parent.
    pub split: Split,
    /// The blake3 of the recording the parent built it from.
    pub blake3: String,
}

/// What a build does with a trial the parent has from a different recording (the same id, new
/// content: the trial was recorded again).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum ReRecorded {
    /// Refuse the build, naming the trials, so that someone chooses.
    #[default]
    Refuse,
    /// Keep each the split its earlier recording had.
    KeepSplit,
    /// Assign each by the rule, as a new trial.
    Redraw,
}

/// Trial splits fixed before the rule: the parent's (by recording content), then an edited
/// splits file over them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Inherited {
    /// The parent version's trials, by trial id.
    pub parent: BTreeMap<String, Carried>,
    /// From a splits file, by trial id.
    pub file: BTreeMap<String, Split>,
    /// What to do with a re-recorded trial.
    pub rerecorded: ReRecorded,
}

/// A trial as the stratified validation draw sees it ([`SplitRule::validation_trials`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrawTrial<'a> {
    /// Its id.
    pub id: &'a str,
    /// Its species: the stratum.
    pub species: &'a str,
    /// Its split so far.
    pub split: Split,
    /// Whether that split is the rule's (drawable) rather than fixed by a parent or a file.
    pub from_rule: bool,
}

/// A trial's split and where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Assigned {
    /// The split.
    pub split: Split,
    /// Where it came from.
    pub from: Origin,
    /// The blake3 of the parent's recording of the trial when it was another (re-recorded).
    pub rerecorded_from: Option<String>,
}

impl SplitRule {
    /// The split of trial `id` on `day` by the rule alone: `test` or `train`. Validation is
    /// drawn later, from all the trials at once: whole trials by [`SplitRule::validation_trials`],
    /// windows by [`WindowDraw`].
    pub fn rule_split(&self, id: &str, day: u32) -> Split {
        let test = match &self.test {
            TestSplit::Fraction { fraction } => draw(self.seed, "test", id) < *fraction,
            TestSplit::Days { days } => days.contains(&day),
            TestSplit::Trials { trials } => trials.iter().any(|t| t == id),
        };
        if test { Split::Test } else { Split::Train }
    }

    /// The trials that trial-level validation draws, from every trial of a build: per species,
    /// `round(fraction x n)` of its `n` non-test trials are validation, at least one when the
    /// fraction is positive and `n` is two or more. Trials whose split is fixed (inherited, or
    /// set in a splits file) count toward their species' share and are never moved; the rule's
    /// training trials make up the rest, lowest seeded draw first, so which trials a build draws
    /// depends on the seed and on the trials, never on their order. Empty for window-level
    /// validation.
    pub fn validation_trials(&self, trials: &[DrawTrial<'_>]) -> BTreeSet<String> {
        let Validation::Trials { fraction } = self.validation else {
            return BTreeSet::new();
        };
        /// One species' non-test trials: how many, how many fixed as validation, the drawable.
        #[derive(Default)]
        struct Stratum<'a> {
            n: usize,
            fixed: usize,
            drawable: Vec<(u64, &'a str)>,
        }
        let mut by_species: BTreeMap<&str, Stratum<'_>> = BTreeMap::new();
        for t in trials.iter().filter(|t| t.split != Split::Test) {
            let s = by_species.entry(t.species).or_default();
            s.n += 1;
            if !t.from_rule {
                s.fixed += usize::from(t.split == Split::Validation);
            } else if t.split == Split::Train {
                s.drawable.push((hash(self.seed, "validation", t.id), t.id));
            }
        }
        let mut out = BTreeSet::new();
        for mut s in by_species.into_values() {
            let share = (fraction * s.n as f64).round() as usize;
            let share = share.max(usize::from(fraction > 0.0 && s.n >= 2));
            s.drawable.sort_unstable();
            let wanted = share.saturating_sub(s.fixed);
            out.extend(
                s.drawable
                    .into_iter()
                    .take(wanted)
                    .map(|(_, id)| id.to_string()),
            );
        }
        out
    }

    /// The split of trial `id` on `day`, recorded in the file with hash `blake3`: the splits
    /// file's; else the parent's when the parent has this very recording (under this id or,
    /// for a recording from before trial ids named their campaign, another); else, for a trial
    /// the parent has from another recording, as [`Inherited::rerecorded`] says (the caller
    /// refuses [`ReRecorded::Refuse`]: the rule's split is returned with `rerecorded_from`
    /// set); else the rule's.
    pub fn assign(&self, id: &str, day: u32, blake3: &str, inherited: &Inherited) -> Assigned {
        let of = |split, from| Assigned {
            split,
            from,
            rerecorded_from: None,
        };
        if let Some(s) = inherited.file.get(id) {
            return of(*s, Origin::SplitsFile);
        }
        if let Some(c) = inherited.parent.values().find(|c| c.blake3 == blake3) {
            return of(c.split, Origin::Parent);
        }
        let rule = of(self.rule_split(id, day), Origin::Rule);
        match inherited.parent.get(id) {
            None => rule,
            Some(c) => Assigned {
                rerecorded_from: Some(c.blake3.clone()),
                ..match inherited.rerecorded {
                    ReRecorded::KeepSplit => of(c.split, Origin::KeptSplit),
                    ReRecorded::Refuse | ReRecorded::Redraw => rule,
                }
            },
        }
    }

    /// Problems with the rule, by field path.
    pub fn check(&self) -> Vec<String> {
        let mut out = Vec::new();
        let fraction = |path: &str, f: f64, out: &mut Vec<String>| {
            if !(0.0..=1.0).contains(&f) {
                out.push(format!("{path}: {f} is not a fraction in [0, 1]"));
            }
        };
        match &self.test {
            TestSplit::Fraction { fraction: f } => fraction("split.test.fraction", *f, &mut out),
            TestSplit::Days { days } if days.is_empty() => {
                out.push("split.test.days: empty; name at least one day".into());
            }
            TestSplit::Days { days } if days.contains(&0) => {
                out.push("split.test.days: day 0 (campaign days count from 1)".into());
            }
            TestSplit::Trials { trials } if trials.is_empty() => {
                out.push("split.test.trials: empty; name at least one trial".into());
            }
            _ => {}
        }
        let (Validation::Trials { fraction: f } | Validation::Windows { fraction: f }) =
            self.validation;
        fraction("split.validation.fraction", f, &mut out);
        out
    }
}

/// What a build's splits name in vain, one warning each: a test day or trial of the rule, or a
/// trial of the splits file, that no input has. `trials` are the (id, day) of the trials
/// built.
pub fn split_warnings(
    rule: &SplitRule,
    file: Option<&SplitsFile>,
    trials: &[(&str, u32)],
) -> Vec<String> {
    let mut out = Vec::new();
    fn absent<'a>(ids: impl Iterator<Item = &'a String>, trials: &[(&str, u32)]) -> Vec<String> {
        ids.filter(|t| !trials.iter().any(|(id, _)| id == t))
            .cloned()
            .collect()
    }
    let listing = |ids: Vec<String>| {
        const SHOWN: usize = 5;
        let more = ids.len().saturating_sub(SHOWN);
        let mut text = ids.into_iter().take(SHOWN).collect::<Vec<_>>().join(", ");
        if more > 0 {
            text.push_str(&format!(" and {more} more"));
        }
        text
    };
    match &rule.test {
        TestSplit::Days { days } => {
            let idle: Vec<String> = days
                .iter()
                .filter(|d| !trials.iter().any(|(_, day)| day == *d))
                .map(u32::to_string)
                .collect();
            if !idle.is_empty() {
                out.push(format!(
                    "split.test.days: no input trial is of day {}",
                    listing(idle)
                ));
            }
        }
        TestSplit::Trials { trials: named } => {
            let unknown = absent(named.iter(), trials);
            if !unknown.is_empty() {
                out.push(format!(
                    "split.test.trials: not among the inputs: {}",
                    listing(unknown)
                ));
            }
        }
        TestSplit::Fraction { .. } => {}
    }
    if let Some(f) = file {
        let unknown = absent(f.trials.keys(), trials);
        if !unknown.is_empty() {
            out.push(format!(
                "the splits file names {} trial(s) that are not among the inputs: {}",
                unknown.len(),
                listing(unknown)
            ));
        }
    }
    out
}

/// Stratified window-level validation: per class, the windows whose hash is at most the
/// class's cutoff are validation, which is exactly `round(fraction x n)` of them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WindowDraw {
    cutoffs: BTreeMap<String, u64>,
}

impl WindowDraw {
    /// The cutoffs for `fraction` of each class, from the hashes of every candidate window
    /// (those of training trials), by class.
    pub fn new(fraction: f64, mut classes: BTreeMap<String, Vec<u64>>) -> Self {
        let mut cutoffs = BTreeMap::new();
        for (class, hashes) in &mut classes {
            hashes.sort_unstable();
            let k = (fraction * hashes.len() as f64).round() as usize;
            if let Some(&c) = k.checked_sub(1).and_then(|i| hashes.get(i)) {
                cutoffs.insert(class.clone(), c);
            }
        }
        Self { cutoffs }
    }

    /// Whether the window with this class and hash is drawn for validation.
    pub fn is_validation(&self, class: &str, hash: u64) -> bool {
        self.cutoffs.get(class).is_some_and(|&c| hash <= c)
    }
}

/// `splits.json`: the trial -> split map of a version, which a user may edit and pass back with
/// `--splits`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitsFile {
    /// Format version (1).
    pub format: u32,
    /// `NAME@vN` it was written for (informational).
    #[serde(default)]
    pub dataset: String,
    /// The rule new trials were assigned by (informational).
    #[serde(default)]
    pub rule: Option<SplitRule>,
    /// Trial id -> split.
    pub trials: BTreeMap<String, Split>,
}

impl SplitsFile {
    /// Reads a splits file; errors name the file, line and column.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|error| DatasetError::Io {
            file: path.to_path_buf(),
            error,
        })?;
        let f: SplitsFile = serde_json::from_str(&text).map_err(|e| DatasetError::Format {
            file: path.to_path_buf(),
            message: format!("not a splits file: {e}"),
        })?;
        if f.format != 1 {
            return Err(DatasetError::Format {
                file: path.to_path_buf(),
                message: format!("splits format {} (this build reads 1)", f.format),
            });
        }
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rule_splits_depend_only_on_seed_and_trial() {
        let r = SplitRule::default();
        let ids: Vec<String> = (0..2000)
            .map(|i| format!("d{:02}-s{:02}", i / 20, i % 20))
            .collect();
        let test = ids
            .iter()
            .filter(|id| r.rule_split(id, 1) == Split::Test)
            .count();
        // 20 % of 2000 = 400, binomial sd about 18.
        assert!((340..460).contains(&test), "{test}");
        let by_day = SplitRule {
            test: TestSplit::Days { days: vec![2] },
            validation: Validation::Trials { fraction: 0.0 },
            seed: 0,
        };
        assert_eq!(
            (by_day.rule_split("a", 2), by_day.rule_split("b", 1)),
            (Split::Test, Split::Train)
        );
        let by_list = SplitRule {
            test: TestSplit::Trials {
                trials: vec!["x".into()],
            },
            validation: Validation::Trials { fraction: 1.0 },
            seed: 0,
        };
        assert_eq!(
            (by_list.rule_split("x", 1), by_list.rule_split("y", 1)),
            (Split::Test, Split::Train)
        );
        let windows = SplitRule {
            validation: Validation::Windows { fraction: 1.0 },
            ..by_list
        };
        assert_eq!(windows.rule_split("y", 1), Split::Train);
    }

    fn draw_trial<'a>(
        id: &'a str,
        species: &'a str,
        split: Split,
        from_rule: bool,
    ) -> DrawTrial<'a> {
        DrawTrial {
            id,
            species,
            split,
            from_rule,
        }
    }

    #[test]
    fn trial_validation_takes_each_species_share() {
        let rule = SplitRule::default();
        let ids: Vec<String> = (0..23).map(|i| format!("t{i:02}")).collect();
        // Species a: 10 training trials and 2 test; b: 8 training; c: 2; d: 1.
        let species = |i: usize| match i {
            0..12 => "a",
            12..20 => "b",
            20..22 => "c",
            _ => "d",
        };
        let trials: Vec<DrawTrial> = ids
            .iter()
            .enumerate()
            .map(|(i, id)| {
                let split = if i < 2 { Split::Test } else { Split::Train };
                draw_trial(id, species(i), split, true)
            })
            .collect();
        let drawn = rule.validation_trials(&trials);
        let of = |s: &str| {
            trials
                .iter()
                .filter(|t| t.species == s && drawn.contains(t.id))
                .count()
        };
        // round(0.2 x 10) = 2, round(0.2 x 8) = 2, round(0.4) = 0 raised to one, one alone stays.
        assert_eq!([of("a"), of("b"), of("c"), of("d")], [2, 2, 1, 0]);
        assert!(
            !drawn.contains("t00") && !drawn.contains("t01"),
            "test stays test"
        );
        // The order of the trials does not matter; the seed does.
        let mut reversed = trials.clone();
        reversed.reverse();
        assert_eq!(rule.validation_trials(&reversed), drawn);
        let reseeded = |seed| {
            SplitRule {
                seed,
                ..rule.clone()
            }
            .validation_trials(&trials)
        };
        assert!((1..6).any(|seed| reseeded(seed) != drawn));
        // None by windows, none at fraction 0.
        let windows = SplitRule {
            validation: Validation::Windows { fraction: 0.2 },
            ..rule.clone()
        };
        let zero = SplitRule {
            validation: Validation::Trials { fraction: 0.0 },
            ..rule
        };
        assert!(windows.validation_trials(&trials).is_empty());
        assert!(zero.validation_trials(&trials).is_empty());
    }

    #[test]
    fn fixed_splits_count_toward_their_species_share() {
        let rule = SplitRule::default();
        let ids: Vec<String> = (0..10).map(|i| format!("t{i}")).collect();
        // Ten trials of one species; t0 inherited as validation, t1 inherited as train.
        let trials: Vec<DrawTrial> = ids
            .iter()
            .enumerate()
            .map(|(i, id)| match i {
                0 => draw_trial(id, "a", Split::Validation, false),
                1 => draw_trial(id, "a", Split::Train, false),
                _ => draw_trial(id, "a", Split::Train, true),
            })
            .collect();
        let drawn = rule.validation_trials(&trials);
        assert_eq!(drawn.len(), 1, "{drawn:?}");
        assert!(!drawn.contains("t0") && !drawn.contains("t1"));
        // Two inherited validation trials already meet the share: nothing new is drawn.
        let mut full = trials.clone();
        full[1].split = Split::Validation;
        assert!(rule.validation_trials(&full).is_empty());
    }

    #[test]
    fn inherited_splits_win_over_the_rule() {
        let r = SplitRule {
            test: TestSplit::Days { days: vec![1] },
            ..SplitRule::default()
        };
        let carried = |blake3: &str| Carried {
            split: Split::Train,
            blake3: blake3.into(),
        };
        let mut inherited = Inherited {
            parent: BTreeMap::from([("a".into(), carried("ha")), ("b".into(), carried("hb"))]),
            file: BTreeMap::from([("b".into(), Split::Validation)]),
            rerecorded: ReRecorded::Refuse,
        };
        let got = |id: &str, blake3: &str, inherited: &Inherited| {
            let a = r.assign(id, 1, blake3, inherited);
            (a.split, a.from, a.rerecorded_from)
        };
        assert_eq!(
            got("a", "ha", &inherited),
            (Split::Train, Origin::Parent, None)
        );
        assert_eq!(
            got("b", "hb", &inherited),
            (Split::Validation, Origin::SplitsFile, None)
        );
        assert_eq!(
            got("c", "hc", &inherited),
            (Split::Test, Origin::Rule, None)
        );
        // The same recording under a new id (an older recording, now qualified): its split.
        assert_eq!(
            got("camp.a", "ha", &inherited),
            (Split::Train, Origin::Parent, None)
        );
        // The same id, another recording: re-recorded, the rule's split unless kept.
        let rerecorded = Some("ha".to_string());
        assert_eq!(
            got("a", "new", &inherited),
            (Split::Test, Origin::Rule, rerecorded.clone())
        );
        inherited.rerecorded = ReRecorded::KeepSplit;
        assert_eq!(
            got("a", "new", &inherited),
            (Split::Train, Origin::KeptSplit, rerecorded)
        );
    }

    #[test]
    fn flags_set_their_parts_over_the_base_rule() {
        let base = SplitRule {
            test: TestSplit::Days { days: vec![5] },
            validation: Validation::Windows { fraction: 0.3 },
            seed: 7,
        };
        assert_eq!(RuleFlags::default().apply(&base), base);
        assert!(RuleFlags::default().keys().is_empty());
        let flags = RuleFlags {
            validation_fraction: Some(0.1),
            seed: Some(2),
            ..RuleFlags::default()
        };
        assert_eq!(
            flags.apply(&base),
            SplitRule {
                validation: Validation::Windows { fraction: 0.1 },
                seed: 2,
                ..base.clone()
            }
        );
        assert_eq!(flags.keys(), ["split.validation", "split.seed"]);
        let by_trials = RuleFlags {
            validate_by_windows: Some(false),
            ..RuleFlags::default()
        };
        assert_eq!(
            by_trials.apply(&base).validation,
            Validation::Trials { fraction: 0.3 }
        );
    }

    #[test]
    fn window_draw_takes_the_rounded_fraction_of_each_class() {
        let classes = BTreeMap::from([
            ("a".to_string(), (0..10u64).map(|i| i * 7 + 1).collect()),
            ("b".to_string(), vec![5, 3]),
            ("c".to_string(), vec![9]),
        ]);
        let d = WindowDraw::new(0.25, classes);
        // a: round(2.5) = 3 of 10 (1, 8, 15); b: round(0.5) = 1 of 2 (the smaller, 3); c: none.
        let a: Vec<u64> = (0..10u64)
            .map(|i| i * 7 + 1)
            .filter(|&h| d.is_validation("a", h))
            .collect();
        assert_eq!(a, [1, 8, 15]);
        assert!(d.is_validation("b", 3) && !d.is_validation("b", 5));
        assert!(!d.is_validation("c", 9) && !d.is_validation("unknown", 0));
    }

    #[test]
    fn bad_fractions_are_named() {
        let r = SplitRule {
            test: TestSplit::Fraction { fraction: 1.5 },
            validation: Validation::Windows { fraction: -0.1 },
            seed: 0,
        };
        let p = r.check();
        assert_eq!(p.len(), 2, "{p:?}");
        assert!(p[0].starts_with("split.test.fraction") && p[1].starts_with("split.validation"));
    }
}

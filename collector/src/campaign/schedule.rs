//! The campaign's days and slots (`[schedule]`) and the slots pinned by `[[trials]]`: the raw
//! tables, the typed [`Schedule`] and [`TrialOverride`], and their checks. How species are
//! ordered into the slots is [`super::order`]'s; who ends up in each slot, [`super::slots`]'s.

use super::checks::Checks;
use super::date::TimeOfDay;
use super::species::{SpeciesSpec, known_list};
use serde::{Deserialize, Serialize};

/// Most days in a campaign (guards against typos that would plan for hours).
const MAX_DAYS: u32 = 366;

/// Most trials in a day.
const MAX_TRIALS_PER_DAY: u32 = 96;

/// Default start time of every day.
const START_TIME: &str = "09:00";

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSchedule {
    pub(super) days: u32,
    pub(super) trials_per_day: u32,
    start_times: Option<Vec<String>>,
    #[serde(default)]
    order: Order,
    species: Option<Vec<String>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawOverride {
    day: u32,
    slot: u32,
    species: String,
    sample: Option<String>,
}

/// How species are ordered within and across days (the designs are in `super::order`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Order {
    /// Rows of a Williams square, one per day; balanced for position and carry-over.
    #[default]
    Counterbalanced,
    /// Contiguous blocks per species, the block order rotating from day to day.
    Blocked,
    /// A seeded shuffle per day of the balanced multiset.
    Random,
}

/// The days and slots of the campaign.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Schedule {
    /// Number of days.
    pub days: u32,
    /// Trials in each day.
    pub trials_per_day: u32,
    /// The start time of each day (UTC), one per day.
    pub start_times: Vec<TimeOfDay>,
    /// Species order.
    pub order: Order,
    /// The scheduled species' ids, in the order the design uses them.
    pub species: Vec<String>,
}

impl Schedule {
    /// The start time of day `day` (1-based).
    pub fn start_time(&self, day: u32) -> Option<TimeOfDay> {
        let i = usize::try_from(day.checked_sub(1)?).ok()?;
        self.start_times.get(i).copied()
    }

    /// Number of trials in the campaign.
    pub fn trial_count(&self) -> usize {
        self.days as usize * self.trials_per_day as usize
    }
}

/// A slot pinned to a species (and optionally a sample) by a `[[trials]]` entry.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialOverride {
    /// Day, 1-based.
    pub day: u32,
    /// Slot in the day, 1-based.
    pub slot: u32,
    /// Species id.
    pub species: String,
    /// Sample id; `None` takes the species' next plate in turn.
    pub sample: Option<String>,
}

pub(super) fn check_schedule(
    c: &mut Checks,
    raw: &RawSchedule,
    species: &[SpeciesSpec],
) -> Schedule {
    if !(1..=MAX_DAYS).contains(&raw.days) {
        c.add(
            "schedule.days",
            format!("must be 1 to {MAX_DAYS}, got {}", raw.days),
        );
    }
    if !(1..=MAX_TRIALS_PER_DAY).contains(&raw.trials_per_day) {
        c.add(
            "schedule.trials_per_day",
            format!(
                "must be 1 to {MAX_TRIALS_PER_DAY}, got {}",
                raw.trials_per_day
            ),
        );
    }
    let written: Vec<String> = raw
        .start_times
        .clone()
        .unwrap_or_else(|| vec![START_TIME.to_string()]);
    let mut times = Vec::with_capacity(written.len());
    for (i, t) in written.iter().enumerate() {
        match TimeOfDay::parse(t) {
            Some(v) => times.push(v),
            None => c.add(
                format!("schedule.start_times[{i}]"),
                format!("`{t}` is not a time of day: use HH:MM (UTC, 00:00 to 23:59)"),
            ),
        }
    }
    let days = raw.days as usize;
    let start_times = match written.len() {
        1 => times.first().map_or_else(Vec::new, |t| vec![*t; days]),
        n if n == days => times,
        n => {
            c.add(
                "schedule.start_times",
                format!(
                    "give one start time for every day or one per day: {n} given for {days} days"
                ),
            );
            Vec::new()
        }
    };

    let ids: Vec<String> = match &raw.species {
        None => species.iter().map(|s| s.id.clone()).collect(),
        Some(list) => {
            if list.is_empty() {
                c.add(
                    "schedule.species",
                    "must name at least one species (or leave it out to use all)",
                );
            }
            for (i, id) in list.iter().enumerate() {
                let f = format!("schedule.species[{i}]");
                if !species.iter().any(|s| &s.id == id) {
                    c.add(
                        &f,
                        format!("unknown species `{id}` (known: {})", known_list(species)),
                    );
                }
                if let Some(j) = list.get(..i).and_then(|l| l.iter().position(|o| o == id)) {
                    c.add(
                        &f,
                        format!("`{id}` is already listed at schedule.species[{j}]"),
                    );
                }
            }
            list.clone()
        }
    };
    Schedule {
        days: raw.days,
        trials_per_day: raw.trials_per_day,
        start_times,
        order: raw.order,
        species: ids,
    }
}

pub(super) fn check_overrides(
    c: &mut Checks,
    raw: &[RawOverride],
    schedule: &RawSchedule,
    species: &[SpeciesSpec],
) -> Vec<TrialOverride> {
    let mut out = Vec::with_capacity(raw.len());
    for (i, o) in raw.iter().enumerate() {
        let f = format!("trials[{i}]");
        if !(1..=schedule.days).contains(&o.day) {
            c.add(
                format!("{f}.day"),
                format!(
                    "day {} is outside the schedule's days 1 to {}",
                    o.day, schedule.days
                ),
            );
        }
        if !(1..=schedule.trials_per_day).contains(&o.slot) {
            c.add(
                format!("{f}.slot"),
                format!(
                    "slot {} is outside the schedule's slots 1 to {}",
                    o.slot, schedule.trials_per_day
                ),
            );
        }
        if let Some(j) = raw
            .get(..i)
            .and_then(|r| r.iter().position(|p| p.day == o.day && p.slot == o.slot))
        {
            c.add(
                &f,
                format!(
                    "day {} slot {} is already pinned by trials[{j}]",
                    o.day, o.slot
                ),
            );
        }
        match species.iter().find(|s| s.id == o.species) {
            None => c.add(
                format!("{f}.species"),
                format!(
                    "unknown species `{}` (known: {})",
                    o.species,
                    known_list(species)
                ),
            ),
            Some(s) => {
                if let Some(sample) = &o.sample
                    && !s.samples.iter().any(|p| &p.id == sample)
                {
                    let own: Vec<&str> = s.samples.iter().map(|p| p.id.as_str()).collect();
                    c.add(
                        format!("{f}.sample"),
                        format!(
                            "unknown sample `{sample}` of species `{}` (its samples: {})",
                            s.id,
                            own.join(", ")
                        ),
                    );
                }
            }
        }
        out.push(TrialOverride {
            day: o.day,
            slot: o.slot,
            species: o.species.clone(),
            sample: o.sample.clone(),
        });
    }
    out
}

//! Who is presented in each slot of the campaign, in campaign order: the species the schedule's
//! order ([`super::order`]) or a `[[trials]]` pin gives, and the plate of that species next in
//! turn. No waypoints: those are the planner's ([`super::plan()`]).

use super::date::Date;
use super::order::day_order;
use super::schedule::{Schedule, TrialOverride};
use super::species::SpeciesSpec;
use crate::Problem;
use scensory_sim::random::derive;
use serde::Serialize;

/// One slot of the schedule: who is presented when (no waypoints yet). A [`super::PlannedTrial`]
/// holds its slot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialSlot {
    /// Trial id, `dDD-sSS` (e.g. `d01-s02`).
    pub id: String,
    /// Position in campaign order, from 0.
    pub index: usize,
    /// Day, 1-based.
    pub day: u32,
    /// Slot in the day, 1-based.
    pub slot: u32,
    /// The day's date.
    pub date: Date,
    /// Species id.
    pub species: String,
    /// Species display name.
    pub species_name: String,
    /// Sample (plate) id.
    pub sample: String,
    /// Whole days from the sample's culture date to the trial's date, if it has one.
    pub culture_age_days: Option<f64>,
    /// The trial's seed (waypoints and dwells), derived from `trial.seed` and `index`.
    pub seed: u64,
}

/// Assigns a species and a plate to every slot, in campaign order.
///
/// Unpinned slots take the species the schedule's order gives; each species' plates are used in
/// turn (the least-used first, ties in the order listed), so pinned plates count too. Problems
/// (a culture date after the first trial that uses the plate, or parts that do not fit, which a
/// validated campaign never has) are returned all together.
pub(crate) fn assign(
    species: &[SpeciesSpec],
    schedule: &Schedule,
    overrides: &[TrialOverride],
    start: Date,
    order_seed: u64,
    trial_seed: u64,
) -> Result<Vec<TrialSlot>, Vec<Problem>> {
    let scheduled = scheduled(species, schedule)?;
    let mut a = Assigner {
        species,
        used: species.iter().map(|s| vec![0; s.samples.len()]).collect(),
        flagged: species
            .iter()
            .map(|s| vec![false; s.samples.len()])
            .collect(),
        problems: Vec::new(),
        out: Vec::with_capacity(schedule.trial_count()),
    };
    let per_day = schedule.trials_per_day as usize;
    for d in 0..schedule.days as usize {
        let Some(date) = start.plus_days(d as i64) else {
            a.problems.push(Problem::new(
                "schedule.days",
                format!("day {} would fall after 9999-12-31", d + 1),
            ));
            break;
        };
        let order = day_order(schedule.order, scheduled.len(), per_day, d, order_seed);
        for s in 0..per_day {
            let (day, slot) = ((d + 1) as u32, (s + 1) as u32);
            let unpinned = order.get(s).and_then(|&k| scheduled.get(k)).copied();
            if let Some((sp, pinned)) = a.species_of(day, slot, overrides, unpinned) {
                a.present(sp, pinned, day, slot, date, trial_seed);
            }
        }
    }
    if a.problems.is_empty() {
        Ok(a.out)
    } else {
        Err(a.problems)
    }
}

/// The schedule's species as indices into `species`, after checking the schedule fits them.
fn scheduled(species: &[SpeciesSpec], schedule: &Schedule) -> Result<Vec<usize>, Vec<Problem>> {
    let mut problems = Vec::new();
    let mut scheduled = Vec::with_capacity(schedule.species.len());
    for (i, id) in schedule.species.iter().enumerate() {
        match species.iter().position(|s| &s.id == id) {
            Some(k) => scheduled.push(k),
            None => problems.push(Problem::new(
                format!("schedule.species[{i}]"),
                format!("unknown species `{id}`"),
            )),
        }
    }
    if scheduled.is_empty() {
        problems.push(Problem::new("schedule.species", "no species to schedule"));
    }
    let days = schedule.days as usize;
    if schedule.start_times.len() != days {
        problems.push(Problem::new(
            "schedule.start_times",
            format!("{} start times for {days} days", schedule.start_times.len()),
        ));
    }
    if problems.is_empty() {
        Ok(scheduled)
    } else {
        Err(problems)
    }
}

/// The slots assigned so far, and how often each plate has been used.
struct Assigner<'s> {
    species: &'s [SpeciesSpec],
    /// `used[species][sample]`: slots given to the plate so far.
    used: Vec<Vec<usize>>,
    /// `flagged[species][sample]`: its culture date is already reported as too late.
    flagged: Vec<Vec<bool>>,
    problems: Vec<Problem>,
    out: Vec<TrialSlot>,
}

impl Assigner<'_> {
    /// The species (and pinned plate, if any) of `day`'s `slot`: its `[[trials]]` pin, else the
    /// schedule's `unpinned` species. `None` (with a problem where one applies) if there is none.
    fn species_of(
        &mut self,
        day: u32,
        slot: u32,
        overrides: &[TrialOverride],
        unpinned: Option<usize>,
    ) -> Option<(usize, Option<usize>)> {
        let Some((i, o)) = overrides
            .iter()
            .enumerate()
            .find(|(_, o)| o.day == day && o.slot == slot)
        else {
            return unpinned.map(|sp| (sp, None));
        };
        let Some(sp) = self.species.iter().position(|x| x.id == o.species) else {
            self.problems.push(Problem::new(
                format!("trials[{i}].species"),
                format!("unknown species `{}`", o.species),
            ));
            return None;
        };
        let Some(id) = &o.sample else {
            return Some((sp, None));
        };
        let k = self
            .species
            .get(sp)
            .and_then(|x| x.samples.iter().position(|p| &p.id == id));
        if k.is_none() {
            self.problems.push(Problem::new(
                format!("trials[{i}].sample"),
                format!("unknown sample `{id}` of species `{}`", o.species),
            ));
            return None;
        }
        Some((sp, k))
    }

    /// Presents species `sp` in `day`'s `slot` on `date`: its `pinned` plate, else its least
    /// used one (`min_by_key` keeps the first of equals, the order listed).
    fn present(
        &mut self,
        sp: usize,
        pinned: Option<usize>,
        day: u32,
        slot: u32,
        date: Date,
        trial_seed: u64,
    ) {
        let (Some(spec), Some(counts)) = (self.species.get(sp), self.used.get_mut(sp)) else {
            return;
        };
        let least = counts
            .iter()
            .enumerate()
            .min_by_key(|(_, c)| **c)
            .map(|(k, _)| k);
        let Some(k) = pinned.or(least) else {
            self.problems.push(Problem::new(
                format!("species[{sp}].samples"),
                "no sample to present",
            ));
            return;
        };
        let Some(sample) = spec.samples.get(k) else {
            return;
        };
        if let Some(c) = counts.get_mut(k) {
            *c += 1;
        }
        let index = self.out.len();
        let id = format!("d{day:02}-s{slot:02}");
        let age = sample.cultured.map(|c| date.days_since(&c));
        if let (Some(age), Some(cultured)) = (age, sample.cultured)
            && age < 0
        {
            self.flag_culture(
                sp,
                k,
                format!("{cultured} is after the plate's first trial, {id} on {date}"),
            );
        }
        self.out.push(TrialSlot {
            id,
            index,
            day,
            slot,
            date,
            species: spec.id.clone(),
            species_name: spec.name.clone(),
            sample: sample.id.clone(),
            culture_age_days: age.map(|a| a as f64),
            seed: derive(trial_seed, &[index as u64]),
        });
    }

    /// Reports plate `k` of species `sp` as cultured too late, once.
    fn flag_culture(&mut self, sp: usize, k: usize, message: String) {
        let Some(flag) = self.flagged.get_mut(sp).and_then(|f| f.get_mut(k)) else {
            return;
        };
        if !*flag {
            *flag = true;
            self.problems.push(Problem::new(
                format!("species[{sp}].samples[{k}].cultured"),
                message,
            ));
        }
    }
}

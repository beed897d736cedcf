//! Expanding a campaign into concrete trials: the species and plate of every slot
//! ([`Campaign::slots`]), then each trial's waypoints, routed legs, dwells and time estimate
//! ([`plan()`]).
//!
//! Every waypoint goes through the arm [`Planner`]: reachable with the dish level and within the
//! joint limits, clear of the testbed, the arrays and the base, and every leg from park, between
//! waypoints and back is routed and checked along its whole path. Trials are independent (each
//! draws from its own seed), so they are planned on all cores and the result does not depend on
//! how many there are. Nothing here runs a trial or reads a clock.

use super::config::{Campaign, Generator, Schedule, SpeciesSpec, TrialOverride};
use super::date::Date;
use super::schedule::{choose, day_order};
use crate::{CollectorError, Problem, Result};
use scensory_arm::{ArmError, Plan, Planner, Rig, Waypoint};
use scensory_labeling::{ArrayPose, Coverage, Timestamp, Vec3};
use scensory_sim::random::{Stream, derive};
use serde::{Serialize, Serializer};

/// Key of the dwell-time stream under a trial's seed.
const DWELL_STREAM: u64 = 0x0064_7765_6c6c; // "dwell"
/// Key of the grid-subset stream under a trial's seed.
const GRID_STREAM: u64 = 0x6772_6964; // "grid"

/// One slot of the schedule: who is presented when (no waypoints yet).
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

/// How long a trial is expected to take, phase by phase (s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// Shortest purge.
    pub purge_s: f64,
    /// Baseline gate: one window and the hold (a lower bound).
    pub baseline_s: f64,
    /// Operator's load time.
    pub load_s: f64,
    /// The legs to every waypoint and the dwells there.
    pub present_s: f64,
    /// The leg back to park and the operator's unload time.
    pub unload_s: f64,
    /// All of it.
    pub total_s: f64,
}

/// A trial with its waypoints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlannedTrial {
    /// Trial id, `dDD-sSS`.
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
    /// The trial's seed.
    pub seed: u64,
    /// Waypoints in visiting order and the routed legs; the last leg returns to park.
    pub plan: Plan,
    /// Dwell at each waypoint (s), in visiting order.
    pub dwell_s: Vec<f64>,
    /// Time estimate.
    pub estimate: Estimate,
}

/// One day of the campaign.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DayPlan {
    /// Day, 1-based.
    pub day: u32,
    /// Its date, `YYYY-MM-DD`.
    pub date: String,
    /// Its first trial's start: the date's midnight (UTC) plus the day's start time.
    #[serde(rename = "start_ns", serialize_with = "as_ns")]
    pub start: Timestamp,
    /// Trials that day.
    pub trials: usize,
    /// Sum of the day's trial estimates (s).
    pub estimate_s: f64,
}

/// How often each species falls on each day and in each slot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Balance {
    /// Species ids, in schedule order (then any only pinned by `[[trials]]`).
    pub species: Vec<String>,
    /// `by_day[species][day - 1]`: trials.
    pub by_day: Vec<Vec<usize>>,
    /// `by_slot[species][slot - 1]`: trials.
    pub by_slot: Vec<Vec<usize>>,
}

/// A campaign expanded into trials.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CampaignPlan {
    /// Campaign name.
    pub campaign: String,
    /// Campaign seed.
    pub seed: u64,
    /// Waypoint generator used.
    pub generator: String,
    /// Every trial, in campaign order.
    pub trials: Vec<PlannedTrial>,
    /// Every day.
    pub days: Vec<DayPlan>,
    /// Sum of all trial estimates (s).
    pub total_s: f64,
    /// Species per day and per slot.
    pub balance: Balance,
}

fn as_ns<S: Serializer>(t: &Timestamp, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_u64(t.as_ns())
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
) -> std::result::Result<Vec<TrialSlot>, Vec<Problem>> {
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
    if !problems.is_empty() {
        return Err(problems);
    }

    let n = scheduled.len();
    let per_day = schedule.trials_per_day as usize;
    let mut used: Vec<Vec<usize>> = species.iter().map(|s| vec![0; s.samples.len()]).collect();
    let mut flagged: Vec<Vec<bool>> = species
        .iter()
        .map(|s| vec![false; s.samples.len()])
        .collect();
    let mut out = Vec::with_capacity(days * per_day);
    for d in 0..days {
        let Some(date) = start.plus_days(d as i64) else {
            problems.push(Problem::new(
                "schedule.days",
                format!("day {} would fall after 9999-12-31", d + 1),
            ));
            break;
        };
        let order = day_order(schedule.order, n, per_day, d, order_seed);
        for s in 0..per_day {
            let (day, slot) = ((d + 1) as u32, (s + 1) as u32);
            let pinned = overrides
                .iter()
                .enumerate()
                .find(|(_, o)| o.day == day && o.slot == slot);
            let (sp, pinned_sample) = match pinned {
                Some((i, o)) => {
                    let Some(sp) = species.iter().position(|x| x.id == o.species) else {
                        problems.push(Problem::new(
                            format!("trials[{i}].species"),
                            format!("unknown species `{}`", o.species),
                        ));
                        continue;
                    };
                    let sample = match &o.sample {
                        None => None,
                        Some(id) => {
                            let k = species
                                .get(sp)
                                .and_then(|x| x.samples.iter().position(|p| &p.id == id));
                            if k.is_none() {
                                problems.push(Problem::new(
                                    format!("trials[{i}].sample"),
                                    format!("unknown sample `{id}` of species `{}`", o.species),
                                ));
                                continue;
                            }
                            k
                        }
                    };
                    (sp, sample)
                }
                None => match order.get(s).and_then(|&k| scheduled.get(k)) {
                    Some(&sp) => (sp, None),
                    None => continue,
                },
            };
            let (Some(spec), Some(counts)) = (species.get(sp), used.get_mut(sp)) else {
                continue;
            };
            // Least used first; `min_by_key` keeps the first of equals, the order listed.
            let least = counts
                .iter()
                .enumerate()
                .min_by_key(|(_, c)| **c)
                .map(|(k, _)| k);
            let Some(k) = pinned_sample.or(least) else {
                problems.push(Problem::new(
                    format!("species[{sp}].samples"),
                    "no sample to present",
                ));
                continue;
            };
            let Some(sample) = spec.samples.get(k) else {
                continue;
            };
            if let Some(c) = counts.get_mut(k) {
                *c += 1;
            }
            let index = out.len();
            let id = format!("d{day:02}-s{slot:02}");
            let age = sample.cultured.map(|c| date.days_since(&c));
            if let (Some(age), Some(cultured)) = (age, sample.cultured) {
                let flag = flagged.get_mut(sp).and_then(|f| f.get_mut(k));
                if age < 0 && flag.as_ref().is_some_and(|f| !**f) {
                    problems.push(Problem::new(
                        format!("species[{sp}].samples[{k}].cultured"),
                        format!("{cultured} is after the plate's first trial, {id} on {date}"),
                    ));
                    if let Some(f) = flag {
                        *f = true;
                    }
                }
            }
            out.push(TrialSlot {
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
    }
    if problems.is_empty() {
        Ok(out)
    } else {
        Err(problems)
    }
}

/// What the generator needs per trial, prepared once.
enum Prepared {
    /// `list`: the same routed plan every trial, and each visited waypoint's fixed dwell.
    Fixed {
        plan: Plan,
        dwell_s: Vec<Option<f64>>,
    },
    /// `grid`: the reachable lattice points to draw from.
    Grid { pool: Vec<Waypoint>, count: usize },
    /// `stratified`: the coverage cells and their targets.
    Stratified {
        coverage: Coverage,
        targets: Vec<f64>,
        count: usize,
    },
}

/// The array poses the coverage cells are defined on.
fn array_poses(rig: &Rig) -> Vec<ArrayPose> {
    rig.arrays
        .iter()
        .map(|m| ArrayPose::new(m.id, Vec3::from_array(m.position_m), m.yaw_rad))
        .collect()
}

/// An arm error as a problem message (a plan failure says what failed, without the error's
/// `plan:` prefix).
fn arm_message(e: ArmError) -> String {
    match e {
        ArmError::Plan(failure) => failure.to_string(),
        e => e.to_string(),
    }
}

fn prepare(c: &Campaign) -> std::result::Result<Prepared, Vec<Problem>> {
    let mut planner = Planner::new(&c.rig).map_err(|e| {
        vec![Problem::new(
            "campaign.rig",
            format!("the arm planner cannot use this rig: {e}"),
        )]
    })?;
    match &c.trial.generator {
        Generator::List { points } => {
            let p: Vec<[f64; 3]> = points.iter().map(|p| p.p_in_bed_m).collect();
            let waypoints = planner.list(&p).map_err(|bad| {
                bad.into_iter()
                    .map(|(i, why)| {
                        Problem::new(format!("trial.points[{i}]"), format!("unreachable: {why}"))
                    })
                    .collect::<Vec<_>>()
            })?;
            let plan = planner
                .sequence(waypoints)
                .map_err(|e| vec![Problem::new("trial.points", arm_message(e))])?;
            // `sequence` reorders the points: find each visited one's entry for its dwell.
            let mut taken = vec![false; points.len()];
            let dwell_s = plan
                .waypoints
                .iter()
                .map(|w| {
                    let k = points
                        .iter()
                        .zip(&taken)
                        .position(|(p, t)| !*t && p.p_in_bed_m == w.p_in_bed_m)?;
                    if let Some(t) = taken.get_mut(k) {
                        *t = true;
                    }
                    points.get(k).and_then(|p| p.dwell_s)
                })
                .collect();
            Ok(Prepared::Fixed { plan, dwell_s })
        }
        Generator::Grid {
            waypoints,
            spacing_m,
            heights_m,
        } => {
            let grid = planner
                .grid(*spacing_m, heights_m)
                .map_err(|e| vec![Problem::new("trial.spacing_m", arm_message(e))])?;
            if grid.waypoints.len() < *waypoints {
                return Err(vec![Problem::new(
                    "trial.waypoints",
                    format!(
                        "the grid ({spacing_m} m apart at heights {heights_m:?} m) has only {} \
                         reachable, clear points; {waypoints} were asked for",
                        grid.waypoints.len()
                    ),
                )]);
            }
            Ok(Prepared::Grid {
                pool: grid.waypoints,
                count: *waypoints,
            })
        }
        Generator::Stratified { waypoints } => {
            let coverage = Coverage::for_planning(array_poses(&c.rig));
            let targets = coverage.targets(*waypoints);
            Ok(Prepared::Stratified {
                coverage,
                targets,
                count: *waypoints,
            })
        }
    }
}

/// One trial's routed plan.
fn trial_plan(
    planner: &mut Planner,
    prepared: &Prepared,
    seed: u64,
) -> std::result::Result<Plan, String> {
    match prepared {
        Prepared::Fixed { plan, .. } => Ok(plan.clone()),
        Prepared::Grid { pool, count } => {
            let pick = choose(pool.len(), *count, derive(seed, &[GRID_STREAM]));
            let waypoints = pick.iter().filter_map(|&i| pool.get(i).copied()).collect();
            planner.sequence(waypoints).map_err(arm_message)
        }
        Prepared::Stratified {
            coverage,
            targets,
            count,
        } => {
            let drawn = planner
                .stratified(*count, seed, targets, |p, cells| {
                    coverage.cells(Vec3::from_array(p), cells)
                })
                .map_err(arm_message)?;
            planner.sequence(drawn.waypoints).map_err(arm_message)
        }
    }
}

/// Every slot's plan, in slot order, planned on all cores (one planner per thread; each trial
/// depends only on its own seed, so the split does not change the result).
fn plan_all(
    c: &Campaign,
    prepared: &Prepared,
    slots: &[TrialSlot],
) -> Vec<std::result::Result<Plan, String>> {
    if let Prepared::Fixed { plan, .. } = prepared {
        return slots.iter().map(|_| Ok(plan.clone())).collect();
    }
    let workers = std::thread::available_parallelism()
        .map_or(1, std::num::NonZeroUsize::get)
        .clamp(1, slots.len().max(1));
    let mut results: Vec<Option<std::result::Result<Plan, String>>> = vec![None; slots.len()];
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                scope.spawn(move || {
                    let mut planner = Planner::new(&c.rig).map_err(|e| e.to_string());
                    slots
                        .iter()
                        .enumerate()
                        .skip(w)
                        .step_by(workers)
                        .map(|(i, slot)| {
                            let r = match &mut planner {
                                Ok(p) => trial_plan(p, prepared, slot.seed),
                                Err(e) => Err(e.clone()),
                            };
                            (i, r)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            // A worker that panicked leaves its slots empty; they are reported below.
            if let Ok(done) = h.join() {
                for (i, r) in done {
                    if let Some(slot) = results.get_mut(i) {
                        *slot = Some(r);
                    }
                }
            }
        }
    });
    results
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err("the planner stopped unexpectedly".into())))
        .collect()
}

/// The trial from its slot and plan: dwells drawn and the estimate added up.
fn finish(c: &Campaign, prepared: &Prepared, slot: TrialSlot, plan: Plan) -> PlannedTrial {
    let fixed = match prepared {
        Prepared::Fixed { dwell_s, .. } => Some(dwell_s),
        _ => None,
    };
    let [lo, hi] = c.trial.dwell_s;
    let mut stream = Stream::new(slot.seed, &[DWELL_STREAM]);
    let n = plan.waypoints.len();
    let dwell_s: Vec<f64> = (0..n)
        .map(|i| {
            // Drawn for every waypoint, fixed or not, so one fixed dwell does not shift the rest;
            // tenths of a second are plenty and read well in a plan.
            let drawn = ((stream.between(lo, hi) * 10.0).round() / 10.0).clamp(lo, hi);
            fixed
                .and_then(|d| d.get(i).copied().flatten())
                .unwrap_or(drawn)
        })
        .collect();
    let present_s = (0..n)
        .map(|i| plan.leg_duration_s(i) + dwell_s.get(i).copied().unwrap_or(0.0))
        .sum::<f64>();
    let purge_s = c.purge.min_s;
    let baseline_s = c.baseline.window_s + c.baseline.hold_s;
    let load_s = c.operator.load_s;
    let unload_s = plan.leg_duration_s(n) + c.operator.unload_s;
    PlannedTrial {
        id: slot.id,
        index: slot.index,
        day: slot.day,
        slot: slot.slot,
        date: slot.date,
        species: slot.species,
        species_name: slot.species_name,
        sample: slot.sample,
        culture_age_days: slot.culture_age_days,
        seed: slot.seed,
        plan,
        dwell_s,
        estimate: Estimate {
            purge_s,
            baseline_s,
            load_s,
            present_s,
            unload_s,
            total_s: purge_s + baseline_s + load_s + present_s + unload_s,
        },
    }
}

/// Expands `c` into trials and checks every waypoint and leg with the arm planner.
///
/// The same campaign gives the same plan, to the bit. Every trial whose waypoints cannot be
/// placed or routed is reported (the `list` generator's bad points once each, not per trial),
/// all in one [`CollectorError::Campaign`].
pub fn plan(c: &Campaign) -> Result<CampaignPlan> {
    let fail = |problems| CollectorError::Campaign {
        file: c.file.clone(),
        problems,
    };
    let slots = c.slots()?;
    let prepared = prepare(c).map_err(fail)?;
    let plans = plan_all(c, &prepared, &slots);
    let mut problems = Vec::new();
    let mut trials = Vec::with_capacity(slots.len());
    for (slot, p) in slots.into_iter().zip(plans) {
        match p {
            Ok(p) => trials.push(finish(c, &prepared, slot, p)),
            Err(why) => problems.push(Problem::new(
                format!("day {} slot {} ({})", slot.day, slot.slot, slot.id),
                why,
            )),
        }
    }
    if !problems.is_empty() {
        return Err(fail(problems));
    }

    let days: Vec<DayPlan> = (1..=c.schedule.days)
        .filter_map(|day| {
            let date = c.start_date.plus_days(i64::from(day) - 1)?;
            let start = c.schedule.start_time(day)?.on(&date);
            let of_day = trials.iter().filter(|t| t.day == day);
            Some(DayPlan {
                day,
                date: date.to_string(),
                start,
                trials: of_day.clone().count(),
                estimate_s: of_day.map(|t| t.estimate.total_s).sum(),
            })
        })
        .collect();

    let mut species = c.schedule.species.clone();
    for t in &trials {
        if !species.contains(&t.species) {
            species.push(t.species.clone());
        }
    }
    let mut by_day = vec![vec![0; c.schedule.days as usize]; species.len()];
    let mut by_slot = vec![vec![0; c.schedule.trials_per_day as usize]; species.len()];
    for t in &trials {
        let Some(s) = species.iter().position(|x| *x == t.species) else {
            continue;
        };
        let cell = |table: &mut Vec<Vec<usize>>, i: u32| {
            if let Some(v) = table
                .get_mut(s)
                .and_then(|row| row.get_mut((i as usize).wrapping_sub(1)))
            {
                *v += 1;
            }
        };
        cell(&mut by_day, t.day);
        cell(&mut by_slot, t.slot);
    }

    Ok(CampaignPlan {
        campaign: c.name.clone(),
        seed: c.seed,
        generator: c.trial.generator.name().to_string(),
        total_s: trials.iter().map(|t| t.estimate.total_s).sum(),
        trials,
        days,
        balance: Balance {
            species,
            by_day,
            by_slot,
        },
    })
}

//! Expanding a campaign into concrete trials: the species and plate of every slot
//! ([`Campaign::slots`], [`super::slots`]), then each trial's waypoints, routed legs, dwells and
//! time estimate ([`plan()`]).
//!
//! Every waypoint goes through the arm [`Planner`]: reachable with the dish level and within the
//! joint limits, clear of the testbed, the arrays and the base, and every leg from park, between
//! waypoints and back is routed and checked along its whole path. Trials are independent (each
//! draws from its own seed), so they are planned on all cores and the result does not depend on
//! how many there are. Nothing here runs a trial or reads a clock.

use super::file::Campaign;
use super::order::choose;
use super::slots::TrialSlot;
use super::trial::Generator;
use crate::{CollectorError, Problem, Result};
use scensory_arm::{ArmError, Plan, Planner, Rig, Waypoint};
use scensory_labeling::{ArrayPose, Coverage, Timestamp, Vec3};
use scensory_sim::random::{Stream, derive};
use serde::{Serialize, Serializer};

/// Key of the dwell-time stream under a trial's seed.
const DWELL_STREAM: u64 = 0x0064_7765_6c6c; // "dwell"
/// Key of the grid-subset stream under a trial's seed.
const GRID_STREAM: u64 = 0x6772_6964; // "grid"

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

/// A trial with its waypoints: its slot, then what the planner made of it (in `plan.json`
/// the slot's fields come first, at the trial's top level).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlannedTrial {
    /// Who is presented when.
    #[serde(flatten)]
    pub slot: TrialSlot,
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
        slot,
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

    let days = day_plans(c, &trials);
    let balance = balance(c, &trials);
    Ok(CampaignPlan {
        campaign: c.name.clone(),
        seed: c.seed,
        generator: c.trial.generator.name().to_string(),
        total_s: trials.iter().map(|t| t.estimate.total_s).sum(),
        trials,
        days,
        balance,
    })
}

/// Every day of the campaign: its date, its first trial's start and its trials' estimate.
fn day_plans(c: &Campaign, trials: &[PlannedTrial]) -> Vec<DayPlan> {
    (1..=c.schedule.days)
        .filter_map(|day| {
            let date = c.start_date.plus_days(i64::from(day) - 1)?;
            let start = c.schedule.start_time(day)?.on(&date);
            let of_day = trials.iter().filter(|t| t.slot.day == day);
            Some(DayPlan {
                day,
                date: date.to_string(),
                start,
                trials: of_day.clone().count(),
                estimate_s: of_day.map(|t| t.estimate.total_s).sum(),
            })
        })
        .collect()
}

/// How often each species falls on each day and in each slot (the schedule's species first,
/// then any only pinned by `[[trials]]`).
fn balance(c: &Campaign, trials: &[PlannedTrial]) -> Balance {
    let mut species = c.schedule.species.clone();
    for t in trials {
        if !species.contains(&t.slot.species) {
            species.push(t.slot.species.clone());
        }
    }
    let mut by_day = vec![vec![0; c.schedule.days as usize]; species.len()];
    let mut by_slot = vec![vec![0; c.schedule.trials_per_day as usize]; species.len()];
    for t in trials {
        let Some(s) = species.iter().position(|x| *x == t.slot.species) else {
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
        cell(&mut by_day, t.slot.day);
        cell(&mut by_slot, t.slot.slot);
    }
    Balance {
        species,
        by_day,
        by_slot,
    }
}

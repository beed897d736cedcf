//! Expanding a campaign into concrete trials: the species and plate of every slot
//! ([`Campaign::slots`], [`super::slots`]), then each trial's waypoints, routed legs, dwells and
//! time estimate ([`plan()`]).
//!
//! Every waypoint goes through the arm [`Planner`]: reachable with the dish level and within the
//! joint limits, clear of the testbed, the arrays and the base, and every leg from park, between
//! waypoints and back is routed and checked along its whole path. A stratified campaign's
//! waypoints are drawn for all its trials at once, from one seeded candidate pool, so that the
//! coverage cells are balanced across the campaign and within each species
//! ([`CoverageBalance`] reports them); a grid trial draws from its own seed. Routing is per
//! trial, on all cores, and the result does not depend on how many there are. Nothing here
//! runs a trial or reads a clock.

use super::cells::{ArrayCells, testbed_bins};
use super::date::Zone;
use super::file::Campaign;
use super::fill::{FillBalance, Filled, Holdings, WindowCells};
use super::order::choose;
use super::slots::TrialSlot;
use super::trial::Generator;
use crate::{CollectorError, Problem, Result};
use scensory_arm::{ArmError, Plan, Planner, Rig, Tally, Waypoint};
use scensory_labeling::{ArrayPose, BedBins, Coverage, DirectionBin, Timestamp, Vec3};
use scensory_sim::random::{Stream, derive};
use serde::{Serialize, Serializer};

/// Key of the dwell-time stream under a trial's seed.
const DWELL_STREAM: u64 = 0x0064_7765_6c6c; // "dwell"
/// Key of the grid-subset stream under a trial's seed.
const GRID_STREAM: u64 = 0x6772_6964; // "grid"
/// Key of the campaign's stratified candidate pool under `trial.seed`.
const POOL_STREAM: u64 = 0x706f_6f6c; // "pool"
/// Most waypoints a stratified campaign draws in all: every draw scans the campaign's candidate
/// pool, which is capped at `scensory_arm::MAX_POOL`; a longer programme is several campaigns.
const MAX_CAMPAIGN_WAYPOINTS: usize = 5000;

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
    /// Its first trial's start: the day's start time on its date, on the lab's clock
    /// ([`CampaignPlan::time_zone`]).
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
    /// The lab's time zone, which the days' dates and start times are on (not written for
    /// UTC, so the plans of campaigns from before there were zones hash as they did).
    #[serde(skip_serializing_if = "Zone::is_utc")]
    pub time_zone: Zone,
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
    /// Waypoints per coverage cell, per species and in all, against the targets.
    pub coverage: CoverageBalance,
}

/// How a campaign's waypoints fill the coverage cells a stratified plan balances (each array's
/// bins and band slices, the testbed's quadrants about its centre that the multi-array labels
/// use; [`Coverage::for_planning`]), per species and for the whole campaign.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CoverageBalance {
    /// The margin a waypoint keeps from every bin boundary to count for a bin (deg).
    pub boundary_deg: f64,
    /// The band slices' edges (m), `slices + 1` of them.
    pub slice_edges_m: Vec<f64>,
    /// Per species, in the balance's species order.
    pub species: Vec<CellCounts>,
    /// All species together.
    pub campaign: CellCounts,
    /// Cells no reachable, collision-free waypoint fills on this rig (stratified plans only):
    /// `testbed back-left`, `array 3 front-right`, `array 2 slice 5`.
    pub unreachable: Vec<String>,
    /// A follow-up's windows per cell before and expected after (plans that fill a dataset
    /// version, [`plan_fill`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fill: Option<FillBalance>,
}

/// Waypoints per cell of one species (or of the campaign) and what an even plan would give.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellCounts {
    /// Species id, or `all`.
    pub species: String,
    /// Waypoints.
    pub waypoints: usize,
    /// Waypoints per testbed quadrant (bins 0..=3 about the testbed centre), clear of the
    /// boundaries.
    pub testbed_bins: [usize; 4],
    /// Each quadrant's even share.
    pub bin_target: f64,
    /// Each slice's even share.
    pub slice_target: f64,
    /// Per array, in the rig's order.
    pub arrays: Vec<ArrayCells>,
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
    /// `stratified`: every trial's waypoints (by slot index), drawn for the whole campaign at
    /// once, and the cells no candidate could fill.
    Drawn {
        waypoints: Vec<std::result::Result<Vec<Waypoint>, String>>,
        unreachable: Vec<bool>,
    },
}

/// The coverage cells a campaign's waypoints are balanced and reported on.
fn coverage(rig: &Rig) -> Coverage {
    let arrays = rig
        .arrays
        .iter()
        .map(|m| ArrayPose::new(m.id, Vec3::from_array(m.position_m), m.yaw_rad))
        .collect();
    Coverage::for_planning(arrays, BedBins::testbed_centre(rig.testbed_m))
}

/// An arm error as a problem message (a plan failure says what failed, without the error's
/// `plan:` prefix).
fn arm_message(e: ArmError) -> String {
    match e {
        ArmError::Plan(failure) => failure.to_string(),
        e => e.to_string(),
    }
}

fn prepare(
    c: &Campaign,
    slots: &[TrialSlot],
    held: Option<&Holdings>,
) -> std::result::Result<Prepared, Vec<Problem>> {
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
            draw_campaign(c, &mut planner, *waypoints, slots, held)
        }
    }
}

/// Every trial's waypoints from one seeded candidate pool, in campaign order, so that across
/// the campaign each species' waypoints fill the coverage cells evenly (the species' own tally
/// decides) and the campaign's do too (its tally breaks the ties): with six waypoints a trial
/// cannot balance 58 cells on its own, and trials of one species must not all favour the same
/// ones. Routing stays per trial. With `held`, each tally starts from what the dataset version
/// holds, so the campaign fills the cells it is thin in.
fn draw_campaign(
    c: &Campaign,
    planner: &mut Planner,
    per_trial: usize,
    slots: &[TrialSlot],
    held: Option<&Holdings>,
) -> std::result::Result<Prepared, Vec<Problem>> {
    let total = per_trial.saturating_mul(slots.len());
    if total > MAX_CAMPAIGN_WAYPOINTS {
        return Err(vec![Problem::new(
            "trial.waypoints",
            format!(
                "{} trials x {per_trial} waypoints is {total} stratified waypoints; a campaign \
                 draws at most {MAX_CAMPAIGN_WAYPOINTS}: split it into campaigns",
                slots.len()
            ),
        )]);
    }
    let coverage = coverage(&c.rig);
    let cells = coverage.cell_count();
    let species = species_order(c, slots);
    let of_species: Vec<usize> = species
        .iter()
        .map(|s| slots.iter().filter(|t| t.species == *s).count())
        .collect();
    let mut tallies: Vec<Vec<usize>> = species
        .iter()
        .map(|s| held.map_or_else(|| vec![0; cells], |h| h.prior(s, &coverage)))
        .collect();
    let mut campaign_tally = vec![0usize; cells];
    for t in &tallies {
        for (all, n) in campaign_tally.iter_mut().zip(t) {
            *all += n;
        }
    }
    let mut pool = planner.candidate_pool(
        total,
        cells,
        derive(c.trial.seed, &[POOL_STREAM]),
        |p, out| coverage.cells(Vec3::from_array(p), out),
    );
    let share = |family: &[usize]| pool.share_filling(family);
    let targets: Vec<Vec<f64>> = of_species
        .iter()
        .zip(&tallies)
        .map(|(n, prior)| cell_targets(&coverage, per_trial * n, prior, share))
        .collect();
    let campaign_targets = cell_targets(&coverage, total, &campaign_tally, share);
    let waypoints = slots
        .iter()
        .map(|slot| {
            let g = species.iter().position(|s| *s == slot.species).unwrap_or(0);
            let Some(tally) = tallies.get_mut(g) else {
                return Err("no tally for the trial's species".to_string());
            };
            let mut both = [
                Tally {
                    counts: tally,
                    targets: targets.get(g).map_or(&campaign_targets, |t| t),
                },
                Tally {
                    counts: &mut campaign_tally,
                    targets: &campaign_targets,
                },
            ];
            planner
                .draw(&mut pool, per_trial, &mut both)
                .map_err(arm_message)
        })
        .collect();
    let unreachable = pool.reachable_cells().iter().map(|r| !r).collect();
    Ok(Prepared::Drawn {
        waypoints,
        unreachable,
    })
}

/// Each cell's wanted fill after `count` more waypoints over `prior`: per family of cells (one
/// array's bins, its slices, the testbed's bins; [`Coverage::families`]) the share of the
/// candidates that can fill it (`share`) of `count`, spread evenly, plus the family's mean
/// prior. Most waypoints miss a given array's band, so its cells want only what they can get,
/// and the fills of different families compare: the testbed's bins, which nearly every
/// waypoint fills, are not always ahead of the arrays' and so are balanced too.
fn cell_targets(
    coverage: &Coverage,
    count: usize,
    prior: &[usize],
    share: impl Fn(&[usize]) -> f64,
) -> Vec<f64> {
    let mut out = vec![0.0; coverage.cell_count()];
    for family in coverage.families() {
        let n = family.len().max(1) as f64;
        let held: usize = family
            .iter()
            .map(|&c| prior.get(c).copied().unwrap_or(0))
            .sum();
        let each = (count as f64 * share(&family) + held as f64) / n;
        for c in family {
            if let Some(t) = out.get_mut(c) {
                *t = each;
            }
        }
    }
    out
}

/// The schedule's species, then any only pinned by `[[trials]]`, as the balance tables list
/// them.
fn species_order(c: &Campaign, slots: &[TrialSlot]) -> Vec<String> {
    let mut species = c.schedule.species.clone();
    for t in slots {
        if !species.contains(&t.species) {
            species.push(t.species.clone());
        }
    }
    species
}

/// One trial's routed plan.
fn trial_plan(
    planner: &mut Planner,
    prepared: &Prepared,
    slot: &TrialSlot,
) -> std::result::Result<Plan, String> {
    match prepared {
        Prepared::Fixed { plan, .. } => Ok(plan.clone()),
        Prepared::Grid { pool, count } => {
            let pick = choose(pool.len(), *count, derive(slot.seed, &[GRID_STREAM]));
            let waypoints = pick.iter().filter_map(|&i| pool.get(i).copied()).collect();
            planner.sequence(waypoints).map_err(arm_message)
        }
        Prepared::Drawn { waypoints, .. } => {
            let drawn = waypoints
                .get(slot.index)
                .cloned()
                .unwrap_or_else(|| Err("no waypoints were drawn for this trial".into()))?;
            planner.sequence(drawn).map_err(arm_message)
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
                                Ok(p) => trial_plan(p, prepared, slot),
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
    plan_with(c, None)
}

/// [`plan()`] for a follow-up of the dataset version `held`: a stratified campaign's tallies
/// start from the version's training windows per cell (in waypoints' worth), so its waypoints
/// go where the version is thin, and the plan's coverage says what the cells hold before and
/// are expected to hold after (see [`FillBalance`]). The same campaign and version give the
/// same plan, to the bit.
pub fn plan_fill(c: &Campaign, held: &Holdings) -> Result<CampaignPlan> {
    if !matches!(c.trial.generator, Generator::Stratified { .. }) {
        return Err(CollectorError::InvalidValue {
            field: "trial.generator".into(),
            reason: format!(
                "filling {} needs the stratified generator (this campaign's is `{}`, which \
                 does not choose its waypoints by coverage)",
                held.version,
                c.trial.generator.name()
            ),
        });
    }
    plan_with(c, Some(held))
}

fn plan_with(c: &Campaign, held: Option<&Holdings>) -> Result<CampaignPlan> {
    let fail = |problems| CollectorError::Campaign {
        file: c.file.clone(),
        problems,
    };
    let slots = c.slots()?;
    let prepared = prepare(c, &slots, held).map_err(fail)?;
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
    let mut coverage = coverage_balance(&c.rig, &prepared, &balance.species, &trials);
    coverage.fill = held.map(|h| fill_balance(&c.rig, h, &balance.species, &trials));
    Ok(CampaignPlan {
        campaign: c.name.clone(),
        time_zone: c.time_zone.clone(),
        seed: c.seed,
        generator: c.trial.generator.name().to_string(),
        total_s: trials.iter().map(|t| t.estimate.total_s).sum(),
        trials,
        days,
        balance,
        coverage,
    })
}

/// Every day of the campaign: its date, its first trial's start and its trials' estimate.
fn day_plans(c: &Campaign, trials: &[PlannedTrial]) -> Vec<DayPlan> {
    (1..=c.schedule.days)
        .filter_map(|day| {
            let date = c.start_date.plus_days(i64::from(day) - 1)?;
            let start = c.time_zone.instant(&date, &c.schedule.start_time(day)?);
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
    let slots: Vec<TrialSlot> = trials.iter().map(|t| t.slot.clone()).collect();
    let species = species_order(c, &slots);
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

/// Waypoints per coverage cell, per species (in `species` order) and in all.
fn coverage_balance(
    rig: &Rig,
    prepared: &Prepared,
    species: &[String],
    trials: &[PlannedTrial],
) -> CoverageBalance {
    let coverage = coverage(rig);
    let counts_of = |name: &str, of: &mut dyn Iterator<Item = &PlannedTrial>| {
        let (waypoints, per_cell) = waypoints_per_cell(&coverage, of);
        cell_counts(&coverage, name, waypoints, &per_cell)
    };
    let unreachable = match prepared {
        Prepared::Drawn { unreachable, .. } => cell_names(&coverage)
            .into_iter()
            .zip(unreachable)
            .filter(|(_, u)| **u)
            .map(|(name, _)| name)
            .collect(),
        _ => Vec::new(),
    };
    let band = coverage.rules().distance_band;
    let slices = coverage.distance_slices();
    CoverageBalance {
        boundary_deg: coverage.rules().boundary_rad.to_degrees(),
        slice_edges_m: (0..=slices)
            .map(|k| band.min_m + (band.max_m - band.min_m) * k as f64 / slices as f64)
            .collect(),
        species: species
            .iter()
            .map(|s| counts_of(s, &mut trials.iter().filter(|t| t.slot.species == *s)))
            .collect(),
        campaign: counts_of("all", &mut trials.iter()),
        unreachable,
        fill: None,
    }
}

/// The waypoints of `trials`, and how many fill each cell of `coverage`.
fn waypoints_per_cell(
    coverage: &Coverage,
    trials: &mut dyn Iterator<Item = &PlannedTrial>,
) -> (usize, Vec<usize>) {
    let mut per_cell = vec![0usize; coverage.cell_count()];
    let mut waypoints = 0;
    let mut cells = Vec::new();
    for w in trials.flat_map(|t| &t.plan.waypoints) {
        waypoints += 1;
        cells.clear();
        coverage.cells(Vec3::from_array(w.p_in_bed_m), &mut cells);
        for &c in &cells {
            if let Some(n) = per_cell.get_mut(c) {
                *n += 1;
            }
        }
    }
    (waypoints, per_cell)
}

/// Per species (in `species` order) and in all: the version's windows per cell and those
/// expected after the campaign, each planned waypoint adding the windows a waypoint gave the
/// species in the version (a species new to it: the mean of the others').
fn fill_balance(
    rig: &Rig,
    held: &Holdings,
    species: &[String],
    trials: &[PlannedTrial],
) -> FillBalance {
    let coverage = coverage(rig);
    let known: Vec<f64> = species
        .iter()
        .filter_map(|s| held.windows_per_waypoint(s))
        .collect();
    let mean = if known.is_empty() {
        1.0
    } else {
        known.iter().sum::<f64>() / known.len() as f64
    };
    let cells = coverage.cell_count();
    let mut all_before = vec![0.0; cells];
    let mut all_after = vec![0.0; cells];
    let per_species = species
        .iter()
        .map(|s| {
            let before = held.windows(s, &coverage);
            let per = held.windows_per_waypoint(s);
            let (_, planned) = waypoints_per_cell(
                &coverage,
                &mut trials.iter().filter(|t| t.slot.species == *s),
            );
            let after: Vec<f64> = before
                .iter()
                .zip(&planned)
                .map(|(b, n)| b + *n as f64 * per.unwrap_or(mean))
                .collect();
            for (all, x) in all_before.iter_mut().zip(&before) {
                *all += x;
            }
            for (all, x) in all_after.iter_mut().zip(&after) {
                *all += x;
            }
            Filled {
                species: s.clone(),
                windows_per_waypoint: per,
                before: WindowCells::new(&coverage, &before),
                after: WindowCells::new(&coverage, &after),
            }
        })
        .collect();
    let slots: Vec<TrialSlot> = trials.iter().map(|t| t.slot.clone()).collect();
    FillBalance {
        version: held.version.clone(),
        species: per_species,
        campaign: Filled {
            species: "all".into(),
            windows_per_waypoint: None,
            before: WindowCells::new(&coverage, &all_before),
            after: WindowCells::new(&coverage, &all_after),
        },
        test_note: held.test_note(&slots),
    }
}

fn cell_counts(
    coverage: &Coverage,
    name: &str,
    waypoints: usize,
    per_cell: &[usize],
) -> CellCounts {
    CellCounts {
        species: name.to_string(),
        waypoints,
        testbed_bins: testbed_bins(coverage, per_cell),
        bin_target: waypoints as f64 / DirectionBin::ALL.len() as f64,
        slice_target: waypoints as f64 / coverage.distance_slices() as f64,
        arrays: ArrayCells::all(coverage, per_cell),
    }
}

/// Every cell's name, in cell order.
fn cell_names(coverage: &Coverage) -> Vec<String> {
    let mut names = vec![String::new(); coverage.cell_count()];
    for (ai, a) in coverage.arrays().iter().enumerate() {
        for b in DirectionBin::ALL {
            names[coverage.bin_cell(ai, b)] = format!("array {} {}", a.id, b.name());
        }
        for s in 0..coverage.distance_slices() {
            names[coverage.slice_cell(ai, s)] = format!("array {} slice {}", a.id, s + 1);
        }
    }
    for b in DirectionBin::ALL {
        if let Some(n) = names.get_mut(coverage.bed_cell(b)) {
            *n = format!("testbed {}", b.name());
        }
    }
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_family_wants_its_share_of_the_draw_and_its_prior_spread_evenly() {
        // One array (cells 0-3 its bins, 4-8 its slices) and the testbed's bins (9-12); of the
        // pool, half fills the array's bins, 40 % its slices and 80 % the testbed's.
        let cov = Coverage::for_planning(
            vec![ArrayPose::new(3, Vec3::new(0.0, 0.0, 0.0), 0.0)],
            BedBins::new(Vec3::new(0.5, 0.5, 0.0)),
        );
        let share = |f: &[usize]| match f[0] {
            0 => 0.5,
            4 => 0.4,
            _ => 0.8,
        };
        let prior = [2, 0, 0, 0, 0, 0, 0, 0, 0, 5, 0, 1, 0];
        let t = cell_targets(&cov, 8, &prior, share);
        // Bins (8 x 0.5 + 2) / 4, slices 8 x 0.4 / 5, the testbed (8 x 0.8 + 6) / 4.
        assert_eq!(t[..4], [1.5; 4]);
        assert_eq!(t[4..9], [0.64; 5]);
        assert_eq!(t[9..], [3.1; 4]);
    }
}

//! The campaign file: raw serde structs that mirror it (unknown keys are errors), validated into
//! a [`Campaign`] whose problems name their field paths. Syntax and type errors stop at the first
//! one (the TOML parser's message, with line and column); every semantic problem after that is
//! collected, so one run of `scensory plan` lists all of them.
//!
//! This module checks what can be checked without the arm: the waypoints themselves (reach,
//! clearance, routes) are checked when the campaign is expanded ([`super::plan()`]).

use super::date::{Date, TimeOfDay};
use super::plan::{PlannedTrial, TrialSlot, assign};
use crate::{CollectorError, Problem, Result};
use scensory_arm::rig::MotionSettings;
use scensory_arm::{Planner, Rig};
use scensory_sim::SimConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

// ---------------------------------------------------------------------------------------------
// Defaults and limits

/// Default dwell range per waypoint (s), DESIGN section 5.
const DWELL_S: [f64; 2] = [10.0, 20.0];
/// Longest dwell a waypoint may have (s).
const MAX_DWELL_S: f64 = 600.0;
/// Default waypoints per trial.
const WAYPOINTS: usize = 6;
/// Most waypoints per trial; more would take the stratified pool past its 3000 candidates.
const MAX_WAYPOINTS: usize = 120;
/// Most days in a campaign (guards against typos that would plan for hours).
const MAX_DAYS: u32 = 366;
/// Most trials in a day.
const MAX_TRIALS_PER_DAY: u32 = 96;
/// Default grid spacing (m) and heights (m).
const GRID_SPACING_M: f64 = 0.1;
const GRID_HEIGHTS_M: [f64; 1] = [0.2];
/// Default start time of every day.
const START_TIME: &str = "09:00";
/// Default operator prompts.
const LOAD_PROMPT: &str =
    "Mount {sample} ({species_name}) uncovered on the dish holder and close the box.";
const UNLOAD_PROMPT: &str = "Remove {sample} and close the box.";

/// The placeholders an operator prompt may use.
pub const PLACEHOLDERS: [&str; 6] = ["trial", "species", "species_name", "sample", "day", "slot"];

// ---------------------------------------------------------------------------------------------
// Raw file

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    campaign: RawCampaign,
    species: Vec<RawSpecies>,
    schedule: RawSchedule,
    #[serde(default)]
    trials: Vec<RawOverride>,
    #[serde(default)]
    trial: RawTrial,
    #[serde(default)]
    purge: RawPurge,
    #[serde(default)]
    baseline: RawBaseline,
    #[serde(default)]
    operator: RawOperator,
    sim: Option<SimConfig>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCampaign {
    name: String,
    rig: String,
    #[serde(default)]
    seed: u64,
    start_date: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpecies {
    id: String,
    name: Option<String>,
    #[serde(default)]
    samples: Vec<RawSample>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSample {
    id: String,
    cultured: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSchedule {
    days: u32,
    trials_per_day: u32,
    start_times: Option<Vec<String>>,
    #[serde(default)]
    order: Order,
    species: Option<Vec<String>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOverride {
    day: u32,
    slot: u32,
    species: String,
    sample: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
enum GeneratorKind {
    #[default]
    Stratified,
    Grid,
    List,
}

impl GeneratorKind {
    fn name(self) -> &'static str {
        match self {
            GeneratorKind::Stratified => "stratified",
            GeneratorKind::Grid => "grid",
            GeneratorKind::List => "list",
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTrial {
    generator: Option<GeneratorKind>,
    waypoints: Option<usize>,
    dwell_s: Option<[f64; 2]>,
    seed: Option<u64>,
    spacing_m: Option<f64>,
    heights_m: Option<Vec<f64>>,
    points: Option<Vec<RawPoint>>,
    velocity_fraction: Option<f64>,
    accel_rad_s2: Option<f64>,
    min_move_s: Option<f64>,
    max_link_loss_s: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPoint {
    p_in_bed_m: [f64; 3],
    dwell_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "snake_case")]
enum FanSafeState {
    On,
    Off,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPurge {
    min_s: Option<f64>,
    max_s: Option<f64>,
    extend_s: Option<f64>,
    fan_after_abort: Option<FanSafeState>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBaseline {
    window_s: Option<f64>,
    hold_s: Option<f64>,
    timeout_s: Option<f64>,
    on_timeout: Option<OnTimeout>,
    mox: Option<RawBounds>,
    hcho: Option<RawBounds>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBounds {
    slope_per_min: Option<f64>,
    std: Option<f64>,
    offset: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOperator {
    load: Option<String>,
    unload: Option<String>,
    load_s: Option<f64>,
    unload_s: Option<f64>,
}

// ---------------------------------------------------------------------------------------------
// Typed campaign

/// How species are ordered within and across days ([`super::schedule`]).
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

/// What the run engine does when the baseline gate does not pass within `timeout_s`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnTimeout {
    /// Purge again for `purge.extend_s`, then retry the gate (up to `purge.max_s` in all).
    #[default]
    ExtendPurge,
    /// Skip the trial (recorded as skipped) and go on with the next.
    Skip,
    /// Stop the campaign.
    Abort,
}

impl OnTimeout {
    /// The word in campaign files and in the recorded `fault` event's `action`.
    pub fn as_str(self) -> &'static str {
        match self {
            OnTimeout::ExtendPurge => "extend_purge",
            OnTimeout::Skip => "skip",
            OnTimeout::Abort => "abort",
        }
    }
}

impl std::fmt::Display for OnTimeout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One physical sample (a culture plate).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampleSpec {
    /// Sample id, unique in the campaign.
    pub id: String,
    /// The day it was cultured, if known (culture ages count from it).
    pub cultured: Option<Date>,
}

/// One species and its samples.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpeciesSpec {
    /// Species id (the label), unique in the campaign.
    pub id: String,
    /// Display name.
    pub name: String,
    /// Its plates, used round-robin.
    pub samples: Vec<SampleSpec>,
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

/// One explicit waypoint of the `list` generator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ListPoint {
    /// Dish centre in `bed` (m).
    pub p_in_bed_m: [f64; 3],
    /// Dwell here (s); `None` draws one from `trial.dwell_s`.
    pub dwell_s: Option<f64>,
}

/// Where each trial's waypoints come from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "generator", rename_all = "snake_case")]
pub enum Generator {
    /// Seeded per trial, balancing every array's bins and distance band.
    Stratified {
        /// Waypoints per trial.
        waypoints: usize,
    },
    /// A seeded subset per trial of the reachable points of a lattice.
    Grid {
        /// Waypoints per trial.
        waypoints: usize,
        /// Lattice spacing in x and y (m).
        spacing_m: f64,
        /// Lattice heights (m).
        heights_m: Vec<f64>,
    },
    /// The same explicit points every trial.
    List {
        /// The points.
        points: Vec<ListPoint>,
    },
}

impl Generator {
    /// The generator's name in the file.
    pub fn name(&self) -> &'static str {
        match self {
            Generator::Stratified { .. } => "stratified",
            Generator::Grid { .. } => "grid",
            Generator::List { .. } => "list",
        }
    }

    /// Waypoints per trial.
    pub fn waypoints(&self) -> usize {
        match self {
            Generator::Stratified { waypoints } | Generator::Grid { waypoints, .. } => *waypoints,
            Generator::List { points } => points.len(),
        }
    }
}

/// What every trial presents.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialTemplate {
    /// Waypoint generator.
    pub generator: Generator,
    /// Dwell range per waypoint (s), `[lo, hi]`; each dwell is a seeded uniform draw.
    pub dwell_s: [f64; 2],
    /// Seed of the waypoint and dwell draws (each trial's seed derives from it and its index).
    pub seed: u64,
    /// Move timing in effect (the rig's `[arm]` values with the trial's overrides).
    pub motion: MotionSettings,
    /// The gap policy: an array link down longer than this (s) stops the trial as a device
    /// fault (rerun on resume). `None`: the gap is recorded and the trial goes on.
    pub max_link_loss_s: Option<f64>,
}

/// Purge rules.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PurgeRules {
    /// Shortest purge before a trial (s).
    pub min_s: f64,
    /// Most purge time one trial may take, extensions included (s).
    pub max_s: f64,
    /// One extension when the baseline gate times out (s).
    pub extend_s: f64,
    /// The fan's safe state when a run stops or aborts: `true` = on.
    pub fan_after_abort: bool,
}

/// Baseline-gate bounds for one kind of gas channel, over the sliding window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bounds {
    /// Largest absolute slope (sensor units per minute).
    pub slope_per_min: f64,
    /// Largest standard deviation (sensor units).
    pub std: f64,
    /// Largest absolute offset from the day's clean-air reference (sensor units).
    pub offset: f64,
}

/// The baseline gate (DESIGN section 5, phase 2).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GateRules {
    /// Sliding window (s).
    pub window_s: f64,
    /// How long every array must pass continuously (s).
    pub hold_s: f64,
    /// How long to wait for the gate (s).
    pub timeout_s: f64,
    /// What to do when it times out.
    pub on_timeout: OnTimeout,
    /// Bounds for the MOx channels (volts at the divider).
    pub mox: Bounds,
    /// Bounds for the HCHO channel (ppb).
    pub hcho: Bounds,
}

/// What the operator is asked to do, and how long it usually takes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OperatorSpec {
    /// Prompt before `present`; may use the [`PLACEHOLDERS`] in braces.
    pub load_prompt: String,
    /// Prompt after `present`.
    pub unload_prompt: String,
    /// Usual time to load (s), for estimates.
    pub load_s: f64,
    /// Usual time to unload (s), for estimates.
    pub unload_s: f64,
}

impl OperatorSpec {
    /// The load prompt for trial `t`.
    pub fn load_text(&self, t: &PlannedTrial) -> String {
        fill(&self.load_prompt, |name| placeholder(t, name))
    }

    /// The unload prompt for trial `t`.
    pub fn unload_text(&self, t: &PlannedTrial) -> String {
        fill(&self.unload_prompt, |name| placeholder(t, name))
    }
}

fn placeholder(t: &PlannedTrial, name: &str) -> Option<String> {
    Some(match name {
        "trial" => t.id.clone(),
        "species" => t.species.clone(),
        "species_name" => t.species_name.clone(),
        "sample" => t.sample.clone(),
        "day" => t.day.to_string(),
        "slot" => t.slot.to_string(),
        _ => return None,
    })
}

/// Replaces every `{name}` that `value` knows; anything else (unknown names, lone braces) is
/// kept as written.
fn fill(template: &str, mut value: impl FnMut(&str) -> Option<String>) -> String {
    let mut out = String::with_capacity(template.len() + 32);
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        let (head, tail) = rest.split_at(open);
        out.push_str(head);
        let name_end = tail.find('}');
        match name_end.and_then(|end| tail.get(1..end).map(|n| (end, n))) {
            Some((end, name)) if !name.contains('{') => {
                match value(name) {
                    Some(v) => out.push_str(&v),
                    None => out.push_str(tail.get(..=end).unwrap_or_default()),
                }
                rest = tail.get(end + 1..).unwrap_or_default();
            }
            _ => {
                out.push('{');
                rest = tail.get(1..).unwrap_or_default();
            }
        }
    }
    out.push_str(rest);
    out
}

/// The `{name}`s in `template` that are not [`PLACEHOLDERS`].
fn unknown_placeholders(template: &str) -> Vec<String> {
    let mut unknown = Vec::new();
    fill(template, |name| {
        if !PLACEHOLDERS.contains(&name) {
            unknown.push(name.to_string());
        }
        Some(String::new())
    });
    unknown
}

/// A validated campaign: everything `plan` and the run engine need.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Campaign {
    /// The campaign file.
    pub file: PathBuf,
    /// Campaign name.
    pub name: String,
    /// Campaign seed (species order for `order = "random"`, and the run's random streams).
    pub seed: u64,
    /// The rig file, resolved against the campaign file's folder.
    pub rig_file: PathBuf,
    /// The rig, with the trial's move-timing overrides applied.
    pub rig: Rig,
    /// The campaign file's text, attached to recordings.
    pub campaign_toml: String,
    /// The rig file's text, attached to recordings.
    pub rig_toml: String,
    /// Day 1 (UTC).
    pub start_date: Date,
    /// Species and their samples.
    pub species: Vec<SpeciesSpec>,
    /// Days, slots and order.
    pub schedule: Schedule,
    /// Pinned slots.
    pub overrides: Vec<TrialOverride>,
    /// What each trial presents.
    pub trial: TrialTemplate,
    /// Purge rules.
    pub purge: PurgeRules,
    /// Baseline gate.
    pub baseline: GateRules,
    /// Operator prompts and times.
    pub operator: OperatorSpec,
    /// The simulated testbed's config (defaults when the file has no `[sim]`).
    pub sim: SimConfig,
}

impl Campaign {
    /// Loads and validates a campaign file and the rig it names.
    ///
    /// Syntax and type errors are a [`CollectorError::Parse`] naming the file; every semantic
    /// problem found is listed in one [`CollectorError::Campaign`].
    pub fn load(path: &Path) -> Result<Campaign> {
        let text = std::fs::read_to_string(path).map_err(|error| CollectorError::Io {
            file: path.to_path_buf(),
            error,
        })?;
        Self::from_toml(&text, path)
    }

    /// Validates campaign TOML `text` as if read from `file` (the rig path is resolved against
    /// its folder, and errors name it).
    pub fn from_toml(text: &str, file: &Path) -> Result<Campaign> {
        let raw: RawFile = toml::from_str(text).map_err(|e| CollectorError::Parse {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut c = Checks::default();

        // [campaign]
        check_id(&mut c, "campaign.name", &raw.campaign.name);
        let start_date = Date::parse(&raw.campaign.start_date);
        if start_date.is_none() {
            c.add(
                "campaign.start_date",
                format!(
                    "`{}` is not a date: use YYYY-MM-DD, 1970 or later",
                    raw.campaign.start_date
                ),
            );
        }
        let rig_file = file
            .parent()
            .unwrap_or_else(|| Path::new(""))
            .join(&raw.campaign.rig);
        let rig = load_rig(&mut c, &raw.campaign.rig, &rig_file);

        // [[species]], [schedule], [[trials]]: the slot assignment needs all three intact.
        let before = c.problems.len();
        let species = check_species(&mut c, &raw.species);
        let schedule = check_schedule(&mut c, &raw.schedule, &species);
        let overrides = check_overrides(&mut c, &raw.trials, &raw.schedule, &species);
        let schedule_ok = c.problems.len() == before;

        let trial_seed = raw.trial.seed.unwrap_or(raw.campaign.seed);
        let before = c.problems.len();
        let (generator, dwell_s) = check_trial(&mut c, &raw.trial, rig.as_ref().map(|r| &r.0));
        let motion = check_motion(&mut c, &raw.trial, rig.as_ref().map(|r| &r.0));
        let max_link_loss_s = raw
            .trial
            .max_link_loss_s
            .map(|v| c.positive("trial.max_link_loss_s", v));
        if let (Generator::List { points }, Some((rig, _)), true) =
            (&generator, &rig, c.problems.len() == before)
        {
            check_list_reach(&mut c, rig, motion, points);
        }
        let purge = check_purge(&mut c, &raw.purge);
        let baseline = check_baseline(&mut c, &raw.baseline);
        let operator = check_operator(&mut c, &raw.operator);
        let sim = match raw.sim {
            Some(sim) => {
                match sim.validate() {
                    Ok(()) => {}
                    Err(scensory_sim::SimError::InvalidValue { field, reason }) => {
                        c.add(field, reason)
                    }
                    Err(e) => c.add("sim", e.to_string()),
                }
                sim
            }
            None => SimConfig::default(),
        };

        if let (true, Some(start)) = (schedule_ok, start_date)
            && let Err(problems) = assign(
                &species,
                &schedule,
                &overrides,
                start,
                raw.campaign.seed,
                trial_seed,
            )
        {
            c.problems.extend(problems);
        }

        let (Some(start_date), Some((mut rig, rig_toml)), true) =
            (start_date, rig, c.problems.is_empty())
        else {
            return Err(CollectorError::Campaign {
                file: file.to_path_buf(),
                problems: c.problems,
            });
        };
        rig.motion = motion;
        Ok(Campaign {
            file: file.to_path_buf(),
            name: raw.campaign.name,
            seed: raw.campaign.seed,
            rig_file,
            rig,
            campaign_toml: text.to_string(),
            rig_toml,
            start_date,
            species,
            schedule,
            overrides,
            trial: TrialTemplate {
                generator,
                dwell_s,
                seed: trial_seed,
                motion,
                max_link_loss_s,
            },
            purge,
            baseline,
            operator,
            sim,
        })
    }

    /// Who is presented in each slot, in campaign order (no waypoints; see [`super::plan()`]).
    pub fn slots(&self) -> Result<Vec<TrialSlot>> {
        assign(
            &self.species,
            &self.schedule,
            &self.overrides,
            self.start_date,
            self.seed,
            self.trial.seed,
        )
        .map_err(|problems| CollectorError::Campaign {
            file: self.file.clone(),
            problems,
        })
    }

    /// The species with id `id`.
    pub fn species_by_id(&self, id: &str) -> Option<&SpeciesSpec> {
        self.species.iter().find(|s| s.id == id)
    }
}

// ---------------------------------------------------------------------------------------------
// Checks

/// Problems found so far.
#[derive(Debug, Default)]
struct Checks {
    problems: Vec<Problem>,
}

impl Checks {
    fn add(&mut self, field: impl Into<String>, message: impl Into<String>) {
        self.problems.push(Problem::new(field, message));
    }

    /// `v`, after checking it is finite and above zero.
    fn positive(&mut self, field: &str, v: f64) -> f64 {
        if !(v.is_finite() && v > 0.0) {
            self.add(field, format!("must be a positive number, got {v}"));
        }
        v
    }

    /// `v`, after checking it is finite and not negative.
    fn non_negative(&mut self, field: &str, v: f64) -> f64 {
        if !(v.is_finite() && v >= 0.0) {
            self.add(field, format!("must be zero or more, got {v}"));
        }
        v
    }
}

/// Ids name folders, files and recordings, so they keep to a portable alphabet.
fn check_id(c: &mut Checks, field: &str, id: &str) {
    if id.is_empty() {
        c.add(field, "must not be empty");
    } else if id.starts_with('.')
        || !id
            .chars()
            .all(|ch| ch.is_ascii_alphanumeric() || matches!(ch, '-' | '_' | '.'))
    {
        c.add(
            field,
            format!(
                "`{id}` may hold only ASCII letters, digits, `-`, `_` and `.` (not first): \
                 it names files and recordings"
            ),
        );
    }
}

fn known_list(species: &[SpeciesSpec]) -> String {
    species
        .iter()
        .map(|s| s.id.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

fn load_rig(c: &mut Checks, written: &str, path: &Path) -> Option<(Rig, String)> {
    if !path.is_file() {
        c.add(
            "campaign.rig",
            format!(
                "rig file {written} does not exist (looked for {})",
                path.display()
            ),
        );
        return None;
    }
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) => {
            c.add("campaign.rig", format!("{}: {e}", path.display()));
            return None;
        }
    };
    match Rig::from_toml(&text) {
        Ok(rig) => Some((rig, text)),
        Err(e) => {
            c.add("campaign.rig", format!("{}: {e}", path.display()));
            None
        }
    }
}

fn check_species(c: &mut Checks, raw: &[RawSpecies]) -> Vec<SpeciesSpec> {
    if raw.is_empty() {
        c.add("species", "at least one [[species]] is needed");
    }
    // (species index, sample index, id) of every sample so far: ids are unique campaign-wide,
    // since a recording names its plate without its species.
    let mut seen_samples: Vec<(usize, usize, &str)> = Vec::new();
    let mut out = Vec::with_capacity(raw.len());
    for (i, rs) in raw.iter().enumerate() {
        let f = format!("species[{i}]");
        check_id(c, &format!("{f}.id"), &rs.id);
        if let Some(j) = raw
            .get(..i)
            .and_then(|r| r.iter().position(|o| o.id == rs.id))
        {
            c.add(
                format!("{f}.id"),
                format!("duplicate species id `{}` (also species[{j}])", rs.id),
            );
        }
        let name = match &rs.name {
            Some(n) if n.trim().is_empty() => {
                c.add(format!("{f}.name"), "must not be blank");
                n.clone()
            }
            Some(n) => n.clone(),
            None => rs.id.clone(),
        };
        if rs.samples.is_empty() {
            c.add(
                format!("{f}.samples"),
                "at least one sample (a plate) is needed",
            );
        }
        let mut samples = Vec::with_capacity(rs.samples.len());
        for (k, s) in rs.samples.iter().enumerate() {
            let sf = format!("{f}.samples[{k}]");
            check_id(c, &format!("{sf}.id"), &s.id);
            if let Some((j, l, _)) = seen_samples.iter().find(|(_, _, id)| *id == s.id) {
                c.add(
                    format!("{sf}.id"),
                    format!(
                        "duplicate sample id `{}` (also species[{j}].samples[{l}])",
                        s.id
                    ),
                );
            }
            seen_samples.push((i, k, s.id.as_str()));
            let cultured = s.cultured.as_ref().and_then(|text| {
                let d = Date::parse(text);
                if d.is_none() {
                    c.add(
                        format!("{sf}.cultured"),
                        format!("`{text}` is not a date: use YYYY-MM-DD, 1970 or later"),
                    );
                }
                d
            });
            samples.push(SampleSpec {
                id: s.id.clone(),
                cultured,
            });
        }
        out.push(SpeciesSpec {
            id: rs.id.clone(),
            name,
            samples,
        });
    }
    out
}

fn check_schedule(c: &mut Checks, raw: &RawSchedule, species: &[SpeciesSpec]) -> Schedule {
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

fn check_overrides(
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

fn check_trial(c: &mut Checks, raw: &RawTrial, rig: Option<&Rig>) -> (Generator, [f64; 2]) {
    let dwell = raw.dwell_s.unwrap_or(DWELL_S);
    let [lo, hi] = dwell;
    let dwell_ok = lo.is_finite() && hi.is_finite() && 1.0 <= lo && lo <= hi && hi <= MAX_DWELL_S;
    if !dwell_ok {
        c.add(
            "trial.dwell_s",
            format!("must be 1 <= lo <= hi <= {MAX_DWELL_S} s, got [{lo}, {hi}]"),
        );
    }
    let kind = raw.generator.unwrap_or_default();
    let only = |c: &mut Checks, field: &str, given: bool, owner: &str| {
        if given {
            c.add(
                format!("trial.{field}"),
                format!(
                    "is only used by the {owner} generator, not by `{}`",
                    kind.name()
                ),
            );
        }
    };
    let count = |c: &mut Checks| {
        let n = raw.waypoints.unwrap_or(WAYPOINTS);
        if !(1..=MAX_WAYPOINTS).contains(&n) {
            c.add(
                "trial.waypoints",
                format!("must be 1 to {MAX_WAYPOINTS}, got {n}"),
            );
        }
        n
    };
    let generator = match kind {
        GeneratorKind::Stratified => {
            only(c, "spacing_m", raw.spacing_m.is_some(), "grid");
            only(c, "heights_m", raw.heights_m.is_some(), "grid");
            only(c, "points", raw.points.is_some(), "list");
            Generator::Stratified {
                waypoints: count(c),
            }
        }
        GeneratorKind::Grid => {
            only(c, "points", raw.points.is_some(), "list");
            let waypoints = count(c);
            let spacing_m = raw.spacing_m.unwrap_or(GRID_SPACING_M);
            if !(spacing_m.is_finite() && spacing_m >= 0.01) {
                c.add(
                    "trial.spacing_m",
                    format!("must be at least 0.01 m, got {spacing_m}"),
                );
            }
            let heights_m = raw
                .heights_m
                .clone()
                .unwrap_or_else(|| GRID_HEIGHTS_M.to_vec());
            if heights_m.is_empty() {
                c.add("trial.heights_m", "must list at least one height");
            }
            let top = rig.map_or(f64::INFINITY, |r| r.testbed_m[2]);
            for (i, z) in heights_m.iter().enumerate() {
                if !(z.is_finite() && *z > 0.0 && *z < top) {
                    c.add(
                        format!("trial.heights_m[{i}]"),
                        format!("must be above the floor and below the ceiling ({top} m), got {z}"),
                    );
                }
            }
            Generator::Grid {
                waypoints,
                spacing_m,
                heights_m,
            }
        }
        GeneratorKind::List => {
            if raw.waypoints.is_some() {
                c.add(
                    "trial.waypoints",
                    "the list generator visits every point of trial.points: leave waypoints out",
                );
            }
            only(c, "spacing_m", raw.spacing_m.is_some(), "grid");
            only(c, "heights_m", raw.heights_m.is_some(), "grid");
            let raw_points = raw.points.as_deref().unwrap_or_default();
            if raw_points.is_empty() {
                c.add(
                    "trial.points",
                    "the list generator needs at least one point",
                );
            }
            let mut points = Vec::with_capacity(raw_points.len());
            for (i, p) in raw_points.iter().enumerate() {
                let f = format!("trial.points[{i}]");
                // `bed` starts at a floor corner, so a point with a coordinate below zero is
                // outside every testbed; with the rig at hand its size bounds the rest.
                let size = rig.map_or([f64::INFINITY; 3], |r| r.testbed_m);
                let inside = p
                    .p_in_bed_m
                    .iter()
                    .zip(size)
                    .all(|(v, s)| v.is_finite() && *v >= 0.0 && *v <= s);
                if !inside {
                    let bound = rig.map_or("every coordinate at least 0".to_string(), |r| {
                        format!("within [0, 0, 0]..{:?} m", r.testbed_m)
                    });
                    c.add(
                        format!("{f}.p_in_bed_m"),
                        format!("{:?} is outside the testbed ({bound})", p.p_in_bed_m),
                    );
                }
                if let (Some(d), true) = (p.dwell_s, dwell_ok)
                    && !(d.is_finite() && lo <= d && d <= hi)
                {
                    c.add(
                        format!("{f}.dwell_s"),
                        format!("{d} s is outside trial.dwell_s [{lo}, {hi}]"),
                    );
                }
                points.push(ListPoint {
                    p_in_bed_m: p.p_in_bed_m,
                    dwell_s: p.dwell_s,
                });
            }
            if raw_points.len() > MAX_WAYPOINTS {
                c.add(
                    "trial.points",
                    format!("at most {MAX_WAYPOINTS} points, got {}", raw_points.len()),
                );
            }
            Generator::List { points }
        }
    };
    (generator, dwell)
}

/// The list generator's points are the same every trial, so they are checked here, with
/// everything else, rather than only when the campaign is planned.
fn check_list_reach(c: &mut Checks, rig: &Rig, motion: MotionSettings, points: &[ListPoint]) {
    let mut rig = rig.clone();
    rig.motion = motion;
    let mut planner = match Planner::new(&rig) {
        Ok(p) => p,
        Err(e) => {
            c.add(
                "campaign.rig",
                format!("the arm planner cannot use this rig: {e}"),
            );
            return;
        }
    };
    let p: Vec<[f64; 3]> = points.iter().map(|p| p.p_in_bed_m).collect();
    if let Err(bad) = planner.list(&p) {
        for (i, why) in bad {
            c.add(format!("trial.points[{i}]"), format!("unreachable: {why}"));
        }
    }
}

fn check_motion(c: &mut Checks, raw: &RawTrial, rig: Option<&Rig>) -> MotionSettings {
    // The rig's values stand when the trial does not override them (placeholders while the rig
    // is missing: the campaign is refused then anyway).
    let base = rig.map_or(
        MotionSettings {
            velocity_fraction: 0.5,
            accel_rad_s2: 5.0,
            min_move_s: 1.0,
        },
        |r| r.motion,
    );
    let velocity_fraction = raw.velocity_fraction.unwrap_or(base.velocity_fraction);
    if !(velocity_fraction.is_finite() && velocity_fraction > 0.0 && velocity_fraction <= 1.0) {
        c.add(
            "trial.velocity_fraction",
            format!("must be in (0, 1], got {velocity_fraction}"),
        );
    }
    let accel_rad_s2 = match raw.accel_rad_s2 {
        Some(v) => c.positive("trial.accel_rad_s2", v),
        None => base.accel_rad_s2,
    };
    let min_move_s = match raw.min_move_s {
        Some(v) => c.non_negative("trial.min_move_s", v),
        None => base.min_move_s,
    };
    MotionSettings {
        velocity_fraction,
        accel_rad_s2,
        min_move_s,
    }
}

fn check_purge(c: &mut Checks, raw: &RawPurge) -> PurgeRules {
    let min_s = c.positive("purge.min_s", raw.min_s.unwrap_or(300.0));
    let max_s = raw.max_s.unwrap_or(1800.0);
    if !(max_s.is_finite() && max_s >= min_s) {
        c.add(
            "purge.max_s",
            format!("must be at least purge.min_s ({min_s} s), got {max_s}"),
        );
    }
    let extend_s = c.positive("purge.extend_s", raw.extend_s.unwrap_or(120.0));
    PurgeRules {
        min_s,
        max_s,
        extend_s,
        fan_after_abort: !matches!(raw.fan_after_abort, Some(FanSafeState::Off)),
    }
}

fn check_bounds(c: &mut Checks, field: &str, raw: Option<&RawBounds>, default: Bounds) -> Bounds {
    let get = |v: Option<f64>, d: f64| v.unwrap_or(d);
    let b = Bounds {
        slope_per_min: get(raw.and_then(|r| r.slope_per_min), default.slope_per_min),
        std: get(raw.and_then(|r| r.std), default.std),
        offset: get(raw.and_then(|r| r.offset), default.offset),
    };
    c.positive(&format!("{field}.slope_per_min"), b.slope_per_min);
    c.positive(&format!("{field}.std"), b.std);
    c.positive(&format!("{field}.offset"), b.offset);
    b
}

fn check_baseline(c: &mut Checks, raw: &RawBaseline) -> GateRules {
    let window_s = c.positive("baseline.window_s", raw.window_s.unwrap_or(30.0));
    let hold_s = c.non_negative("baseline.hold_s", raw.hold_s.unwrap_or(20.0));
    let timeout_s = c.positive("baseline.timeout_s", raw.timeout_s.unwrap_or(600.0));
    // The gate needs a full window and then the hold before it can pass.
    if timeout_s.is_finite() && timeout_s < window_s + hold_s {
        c.add(
            "baseline.timeout_s",
            format!(
                "must be at least window_s + hold_s ({} s): the gate cannot pass sooner",
                window_s + hold_s
            ),
        );
    }
    GateRules {
        window_s,
        hold_s,
        timeout_s,
        on_timeout: raw.on_timeout.unwrap_or_default(),
        mox: check_bounds(
            c,
            "baseline.mox",
            raw.mox.as_ref(),
            // A few times the clean-air noise of the boards' MOx output (std about 0.012 V,
            // 30 s slopes within about 0.08 V/min), so only a recovering sensor fails; the
            // offset allows the 0.1-0.2 V a baseline wanders with the box climate in a day.
            Bounds {
                slope_per_min: 0.2,
                std: 0.03,
                offset: 0.25,
            },
        ),
        hcho: check_bounds(
            c,
            "baseline.hcho",
            raw.hcho.as_ref(),
            // The HCHO cell's noise is about 4 ppb.
            Bounds {
                slope_per_min: 10.0,
                std: 8.0,
                offset: 10.0,
            },
        ),
    }
}

fn check_operator(c: &mut Checks, raw: &RawOperator) -> OperatorSpec {
    let mut prompt = |field: &str, given: &Option<String>, default: &str| {
        let text = given.clone().unwrap_or_else(|| default.to_string());
        if text.trim().is_empty() {
            c.add(field, "must not be blank");
        }
        for name in unknown_placeholders(&text) {
            c.add(
                field,
                format!(
                    "unknown placeholder `{{{name}}}` (known: {})",
                    PLACEHOLDERS.map(|p| format!("{{{p}}}")).join(", ")
                ),
            );
        }
        text
    };
    let load_prompt = prompt("operator.load", &raw.load, LOAD_PROMPT);
    let unload_prompt = prompt("operator.unload", &raw.unload, UNLOAD_PROMPT);
    OperatorSpec {
        load_prompt,
        unload_prompt,
        load_s: c.non_negative("operator.load_s", raw.load_s.unwrap_or(60.0)),
        unload_s: c.non_negative("operator.unload_s", raw.unload_s.unwrap_or(30.0)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_replaces_known_names_and_keeps_the_rest() {
        let v = |n: &str| match n {
            "sample" => Some("p513-a".to_string()),
            "day" => Some("2".to_string()),
            _ => None,
        };
        assert_eq!(
            fill("Mount {sample} on day {day}.", v),
            "Mount p513-a on day 2."
        );
        assert_eq!(fill("{nope} {sample}", v), "{nope} p513-a");
        assert_eq!(fill("a { b {sample} }", v), "a { b p513-a }");
        assert_eq!(fill("open {", v), "open {");
        assert_eq!(fill("", v), "");
    }

    #[test]
    fn unknown_placeholders_are_found() {
        assert!(unknown_placeholders(LOAD_PROMPT).is_empty());
        assert!(unknown_placeholders(UNLOAD_PROMPT).is_empty());
        assert_eq!(
            unknown_placeholders("{plate} {sample} {x}"),
            vec!["plate", "x"]
        );
    }

    #[test]
    fn ids_keep_to_a_portable_alphabet() {
        let mut c = Checks::default();
        for good in ["p513", "plate-513.a", "B_adusta"] {
            check_id(&mut c, "id", good);
        }
        assert!(c.problems.is_empty(), "{:?}", c.problems);
        for bad in ["", "a b", ".hidden", "a/b", "é"] {
            check_id(&mut c, bad, bad);
        }
        assert_eq!(c.problems.len(), 5);
    }
}

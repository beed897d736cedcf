//! The campaign file: [`Campaign::load`] parses it into raw serde structs that mirror it
//! (unknown keys are errors) and validates them, section by section, into a [`Campaign`] whose
//! problems name their field paths. Syntax and type errors stop at the first one (the TOML
//! parser's message, with line and column); every semantic problem after that is collected, so
//! one run of `scensory plan` lists all of them.
//!
//! This module checks what can be checked without the arm: the waypoints themselves (reach,
//! clearance, routes) are checked when the campaign is expanded ([`super::plan()`]). Each
//! section's raw table, typed form and checks live in its own module ([`super::species`],
//! [`super::schedule`], [`super::trial`], [`super::rules`], [`super::operator`]).

use super::checks::Checks;
use super::date::{Date, Zone};
use super::operator::{OperatorSpec, RawOperator, check_operator};
use super::rules::{GateRules, PurgeRules, RawBaseline, RawPurge, check_baseline, check_purge};
use super::schedule::{
    RawOverride, RawSchedule, Schedule, TrialOverride, check_overrides, check_schedule,
};
use super::slots::{TrialSlot, assign};
use super::species::{RawSpecies, SpeciesSpec, check_species, unsimulated};
use super::trial::{
    Generator, RawTrial, TrialTemplate, check_list_reach, check_motion, check_trial,
};
use crate::{CollectorError, Result};
use scensory_arm::Rig;
use scensory_sim::SimConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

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
    time_zone: Option<String>,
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
    /// Day 1, a date on the lab's calendar.
    pub start_date: Date,
    /// The lab's time zone: the days' dates and start times are its wall clock's.
    pub time_zone: Zone,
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
        if let Err(e) = scensory_labeling::check_campaign_id(&raw.campaign.name) {
            c.add("campaign.name", e.to_string());
        }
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
        let time_zone = match &raw.campaign.time_zone {
            None => Zone::utc(),
            Some(name) => Zone::parse(name).unwrap_or_else(|| {
                c.add(
                    "campaign.time_zone",
                    format!(
                        "`{name}` is not an IANA time zone: use a name such as Europe/Berlin, America/New_York or UTC"
                    ),
                );
                Zone::utc()
            }),
        };
        let rig_file = file
            .parent()
            .unwrap_or_else(|| Path::new(""))
            .join(&raw.campaign.rig);
        let rig = load_rig(&mut c, &raw.campaign.rig, &rig_file);

        // [[species]], [schedule], [[trials]]: the slot assignment needs all three intact.
        let before = c.problems.len();
        let species = check_species(&mut c, &raw.species);
        if raw.sim.is_some() {
            // A campaign with a [sim] table is meant for the twin: say so now, not at collect.
            c.problems.extend(unsimulated(&species));
        }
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
            time_zone,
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

fn load_rig(c: &mut Checks, written: &str, path: &Path) -> Option<(Rig, String)> {
    if !path.exists() {
        c.add(
            "campaign.rig",
            format!(
                "rig file {written} does not exist (looked for {})",
                path.display()
            ),
        );
        return None;
    }
    match Rig::load_with_text(path) {
        Ok(loaded) => Some(loaded),
        Err(e) => {
            c.add("campaign.rig", e.to_string());
            None
        }
    }
}

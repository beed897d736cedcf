//! Where a campaign directory stands (`scensory campaign status`): every planned trial with its
//! journal state, attempts, recording, QC and reason, the trial a resume would start with, and
//! where the rig's time went ([`PhaseTime`], per day and overall).
//! Reads `plan.json` and the journal only, so it works without the campaign file.

use super::calendar::{Day, Outlook};
use super::layout::{Layout, io_err};
use crate::campaign::{Date, Zone};
use crate::journal::{self, Standing};
use crate::{CollectorError, Result};
use scensory_labeling::Timestamp;
use scensory_rig::Qc;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One planned trial's standing.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialStatus {
    /// Trial id.
    pub id: String,
    /// Day (1-based).
    pub day: u64,
    /// Slot in the day (1-based).
    pub slot: u64,
    /// Species id.
    pub species: String,
    /// Sample id.
    pub sample: String,
    /// `planned` if it never started, else its journal state.
    pub state: Standing,
    /// Attempts started.
    pub attempts: u32,
    /// The recording (completed or skipped).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// The recording's BLAKE3 as the journal has it (completed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub blake3: Option<String>,
    /// The recording re-hashed against the journal ([`verify_recordings`]; completed trials).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingCheck>,
    /// QC (completed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub qc: Option<Qc>,
    /// Why it was skipped, stopped or aborted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The dish centre at each planned waypoint, in `bed` (m): what the plan meant to cover.
    /// Not in `--json`, which `plan.json` already has.
    #[serde(skip)]
    pub planned_m: Vec<[f64; 3]>,
}

/// A completed trial's recording, re-hashed against the journal.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "check", rename_all = "snake_case")]
pub enum RecordingCheck {
    /// Its bytes hash as the journal says.
    Intact,
    /// Not there.
    Missing,
    /// Its bytes changed since the trial completed.
    Altered {
        /// What it hashes to now.
        blake3: String,
    },
    /// It could not be read.
    Unreadable {
        /// The OS error.
        error: String,
    },
}

impl RecordingCheck {
    /// Whether the recording is as the trial left it.
    pub fn is_intact(&self) -> bool {
        *self == RecordingCheck::Intact
    }
}

impl std::fmt::Display for RecordingCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RecordingCheck::Intact => f.write_str("intact"),
            RecordingCheck::Missing => f.write_str("MISSING"),
            RecordingCheck::Altered { blake3 } => {
                write!(
                    f,
                    "ALTERED (now BLAKE3 {})",
                    &blake3[..blake3.len().min(16)]
                )
            }
            RecordingCheck::Unreadable { error } => write!(f, "UNREADABLE ({error})"),
        }
    }
}

/// Where a campaign directory stands.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Status {
    /// Campaign name.
    pub campaign: String,
    /// Trials planned.
    pub total: usize,
    /// Completed.
    pub completed: usize,
    /// Skipped by the baseline policy.
    pub skipped: usize,
    /// Not yet done.
    pub remaining: usize,
    /// The trial a resume would start with.
    pub resume_at: Option<String>,
    /// Every trial, in plan order.
    pub trials: Vec<TrialStatus>,
    /// Rig time per phase, per day with completed trials.
    pub time_per_day: Vec<PhaseTime>,
    /// Rig time per phase over the whole campaign so far (`day` 0).
    pub time_overall: PhaseTime,
    /// The lab's time zone, which the days' dates and starts are on.
    pub time_zone: Zone,
    /// Every day of the plan, with what is left of it.
    pub days: Vec<Day>,
    /// Where the campaign stands on the calendar at the caller's clock ([`Status::at`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calendar: Option<Outlook>,
}

impl Status {
    /// This status with its calendar at instant `now`: the day due, the next, the overdue.
    pub fn at(mut self, now: Timestamp) -> Self {
        self.calendar = Some(Outlook::at(&self.days, &self.time_zone, now));
        self
    }
}

/// Where the rig's time went over some completed trials, from their QC: the figure a lab tunes
/// (purge length, gate window, dwell) to get more presenting time per day.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PhaseTime {
    /// The day (1-based), or 0 for all days.
    pub day: u64,
    /// Completed trials timed (a journal older than per-phase times has some that are not).
    pub trials: usize,
    /// Fan on (s).
    pub purge_s: f64,
    /// Waiting for the baseline gate (s).
    pub baseline_s: f64,
    /// The operator mounting the sample (s).
    pub load_s: f64,
    /// The dish through the waypoints (s).
    pub present_s: f64,
    /// Back to park and the sample removed (s).
    pub unload_s: f64,
    /// All five (s).
    pub total_s: f64,
    /// Presenting's share of the total (0 when nothing was timed).
    pub presenting_share: f64,
}

impl PhaseTime {
    fn add(&mut self, q: &Qc) {
        let (Some(load), Some(present), Some(unload)) = (q.load_s, q.present_s, q.unload_s) else {
            return;
        };
        self.trials += 1;
        self.purge_s += q.purge_s.unwrap_or(0.0);
        self.baseline_s += q.baseline_s.unwrap_or(0.0);
        self.load_s += load;
        self.present_s += present;
        self.unload_s += unload;
        self.total_s =
            self.purge_s + self.baseline_s + self.load_s + self.present_s + self.unload_s;
        self.presenting_share = if self.total_s > 0.0 {
            self.present_s / self.total_s
        } else {
            0.0
        };
    }
}

impl PhaseTime {
    /// Its day as tables show it: the number, or `all` for the whole campaign (day 0).
    pub fn day_label(&self) -> String {
        match self.day {
            0 => "all".into(),
            d => d.to_string(),
        }
    }
}

/// The time per phase of the completed trials: per day in day order, and overall.
fn phase_times(trials: &[TrialStatus]) -> (Vec<PhaseTime>, PhaseTime) {
    let mut days: std::collections::BTreeMap<u64, PhaseTime> = Default::default();
    let mut overall = PhaseTime::default();
    for t in trials.iter().filter(|t| t.state == Standing::Completed) {
        if let Some(q) = &t.qc {
            let day = days.entry(t.day).or_insert_with(|| PhaseTime {
                day: t.day,
                ..PhaseTime::default()
            });
            day.add(q);
            overall.add(q);
        }
    }
    (days.into_values().collect(), overall)
}

/// What `status` reads of `plan.json` (the campaign file is not needed).
#[derive(Debug, Deserialize)]
struct PlanFile {
    campaign: String,
    /// Absent in plans of UTC campaigns.
    #[serde(default)]
    time_zone: Option<String>,
    trials: Vec<PlanFileTrial>,
    days: Vec<PlanFileDay>,
}

/// A day of `plan.json`.
#[derive(Debug, Deserialize)]
struct PlanFileDay {
    day: u32,
    date: String,
    start_ns: u64,
    trials: usize,
}

/// A trial of `plan.json`: its slot's ids and where its waypoints are.
#[derive(Debug, Deserialize)]
struct PlanFileTrial {
    id: String,
    day: u64,
    slot: u64,
    species: String,
    sample: String,
    plan: PlanFileRoute,
}

/// A trial's routed plan as `plan.json` has it: only the waypoints' dish centres are read.
#[derive(Debug, Deserialize)]
struct PlanFileRoute {
    waypoints: Vec<PlanFileWaypoint>,
}

#[derive(Debug, Deserialize)]
struct PlanFileWaypoint {
    p_in_bed_m: [f64; 3],
}

/// Reads `dir`'s plan and journal (the campaign file is not needed).
pub fn status(dir: &Path) -> Result<Status> {
    let layout = Layout::new(dir);
    let plan_path = layout.plan();
    let text = std::fs::read(&plan_path).map_err(io_err(&plan_path))?;
    let plan: PlanFile = serde_json::from_slice(&text).map_err(|e| CollectorError::Parse {
        file: plan_path.clone(),
        message: e.to_string(),
    })?;
    let (entries, _) = journal::read(&layout.journal())?;
    let states = journal::trial_states(&entries);
    let trials: Vec<TrialStatus> = plan
        .trials
        .into_iter()
        .map(|t| {
            let s = states.get(&t.id);
            TrialStatus {
                day: t.day,
                slot: t.slot,
                species: t.species,
                sample: t.sample,
                state: s.map_or(Standing::Planned, |s| s.state),
                attempts: s.map_or(0, |s| s.attempts),
                file: s.and_then(|s| s.file.clone()),
                blake3: s.and_then(|s| s.blake3.clone()),
                recording: None,
                qc: s.and_then(|s| s.qc.clone()),
                reason: s.and_then(|s| s.reason.clone()),
                planned_m: t.plan.waypoints.iter().map(|w| w.p_in_bed_m).collect(),
                id: t.id,
            }
        })
        .collect();
    let parse_err = |message: String| CollectorError::Parse {
        file: plan_path.clone(),
        message,
    };
    let time_zone = match &plan.time_zone {
        None => Zone::utc(),
        Some(name) => Zone::parse(name)
            .ok_or_else(|| parse_err(format!("time_zone: `{name}` is not an IANA time zone")))?,
    };
    let days = plan
        .days
        .iter()
        .map(|d| {
            Ok(Day {
                day: d.day,
                date: Date::parse(&d.date).ok_or_else(|| {
                    parse_err(format!("days[{}].date: `{}` is not a date", d.day, d.date))
                })?,
                start: Timestamp::from_ns(d.start_ns),
                trials: d.trials,
                remaining: trials
                    .iter()
                    .filter(|t| t.day == u64::from(d.day) && !t.state.is_done())
                    .count(),
            })
        })
        .collect::<Result<Vec<Day>>>()?;
    let count = |state: Standing| trials.iter().filter(|t| t.state == state).count();
    let (completed, skipped) = (count(Standing::Completed), count(Standing::Skipped));
    let (time_per_day, time_overall) = phase_times(&trials);
    Ok(Status {
        time_per_day,
        time_overall,
        time_zone,
        days,
        calendar: None,
        campaign: plan.campaign,
        total: trials.len(),
        completed,
        skipped,
        remaining: trials.len() - completed - skipped,
        resume_at: trials
            .iter()
            .find(|t| !t.state.is_done())
            .map(|t| t.id.clone()),
        trials,
    })
}

/// Re-hashes the recording of every completed trial of `status` (read from `dir`) against the
/// journal's hash, setting each one's [`TrialStatus::recording`]; returns how many are not
/// intact. Reads only, so it may run beside a collect session.
pub fn verify_recordings(dir: &Path, status: &mut Status) -> usize {
    let mut damaged = 0;
    for t in &mut status.trials {
        let (Some(file), Some(want)) = (&t.file, &t.blake3) else {
            continue;
        };
        let check = check_recording(&dir.join(file), want);
        damaged += usize::from(!check.is_intact());
        t.recording = Some(check);
    }
    damaged
}

fn check_recording(path: &Path, want: &str) -> RecordingCheck {
    let mut file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return RecordingCheck::Missing,
        Err(e) => {
            return RecordingCheck::Unreadable {
                error: e.to_string(),
            };
        }
    };
    let mut hasher = blake3::Hasher::new();
    if let Err(e) = std::io::copy(&mut file, &mut hasher) {
        return RecordingCheck::Unreadable {
            error: e.to_string(),
        };
    }
    let found = hasher.finalize().to_hex().to_string();
    if found == want {
        RecordingCheck::Intact
    } else {
        RecordingCheck::Altered { blake3: found }
    }
}

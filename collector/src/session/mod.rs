//! A collect session: runs a planned campaign's remaining trials into a campaign directory,
//! journaling every trial state change, and resumes exactly after a crash or a stop.
//!
//! [`collect`] does it in named steps: open or create the journal (a resume must plan the same
//! trials), choose the trials left to run, start the clock, set aside what a dead process left
//! open, then run each trial into its recording and journal how it ended. The campaign
//! folder's files are [`layout`]'s; what a recording says about its trial and rig,
//! `record`'s; where a folder stands, [`status()`]'s; which day the real rig runs today, and
//! what a day run off its date does to the culture ages, [`calendar`]'s.
//!
//! Only finished, journaled recordings are in `recordings/`; anything else is moved aside, so a
//! dataset build never mixes in a partial trial. Beside them, a rosbag2 `metadata.yaml` lists
//! them (rewritten after every completed trial and at the close), so ROS 2's bag tools read
//! the folder as one bag. A resumed simulated campaign rebuilds the twin
//! at the resume point (clean air, the day's drift): the trials before it are not replayed.

pub mod calendar;
pub mod layout;
mod record;
mod status;

pub use crate::journal::Ended;
pub use layout::Layout;
pub use record::rig_info;
pub use status::{PhaseTime, RecordingCheck, Status, TrialStatus, status, verify_recordings};

use crate::campaign::{Campaign, CampaignPlan, PlannedTrial};
use crate::engine::gate::DayReferences;
use crate::engine::{Engine, EngineEvent, PurgeChoice, TrialOutcome};
use crate::journal::{self, Entry, Journal, Record, Standing, TrialState};
use crate::{CollectorError, Result};
use layout::{file_hash, io_err, move_aside};
use scensory_dataset::lock::FolderLock;
use scensory_dataset::recording::{AttachmentFile, Mirror, Recorder, RigInfo, bag};
use scensory_labeling::Timestamp;
use scensory_rig::{ArrayLink, Clock, Devices, PacedClock, SimClock};
use scensory_sim::SimRig;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// What runs the trials.
pub enum Backend<'a> {
    /// The simulated testbed, in simulated time; `speed` paces it against the wall (simulated
    /// seconds per wall second), `None` runs as fast as possible.
    Simulated {
        /// Pace, if any.
        speed: Option<f64>,
    },
    /// Devices on a clock (the real rig, or test doubles).
    Devices {
        /// The devices.
        devices: Devices,
        /// Their clock.
        clock: &'a dyn Clock,
    },
}

impl std::fmt::Debug for Backend<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Backend::Simulated { speed } => {
                f.debug_struct("Simulated").field("speed", speed).finish()
            }
            Backend::Devices { devices, .. } => f.debug_tuple("Devices").field(devices).finish(),
        }
    }
}

/// Which trials to run, and where their recordings are mirrored.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Continue the campaign in the directory (else it must be new).
    pub resume: bool,
    /// Run only this day's remaining trials. Without it the simulated rig runs every
    /// remaining day back to back, and the real rig (any [`Backend::Devices`]) runs the day
    /// whose date is today on its clock in the campaign's time zone ([`calendar`]).
    pub day: Option<u32>,
    /// Every recording's messages are also handed to this (the live view of `--live`).
    pub mirror: Mirror,
}

/// What a session reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum SessionEvent {
    /// The folder's lock was left by a session that died; this one took it over.
    TookOverLock {
        /// The dead holder's process id.
        holder: String,
    },
    /// The session is about to run `to_run` of `total` trials.
    Opened {
        /// Trials in the plan.
        total: usize,
        /// Done before this session.
        done: usize,
        /// To run now.
        to_run: usize,
    },
    /// The trials about to run are off their planned date (a missed day run late, a future
    /// day run early): their recordings carry the date they run on and that date's culture
    /// ages. Said once per session.
    OffPlan {
        /// The day.
        day: u32,
        /// Its planned date.
        planned: crate::campaign::Date,
        /// The date it runs on.
        date: crate::campaign::Date,
        /// Days late (negative: early).
        days: i64,
    },
    /// A recording was moved aside.
    Moved {
        /// Trial id.
        trial: String,
        /// Where it went (relative to the campaign directory).
        to: String,
        /// Why.
        why: String,
    },
    /// A trial starts.
    TrialStart {
        /// Trial id.
        trial: String,
        /// 1-based position among this session's trials.
        index: usize,
        /// Trials this session runs.
        of: usize,
        /// Species id.
        species: String,
        /// Sample id.
        sample: String,
        /// Attempt number.
        attempt: u32,
    },
    /// Engine progress.
    Engine(EngineEvent),
    /// A trial ended.
    TrialEnd {
        /// Trial id.
        trial: String,
        /// Completed, skipped, stopped or aborted.
        state: Standing,
        /// The recording's place, or why.
        detail: String,
    },
}

/// What a session did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// How it ended.
    pub ended: Ended,
    /// Trials completed in this session.
    pub completed: Vec<String>,
    /// Trials skipped in this session.
    pub skipped: Vec<String>,
    /// Trials of the campaign not yet done.
    pub remaining: usize,
    /// Why it stopped or aborted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The recordings folder.
    pub recordings: PathBuf,
    /// The day this session ran: `--day`'s, or on the real rig the day due today.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub day: Option<u32>,
    /// Of its trials, how many days off their planned date they ran (late positive, early
    /// negative), when they did not run on it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub days_off_plan: Option<i64>,
    /// On the real rig, where the campaign stands on the calendar as the session closes: the
    /// next day, and the days missed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calendar: Option<calendar::Outlook>,
}

/// The plan as written to `plan.json`, and its blake3 hash.
pub fn plan_bytes(plan: &CampaignPlan) -> Result<(Vec<u8>, String)> {
    let mut bytes = serde_json::to_vec_pretty(plan).map_err(|e| CollectorError::InvalidValue {
        field: "plan".into(),
        reason: e.to_string(),
    })?;
    bytes.push(b'\n');
    let hash = blake3::hash(&bytes).to_hex().to_string();
    Ok((bytes, hash))
}

/// The twin for campaign day `day`, built at the clock's time: the day's climate and drift, the
/// arm at park with torque on, clean air. Its sensors are the same units every day (the unit
/// draws depend on the seed only).
fn simulated_day(campaign: &Campaign, clock: &SimClock, day: u32) -> Result<Devices> {
    let sim = SimRig::new(
        &campaign.rig,
        campaign.sim.clone(),
        campaign.seed,
        clock.clone(),
    )?;
    sim.with_world(|w| w.start_day(u64::from(day.saturating_sub(1))))?;
    let mut devices = Devices {
        arm: Box::new(sim.arm()),
        arrays: sim
            .arrays()?
            .into_iter()
            .map(|l| Box::new(l) as Box<dyn ArrayLink>)
            .collect(),
        fan: Box::new(sim.fan()),
        operator: Box::new(sim.operator()),
    };
    devices.arm.set_torque(true)?;
    Ok(devices)
}

/// Runs `plan`'s remaining trials of `campaign` into `dir` on `backend`. `stop` is polled every
/// tick (Ctrl-C sets it); `report` hears the progress.
pub fn collect(
    campaign: &Campaign,
    plan: &CampaignPlan,
    dir: &Path,
    backend: Backend<'_>,
    options: Options,
    stop: &AtomicBool,
    report: &mut dyn FnMut(SessionEvent),
) -> Result<Summary> {
    let simulated = matches!(backend, Backend::Simulated { .. });
    if simulated {
        let problems = crate::campaign::unsimulated(&campaign.species);
        if !problems.is_empty() {
            return Err(CollectorError::Campaign {
                file: campaign.file.clone(),
                problems,
            });
        }
    }
    let layout = Layout::new(dir);
    // One session per campaign folder, for as long as it runs (`campaign status` only reads).
    let lock = FolderLock::acquire(dir, "collect session of this campaign folder")?;
    if let Some(holder) = lock.took_over() {
        report(SessionEvent::TookOverLock {
            holder: holder.to_string(),
        });
    }
    let (plan_json, plan_hash) = plan_bytes(plan)?;
    let (mut journal, entries) = open_journal(&layout, &plan_json, &plan_hash, options.resume)?;
    let mut states = journal::trial_states(&entries);
    let day_of: BTreeMap<&str, u32> = plan
        .trials
        .iter()
        .map(|t| (t.slot.id.as_str(), t.slot.day))
        .collect();
    let references = journal::day_references(&entries, |id| day_of.get(id).copied());
    let recoveries = journal::day_recoveries(&entries, |id| day_of.get(id).copied());
    // The real rig runs the day its clock says is today, unless told which.
    let calendar_clock = match (&backend, options.day) {
        (Backend::Devices { clock, .. }, None) => Some(*clock),
        _ => None,
    };
    let day = match calendar_clock {
        Some(c) => calendar::Outlook::at(&days(plan, &states), &campaign.time_zone, c.now()).due,
        None => options.day,
    };
    let to_run = match (calendar_clock, day) {
        (Some(_), None) => Vec::new(),
        _ => remaining(plan, &states, day),
    };
    let done = plan.trials.len() - remaining(plan, &states, None).len();

    // A simulated session keeps its own clock, from the resume point; the twin itself is
    // built afresh each day (below), as a powered-down rig starts its day.
    let sim_clock = SimClock::new(resume_time(plan, &to_run, entries.last()));
    let paced;
    let (devices, clock): (Option<Devices>, &dyn Clock) = match backend {
        Backend::Simulated { speed } => {
            let clock: &dyn Clock = match speed {
                Some(s) => {
                    paced = PacedClock::new(sim_clock.clone(), s);
                    &paced
                }
                None => &sim_clock,
            };
            (None, clock)
        }
        Backend::Devices { devices, clock } => (Some(devices), clock),
    };
    journal.append(
        clock.now(),
        Record::Opened {
            campaign: campaign.name.clone(),
            plan_hash,
            simulated,
            software: concat!("scensory ", env!("CARGO_PKG_VERSION")).into(),
        },
    )?;
    set_aside_interrupted(&layout, plan, &mut states, &mut journal, clock, report)?;
    report(SessionEvent::Opened {
        total: plan.trials.len(),
        done,
        to_run: to_run.len(),
    });
    let mut run = Run {
        campaign,
        plan,
        layout: &layout,
        journal,
        states,
        references,
        recoveries,
        simulated,
        clock,
        sim_clock: &sim_clock,
        devices,
        stop,
        report,
        attachments: record::attachments(campaign),
        mirror: options.mirror,
        info: rig_info(&campaign.rig),
        summary: Summary {
            ended: Ended::Finished,
            completed: Vec::new(),
            skipped: Vec::new(),
            remaining: 0,
            reason: None,
            recordings: layout.recordings(),
            day,
            days_off_plan: None,
            calendar: None,
        },
    };
    run.all(&to_run)?;
    let summary = run.close();
    drop(lock);
    summary
}

/// The journal of a new run (created, with `plan.json` beside it) or of the run being resumed
/// (which must have planned the same trials), and its entries. A journal without one intact
/// entry is a run that died before it opened: nothing was done, so it starts afresh, resumed or
/// not.
fn open_journal(
    layout: &Layout,
    plan_json: &[u8],
    plan_hash: &str,
    resume: bool,
) -> Result<(Journal, Vec<Entry>)> {
    let journal_path = layout.journal();
    let existed = journal_path.exists();
    if existed && journal::read(&journal_path)?.0.is_empty() {
        std::fs::remove_file(&journal_path).map_err(io_err(&journal_path))?;
    }
    let opened = if journal_path.exists() {
        if !resume {
            return Err(CollectorError::Journal {
                file: journal_path,
                message: "this directory already holds a campaign run; pass --resume to continue it, or choose a new --out".into(),
            });
        }
        let (j, entries) = Journal::open(&journal_path)?;
        let first_hash = entries.iter().find_map(|e| match &e.record {
            Record::Opened { plan_hash, .. } => Some(plan_hash.clone()),
            _ => None,
        });
        if first_hash.as_deref() != Some(plan_hash) {
            return Err(CollectorError::Journal {
                file: layout.plan(),
                message: "the campaign plans differently from the run in this directory (campaign, rig, --fill version or software changed): resume with the same files and flags, or start a new --out".into(),
            });
        }
        (j, entries)
    } else {
        if resume && !existed {
            return Err(CollectorError::Journal {
                file: journal_path,
                message: "nothing to resume: no journal here".into(),
            });
        }
        std::fs::create_dir_all(layout.recordings()).map_err(io_err(layout.dir()))?;
        let plan_path = layout.plan();
        std::fs::write(&plan_path, plan_json).map_err(io_err(&plan_path))?;
        (Journal::create(&journal_path)?, Vec::new())
    };
    std::fs::create_dir_all(layout.recordings()).map_err(io_err(layout.dir()))?;
    Ok(opened)
}

/// The plan's trials not yet done (of `day` only, if given), in plan order.
fn remaining<'p>(
    plan: &'p CampaignPlan,
    states: &BTreeMap<String, TrialState>,
    day: Option<u32>,
) -> Vec<&'p PlannedTrial> {
    plan.trials
        .iter()
        .filter(|t| !states.get(&t.slot.id).is_some_and(|s| s.is_done()))
        .filter(|t| day.is_none_or(|d| d == t.slot.day))
        .collect()
}

/// The plan's days, with what is left of each.
fn days(plan: &CampaignPlan, states: &BTreeMap<String, TrialState>) -> Vec<calendar::Day> {
    let left = remaining(plan, states, None);
    plan.days
        .iter()
        .filter_map(|d| {
            Some(calendar::Day {
                day: d.day,
                date: crate::campaign::Date::parse(&d.date)?,
                start: d.start,
                trials: d.trials,
                remaining: left.iter().filter(|t| t.slot.day == d.day).count(),
            })
        })
        .collect()
}

/// Where the session's clock starts: the first trial's day start, or the journal's last time
/// if that is later (a resume never goes back in time).
fn resume_time(plan: &CampaignPlan, to_run: &[&PlannedTrial], last: Option<&Entry>) -> Timestamp {
    let start = to_run
        .first()
        .and_then(|t| plan.days.iter().find(|d| d.day == t.slot.day))
        .map(|d| d.start)
        .unwrap_or(Timestamp::from_ns(0));
    last.map_or(start, |l| Timestamp::from_ns(l.t_ns).max(start))
}

/// Trials the last process left open: their partial recordings go aside, never mixed in, and
/// the journal says they were interrupted.
fn set_aside_interrupted(
    layout: &Layout,
    plan: &CampaignPlan,
    states: &mut BTreeMap<String, TrialState>,
    journal: &mut Journal,
    clock: &dyn Clock,
    report: &mut dyn FnMut(SessionEvent),
) -> Result<()> {
    for t in &plan.trials {
        let id = &t.slot.id;
        let Some(s) = states.get_mut(id) else {
            continue;
        };
        if s.state != Standing::Running {
            continue;
        }
        let mut moved_to = None;
        for (path, part) in [
            (layout.recording(id).with_extension("mcap.part"), true),
            (layout.recording(id), false),
        ] {
            if path.exists() {
                let to = layout.aborted(id, s.attempts, part);
                move_aside(&path, &to)?;
                let rel = layout.relative(&to);
                report(SessionEvent::Moved {
                    trial: id.clone(),
                    to: rel.clone(),
                    why: "the process ended during this trial".into(),
                });
                moved_to = Some(rel);
            }
        }
        journal.append(
            clock.now(),
            Record::Interrupted {
                trial: id.clone(),
                attempt: s.attempts,
                moved_to,
            },
        )?;
        s.state = Standing::Interrupted;
    }
    Ok(())
}

/// A session running its trials.
struct Run<'a, 'r> {
    campaign: &'a Campaign,
    plan: &'a CampaignPlan,
    layout: &'a Layout,
    journal: Journal,
    states: BTreeMap<String, TrialState>,
    /// Each day's clean-air references (its first pass and its last), once a gate has passed.
    references: BTreeMap<u32, DayReferences>,
    /// Each day's recovery times so far (the adaptive purge chooses from them).
    recoveries: BTreeMap<u32, Vec<f64>>,
    simulated: bool,
    clock: &'a dyn Clock,
    sim_clock: &'a SimClock,
    /// The devices: the caller's, or the twin of the current day.
    devices: Option<Devices>,
    stop: &'a AtomicBool,
    report: &'r mut dyn FnMut(SessionEvent),
    attachments: Vec<AttachmentFile>,
    mirror: Mirror,
    info: RigInfo,
    summary: Summary,
}

impl Run<'_, '_> {
    /// Runs `to_run` in order until one stops or aborts the session.
    fn all(&mut self, to_run: &[&PlannedTrial]) -> Result<()> {
        // A session with nothing to run (no day due today) leaves the arm as it found it.
        if let (Some(d), false) = (self.devices.as_mut(), to_run.is_empty()) {
            d.arm.set_torque(true)?;
        }
        let mut current_day = None;
        for (n, trial) in to_run.iter().enumerate() {
            if self.stop.load(Ordering::Relaxed) {
                self.summary.ended = Ended::Stopped;
                self.summary.reason = Some("stopped by the user".into());
                break;
            }
            if current_day != Some(trial.slot.day) {
                current_day = Some(trial.slot.day);
                self.begin_day(trial.slot.day)?;
            }
            let ended = self.one(trial, n + 1, to_run.len())?;
            if let Some((ended, reason)) = ended {
                self.summary.ended = ended;
                self.summary.reason = Some(reason);
                break;
            }
        }
        Ok(())
    }

    /// A simulated session's new day: the clock jumps to its start and the twin is rebuilt.
    fn begin_day(&mut self, day: u32) -> Result<()> {
        if !self.simulated {
            return Ok(());
        }
        if let Some(d) = self.plan.days.iter().find(|d| d.day == day) {
            self.sim_clock.advance_to(d.start);
        }
        self.devices = Some(simulated_day(self.campaign, self.sim_clock, day)?);
        Ok(())
    }

    /// Runs `trial` (the `index`-th of `of`) into its recording and journals how it ended;
    /// `Some` when the session must end with it.
    fn one(
        &mut self,
        trial: &PlannedTrial,
        index: usize,
        of: usize,
    ) -> Result<Option<(Ended, String)>> {
        // The trial as it runs: on today's date, with the culture ages of today.
        let off =
            calendar::OffPlan::of(&trial.slot.date, &self.campaign.time_zone, self.clock.now());
        let actual;
        let trial = if off.days == 0 {
            trial
        } else {
            let mut t = trial.clone();
            t.slot.date = off.date;
            t.slot.culture_age_days = off.culture_age(trial.slot.culture_age_days);
            if self.summary.days_off_plan.is_none() {
                (self.report)(SessionEvent::OffPlan {
                    day: trial.slot.day,
                    planned: trial.slot.date,
                    date: off.date,
                    days: off.days,
                });
            }
            self.summary.days_off_plan = Some(off.days);
            actual = t;
            &actual
        };
        let id = &trial.slot.id;
        let attempt = self.states.get(id).map_or(0, |s| s.attempts) + 1;
        let day = trial.slot.day;
        let purge = PurgeChoice::for_trial(
            &self.campaign.purge,
            &self.campaign.baseline,
            self.recoveries.get(&day).map_or(&[][..], Vec::as_slice),
        );
        self.journal.append(
            self.clock.now(),
            Record::Started {
                trial: id.clone(),
                attempt,
                purge_s: purge.day_recoveries_s.is_some().then_some(purge.seconds),
                date: Some(trial.slot.date.to_string()),
                culture_age_days: trial.slot.culture_age_days,
                days_off_plan: (off.days != 0).then_some(off.days),
            },
        )?;
        (self.report)(SessionEvent::TrialStart {
            trial: id.clone(),
            index,
            of,
            species: trial.slot.species.clone(),
            sample: trial.slot.sample.clone(),
            attempt,
        });
        let mut rec = Recorder::create(
            &self.layout.recording(id),
            self.clock.now(),
            &record::trial_info(self.campaign, trial, self.simulated),
            &self.info,
            &self.attachments,
            &self.mirror,
        )?;
        let references = self.references.get(&day).cloned();
        let Some(devices) = self.devices.as_mut() else {
            return Err(CollectorError::InvalidValue {
                field: "backend".into(),
                reason: "no devices to run on".into(),
            });
        };
        let outcome = {
            let report = &mut *self.report;
            let mut forward = |p: EngineEvent| report(SessionEvent::Engine(p));
            let mut engine =
                Engine::new(self.campaign, devices, self.clock, self.stop, &mut forward)?;
            engine.run_trial(trial, &mut rec, references.as_ref(), &purge)?
        };
        let finished = rec.finish()?;
        self.journal_outcome(trial, attempt, outcome, &finished)
    }

    /// Journals how `trial`'s attempt ended, moving a recording that is not a completed
    /// trial's aside; `Some` when the session must end with it.
    fn journal_outcome(
        &mut self,
        trial: &PlannedTrial,
        attempt: u32,
        outcome: TrialOutcome,
        finished: &Path,
    ) -> Result<Option<(Ended, String)>> {
        let id = trial.slot.id.clone();
        let now = self.clock.now();
        let layout = self.layout;
        let (record, state, detail, ends) = match outcome {
            TrialOutcome::Completed { qc, reference } => {
                let day = trial.slot.day;
                if let Some(r) = &reference {
                    DayReferences::record_pass(&mut self.references, day, r.clone());
                }
                if let Some(r) = qc.recovery_s {
                    self.recoveries.entry(day).or_default().push(r);
                }
                self.summary.completed.push(id.clone());
                let file = layout.relative(finished);
                let record = Record::Completed {
                    trial: id.clone(),
                    file: file.clone(),
                    blake3: file_hash(finished)?,
                    qc,
                    reference,
                };
                (record, Standing::Completed, file, None)
            }
            TrialOutcome::Skipped { reason, .. } => {
                let to = layout.skipped(&id, attempt);
                move_aside(finished, &to)?;
                self.summary.skipped.push(id.clone());
                let record = Record::Skipped {
                    trial: id.clone(),
                    reason: reason.clone(),
                    file: layout.relative(&to),
                };
                (record, Standing::Skipped, reason, None)
            }
            TrialOutcome::Stopped {
                reason,
                sample_mounted,
            } => {
                let to = layout.aborted(&id, attempt, false);
                move_aside(finished, &to)?;
                let record = Record::Stopped {
                    trial: id.clone(),
                    reason: reason.clone(),
                    moved_to: layout.relative(&to),
                    sample_mounted,
                };
                let ends = Some((Ended::Stopped, reason.clone()));
                (record, Standing::Stopped, reason, ends)
            }
            TrialOutcome::Aborted { reason } => {
                let to = layout.aborted(&id, attempt, false);
                move_aside(finished, &to)?;
                let record = Record::Aborted {
                    trial: id.clone(),
                    reason: reason.clone(),
                    moved_to: layout.relative(&to),
                };
                let ends = Some((Ended::Aborted, reason.clone()));
                (record, Standing::Aborted, reason, ends)
            }
        };
        self.journal.append(now, record)?;
        if state == Standing::Completed {
            // The folder stays one ROS 2 bag of the completed trials, whenever the run stops.
            bag::write_metadata(&layout.recordings())?;
        }
        (self.report)(SessionEvent::TrialEnd {
            trial: id,
            state,
            detail,
        });
        Ok(ends)
    }

    /// Counts what remains, rests the fan after a finished campaign, brings the bag metadata up
    /// to date (a resume with nothing left to run still writes it) and journals the close.
    fn close(mut self) -> Result<Summary> {
        bag::write_metadata(&self.layout.recordings())?;
        let (all, _) = journal::read(&self.layout.journal())?;
        let states = journal::trial_states(&all);
        self.summary.remaining = remaining(self.plan, &states, None).len();
        if self.summary.ended == Ended::Finished && self.summary.remaining > 0 {
            self.summary.ended = Ended::DayDone;
        }
        if !self.simulated {
            self.summary.calendar = Some(calendar::Outlook::at(
                &days(self.plan, &states),
                &self.campaign.time_zone,
                self.clock.now(),
            ));
        }
        if self.summary.ended == Ended::Finished
            && let Some(d) = self.devices.as_mut()
        {
            // The box is clean and the run is over: the fan can rest.
            d.fan.set(false)?;
        }
        self.journal.append(
            self.clock.now(),
            Record::Closed {
                reason: self.summary.ended,
            },
        )?;
        Ok(self.summary)
    }
}

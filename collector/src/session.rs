//! A collect session: runs a planned campaign's remaining trials into a campaign directory,
//! journaling every trial state change, and resumes exactly after a crash or a stop.
//!
//! ```text
//! <dir>/plan.json             the expanded plan (its hash pins what a resume may run)
//! <dir>/journal.jsonl         append-only, fsynced trial states (crate::journal)
//! <dir>/recordings/<id>.mcap  one finished recording per completed trial
//! <dir>/recordings/aborted/   partial or stopped recordings, `<id>.a<attempt>.mcap[.part]`
//! <dir>/recordings/skipped/   recordings of trials whose baseline never came back
//! ```
//!
//! Only finished, journaled recordings are in `recordings/`; anything else is moved aside, so a
//! dataset build never mixes in a partial trial. A resumed simulated campaign rebuilds the twin
//! at the resume point (clean air, the day's drift): the trials before it are not replayed.

use crate::campaign::{Campaign, CampaignPlan, PlannedTrial};
use crate::engine::gate::Reference;
use crate::engine::{Engine, Progress, TrialOutcome};
use crate::journal::{self, Journal, Record};
use crate::{CollectorError, Result};
use scensory_arm::Rig;
use scensory_dataset::recording::{
    ArrayInfo, AttachmentFile, OperatorKind, PlannedWaypoint, PoseInfo, Recorder, RigInfo,
    TrialInfo, TrialSeeds,
};
use scensory_labeling::Timestamp;
use scensory_rig::{ArrayLink, Clock, Devices, PacedClock, Qc, SimClock};
use scensory_sim::SimRig;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// The files of a campaign directory.
#[derive(Debug, Clone)]
pub struct Layout {
    dir: PathBuf,
}

impl Layout {
    /// The layout under `dir`.
    pub fn new(dir: &Path) -> Self {
        Self {
            dir: dir.to_path_buf(),
        }
    }

    /// The campaign directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `plan.json`.
    pub fn plan(&self) -> PathBuf {
        self.dir.join("plan.json")
    }

    /// `journal.jsonl`.
    pub fn journal(&self) -> PathBuf {
        self.dir.join("journal.jsonl")
    }

    /// `recordings/`.
    pub fn recordings(&self) -> PathBuf {
        self.dir.join("recordings")
    }

    /// A trial's finished recording.
    pub fn recording(&self, trial: &str) -> PathBuf {
        self.recordings().join(format!("{trial}.mcap"))
    }

    /// Where a partial or stopped recording goes.
    pub fn aborted(&self, trial: &str, attempt: u32, part: bool) -> PathBuf {
        let ext = if part { "mcap.part" } else { "mcap" };
        self.recordings()
            .join("aborted")
            .join(format!("{trial}.a{attempt}.{ext}"))
    }

    /// Where a skipped trial's recording goes.
    pub fn skipped(&self, trial: &str, attempt: u32) -> PathBuf {
        self.recordings()
            .join("skipped")
            .join(format!("{trial}.a{attempt}.mcap"))
    }

    fn relative(&self, path: &Path) -> String {
        path.strip_prefix(&self.dir)
            .unwrap_or(path)
            .display()
            .to_string()
    }
}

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

/// Which trials to run.
#[derive(Debug, Clone, Copy, Default)]
pub struct Options {
    /// Continue the campaign in the directory (else it must be new).
    pub resume: bool,
    /// Run only this day's remaining trials.
    pub day: Option<u32>,
}

/// What a session reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum SessionEvent {
    /// The session is about to run `to_run` of `total` trials.
    Opened {
        /// Trials in the plan.
        total: usize,
        /// Done before this session.
        done: usize,
        /// To run now.
        to_run: usize,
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
    Engine(Progress),
    /// A trial ended.
    TrialEnd {
        /// Trial id.
        trial: String,
        /// `completed`, `skipped`, `stopped` or `aborted`.
        state: &'static str,
        /// The recording's place, or why.
        detail: String,
    },
}

/// How a session ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Ended {
    /// Every trial of the campaign is done.
    Finished,
    /// The requested day is done; other days remain.
    DayDone,
    /// Stopped by the user or a device fault; `--resume` continues.
    Stopped,
    /// The baseline policy aborted the campaign.
    Aborted,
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
}

/// The rig description recordings carry (`scensory.rig`).
pub fn rig_info(rig: &Rig) -> RigInfo {
    RigInfo {
        testbed_m: rig.testbed_m,
        arm_base: PoseInfo {
            position_m: rig.base.position_m,
            yaw_rad: rig.base.yaw_rad,
        },
        tool_offset_m: rig.tool_offset_m,
        arrays: rig
            .arrays
            .iter()
            .map(|a| ArrayInfo {
                id: a.id,
                position_m: a.position_m,
                yaw_rad: a.yaw_rad,
            })
            .collect(),
    }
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

/// The blake3 hash of a file (hex).
pub fn file_hash(path: &Path) -> Result<String> {
    let mut f = std::fs::File::open(path).map_err(|error| CollectorError::Io {
        file: path.to_path_buf(),
        error,
    })?;
    let mut h = blake3::Hasher::new();
    std::io::copy(&mut f, &mut h).map_err(|error| CollectorError::Io {
        file: path.to_path_buf(),
        error,
    })?;
    Ok(h.finalize().to_hex().to_string())
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> CollectorError + '_ {
    move |error| CollectorError::Io {
        file: path.to_path_buf(),
        error,
    }
}

fn move_aside(from: &Path, to: &Path) -> Result<()> {
    if let Some(dir) = to.parent() {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    std::fs::rename(from, to).map_err(io_err(from))?;
    journal::sync_dir(to);
    Ok(())
}

/// The trial as its recording describes it (`scensory.trial`).
fn trial_info(campaign: &Campaign, trial: &PlannedTrial, simulated: bool) -> TrialInfo {
    TrialInfo {
        campaign: Some(campaign.name.clone()),
        culture_age_days: trial.slot.culture_age_days,
        day: trial.slot.day,
        operator: Some(if simulated {
            OperatorKind::Simulated
        } else {
            OperatorKind::Person
        }),
        sample_id: trial.slot.sample.clone(),
        seeds: Some(TrialSeeds {
            campaign: campaign.seed,
            trial: trial.slot.seed,
        }),
        simulated: Some(simulated),
        slot: Some(trial.slot.slot),
        software: Some(concat!("scensory ", env!("CARGO_PKG_VERSION")).into()),
        species: trial.slot.species.clone(),
        species_name: Some(trial.slot.species_name.clone()),
        trial_id: trial.slot.id.clone(),
        waypoints: trial
            .plan
            .waypoints
            .iter()
            .zip(&trial.dwell_s)
            .map(|(w, d)| PlannedWaypoint {
                dwell_s: *d,
                joints_rad: w.joints.0.to_vec(),
                p_in_bed_m: w.p_in_bed_m,
            })
            .collect(),
    }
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
    let layout = Layout::new(dir);
    let (plan_json, plan_hash) = plan_bytes(plan)?;
    let simulated = matches!(backend, Backend::Simulated { .. });
    let journal_path = layout.journal();
    let (mut journal, entries) = if journal_path.exists() {
        if !options.resume {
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
        if first_hash.as_deref() != Some(plan_hash.as_str()) {
            return Err(CollectorError::Journal {
                file: layout.plan(),
                message: "the campaign plans differently from the run in this directory (campaign, rig or software changed): resume with the same files, or start a new --out".into(),
            });
        }
        (j, entries)
    } else {
        if options.resume {
            return Err(CollectorError::Journal {
                file: journal_path,
                message: "nothing to resume: no journal here".into(),
            });
        }
        std::fs::create_dir_all(layout.recordings()).map_err(io_err(dir))?;
        let plan_path = layout.plan();
        std::fs::write(&plan_path, &plan_json).map_err(io_err(&plan_path))?;
        (Journal::create(&journal_path)?, Vec::new())
    };
    std::fs::create_dir_all(layout.recordings()).map_err(io_err(dir))?;

    let mut states = journal::trial_states(&entries);
    let day_of: BTreeMap<&str, u32> = plan
        .trials
        .iter()
        .map(|t| (t.slot.id.as_str(), t.slot.day))
        .collect();
    let mut references = journal::day_references(&entries, |id| day_of.get(id).copied());
    let last_t = entries.last().map(|e| Timestamp::from_ns(e.t_ns));

    let to_run: Vec<&PlannedTrial> = plan
        .trials
        .iter()
        .filter(|t| !states.get(&t.slot.id).is_some_and(|s| s.is_done()))
        .filter(|t| options.day.is_none_or(|d| d == t.slot.day))
        .collect();
    let done = plan.trials.len()
        - plan
            .trials
            .iter()
            .filter(|t| !states.get(&t.slot.id).is_some_and(|s| s.is_done()))
            .count();
    let start = to_run
        .first()
        .and_then(|t| plan.days.iter().find(|d| d.day == t.slot.day))
        .map(|d| d.start)
        .unwrap_or(Timestamp::from_ns(0));
    let t0 = last_t.map_or(start, |l| l.max(start));

    // A simulated session keeps its own clock, from the resume point; the twin itself is
    // built afresh each day (below), as a powered-down rig starts its day.
    let sim_clock = SimClock::new(t0);
    let paced;
    let (mut devices, clock): (Option<Devices>, &dyn Clock) = match backend {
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

    // Trials the last process left open: their partial recordings go aside, never mixed in.
    for t in &plan.trials {
        let Some(s) = states.get_mut(&t.slot.id) else {
            continue;
        };
        if s.state != "running" {
            continue;
        }
        let mut moved_to = None;
        for (path, part) in [
            (
                layout.recording(&t.slot.id).with_extension("mcap.part"),
                true,
            ),
            (layout.recording(&t.slot.id), false),
        ] {
            if path.exists() {
                let to = layout.aborted(&t.slot.id, s.attempts, part);
                move_aside(&path, &to)?;
                let rel = layout.relative(&to);
                report(SessionEvent::Moved {
                    trial: t.slot.id.clone(),
                    to: rel.clone(),
                    why: "the process ended during this trial".into(),
                });
                moved_to = Some(rel);
            }
        }
        journal.append(
            clock.now(),
            Record::Interrupted {
                trial: t.slot.id.clone(),
                attempt: s.attempts,
                moved_to,
            },
        )?;
        s.state = "interrupted";
    }

    report(SessionEvent::Opened {
        total: plan.trials.len(),
        done,
        to_run: to_run.len(),
    });

    let attachments = vec![
        AttachmentFile {
            name: "campaign.toml".into(),
            media_type: "application/toml".into(),
            data: campaign.campaign_toml.as_bytes().to_vec(),
        },
        AttachmentFile {
            name: "rig.toml".into(),
            media_type: "application/toml".into(),
            data: campaign.rig_toml.as_bytes().to_vec(),
        },
        AttachmentFile {
            name: "wx200.urdf".into(),
            media_type: "application/xml".into(),
            data: scensory_arm::model::WX200_URDF.as_bytes().to_vec(),
        },
    ];
    let info = rig_info(&campaign.rig);
    let mut summary = Summary {
        ended: Ended::Finished,
        completed: Vec::new(),
        skipped: Vec::new(),
        remaining: 0,
        reason: None,
        recordings: layout.recordings(),
    };
    let mut current_day = None;
    if let Some(d) = devices.as_mut() {
        d.arm.set_torque(true)?;
    }
    for (n, trial) in to_run.iter().enumerate() {
        if stop.load(Ordering::Relaxed) {
            summary.ended = Ended::Stopped;
            summary.reason = Some("stopped by the user".into());
            break;
        }
        if current_day != Some(trial.slot.day) {
            current_day = Some(trial.slot.day);
            if simulated {
                if let Some(d) = plan.days.iter().find(|d| d.day == trial.slot.day) {
                    sim_clock.advance_to(d.start);
                }
                devices = Some(simulated_day(campaign, &sim_clock, trial.slot.day)?);
            }
        }
        let Some(devices) = devices.as_mut() else {
            return Err(CollectorError::InvalidValue {
                field: "backend".into(),
                reason: "no devices to run on".into(),
            });
        };
        let attempt = states.get(&trial.slot.id).map_or(0, |s| s.attempts) + 1;
        journal.append(
            clock.now(),
            Record::Started {
                trial: trial.slot.id.clone(),
                attempt,
            },
        )?;
        report(SessionEvent::TrialStart {
            trial: trial.slot.id.clone(),
            index: n + 1,
            of: to_run.len(),
            species: trial.slot.species.clone(),
            sample: trial.slot.sample.clone(),
            attempt,
        });
        let path = layout.recording(&trial.slot.id);
        let mut rec = Recorder::create(
            &path,
            clock.now(),
            &trial_info(campaign, trial, simulated),
            &info,
            &attachments,
        )?;
        let reference: Option<Reference> = references.get(&trial.slot.day).cloned();
        let outcome = {
            let mut forward = |p: Progress| report(SessionEvent::Engine(p));
            let mut engine = Engine::new(campaign, devices, clock, stop, &mut forward)?;
            engine.run_trial(trial, &mut rec, reference.as_ref())?
        };
        let finished = rec.finish()?;
        let now = clock.now();
        match outcome {
            TrialOutcome::Completed { qc, reference } => {
                let blake3 = file_hash(&finished)?;
                if let Some(r) = &reference {
                    references.insert(trial.slot.day, r.clone());
                }
                journal.append(
                    now,
                    Record::Completed {
                        trial: trial.slot.id.clone(),
                        file: layout.relative(&finished),
                        blake3,
                        qc,
                        reference,
                    },
                )?;
                report(SessionEvent::TrialEnd {
                    trial: trial.slot.id.clone(),
                    state: "completed",
                    detail: layout.relative(&finished),
                });
                summary.completed.push(trial.slot.id.clone());
            }
            TrialOutcome::Skipped { reason, .. } => {
                let to = layout.skipped(&trial.slot.id, attempt);
                move_aside(&finished, &to)?;
                journal.append(
                    now,
                    Record::Skipped {
                        trial: trial.slot.id.clone(),
                        reason: reason.clone(),
                        file: layout.relative(&to),
                    },
                )?;
                report(SessionEvent::TrialEnd {
                    trial: trial.slot.id.clone(),
                    state: "skipped",
                    detail: reason,
                });
                summary.skipped.push(trial.slot.id.clone());
            }
            TrialOutcome::Stopped {
                reason,
                sample_mounted,
            } => {
                let to = layout.aborted(&trial.slot.id, attempt, false);
                move_aside(&finished, &to)?;
                journal.append(
                    now,
                    Record::Stopped {
                        trial: trial.slot.id.clone(),
                        reason: reason.clone(),
                        moved_to: layout.relative(&to),
                        sample_mounted,
                    },
                )?;
                report(SessionEvent::TrialEnd {
                    trial: trial.slot.id.clone(),
                    state: "stopped",
                    detail: reason.clone(),
                });
                summary.ended = Ended::Stopped;
                summary.reason = Some(reason);
                break;
            }
            TrialOutcome::Aborted { reason } => {
                let to = layout.aborted(&trial.slot.id, attempt, false);
                move_aside(&finished, &to)?;
                journal.append(
                    now,
                    Record::Aborted {
                        trial: trial.slot.id.clone(),
                        reason: reason.clone(),
                        moved_to: layout.relative(&to),
                    },
                )?;
                report(SessionEvent::TrialEnd {
                    trial: trial.slot.id.clone(),
                    state: "aborted",
                    detail: reason.clone(),
                });
                summary.ended = Ended::Aborted;
                summary.reason = Some(reason);
                break;
            }
        }
    }
    let (all, _) = journal::read(&journal_path)?;
    let final_states = journal::trial_states(&all);
    summary.remaining = plan
        .trials
        .iter()
        .filter(|t| !final_states.get(&t.slot.id).is_some_and(|s| s.is_done()))
        .count();
    if summary.ended == Ended::Finished && summary.remaining > 0 {
        summary.ended = Ended::DayDone;
    }
    if summary.ended == Ended::Finished
        && let Some(d) = devices.as_mut()
    {
        // The box is clean and the run is over: the fan can rest.
        d.fan.set(false)?;
    }
    let reason = match summary.ended {
        Ended::Finished => "finished",
        Ended::DayDone => "day_done",
        Ended::Stopped => "stopped",
        Ended::Aborted => "aborted",
    };
    journal.append(
        clock.now(),
        Record::Closed {
            reason: reason.into(),
        },
    )?;
    Ok(summary)
}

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
    pub state: String,
    /// Attempts started.
    pub attempts: u32,
    /// The recording (completed or skipped).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// QC (completed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub qc: Option<Qc>,
    /// Why it was skipped, stopped or aborted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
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
}

/// Reads `dir`'s plan and journal (the campaign file is not needed).
pub fn status(dir: &Path) -> Result<Status> {
    let layout = Layout::new(dir);
    let plan_path = layout.plan();
    let text = std::fs::read(&plan_path).map_err(io_err(&plan_path))?;
    let plan: serde_json::Value =
        serde_json::from_slice(&text).map_err(|e| CollectorError::Parse {
            file: plan_path.clone(),
            message: e.to_string(),
        })?;
    let (entries, _) = journal::read(&layout.journal())?;
    let states = journal::trial_states(&entries);
    let field = |v: &serde_json::Value, k: &str| {
        v.get(k).and_then(|x| x.as_str()).unwrap_or("").to_string()
    };
    let number =
        |v: &serde_json::Value, k: &str| v.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
    let trials: Vec<TrialStatus> = plan
        .get("trials")
        .and_then(|t| t.as_array())
        .ok_or_else(|| CollectorError::Parse {
            file: plan_path.clone(),
            message: "no `trials` list".into(),
        })?
        .iter()
        .map(|t| {
            let id = field(t, "id");
            let s = states.get(&id);
            TrialStatus {
                day: number(t, "day"),
                slot: number(t, "slot"),
                species: field(t, "species"),
                sample: field(t, "sample"),
                state: s.map_or("planned", |s| s.state).to_string(),
                attempts: s.map_or(0, |s| s.attempts),
                file: s.and_then(|s| s.file.clone()),
                qc: s.and_then(|s| s.qc.clone()),
                reason: s.and_then(|s| s.reason.clone()),
                id,
            }
        })
        .collect();
    let count = |state: &str| trials.iter().filter(|t| t.state == state).count();
    let (completed, skipped) = (count("completed"), count("skipped"));
    Ok(Status {
        campaign: field(&plan, "campaign"),
        total: trials.len(),
        completed,
        skipped,
        remaining: trials.len() - completed - skipped,
        resume_at: trials
            .iter()
            .find(|t| t.state != "completed" && t.state != "skipped")
            .map(|t| t.id.clone()),
        trials,
    })
}

//! Where a campaign directory stands (`scensory campaign status`): every planned trial with its
//! journal state, attempts, recording, QC and reason, and the trial a resume would start with.
//! Reads `plan.json` and the journal only, so it works without the campaign file.

use super::layout::{Layout, io_err};
use crate::journal::{self, Standing};
use crate::{CollectorError, Result};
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

/// What `status` reads of `plan.json` (the campaign file is not needed).
#[derive(Debug, Deserialize)]
struct PlanFile {
    campaign: String,
    trials: Vec<PlanFileTrial>,
}

/// A trial of `plan.json`: its slot's ids.
#[derive(Debug, Deserialize)]
struct PlanFileTrial {
    id: String,
    day: u64,
    slot: u64,
    species: String,
    sample: String,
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
                qc: s.and_then(|s| s.qc.clone()),
                reason: s.and_then(|s| s.reason.clone()),
                id: t.id,
            }
        })
        .collect();
    let count = |state: Standing| trials.iter().filter(|t| t.state == state).count();
    let (completed, skipped) = (count(Standing::Completed), count(Standing::Skipped));
    Ok(Status {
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

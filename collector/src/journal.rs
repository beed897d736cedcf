//! The campaign journal, `<campaign-dir>/journal.jsonl`: one JSON object per line, appended and
//! fsynced at every trial state change, so after a crash it says exactly which trials are done
//! (with their recording's blake3 hash), which one was running, and where to resume.
//!
//! Lines are never rewritten. A kill can tear only the last line; [`Journal::open`] drops that
//! torn tail (it never finished, so nothing relied on it) and any other damage is an error naming
//! the line.

use crate::engine::gate::{DayReferences, Reference};
use crate::{CollectorError, Result};
use scensory_labeling::Timestamp;
use scensory_rig::Qc;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// One journal line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    /// Position in the journal, from 0.
    pub seq: u64,
    /// The run's clock (simulated time in simulated runs), ns since the epoch.
    pub t_ns: u64,
    /// What happened.
    #[serde(flatten)]
    pub record: Record,
}

/// A trial state change (or a session opening or closing).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum Record {
    /// A collect session began.
    Opened {
        /// Campaign name.
        campaign: String,
        /// blake3 of the expanded plan (`plan.json`): a resume must plan the same trials.
        plan_hash: String,
        /// On the simulated testbed.
        simulated: bool,
        /// Software version.
        software: String,
    },
    /// A trial began (its recording is open).
    Started {
        /// Trial id.
        trial: String,
        /// 1 for the first try.
        attempt: u32,
        /// Under the adaptive purge, the first purge it chose for this attempt (s), from the
        /// day's recoveries so far.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        purge_s: Option<f64>,
        /// The date it ran on (the lab's; older journals do not say).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        date: Option<String>,
        /// The culture's age that day (days), if its culture date is known.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        culture_age_days: Option<f64>,
        /// Days after its planned date (negative: before), when it ran off it.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        days_off_plan: Option<i64>,
    },
    /// A trial ran every phase; its recording is final.
    Completed {
        /// Trial id.
        trial: String,
        /// The recording, relative to the campaign directory.
        file: String,
        /// Its blake3 hash (hex).
        blake3: String,
        /// Its QC.
        qc: Qc,
        /// The gate's window means as it passed: the day's clean-air reference when this was
        /// the day's first pass, and the reference of the day's next trial under the
        /// `last_pass` policy. (Journals from before every pass was recorded carry only the
        /// day's first.)
        #[serde(default, skip_serializing_if = "Option::is_none")]
        reference: Option<Reference>,
    },
    /// The baseline never came back and the policy skipped the trial.
    Skipped {
        /// Trial id.
        trial: String,
        /// Why.
        reason: String,
        /// Where its recording was put.
        file: String,
    },
    /// Found open at resume: the process died during the trial.
    Interrupted {
        /// Trial id.
        trial: String,
        /// The attempt that died.
        attempt: u32,
        /// Where its partial recording was moved, if there was one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        moved_to: Option<String>,
    },
    /// Stopped by the user or a device fault; the trial will run again.
    Stopped {
        /// Trial id.
        trial: String,
        /// Why.
        reason: String,
        /// Where its recording was moved.
        moved_to: String,
        /// The sample was still on the arm.
        sample_mounted: bool,
    },
    /// The baseline policy aborted the campaign at this trial.
    Aborted {
        /// Trial id.
        trial: String,
        /// Why.
        reason: String,
        /// Where its recording was moved.
        moved_to: String,
    },
    /// A collect session ended.
    Closed {
        /// How.
        reason: Ended,
    },
}

/// How a collect session ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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

impl Ended {
    /// The word in the journal and in `collect --json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Ended::Finished => "finished",
            Ended::DayDone => "day_done",
            Ended::Stopped => "stopped",
            Ended::Aborted => "aborted",
        }
    }
}

/// Where a trial stands: `planned` until the journal says otherwise, then the state of its
/// latest record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Standing {
    /// Never started.
    Planned,
    /// Started and never ended (the process died, or it runs now).
    Running,
    /// Every phase ran; its recording is final.
    Completed,
    /// The baseline policy skipped it.
    Skipped,
    /// Found running at a resume: the process had died during it.
    Interrupted,
    /// Stopped by the user or a device fault; it runs again.
    Stopped,
    /// The baseline policy aborted the campaign at it.
    Aborted,
}

impl Standing {
    /// The word shown in `campaign status` and its JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Standing::Planned => "planned",
            Standing::Running => "running",
            Standing::Completed => "completed",
            Standing::Skipped => "skipped",
            Standing::Interrupted => "interrupted",
            Standing::Stopped => "stopped",
            Standing::Aborted => "aborted",
        }
    }

    /// Whether the trial needs no more running.
    pub fn is_done(self) -> bool {
        matches!(self, Standing::Completed | Standing::Skipped)
    }
}

impl std::fmt::Display for Standing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

impl Record {
    /// The trial this record is about.
    pub fn trial(&self) -> Option<&str> {
        match self {
            Record::Started { trial, .. }
            | Record::Completed { trial, .. }
            | Record::Skipped { trial, .. }
            | Record::Interrupted { trial, .. }
            | Record::Stopped { trial, .. }
            | Record::Aborted { trial, .. } => Some(trial),
            Record::Opened { .. } | Record::Closed { .. } => None,
        }
    }
}

/// The appendable journal.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: File,
    next_seq: u64,
}

/// Reads the entries of `path` and the byte length of its intact part (a torn last line,
/// written by a process that was killed, is not part of it).
pub fn read(path: &Path) -> Result<(Vec<Entry>, u64)> {
    let text = std::fs::read(path).map_err(|error| CollectorError::Io {
        file: path.to_path_buf(),
        error,
    })?;
    let mut entries = Vec::new();
    let mut offset = 0usize;
    let mut line_no = 0usize;
    while offset < text.len() {
        line_no += 1;
        let rest = &text[offset..];
        let Some(end) = rest.iter().position(|&b| b == b'\n') else {
            // No newline: the last write never finished.
            break;
        };
        let line = &rest[..end];
        let entry: Entry = serde_json::from_slice(line).map_err(|e| CollectorError::Journal {
            file: path.to_path_buf(),
            message: format!("line {line_no}: {e}"),
        })?;
        if entry.seq != entries.len() as u64 {
            return Err(CollectorError::Journal {
                file: path.to_path_buf(),
                message: format!(
                    "line {line_no}: sequence {} where {} was expected (lines lost or reordered)",
                    entry.seq,
                    entries.len()
                ),
            });
        }
        entries.push(entry);
        offset += end + 1;
    }
    Ok((entries, offset as u64))
}

impl Journal {
    /// Starts a new journal at `path` (refusing to overwrite one).
    pub fn create(path: &Path) -> Result<Journal> {
        let file = OpenOptions::new()
            .create_new(true)
            .append(true)
            .open(path)
            .map_err(|error| CollectorError::Io {
                file: path.to_path_buf(),
                error,
            })?;
        sync_dir(path);
        Ok(Journal {
            path: path.to_path_buf(),
            file,
            next_seq: 0,
        })
    }

    /// Opens the journal at `path` for appending, cutting a torn last line; returns its entries.
    pub fn open(path: &Path) -> Result<(Journal, Vec<Entry>)> {
        let (entries, intact) = read(path)?;
        let io = |error| CollectorError::Io {
            file: path.to_path_buf(),
            error,
        };
        let file = OpenOptions::new().append(true).open(path).map_err(io)?;
        if file.metadata().map_err(io)?.len() > intact {
            file.set_len(intact).map_err(io)?;
            file.sync_all().map_err(io)?;
        }
        Ok((
            Journal {
                path: path.to_path_buf(),
                file,
                next_seq: entries.len() as u64,
            },
            entries,
        ))
    }

    /// Appends `record` at time `t` and makes it durable before returning.
    pub fn append(&mut self, t: Timestamp, record: Record) -> Result<Entry> {
        let entry = Entry {
            seq: self.next_seq,
            t_ns: t.as_ns(),
            record,
        };
        let mut line = serde_json::to_vec(&entry).map_err(|e| CollectorError::Journal {
            file: self.path.clone(),
            message: e.to_string(),
        })?;
        line.push(b'\n');
        let io = |error| CollectorError::Io {
            file: self.path.clone(),
            error,
        };
        self.file.write_all(&line).map_err(io)?;
        self.file.sync_data().map_err(io)?;
        self.next_seq += 1;
        Ok(entry)
    }
}

/// Makes a new directory entry durable (best effort: not every filesystem supports it).
pub(crate) fn sync_dir(path: &Path) {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && let Ok(d) = File::open(dir)
    {
        let _ = d.sync_all();
    }
}

/// Where one trial stands according to the journal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialState {
    /// Attempts started.
    pub attempts: u32,
    /// Its latest state (never [`Standing::Planned`]: it has a record).
    pub state: Standing,
    /// The recording (completed or skipped trials).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// Its blake3 hash (completed trials).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub blake3: Option<String>,
    /// QC (completed trials).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub qc: Option<Qc>,
    /// Why it was skipped, stopped or aborted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

impl TrialState {
    /// Whether the trial needs no more running.
    pub fn is_done(&self) -> bool {
        self.state.is_done()
    }
}

/// Every trial's latest state, by trial id.
pub fn trial_states(entries: &[Entry]) -> BTreeMap<String, TrialState> {
    let mut out: BTreeMap<String, TrialState> = BTreeMap::new();
    for e in entries {
        let Some(id) = e.record.trial() else { continue };
        let s = out.entry(id.to_string()).or_insert(TrialState {
            attempts: 0,
            state: Standing::Running,
            file: None,
            blake3: None,
            qc: None,
            reason: None,
        });
        match &e.record {
            Record::Started { attempt, .. } => {
                s.attempts = s.attempts.max(*attempt);
                s.state = Standing::Running;
                s.reason = None;
            }
            Record::Completed {
                file, blake3, qc, ..
            } => {
                s.state = Standing::Completed;
                s.file = Some(file.clone());
                s.blake3 = Some(blake3.clone());
                s.qc = Some(qc.clone());
            }
            Record::Skipped { reason, file, .. } => {
                s.state = Standing::Skipped;
                s.file = Some(file.clone());
                s.reason = Some(reason.clone());
            }
            Record::Interrupted { .. } => s.state = Standing::Interrupted,
            Record::Stopped { reason, .. } => {
                s.state = Standing::Stopped;
                s.reason = Some(reason.clone());
            }
            Record::Aborted { reason, .. } => {
                s.state = Standing::Aborted;
                s.reason = Some(reason.clone());
            }
            Record::Opened { .. } | Record::Closed { .. } => {}
        }
    }
    out
}

/// The clean-air references of each day that has one (its first pass and its last), from
/// completed trials in journal order (`day_of` maps a trial id to its day).
pub fn day_references(
    entries: &[Entry],
    day_of: impl Fn(&str) -> Option<u32>,
) -> BTreeMap<u32, DayReferences> {
    let mut out: BTreeMap<u32, DayReferences> = BTreeMap::new();
    for e in entries {
        if let Record::Completed {
            trial,
            reference: Some(r),
            ..
        } = &e.record
            && let Some(day) = day_of(trial)
        {
            DayReferences::record_pass(&mut out, day, r.clone());
        }
    }
    out
}

/// The recovery times of each day's completed trials, in journal order (the adaptive purge
/// chooses from them).
pub fn day_recoveries(
    entries: &[Entry],
    day_of: impl Fn(&str) -> Option<u32>,
) -> BTreeMap<u32, Vec<f64>> {
    let mut out: BTreeMap<u32, Vec<f64>> = BTreeMap::new();
    for e in entries {
        if let Record::Completed { trial, qc, .. } = &e.record
            && let (Some(day), Some(r)) = (day_of(trial), qc.recovery_s)
        {
            out.entry(day).or_default().push(r);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn started(trial: &str) -> Record {
        Record::Started {
            trial: trial.into(),
            attempt: 1,
            purge_s: None,
            date: Some("2026-12-14".into()),
            culture_age_days: None,
            days_off_plan: None,
        }
    }

    #[test]
    fn appends_reads_back_and_cuts_a_torn_tail() -> Result<()> {
        let dir = tempfile::tempdir().map_err(|error| CollectorError::Io {
            file: PathBuf::from("tempdir"),
            error,
        })?;
        let path = dir.path().join("journal.jsonl");
        let mut j = Journal::create(&path)?;
        j.append(Timestamp::from_ns(5), started("d01-s01"))?;
        j.append(
            Timestamp::from_ns(9),
            Record::Closed {
                reason: Ended::Stopped,
            },
        )?;
        drop(j);
        assert!(Journal::create(&path).is_err(), "never overwrites");
        // A kill in the middle of the third write.
        let mut f = OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|error| CollectorError::Io {
                file: path.clone(),
                error,
            })?;
        f.write_all(br#"{"seq":2,"t_ns":12,"state":"sta"#)
            .map_err(|error| CollectorError::Io {
                file: path.clone(),
                error,
            })?;
        drop(f);
        let (mut j, entries) = Journal::open(&path)?;
        assert_eq!(entries.len(), 2);
        assert_eq!(entries[0].record, started("d01-s01"));
        assert_eq!(entries[1].t_ns, 9);
        j.append(Timestamp::from_ns(20), started("d01-s02"))?;
        let (entries, _) = read(&path)?;
        assert_eq!(entries.len(), 3);
        assert_eq!(entries[2].seq, 2);
        let states = trial_states(&entries);
        assert_eq!(states["d01-s01"].state, Standing::Running);
        assert!(!states["d01-s02"].is_done());
        Ok(())
    }

    #[test]
    fn damage_in_the_middle_names_the_line() -> Result<()> {
        let dir = tempfile::tempdir().map_err(|error| CollectorError::Io {
            file: PathBuf::from("tempdir"),
            error,
        })?;
        let path = dir.path().join("journal.jsonl");
        let good = r#"{"seq":0,"t_ns":1,"state":"closed","reason":"finished"}"#;
        std::fs::write(&path, format!("{good}\nnot json\n{good}\n")).map_err(|error| {
            CollectorError::Io {
                file: path.clone(),
                error,
            }
        })?;
        let e = read(&path).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("journal.jsonl") && e.contains("line 2"), "{e}");
        std::fs::write(&path, format!("{good}\n{good}\n")).map_err(|error| CollectorError::Io {
            file: path.clone(),
            error,
        })?;
        let e = read(&path).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("line 2") && e.contains("sequence 0"), "{e}");
        Ok(())
    }

    #[test]
    fn states_follow_the_last_record() {
        let e = |seq, record| Entry {
            seq,
            t_ns: seq,
            record,
        };
        let entries = vec![
            e(0, started("a")),
            e(
                1,
                Record::Interrupted {
                    trial: "a".into(),
                    attempt: 1,
                    moved_to: None,
                },
            ),
            e(
                2,
                Record::Started {
                    trial: "a".into(),
                    attempt: 2,
                    purge_s: None,
                    date: None,
                    culture_age_days: None,
                    days_off_plan: None,
                },
            ),
            e(
                3,
                Record::Completed {
                    trial: "a".into(),
                    file: "recordings/a.mcap".into(),
                    blake3: "00".into(),
                    qc: Qc::default(),
                    reference: None,
                },
            ),
        ];
        let s = trial_states(&entries);
        assert_eq!((s["a"].state, s["a"].attempts), (Standing::Completed, 2));
        assert!(s["a"].is_done());
    }

    #[test]
    fn each_day_keeps_its_first_and_last_reference_and_its_recoveries() {
        let at = |v: f64| Reference {
            arrays: vec![0],
            means: vec![[v; 7]],
        };
        let completed =
            |trial: &str, reference: Option<Reference>, recovery: f64| Record::Completed {
                trial: trial.into(),
                file: String::new(),
                blake3: String::new(),
                qc: Qc {
                    recovery_s: Some(recovery),
                    ..Qc::default()
                },
                reference,
            };
        let entries: Vec<Entry> = [
            completed("d1-a", Some(at(1.0)), 400.0),
            completed("d2-a", Some(at(5.0)), 350.0),
            // A journal from before every pass was kept: a completed trial without means.
            completed("d1-b", None, 500.0),
            completed("d1-c", Some(at(1.2)), 600.0),
        ]
        .into_iter()
        .enumerate()
        .map(|(i, record)| Entry {
            seq: i as u64,
            t_ns: i as u64,
            record,
        })
        .collect();
        let day = |id: &str| id.get(1..2).and_then(|d| d.parse().ok());
        let refs = day_references(&entries, day);
        assert_eq!(
            (refs[&1].first.clone(), refs[&1].last.clone()),
            (at(1.0), at(1.2))
        );
        assert_eq!(
            (refs[&2].first.clone(), refs[&2].last.clone()),
            (at(5.0), at(5.0))
        );
        let rec = day_recoveries(&entries, day);
        assert_eq!(rec[&1], [400.0, 500.0, 600.0]);
        assert_eq!(rec[&2], [350.0]);
    }
}

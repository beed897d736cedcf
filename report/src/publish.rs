//! `campaign report`: the campaign's figures and one per completed trial drawn into the output
//! folder as PNGs, and the page that shows them all (`report.html`, the PNGs embedded) written
//! last, to a temporary name renamed into place, so a report that failed half-way is never
//! mistaken for a finished one.

use crate::campaign::{self, CampaignFacts, CellCount, Unreadable};
use crate::html::Page;
use crate::{ReportError, Result, trial};
use scensory_collector::journal::Standing;
use scensory_collector::session::{PhaseTime, Status, TrialStatus};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The page's name in the output folder.
pub const PAGE: &str = "report.html";
/// Where the trial figures go in the output folder.
pub const TRIALS: &str = "trials";

/// What a report is busy with, for a progress bar.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Reading the completed trials' recordings.
    Read,
    /// Drawing the figures.
    Draw,
}

/// What a report wrote.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Written {
    /// The page.
    pub html: PathBuf,
    /// Every PNG beside it, campaign figures first.
    pub figures: Vec<PathBuf>,
    /// Trials drawn (one figure each).
    pub trials: usize,
    /// Recordings left out.
    pub unreadable: Vec<Unreadable>,
}

/// Writes the report of the campaign in `dir` into `out` (created); `progress(stage, done,
/// of)` as it goes.
pub fn campaign_report(
    dir: &Path,
    out: &Path,
    progress: &mut dyn FnMut(Stage, usize, usize),
) -> Result<Written> {
    let mut facts = CampaignFacts::read(dir, &mut |d, n| progress(Stage::Read, d, n))?;
    let trials_dir = out.join(TRIALS);
    std::fs::create_dir_all(&trials_dir).map_err(io(&trials_dir))?;
    let mut page = Page::default();
    let s = &facts.status;
    page.heading(1, &format!("Campaign {}", s.campaign), None);
    page.paragraph(&format!(
        "{} of {} trials completed, {} skipped, {} remaining; {}.",
        s.completed,
        s.total,
        s.skipped,
        s.remaining,
        s.resume_at
            .as_ref()
            .map_or("nothing left to run".to_string(), |id| format!(
                "a resume starts at {id}"
            ))
    ));
    time_table(&mut page, s);

    let mut figures = Vec::new();
    page.heading(2, "The campaign", None);
    let mut draw = |page: &mut Page, name: &str, caption: &str, f: &dyn Fn(&Path) -> Result<()>| {
        let file = out.join(name);
        f(&file)?;
        let png = std::fs::read(&file).map_err(io(&file))?;
        page.figure(&png, caption, None);
        figures.push(file);
        Ok::<(), ReportError>(())
    };
    draw(
        &mut page,
        "recovery.png",
        "Recovery time by day and slot: how long each trial waited for clean air",
        &|f| campaign::recovery(f, s),
    )?;
    draw(&mut page, "qc.png", "QC per trial and array", &|f| {
        campaign::qc(s).draw(f)
    })?;
    draw(&mut page, "species-by-day.png", "Species by day", &|f| {
        campaign::species_by_day(s).draw(f)
    })?;
    match CellCount::of(&facts) {
        Some(cells) => draw(
            &mut page,
            "coverage.png",
            "Coverage achieved against the plan",
            &|f| cells.table().draw(f),
        )?,
        None => page
            .note("No coverage figure: no completed trial's recording could be read for the rig."),
    }

    page.heading(2, "Trials", None);
    trial_table(&mut page, s, &facts);
    page.heading(2, "Every completed trial", None);
    let drawn: Vec<&TrialStatus> = s
        .trials
        .iter()
        .filter(|t| facts.traces.contains_key(&t.id))
        .collect();
    let mut unsafe_ids = Vec::new();
    let mut trials = 0;
    for (i, t) in drawn.iter().enumerate() {
        progress(Stage::Draw, i, drawn.len());
        let Some(trace) = facts.traces.get(&t.id) else {
            continue;
        };
        // A trial id becomes a file name: plan.json is only as trustworthy as its folder.
        if let Err(e) = scensory_labeling::check_id(&t.id) {
            unsafe_ids.push(Unreadable {
                file: dir.join(t.file.as_deref().unwrap_or_default()),
                reason: format!("trial id: {e}"),
            });
            continue;
        }
        let file = trials_dir.join(format!("{}.png", t.id));
        let title = trial_title(t);
        trial::draw(&file, &title, trace)?;
        let png = std::fs::read(&file).map_err(io(&file))?;
        page.heading(3, &title, Some(&anchor(&t.id)));
        page.figure(
            &png,
            &format!(
                "{}: each array's gas channels against its clean air, the phases shaded",
                t.id
            ),
            None,
        );
        figures.push(file);
        trials += 1;
    }
    progress(Stage::Draw, drawn.len(), drawn.len());
    facts.unreadable.extend(unsafe_ids);
    if !facts.unreadable.is_empty() {
        page.heading(2, "Left out", None);
        for u in &facts.unreadable {
            page.paragraph(&format!("{}: {}", u.file.display(), u.reason));
        }
    }
    let html = out.join(PAGE);
    let tmp = out.join(format!(".{PAGE}.tmp"));
    let text = page.finish(&format!("Campaign {} report", facts.status.campaign));
    if let Err(e) = std::fs::write(&tmp, text).map_err(io(&tmp)) {
        // A full disk leaves no half page behind to fill it further.
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, &html).map_err(io(&html))?;
    Ok(Written {
        html,
        figures,
        trials,
        unreadable: facts.unreadable,
    })
}

fn io(file: &Path) -> impl Fn(std::io::Error) -> ReportError + '_ {
    move |error| ReportError::Io {
        file: file.to_path_buf(),
        error,
    }
}

/// The page anchor of a trial's figure.
fn anchor(id: &str) -> String {
    format!("trial-{id}")
}

/// `d01-s02: day 1, slot 2, x510 (sample x510-a), recovery 6.5 min`.
fn trial_title(t: &TrialStatus) -> String {
    let recovery =
        t.qc.as_ref()
            .and_then(|q| q.recovery_s)
            .map_or(String::new(), |r| format!(", recovery {}", minutes(r)));
    format!(
        "{}: day {}, slot {}, {} (sample {}){recovery}",
        t.id, t.day, t.slot, t.species, t.sample
    )
}

/// Seconds as minutes, one decimal.
fn minutes(s: f64) -> String {
    format!("{:.1} min", s / 60.0)
}

/// Rig time per phase per day and overall, with presenting's share (as `campaign status`).
fn time_table(page: &mut Page, s: &Status) {
    if s.time_overall.trials == 0 {
        return;
    }
    page.heading(2, "Where the rig's time went", None);
    let row = |t: &PhaseTime| {
        let day = t.day_label();
        [
            day,
            t.trials.to_string(),
            minutes(t.purge_s),
            minutes(t.baseline_s),
            minutes(t.load_s),
            minutes(t.present_s),
            minutes(t.unload_s),
            minutes(t.total_s),
            format!("{:.1} %", 100.0 * t.presenting_share),
        ]
        .into_iter()
        .map(|c| (c, None))
        .collect()
    };
    let rows: Vec<Vec<(String, Option<String>)>> = s
        .time_per_day
        .iter()
        .chain([&s.time_overall])
        .map(row)
        .collect();
    page.table(
        &[
            "day",
            "trials",
            "purge",
            "baseline",
            "load",
            "present",
            "unload",
            "total",
            "presenting",
        ],
        &rows,
        1,
    );
    page.note("Rig time of the completed trials per phase: purge = fan on; baseline = waiting for the gate; presenting = the dish through the waypoints, the time a trial is run for.");
}

/// One row per planned trial: its standing and QC, linked to its figure.
fn trial_table(page: &mut Page, s: &Status, facts: &CampaignFacts) {
    let rows: Vec<Vec<(String, Option<String>)>> = s
        .trials
        .iter()
        .map(|t| {
            let q = t.qc.as_ref();
            let link = facts.traces.contains_key(&t.id).then(|| anchor(&t.id));
            let worst = q.map_or("-".into(), |q| format!("{:.1} %", 100.0 * q.completeness()));
            let gaps = q.map_or("-".into(), |q| {
                q.arrays.iter().map(|a| a.gaps).sum::<u64>().to_string()
            });
            let note = match t.state {
                Standing::Completed => t.file.clone().unwrap_or_default(),
                _ => t.reason.clone().unwrap_or_default(),
            };
            vec![
                (t.id.clone(), link),
                (t.species.clone(), None),
                (t.sample.clone(), None),
                (t.state.to_string(), None),
                (t.day.to_string(), None),
                (t.slot.to_string(), None),
                (t.attempts.to_string(), None),
                (
                    q.and_then(|q| q.recovery_s).map_or("-".into(), minutes),
                    None,
                ),
                (q.and_then(|q| q.purge_s).map_or("-".into(), minutes), None),
                (worst, None),
                (gaps, None),
                (note, None),
            ]
        })
        .collect();
    page.table(
        &[
            "trial",
            "species",
            "sample",
            "state",
            "day",
            "slot",
            "tries",
            "recovery",
            "purge",
            "worst array",
            "gaps",
            "recording / reason",
        ],
        &rows,
        4,
    );
    page.note("recovery = end of the last exposure to the gate's pass; purge = of it, with the fan on; worst array = the least complete array's samples against 10 Hz; gaps = skips in the arrays' firmware sequence.");
}

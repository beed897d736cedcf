//! `scensory campaign status`: what a campaign directory holds — done and remaining trials,
//! per-trial QC, where a resume would start, and the rig time per phase per day — read from its
//! plan and journal alone. `scensory campaign report`: the same as pictures, one per trial and
//! four of the campaign, on one HTML page.

use super::plan::duration;
use crate::Outcome;
use crate::cli::{CampaignCommand, ReportArgs, StatusArgs};
use crate::output::json;
use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use scensory_collector::session;
use scensory_report::{Stage, Written};
use scensory_rig::clock::SystemClock;
use std::path::Path;

pub fn run(cmd: CampaignCommand) -> Result<Outcome> {
    match cmd {
        CampaignCommand::Status(args) => status(args),
        CampaignCommand::Report(args) => report(&args),
    }
}

fn report(args: &ReportArgs) -> Result<Outcome> {
    let out = args.out.clone().unwrap_or_else(|| args.dir.join("report"));
    let written = write_report(&args.dir, &out)?;
    if args.json {
        json(&written)?;
    } else {
        say_report(&written)?;
    }
    Ok(if written.unreadable.is_empty() {
        Outcome::Done
    } else {
        Outcome::Failed
    })
}

/// Writes the report of `dir` into `out` with a progress bar per stage.
pub(super) fn write_report(dir: &Path, out: &Path) -> Result<Written> {
    let style = |what: &str| {
        ProgressStyle::with_template(&format!(
            "{what} {{bar:30.cyan/blue}} {{pos}}/{{len}} trials"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
    };
    let read = ProgressBar::new(0).with_style(style("read"));
    let draw = ProgressBar::hidden().with_style(style("draw"));
    let written = scensory_report::campaign_report(dir, out, &mut |stage, done, of| {
        let bar = match stage {
            Stage::Read => &read,
            Stage::Draw => {
                if draw.is_hidden() {
                    read.finish_and_clear();
                    draw.set_draw_target(indicatif::ProgressDrawTarget::stderr());
                }
                &draw
            }
        };
        bar.set_length(of as u64);
        bar.set_position(done as u64);
    });
    read.finish_and_clear();
    draw.finish_and_clear();
    Ok(written?)
}

/// What a report wrote, and what it left out.
pub(super) fn say_report(w: &Written) -> std::io::Result<()> {
    for u in &w.unreadable {
        say!("left out {}: {}", u.file.display(), u.reason)?;
    }
    say!(
        "report: {} ({} figures: {} of the campaign, {} trials; the PNGs beside it)",
        w.html.display(),
        w.figures.len(),
        w.figures.len() - w.trials,
        w.trials
    )
}

/// On the real rig: the day due today, the next collection day, and what is overdue.
fn calendar_lines(c: &session::calendar::Outlook) -> Result<()> {
    let zone = &c.time_zone;
    if let Some(d) = c.due {
        say!(
            "today ({}, {zone}) is day {d}: `collect` without --day runs it",
            c.today
        )?;
    }
    match &c.next {
        Some(n) => say!(
            "next collection day: day {} on {} at {} ({zone}), {} trials",
            n.day,
            n.date,
            n.start,
            n.remaining
        )?,
        None if c.due.is_none() && c.overdue.is_empty() => {}
        None => say!("no collection day after today")?,
    }
    for o in &c.overdue {
        say!("overdue: {}", super::collect::overdue(o))?;
    }
    Ok(())
}

/// Rig time per phase per day, and overall, with presenting's share: what purge length, gate
/// window and dwell cost.
fn time_table(s: &session::Status) -> Result<()> {
    if s.time_overall.trials == 0 {
        return Ok(());
    }
    say!()?;
    say!(
        "{:<5} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
        "day",
        "trials",
        "purge",
        "baseline",
        "load",
        "present",
        "unload",
        "total",
        "presenting"
    )?;
    for t in s.time_per_day.iter().chain([&s.time_overall]) {
        let day = t.day_label();
        say!(
            "{day:<5} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9.1}%",
            t.trials,
            duration(t.purge_s),
            duration(t.baseline_s),
            duration(t.load_s),
            duration(t.present_s),
            duration(t.unload_s),
            duration(t.total_s),
            100.0 * t.presenting_share
        )?;
    }
    let untimed = s.completed - s.time_overall.trials;
    if untimed > 0 {
        say!("({untimed} completed trials were journaled without per-phase times)")?;
    }
    say!(
        "rig time of the completed trials per phase: purge = fan on; baseline = waiting for the gate; presenting = the dish through the waypoints, the time a trial is run for"
    )?;
    Ok(())
}

fn status(args: StatusArgs) -> Result<Outcome> {
    // Today, as the lab's clock on the wall says: where the campaign stands on its calendar.
    let mut s = session::status(&args.dir)?.at(scensory_rig::Clock::now(&SystemClock));
    let damaged = if args.verify {
        session::verify_recordings(&args.dir, &mut s)
    } else {
        0
    };
    let outcome = if damaged == 0 {
        Outcome::Done
    } else {
        Outcome::Failed
    };
    if args.json {
        json(&s)?;
        return Ok(outcome);
    }
    say!(
        "campaign {}: {} of {} trials completed, {} skipped, {} remaining",
        s.campaign,
        s.completed,
        s.total,
        s.skipped,
        s.remaining
    )?;
    match &s.resume_at {
        Some(id) => say!("a resume starts at {id}")?,
        None => say!("nothing left to run")?,
    }
    if let Some(c) = &s.calendar {
        calendar_lines(c)?;
    }
    say!()?;
    say!(
        "{:<9} {:>3} {:>4}  {:<14} {:<12} {:<11} {:>3} {:>9} {:>9} {:>5} {:>6} {:>5} {:>6} {:>5}  file / reason",
        "trial",
        "day",
        "slot",
        "species",
        "sample",
        "state",
        "try",
        "recovery",
        "purge",
        "drift",
        "worst",
        "gaps",
        "range",
        "bad"
    )?;
    for t in &s.trials {
        let (recovery, purge, drift, complete, gaps, range, bad) = t.qc.as_ref().map_or(
            (
                "-".to_string(),
                "-".to_string(),
                "-".to_string(),
                "-".to_string(),
                "-".to_string(),
                "-".to_string(),
                "-".to_string(),
            ),
            |q| {
                (
                    q.recovery_s.map_or("-".into(), duration),
                    q.purge_s.map_or("-".into(), duration),
                    q.day_drift.map_or("-".into(), |d| format!("{d:.2}")),
                    format!("{:.1}%", 100.0 * q.completeness()),
                    q.arrays.iter().map(|a| a.gaps).sum::<u64>().to_string(),
                    q.arrays
                        .iter()
                        .map(|a| a.out_of_range + a.saturated)
                        .sum::<u64>()
                        .to_string(),
                    q.arrays
                        .iter()
                        .map(|a| a.bad_lines)
                        .sum::<u64>()
                        .to_string(),
                )
            },
        );
        let note = match (&t.file, &t.recording) {
            (Some(file), Some(check)) if !check.is_intact() => format!("{file}: {check}"),
            (Some(file), _) => file.clone(),
            (None, _) => t.reason.clone().unwrap_or_default(),
        };
        say!(
            "{:<9} {:>3} {:>4}  {:<14} {:<12} {:<11} {:>3} {:>9} {:>9} {:>5} {:>6} {:>5} {:>6} {:>5}  {note}",
            t.id,
            t.day,
            t.slot,
            t.species,
            t.sample,
            t.state,
            t.attempts,
            recovery,
            purge,
            drift,
            complete,
            gaps,
            range,
            bad
        )?;
    }
    say!()?;
    say!(
        "recovery = end of the last exposure to the gate's pass; purge = of it, with the fan on; drift = the day's clean air at the pass against its first, in offset bounds (the gate allows baseline.drift_budget); worst = the least complete array's samples against 10 Hz; range = out-of-range + saturated values; bad = lines the array links threw away (garbage, bad checksums)"
    )?;
    time_table(&s)?;
    if args.verify {
        let checked = s.trials.iter().filter(|t| t.recording.is_some()).count();
        match damaged {
            0 => say!("all {checked} completed recordings match the journal")?,
            n => say!(
                "{n} of {checked} completed recordings do NOT match the journal: restore them from a backup, or leave them out of dataset builds"
            )?,
        }
    }
    Ok(outcome)
}

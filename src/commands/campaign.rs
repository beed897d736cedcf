//! `scensory campaign status`: what a campaign directory holds — done and remaining trials,
//! per-trial QC, and where a resume would start — read from its plan and journal alone.

use super::plan::duration;
use crate::Outcome;
use crate::cli::{CampaignCommand, StatusArgs};
use crate::output::json;
use anyhow::Result;
use scensory_collector::session;

pub fn run(cmd: CampaignCommand) -> Result<Outcome> {
    match cmd {
        CampaignCommand::Status(args) => status(args),
    }
}

fn status(args: StatusArgs) -> Result<Outcome> {
    let s = session::status(&args.dir)?;
    if args.json {
        json(&s)?;
        return Ok(Outcome::Done);
    }
    println!(
        "campaign {}: {} of {} trials completed, {} skipped, {} remaining",
        s.campaign, s.completed, s.total, s.skipped, s.remaining
    );
    match &s.resume_at {
        Some(id) => println!("a resume starts at {id}"),
        None => println!("nothing left to run"),
    }
    println!();
    println!(
        "{:<9} {:>3} {:>4}  {:<14} {:<12} {:<11} {:>3} {:>9} {:>6} {:>5} {:>6} {:>5}  file / reason",
        "trial",
        "day",
        "slot",
        "species",
        "sample",
        "state",
        "try",
        "recovery",
        "worst",
        "gaps",
        "range",
        "bad"
    );
    for t in &s.trials {
        let (recovery, complete, gaps, range, bad) = t.qc.as_ref().map_or(
            (
                "-".to_string(),
                "-".to_string(),
                "-".to_string(),
                "-".to_string(),
                "-".to_string(),
            ),
            |q| {
                (
                    q.recovery_s.map_or("-".into(), duration),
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
        let note = t
            .file
            .clone()
            .or_else(|| t.reason.clone())
            .unwrap_or_default();
        println!(
            "{:<9} {:>3} {:>4}  {:<14} {:<12} {:<11} {:>3} {:>9} {:>6} {:>5} {:>6} {:>5}  {note}",
            t.id,
            t.day,
            t.slot,
            t.species,
            t.sample,
            t.state,
            t.attempts,
            recovery,
            complete,
            gaps,
            range,
            bad
        );
    }
    println!();
    println!(
        "worst = the least complete array's samples against 10 Hz; range = out-of-range + saturated values; bad = lines the array links threw away (garbage, bad checksums)"
    );
    Ok(Outcome::Done)
}

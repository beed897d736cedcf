//! `scensory demo`: plan and collect the small simulated campaign in simulated time, then say
//! what was written and where.

use super::collect::{outcome, print_summary, run_simulated};
use super::plan::{duration, load_and_plan};
use crate::Outcome;
use crate::cli::DemoArgs;
use anyhow::Result;
use scensory_collector::session::{self, Options};

pub fn run(args: DemoArgs) -> Result<Outcome> {
    let Some((campaign, plan)) = load_and_plan(&args.campaign)? else {
        return Ok(Outcome::Refused);
    };
    println!(
        "plan: campaign {}, {} trials over {} days, every waypoint checked; estimated {} of rig time",
        plan.campaign,
        plan.trials.len(),
        plan.days.len(),
        duration(plan.total_s)
    );
    // Run again on the same folder to finish an interrupted demo.
    let resume = session::Layout::new(&args.out).journal().exists();
    let summary = run_simulated(
        &campaign,
        &plan,
        &args.out,
        None,
        Options { resume, day: None },
        false,
    )?;
    print_summary(&summary);
    let status = session::status(&args.out)?;
    println!();
    println!(
        "{:<9} {:<14} {:<12} {:<10} {:>9}  recording",
        "trial", "species", "sample", "state", "recovery"
    );
    for t in &status.trials {
        let recovery =
            t.qc.as_ref()
                .and_then(|q| q.recovery_s)
                .map_or("-".into(), duration);
        println!(
            "{:<9} {:<14} {:<12} {:<10} {:>9}  {}",
            t.id,
            t.species,
            t.sample,
            t.state,
            recovery,
            t.file.as_deref().unwrap_or("-")
        );
    }
    // The dataset: day 2 held out for test.
    let files = super::dataset::recordings_in(&args.out)?;
    let mut config = scensory_dataset::build::BuildConfig::default();
    config.split.test = scensory_dataset::build::TestSplit::Days { days: vec![2] };
    // Too few trials to hold out whole ones for validation too: a stratified window draw.
    config.split.validation = scensory_dataset::build::Validation::Windows { fraction: 0.2 };
    let created = super::dataset::now_utc();
    let req = scensory_dataset::build::Request {
        recordings: &files,
        name: "demo",
        config: &config,
        parent: scensory_dataset::build::Parent::Latest,
        splits: None,
        strict: false,
        created: &created,
        reader: &scensory_dataset::recording::Recording::read,
    };
    let store = args.out.join("datasets");
    let (version, manifest) = super::dataset::build_with_progress(&req, &store)?;
    println!();
    super::dataset::print_manifest(&version, &manifest);
    let dir = args.out.display();
    println!();
    println!(
        "wrote {dir}/plan.json, {dir}/journal.jsonl, one MCAP file per trial in {dir}/recordings/"
    );
    println!(
        "  and the dataset {} (Parquet: samples/, windows_single/, windows_multi/, splits.json, manifest.json)",
        version.display()
    );
    println!(
        "  open a recording in Foxglove (ROS 2 profile: arrays, arm, dish pose, fan, events, tf)"
    );
    println!("  scensory campaign status {dir}     per-trial QC and where a resume would start");
    Ok(outcome(&summary))
}

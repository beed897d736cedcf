//! `scensory sim calibrate`: a calibration campaign collected on the twin, built into a
//! dataset, and judged figure by figure against sim-physics.md section 7's bands
//! (`scensory_train::calibration`), with the twin's own oracle ceiling beside them.

use super::collect::run_simulated;
use super::plan::load_and_plan;
use crate::Outcome;
use crate::cli::CalibrateArgs;
use crate::output::json;
use anyhow::{Context, Result, anyhow};
use indicatif::{ProgressBar, ProgressStyle};
use scensory_collector::campaign::Campaign;
use scensory_collector::session::{self, Options};
use scensory_train::calibration::{self, Band, Figure, Report, Set};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

/// The campaign calibrated when none is named (the built-in rig is written beside it).
const EXAMPLE_CAMPAIGN: &str = include_str!("../../examples/campaign.toml");
/// Cultures per species on each side of the oracle's Monte Carlo.
const ORACLE_TRIALS: usize = 400;

pub fn run(args: CalibrateArgs) -> Result<Outcome> {
    // The scratch folder lives as long as this function unless --out keeps it.
    let scratch;
    let out: PathBuf = match &args.out {
        Some(dir) => dir.clone(),
        None => {
            scratch = tempfile::tempdir().context("creating a scratch folder")?;
            scratch.path().to_path_buf()
        }
    };
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let file = write_campaign(&args, &out)?;
    let Some((campaign, plan)) = load_and_plan(&file)? else {
        return Ok(Outcome::Refused);
    };
    tell!(
        "calibration campaign: {} trials over {} days on the twin, in {}",
        plan.trials.len(),
        plan.days.len(),
        out.display()
    );
    let folder = out.join("campaign");
    let resume = session::Layout::new(&folder).journal().exists();
    let summary = run_simulated(
        &campaign,
        &plan,
        &folder,
        None,
        Options { resume, day: None },
        false,
    )?;
    if !matches!(summary.ended, session::Ended::Finished) {
        let again = match &args.out {
            Some(_) => "run again with the same --out to resume",
            None => "pass --out DIR to keep a calibration that can be resumed",
        };
        tell!("error: the calibration campaign did not finish; {again}");
        return Ok(Outcome::Incomplete);
    }
    let (version, manifest) = build(&folder, &out)?;
    let set = Set::load(&version, &manifest)?;
    let options = calibration::Options {
        folds: args.folds,
        seed: args.seed,
        confusable: scensory_sim::species::CONFUSABLE.map(String::from).to_vec(),
        ..calibration::Options::default()
    };
    let bar = ProgressBar::new(calibration::STAGES.len() as u64 + 1).with_style(
        ProgressStyle::with_template("calibrate {bar:30.cyan/blue} {pos}/{len}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    // Ctrl-C (which the collection turned into a stop request) ends the judging at its next
    // stage: nothing it computes is written.
    let judged = calibration::calibrate(&set, &manifest.id(), &options, &mut |i| {
        bar.set_position(i as u64);
        bar.set_message(calibration::STAGES[i]);
        if super::collect::stop_requested() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })?;
    let Some(mut report) = judged else {
        bar.finish_and_clear();
        tell!("stopped before the figures were all computed; nothing was judged");
        return Ok(Outcome::Incomplete);
    };
    bar.set_message("oracle");
    report.figures.push(oracle(&campaign, args.seed));
    bar.finish_and_clear();
    if args.json {
        json(&serde_json::json!({ "passed": report.passed(), "report": report }))?;
    } else {
        print(&report)?;
    }
    Ok(if report.passed() {
        Outcome::Done
    } else {
        Outcome::Failed
    })
}

/// Writes the calibration campaign into `out`: the named (or built-in) campaign renamed
/// `calibration`, seeded with `--seed`, with as many days as `--trials` needs, one start time
/// and no pinned trials. The built-in one gets the built-in rig beside it.
fn write_campaign(args: &CalibrateArgs, out: &Path) -> Result<PathBuf> {
    let (text, source) = match &args.campaign {
        Some(path) => (
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?,
            Some(path.as_path()),
        ),
        None => (EXAMPLE_CAMPAIGN.to_string(), None),
    };
    let name = source.map_or("examples/campaign.toml".into(), |p| p.display().to_string());
    let mut doc: toml::Table = toml::from_str(&text).with_context(|| name.clone())?;
    let table = |doc: &mut toml::Table, key: &str| -> Result<toml::Table> {
        match doc.remove(key) {
            Some(toml::Value::Table(t)) => Ok(t),
            None => Ok(toml::Table::new()),
            Some(_) => Err(anyhow!("{name}: `{key}` is not a table")),
        }
    };
    let mut campaign = table(&mut doc, "campaign")?;
    let mut schedule = table(&mut doc, "schedule")?;
    let mut trial = table(&mut doc, "trial")?;
    let per_day = schedule
        .get("trials_per_day")
        .and_then(toml::Value::as_integer)
        .filter(|&n| n > 0)
        .ok_or_else(|| anyhow!("{name}: schedule.trials_per_day must be a positive integer"))?;
    let days = (i64::from(args.trials) + per_day - 1) / per_day;
    let seed = i64::try_from(args.seed).context("--seed must be below 2^63 here")?;
    campaign.insert("name".into(), "calibration".into());
    campaign.insert("seed".into(), seed.into());
    let rig = match source {
        // The rig stays where the user's file names it.
        Some(path) => {
            let folder = match path.parent() {
                Some(p) if !p.as_os_str().is_empty() => p,
                _ => Path::new("."),
            };
            let folder = folder
                .canonicalize()
                .with_context(|| format!("the folder of {}", path.display()))?;
            let named = campaign
                .get("rig")
                .and_then(toml::Value::as_str)
                .ok_or_else(|| anyhow!("{name}: campaign.rig is missing"))?;
            folder.join(named)
        }
        None => {
            let rig = out.join("rig.toml");
            std::fs::write(&rig, super::EXAMPLE_RIG)
                .with_context(|| format!("writing {}", rig.display()))?;
            rig
        }
    };
    campaign.insert("rig".into(), rig.display().to_string().into());
    schedule.insert("days".into(), days.into());
    if let Some(toml::Value::Array(times)) = schedule.get_mut("start_times") {
        times.truncate(1);
    }
    trial.insert("seed".into(), seed.into());
    doc.remove("trials");
    doc.insert("campaign".into(), campaign.into());
    doc.insert("schedule".into(), schedule.into());
    doc.insert("trial".into(), trial.into());
    let file = out.join("calibration.toml");
    let text = format!(
        "# Written by `scensory sim calibrate` from {name}.\n{}",
        toml::to_string(&doc)?
    );
    std::fs::write(&file, text).with_context(|| format!("writing {}", file.display()))?;
    Ok(file)
}

/// Builds the collected recordings into `out/datasets/calibration` (the calibration folds
/// over every split, so the split only has to be a valid one for any number of days).
fn build(folder: &Path, out: &Path) -> Result<(PathBuf, scensory_dataset::store::Manifest)> {
    let files = super::dataset::recordings_in(folder)?;
    let mut config = scensory_dataset::BuildConfig::default();
    config.split.test = scensory_dataset::TestSplit::Fraction { fraction: 0.2 };
    config.split.validation = scensory_dataset::Validation::Windows { fraction: 0.2 };
    let created = super::dataset::now_utc();
    let req = scensory_dataset::BuildRequest {
        recordings: &files,
        name: "calibration",
        config: &config,
        parent: scensory_dataset::Parent::None,
        splits: None,
        policy: Default::default(),
        strict: false,
        created: &created,
        reader: &scensory_dataset::recording::Recording::read,
    };
    super::dataset::build_with_progress(&req, &out.join("datasets"))
}

/// The species oracle on the campaign's twin.
fn oracle(campaign: &Campaign, seed: u64) -> Figure {
    let value = scensory_sim::oracle::oracle_accuracy(&campaign.sim, ORACLE_TRIALS, seed);
    Figure::new(
        "oracle_species",
        "species oracle given the trial mixture",
        "%",
        value.map(|v| 100.0 * v),
        Band::Within { lo: 80.0, hi: 92.0 },
    )
    .floor(20.0)
    .source("sim-physics.md 3.2 and 7: about 80-88 %, over 92 % too easy")
}

fn value(f: &Figure) -> String {
    let digits = if f.unit == "m" { 3 } else { 1 };
    match f.value {
        Some(v) => format!("{v:.digits$}"),
        None => "none".into(),
    }
}

fn print(r: &Report) -> std::io::Result<()> {
    say!(
        "calibration of {}: {} trials, {} of {} single-array and {} of {} six-array windows, {} trial-grouped folds",
        r.dataset,
        r.trials,
        r.windows_single[0],
        r.windows_single[1],
        r.windows_multi[0],
        r.windows_multi[1],
        r.options.folds
    )?;
    say!()?;
    say!(
        "{:<46} {:>8} {:>5} {:>14} {:>8}  {:<5} band from",
        "figure",
        "value",
        "unit",
        "band",
        "floor",
        "check"
    )?;
    for f in &r.figures {
        let digits = if f.unit == "m" { 3 } else { 1 };
        let check = match (f.band, f.pass()) {
            (Band::Reported, _) => "",
            (_, true) => "PASS",
            (_, false) => "FAIL",
        };
        let floor = f.floor.map_or(String::new(), |v| format!("{v:.digits$}"));
        say!(
            "{:<46} {:>8} {:>5} {:>14} {:>8}  {:<5} {}",
            f.label,
            value(f),
            f.unit,
            format!("{:.digits$}", f.band),
            floor,
            check,
            f.source
        )?;
    }
    say!()?;
    say!("single-array species confusion (%, rows true, columns predicted):")?;
    let c = &r.confusion;
    let head: String = c.classes.iter().map(|n| format!(" {n:>12}")).collect();
    say!("{:<12}{head}", "")?;
    for (name, row) in c.classes.iter().zip(&c.rows) {
        let cells: String = row.iter().map(|v| format!(" {v:>12.1}")).collect();
        say!("{name:<12}{cells}")?;
    }
    let failed: Vec<&str> = r
        .figures
        .iter()
        .filter(|f| !f.pass())
        .map(|f| f.key.as_str())
        .collect();
    say!()?;
    if failed.is_empty() {
        say!("every figure is inside its band")
    } else {
        say!(
            "{} outside their bands: {}",
            failed.len(),
            failed.join(", ")
        )
    }
}

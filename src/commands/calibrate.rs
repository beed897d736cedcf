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
use scensory_dataset::recording::Recording;
use scensory_dataset::store::{MANIFEST_FILE, Manifest, Store};
use scensory_sim::SimConfig;
use scensory_train::calibration::{self, Band, Figure, Marginals, Report, Set};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

/// The campaign calibrated when none is named (the built-in rig is written beside it).
const EXAMPLE_CAMPAIGN: &str = include_str!("../../examples/campaign.toml");
/// The rig file written beside a calibration campaign.
const RIG_FILE: &str = "rig.toml";
/// Cultures per species on each side of the oracle's Monte Carlo.
const ORACLE_TRIALS: usize = 400;

pub fn run(args: CalibrateArgs) -> Result<Outcome> {
    let lab = args.against.as_deref().map(Lab::open).transpose()?;
    // The scratch folder lives as long as this function unless --out keeps it.
    let (out, _scratch) = out_folder(args.out.as_deref())?;
    let spec = Spec {
        campaign: args.campaign.as_deref(),
        trials: args.trials,
        seed: args.seed,
        rig: lab.as_ref().map(|l| l.rig_toml.as_str()),
        sim: None,
    };
    let twin = match collect_and_build(&spec, &out, args.out.is_some())? {
        Ran::Built(twin) => twin,
        Ran::Stopped(outcome) => return Ok(outcome),
    };
    let set = Set::load(&twin.version, &twin.manifest)?;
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
    let judged = calibration::calibrate(&set, &twin.manifest.id(), &options, &mut |i| {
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
    report.figures.push(oracle(&twin.campaign, args.seed));
    bar.finish_and_clear();
    if args.json {
        json(&serde_json::json!({
            "passed": report.passed(),
            "report": report,
            "against": lab.as_ref().map(|l| serde_json::json!({
                "dataset": l.id,
                "marginals": l.marginals,
            })),
        }))?;
    } else {
        print(&report)?;
        if let Some(lab) = &lab {
            say!()?;
            side_by_side(
                &lab.id,
                &lab.marginals,
                &[("twin", report.marginals.as_ref())],
            )?;
        }
    }
    Ok(if report.passed() {
        Outcome::Done
    } else {
        Outcome::Failed
    })
}

/// `--out`, or a scratch folder (removed when the second value drops) where there is none.
pub(crate) fn out_folder(out: Option<&Path>) -> Result<(PathBuf, Option<tempfile::TempDir>)> {
    match out {
        Some(dir) => Ok((dir.to_path_buf(), None)),
        None => {
            let scratch = tempfile::tempdir().context("creating a scratch folder")?;
            Ok((scratch.path().to_path_buf(), Some(scratch)))
        }
    }
}

/// A lab's dataset version set beside the twin (`--against STORE/NAME@vN`): its marginals and
/// the rig file its recordings were made on.
pub(crate) struct Lab {
    /// `NAME@vN`.
    pub id: String,
    pub marginals: Marginals,
    /// The `rig.toml` attached to the version's first recording.
    pub rig_toml: String,
}

impl Lab {
    pub(crate) fn open(arg: &str) -> Result<Self> {
        let (store, r) = super::train::split_dataset("--against", arg)?;
        let (_, dir) = Store::new(&store).resolve(&r)?;
        let manifest = Manifest::load(&dir.join(MANIFEST_FILE))?;
        let id = manifest.id();
        let marginals = calibration::set::read_marginals(&dir, &manifest)?
            .ok_or_else(|| anyhow!("{id}: no presented samples to measure"))?;
        let source = manifest
            .sources
            .iter()
            .find(|s| !s.path.is_empty())
            .ok_or_else(|| anyhow!("{id}: the manifest names no recording paths (built before they were recorded); rebuild it to use it here"))?;
        let path = Path::new(&source.path);
        let rig = Recording::attachment(path, "rig.toml")
            .with_context(|| format!("{id}: reading the rig its recordings were made on"))?
            .ok_or_else(|| anyhow!("{}: no rig.toml attached", path.display()))?;
        let rig_toml = String::from_utf8(rig)
            .map_err(|_| anyhow!("{}: the attached rig.toml is not UTF-8", path.display()))?;
        Ok(Self {
            id,
            marginals,
            rig_toml,
        })
    }
}

/// A calibration campaign: which campaign file (the built-in one if none), how many trials,
/// the seed, and what replaces the file's own rig and `[sim]`.
pub(crate) struct Spec<'a> {
    pub campaign: Option<&'a Path>,
    pub trials: u32,
    pub seed: u64,
    /// A rig file's text to run on instead of the campaign's.
    pub rig: Option<&'a str>,
    /// The twin's configuration instead of the campaign's `[sim]`.
    pub sim: Option<&'a SimConfig>,
}

/// A calibration campaign collected and built.
pub(crate) struct Twin {
    pub campaign: Campaign,
    /// The version's folder and manifest.
    pub version: PathBuf,
    pub manifest: Manifest,
}

/// How [`collect_and_build`] ended.
pub(crate) enum Ran {
    Built(Box<Twin>),
    /// Refused (a bad campaign) or stopped before the end: the command's outcome.
    Stopped(Outcome),
}

/// Writes the calibration campaign of `spec` into `out`, collects it on the twin into
/// `out/campaign` (resuming what an earlier run left there) and builds it into
/// `out/datasets/calibration`. `kept`: `out` outlives the command (the resume advice says so).
pub(crate) fn collect_and_build(spec: &Spec, out: &Path, kept: bool) -> Result<Ran> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let file = write_campaign(spec, out)?;
    let Some((campaign, plan)) = load_and_plan(&file, None)? else {
        return Ok(Ran::Stopped(Outcome::Refused));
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
        Options {
            resume,
            ..Options::default()
        },
        false,
    )?;
    if !matches!(summary.ended, session::Ended::Finished) {
        let again = if kept {
            "run again with the same --out to resume"
        } else {
            "pass --out DIR to keep a calibration that can be resumed"
        };
        tell!("error: the calibration campaign did not finish; {again}");
        return Ok(Ran::Stopped(Outcome::Incomplete));
    }
    let (version, manifest) = build(&folder, out)?;
    Ok(Ran::Built(Box::new(Twin {
        campaign,
        version,
        manifest,
    })))
}

/// Writes the calibration campaign into `out`: the named (or built-in) campaign renamed
/// `calibration`, seeded with `--seed`, with as many days as `--trials` needs, one start time
/// and no pinned trials. The built-in one, or a replacement rig, is written beside it.
fn write_campaign(spec: &Spec, out: &Path) -> Result<PathBuf> {
    let (text, source) = match spec.campaign {
        Some(path) => (
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?,
            Some(path),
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
    let days = (i64::from(spec.trials) + per_day - 1) / per_day;
    let seed = i64::try_from(spec.seed).context("--seed must be below 2^63 here")?;
    campaign.insert("name".into(), "calibration".into());
    campaign.insert("seed".into(), seed.into());
    let rig = match (spec.rig, source) {
        (Some(text), _) => write_rig(out, text)?,
        // The rig stays where the user's file names it.
        (None, Some(path)) => {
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
        (None, None) => write_rig(out, super::EXAMPLE_RIG)?,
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
    if let Some(sim) = spec.sim {
        doc.insert("sim".into(), toml::Value::try_from(sim)?);
    }
    let file = out.join("calibration.toml");
    let text = format!(
        "# Written by `scensory sim calibrate` from {name}.\n{}",
        toml::to_string(&doc)?
    );
    std::fs::write(&file, text).with_context(|| format!("writing {}", file.display()))?;
    Ok(file)
}

/// Writes a rig file beside the calibration campaign; its name, which the campaign resolves
/// from its own folder.
fn write_rig(out: &Path, text: &str) -> Result<PathBuf> {
    let rig = out.join(RIG_FILE);
    std::fs::write(&rig, text).with_context(|| format!("writing {}", rig.display()))?;
    Ok(PathBuf::from(RIG_FILE))
}

/// Builds the collected recordings into `out/datasets/calibration` (the calibration folds
/// over every split, so the split only has to be a valid one for any number of days).
fn build(folder: &Path, out: &Path) -> Result<(PathBuf, Manifest)> {
    let files = super::dataset::recordings_in(folder)?;
    let mut config = scensory_dataset::BuildConfig::default();
    config.split.test = scensory_dataset::TestSplit::Fraction { fraction: 0.2 };
    config.split.validation = scensory_dataset::Validation::Windows { fraction: 0.2 };
    let store = out.join("datasets");
    // A rerun on a kept --out judges the version it built, rather than publishing its twin.
    if let Some((dir, manifest)) = Store::new(&store).built_from(NAME, &files, &config)? {
        tell!(
            "{NAME}@v{} is already built from these {} recordings: judging it again",
            manifest.version,
            files.len()
        );
        return Ok((dir, manifest));
    }
    let created = super::dataset::now_utc();
    let req = scensory_dataset::BuildRequest {
        recordings: &files,
        name: NAME,
        config: &config,
        parent: scensory_dataset::Parent::None,
        splits: None,
        policy: Default::default(),
        strict: false,
        created: &created,
        reader: &Recording::read,
    };
    super::dataset::build_with_progress(&req, &store)
}

/// The calibration's dataset in `out/datasets`.
const NAME: &str = "calibration";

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

/// Decimals a figure is shown with: three for metres and for values below one.
fn digits(f: &Figure) -> usize {
    match f.value {
        _ if f.unit == "m" => 3,
        Some(v) if v.abs() < 1.0 => 3,
        _ => 1,
    }
}

fn value(f: &Figure) -> String {
    let digits = digits(f);
    match f.value {
        Some(v) => format!("{v:.digits$}"),
        None => "none".into(),
    }
}

/// `v` with three significant decimals below ten, one above.
pub(crate) fn shown(v: Option<f64>) -> String {
    match v {
        Some(v) if v.abs() < 10.0 => format!("{v:.3}"),
        Some(v) => format!("{v:.1}"),
        None => "none".into(),
    }
}

/// The lab's marginals beside the twin's: one column per twin, then the last one's ratio to
/// the lab's.
pub(crate) fn side_by_side(
    lab_id: &str,
    lab: &Marginals,
    twins: &[(&str, Option<&Marginals>)],
) -> std::io::Result<()> {
    let head: String = twins.iter().map(|(n, _)| format!(" {n:>12}")).collect();
    say!("{:<12} {:>12}{head} {:>9}", "marginal", lab_id, "last/lab")?;
    for (i, (key, l)) in lab.entries().into_iter().enumerate() {
        let values: Vec<Option<f64>> = twins
            .iter()
            .map(|(_, m)| m.and_then(|m| m.entries()[i].1))
            .collect();
        let cells: String = values
            .iter()
            .map(|v| format!(" {:>12}", shown(*v)))
            .collect();
        let ratio = match (values.last().copied().flatten(), l) {
            (Some(t), Some(l)) if l != 0.0 => format!("{:.2}", t / l),
            _ => String::new(),
        };
        say!("{key:<12} {:>12}{cells} {ratio:>9}", shown(l))?;
    }
    Ok(())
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
        "{:<46} {:>8} {:>11} {:>5} {:>14} {:>8}  {:<5} band from",
        "figure",
        "value",
        "95 % trials",
        "unit",
        "band",
        "floor",
        "check"
    )?;
    for f in &r.figures {
        let digits = digits(f);
        let check = match (f.band, f.pass()) {
            (Band::Reported, _) => "",
            (_, true) => "PASS",
            (_, false) => "FAIL",
        };
        let floor = f.floor.map_or(String::new(), |v| format!("{v:.digits$}"));
        let interval = f
            .interval
            .map_or(String::new(), |[lo, hi]| format!("{lo:.1}-{hi:.1}"));
        say!(
            "{:<46} {:>8} {:>11} {:>5} {:>14} {:>8}  {:<5} {}",
            f.label,
            value(f),
            interval,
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

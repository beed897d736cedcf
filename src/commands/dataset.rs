//! `scensory dataset build | list | show | diff | verify`: recordings -> the next version of a
//! dataset in the store (progress bars per pass, a summary of rows, splits and skipped files),
//! and the store's versions shown, compared and re-hashed.

use crate::Outcome;
use crate::cli::{
    DatasetBuildArgs, DatasetCommand, DatasetShowArgs, DiffArgs, ShowArgs, StoreArgs, ValidateBy,
};
use crate::output::json;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use scensory_collector::campaign::Date;
use scensory_dataset::store::{SpeciesCells, Store, short_blake3};
use scensory_dataset::{
    BuildConfig, BuildEvent, BuildRequest as Request, Manifest, Parent, ReRecorded, RuleFlags,
    Split, SplitPolicy, SplitsFile, Table, TestSplit,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub fn run(cmd: DatasetCommand) -> Result<Outcome> {
    match cmd {
        DatasetCommand::Build(args) => build_cmd(*args),
        DatasetCommand::List(args) => list(&args),
        DatasetCommand::Show(args) => show(&args),
        DatasetCommand::Diff(args) => diff(&args),
        DatasetCommand::Verify(args) => verify(&args),
    }
}

/// The deepest folder searched for recordings below a `--recordings` folder.
const MAX_DEPTH: usize = 16;

/// The trial recordings under `path`, sorted: one file; a campaign directory's `recordings/`
/// (finished trials only: aborted and skipped ones live in its subfolders); or any other
/// folder, searched for `.mcap` files at any depth (so a folder of campaigns, or of ROS 2 bag
/// folders, `name/name_0.mcap` beside `metadata.yaml`). A bag in SQLite storage (`.db3`) is
/// an error saying so, rather than a silent omission. Symbolic links to folders are not
/// followed (no loops).
pub(super) fn recordings_in(path: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    if path.is_file() {
        out.push(path.to_path_buf());
    } else if path.join("recordings").is_dir() {
        let dir = path.join("recordings");
        for e in std::fs::read_dir(&dir).with_context(|| format!("{}", dir.display()))? {
            let p = e.with_context(|| format!("{}", dir.display()))?.path();
            if p.is_file() && p.extension().is_some_and(|x| x == "mcap") {
                out.push(p);
            }
        }
    } else {
        let mut db3 = Vec::new();
        walk(path, 0, &mut out, &mut db3)?;
        if let Some(first) = db3.first() {
            anyhow::bail!(
                "{}: a ROS 2 bag in SQLite storage (.db3{}), which this build does not read; convert it to MCAP storage (`ros2 bag convert`, or the `rosbags-convert` tool) and build from that",
                first.display(),
                if db3.len() > 1 {
                    format!(", and {} more", db3.len() - 1)
                } else {
                    String::new()
                }
            );
        }
    }
    out.sort();
    Ok(out)
}

/// Adds the `.mcap` files under `dir` to `out` (and `.db3` files to `db3`), recursing into
/// campaign folders through [`recordings_in`]'s rule for them.
fn walk(dir: &Path, depth: usize, out: &mut Vec<PathBuf>, db3: &mut Vec<PathBuf>) -> Result<()> {
    anyhow::ensure!(
        depth <= MAX_DEPTH,
        "{}: more than {MAX_DEPTH} folders deep below --recordings",
        dir.display()
    );
    let mut entries = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("{}", dir.display()))? {
        entries.push(e.with_context(|| format!("{}", dir.display()))?);
    }
    for e in entries {
        let p = e.path();
        let kind = e.file_type().with_context(|| format!("{}", p.display()))?;
        if kind.is_dir() {
            if p.join("recordings").is_dir() {
                out.extend(recordings_in(&p)?);
            } else {
                walk(&p, depth + 1, out, db3)?;
            }
        } else if p.is_file() {
            match p.extension().and_then(|x| x.to_str()) {
                Some("mcap") => out.push(p),
                Some("db3") => db3.push(p),
                _ => {}
            }
        }
    }
    Ok(())
}

/// Now, as `YYYY-MM-DDTHH:MM:SSZ` (the manifest's creation stamp; the only wall-clock read).
pub(super) fn now_utc() -> String {
    let s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let date = Date::from_days_since_epoch((s / 86_400) as i64)
        .map(|d| d.to_string())
        .unwrap_or_default();
    let t = s % 86_400;
    format!("{date}T{:02}:{:02}:{:02}Z", t / 3600, t / 60 % 60, t % 60)
}

/// Builds with progress bars (one per pass); returns the version folder and manifest.
pub(super) fn build_with_progress(req: &Request<'_>, store: &Path) -> Result<(PathBuf, Manifest)> {
    let style = |what: &str| {
        ProgressStyle::with_template(&format!(
            "{what} {{bar:30.cyan/blue}} {{pos}}/{{len}} trials  {{msg}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
    };
    let read = ProgressBar::new(req.recordings.len() as u64).with_style(style("read "));
    let write = ProgressBar::hidden().with_style(style("write"));
    let out = scensory_dataset::build(req, &Store::new(store), &|e| match e {
        BuildEvent::TookOverLock { lock, holder } => {
            read.suspend(|| {
                tell!(
                    "note: took over {} from process {holder}, which no longer runs (a build that was killed)",
                    lock.display()
                )
            });
        }
        BuildEvent::DamagedVersion { version, reason } => {
            read.suspend(|| tell!("warning: {version} is damaged, so not the parent: {reason}"));
        }
        BuildEvent::Read { file } => {
            read.inc(1);
            read.set_message(file.display().to_string());
        }
        BuildEvent::Skipped { file, reason } => {
            read.inc(1);
            read.suspend(|| tell!("skipped {}: {reason}", file.display()));
        }
        BuildEvent::Warning { message } => {
            read.suspend(|| tell!("warning: {message}"));
        }
        BuildEvent::Note { trial_id, message } => {
            read.suspend(|| tell!("note {trial_id}: {message}"));
        }
        BuildEvent::Wrote { trial_id } => {
            if write.is_hidden() {
                read.finish_and_clear();
                write.set_draw_target(indicatif::ProgressDrawTarget::stderr());
                write.set_length(read.position());
            }
            write.inc(1);
            write.set_message(trial_id);
        }
    });
    read.finish_and_clear();
    write.finish_and_clear();
    Ok(out?)
}

/// Prints the version's trials and rows per split.
pub(super) fn print_manifest(dir: &Path, m: &Manifest) -> std::io::Result<()> {
    say!(
        "{} v{}: {} trials -> {}{}",
        m.name,
        m.version,
        m.sources.len(),
        dir.display(),
        m.parent
            .as_ref()
            .map_or(String::new(), |p| format!(" (splits kept from {p})"))
    )?;
    say!(
        "  {:<10} {:>6} {:>9} {:>8} {:>8}  bins (single)",
        "split",
        "trials",
        "samples",
        "single",
        "multi"
    )?;
    for split in Split::ALL {
        let trials = m.splits.values().filter(|s| **s == split).count();
        let bins = m
            .bins
            .get(&Table::WindowsSingle)
            .and_then(|b| b.get(&split))
            .copied()
            .unwrap_or_default();
        say!(
            "  {:<10} {trials:>6} {:>9} {:>8} {:>8}  {bins:?}",
            split.as_str(),
            m.rows_of(Table::Samples, split),
            m.rows_of(Table::WindowsSingle, split),
            m.rows_of(Table::WindowsMulti, split),
        )?;
    }
    for s in &m.sources {
        for (id, why) in &s.unusable_arrays {
            say!("  {}: array {id} left out: {why}", s.trial_id)?;
        }
        if let Some(why) = &s.multi_missing {
            say!("  {}: no multi-array windows ({why})", s.trial_id)?;
        }
    }
    for s in &m.skipped {
        say!("  skipped {}: {}", s.file, s.reason)?;
    }
    Ok(())
}

/// The configuration (the file's, or the defaults, with `--stride` over it) and the split
/// policy: the rule starts from the parent's unless the file sets `[split]`, the split flags
/// set their parts over it, and `--keep-split` / `--redraw-split` settle re-recorded trials.
fn config_of(args: &DatasetBuildArgs) -> Result<(BuildConfig, SplitPolicy)> {
    let (mut c, sets_split) = match &args.config {
        Some(path) => BuildConfig::load_telling_split(path)?,
        None => (BuildConfig::default(), false),
    };
    if let Some(stride) = args.stride {
        c.windows.stride = stride as usize;
    }
    let problems = c.check();
    anyhow::ensure!(problems.is_empty(), "{}", problems.join("\n"));
    let test = if !args.test_days.is_empty() {
        Some(TestSplit::Days {
            days: args.test_days.clone(),
        })
    } else if !args.test_trials.is_empty() {
        Some(TestSplit::Trials {
            trials: args.test_trials.clone(),
        })
    } else {
        args.test_fraction
            .map(|fraction| TestSplit::Fraction { fraction })
    };
    let policy = SplitPolicy {
        inherit_rule: !sets_split,
        flags: RuleFlags {
            test,
            validate_by_windows: args.validate_by.map(|b| b == ValidateBy::Windows),
            validation_fraction: args.validation_fraction,
            seed: args.seed,
        },
        rerecorded: if args.keep_split {
            ReRecorded::KeepSplit
        } else if args.redraw_split {
            ReRecorded::Redraw
        } else {
            ReRecorded::Refuse
        },
    };
    Ok((c, policy))
}

fn build_cmd(args: DatasetBuildArgs) -> Result<Outcome> {
    let mut files = Vec::new();
    for p in &args.recordings {
        files.extend(recordings_in(p)?);
    }
    if files.is_empty() {
        anyhow::bail!("no .mcap recordings under the given --recordings");
    }
    let (config, policy) = config_of(&args)?;
    let splits = args.splits.as_deref().map(SplitsFile::load).transpose()?;
    let parent = match (&args.parent, args.no_parent) {
        (Some(r), _) => Parent::Version(r.clone()),
        (None, true) => Parent::None,
        (None, false) => Parent::Latest,
    };
    let created = now_utc();
    let import = super::recording_reader(args.topic_map.as_deref(), args.rig.clone())?;
    let req = Request {
        recordings: &files,
        name: &args.name,
        config: &config,
        parent,
        splits: splits.as_ref(),
        policy,
        strict: args.strict,
        created: &created,
        reader: &import,
    };
    let (dir, manifest) = build_with_progress(&req, &args.store)?;
    if args.json {
        json(&manifest)?;
    } else {
        print_manifest(&dir, &manifest)?;
    }
    Ok(if manifest.sources.is_empty() {
        Outcome::Refused
    } else {
        Outcome::Done
    })
}

fn list(args: &StoreArgs) -> Result<Outcome> {
    let store = Store::new(&args.store);
    let mut rows = Vec::new();
    let mut damaged = Vec::new();
    for name in store.datasets()? {
        for v in store.versions(&name)? {
            let r = scensory_dataset::store::DatasetRef::new(&name, Some(v));
            // One damaged version is listed as such; it does not hide the others.
            match store.manifest(&r) {
                Ok(m) => rows.push(m),
                Err(e) => damaged.push((r.to_string(), e.to_string())),
            }
        }
    }
    if args.json {
        let out: Vec<serde_json::Value> = rows
            .iter()
            .map(|m| {
                serde_json::json!({
                    "version": m.id(), "parent": m.parent, "created": m.created,
                    "trials": m.sources.len(), "rows": m.rows,
                })
            })
            .chain(
                damaged
                    .iter()
                    .map(|(v, why)| serde_json::json!({ "version": v, "damaged": why })),
            )
            .collect();
        json(&out)?;
        return Ok(Outcome::Done);
    }
    if rows.is_empty() && damaged.is_empty() {
        say!("no datasets in {}", args.store.display())?;
    }
    say!(
        "{:<20} {:<20} {:>6} {:>9} {:>9} {:>8}  parent",
        "version",
        "created",
        "trials",
        "samples",
        "single",
        "multi"
    )?;
    for m in &rows {
        let total = |t: Table| Split::ALL.iter().map(|s| m.rows_of(t, *s)).sum::<u64>();
        say!(
            "{:<20} {:<20} {:>6} {:>9} {:>9} {:>8}  {}",
            m.id(),
            m.created,
            m.sources.len(),
            total(Table::Samples),
            total(Table::WindowsSingle),
            total(Table::WindowsMulti),
            m.parent.as_deref().unwrap_or("-")
        )?;
    }
    for (version, why) in &damaged {
        say!("{version:<20} damaged: {why}")?;
    }
    Ok(Outcome::Done)
}

fn show(show: &DatasetShowArgs) -> Result<Outcome> {
    let args = &show.version;
    let store = Store::new(&args.store.store);
    let (_, dir) = store.resolve(&args.dataset)?;
    let m = store.manifest(&args.dataset)?;
    let plots = match &show.plots {
        Some(out) => scensory_report::balance::plots(&m, out)?,
        None => Vec::new(),
    };
    if show.plots.is_some() && plots.is_empty() {
        tell!(
            "note: {}@v{} was built before windows were counted per cell: no balance to draw",
            m.name,
            m.version
        );
    }
    if args.store.json {
        json(&m)?;
        return Ok(Outcome::Done);
    }
    print_manifest(&dir, &m)?;
    say!("  created {}, {}", m.created, m.tool)?;
    say!("  split rule: {}", m.split_rule)?;
    let width = |f: &dyn Fn(&scensory_dataset::store::Source) -> usize, min: usize| {
        m.sources.iter().map(f).max().unwrap_or(0).max(min)
    };
    let tw = width(&|s| s.trial_id.len(), 5);
    let cw = width(&|s| s.campaign.as_deref().map_or(1, str::len), 8);
    say!(
        "  {:<tw$} {:<cw$} {:<8} {:<10} {:<10} {:>7} {:>7} {:>6}  single kept/candidates per array",
        "trial",
        "campaign",
        "species",
        "split",
        "from",
        "samples",
        "single",
        "multi"
    )?;
    for s in &m.sources {
        let per_array: Vec<String> = s
            .filters
            .iter()
            .map(|(a, c)| format!("a{a} {}/{}", c.kept, c.candidates))
            .collect();
        say!(
            "  {:<tw$} {:<cw$} {:<8} {:<10} {:<10} {:>7} {:>7} {:>6}  {}",
            s.trial_id,
            s.campaign.as_deref().unwrap_or("-"),
            s.species,
            s.split.as_str(),
            origin_word(s.split_from),
            s.samples,
            s.windows_single,
            s.windows_multi,
            per_array.join(", ")
        )?;
    }
    let shift: Vec<String> = m.shift.iter().map(|v| format!("{v:.4}")).collect();
    say!("  shift (gas channels): [{}]", shift.join(", "))?;
    show_coverage(&m)?;
    for p in &plots {
        say!("  drew {}", p.display())?;
    }
    Ok(Outcome::Done)
}

/// The training windows (train and validation) per coverage cell: the multi-array windows per
/// testbed bin for each species, and each array's single-array windows per bin and band slice
/// over all species. A version built before the cells were counted shows nothing.
fn show_coverage(m: &Manifest) -> Result<()> {
    let mut per_species: BTreeMap<&str, SpeciesCells> = BTreeMap::new();
    for (split, by) in &m.coverage {
        if *split == Split::Test {
            continue;
        }
        for (species, cells) in by {
            per_species.entry(species).or_default().add(cells);
        }
    }
    if per_species.is_empty() {
        return Ok(());
    }
    let mut all = SpeciesCells::default();
    for cells in per_species.values() {
        all.add(cells);
    }
    let width = per_species
        .keys()
        .map(|s| s.len())
        .max()
        .unwrap_or(7)
        .max(7);
    let row = |v: &[u64]| v.iter().map(|n| format!(" {n:>6}")).collect::<String>();
    say!("  training windows (train + validation) per coverage cell")?;
    say!(
        "    {:<width$} {:>6} {:>6} {:>6} {:>6}   multi-array, per testbed bin",
        "species",
        "BL",
        "FL",
        "BR",
        "FR"
    )?;
    for (species, cells) in &per_species {
        say!("    {species:<width$}{}", row(&cells.testbed_bins))?;
    }
    say!(
        "    {:<width$} {:>6} {:>6} {:>6} {:>6}   single-array per bin | per band slice",
        "array",
        "BL",
        "FL",
        "BR",
        "FR"
    )?;
    for (id, a) in &all.arrays {
        say!(
            "    {:<width$}{} |{}",
            format!("a{id}"),
            row(&a.bins),
            row(&a.slices)
        )?;
    }
    Ok(())
}

/// How `show` names where a trial's split came from.
fn origin_word(o: scensory_dataset::Origin) -> &'static str {
    match o {
        scensory_dataset::Origin::Rule => "rule",
        scensory_dataset::Origin::Parent => "parent",
        scensory_dataset::Origin::SplitsFile => "splitsfile",
        scensory_dataset::Origin::KeptSplit => "kept",
    }
}

fn diff(args: &DiffArgs) -> Result<Outcome> {
    let store = Store::new(&args.store.store);
    let (a, b) = (store.manifest(&args.from)?, store.manifest(&args.to)?);
    let d = a.diff(&b);
    if args.store.json {
        json(&d)?;
        return Ok(Outcome::Done);
    }
    say!("{} -> {}", d.from, d.to)?;
    let list = |v: &[String]| {
        if v.is_empty() {
            "none".to_string()
        } else {
            v.join(", ")
        }
    };
    say!("  trials added ({}): {}", d.added.len(), list(&d.added))?;
    say!(
        "  trials removed ({}): {}",
        d.removed.len(),
        list(&d.removed)
    )?;
    for r in &d.renamed {
        say!("  renamed (same recording): {} -> {}", r.from, r.to)?;
    }
    say!(
        "  recordings changed ({}){}",
        d.content_changes.len(),
        if d.content_changes.is_empty() {
            ": none"
        } else {
            ":"
        }
    )?;
    for c in &d.content_changes {
        let at = |p: &str| {
            if p.is_empty() {
                String::new()
            } else {
                format!(" ({p})")
            }
        };
        say!(
            "    {}: blake3 {}{} -> {}{}",
            c.trial,
            short_blake3(&c.from),
            at(&c.from_path),
            short_blake3(&c.to),
            at(&c.to_path)
        )?;
    }
    say!(
        "  campaigns added ({}): {}",
        d.campaigns_added.len(),
        list(&d.campaigns_added)
    )?;
    if !d.campaigns_removed.is_empty() {
        say!(
            "  campaigns removed ({}): {}",
            d.campaigns_removed.len(),
            list(&d.campaigns_removed)
        )?;
    }
    say!("  split rule of {}: {}", d.to, d.split_rule)?;
    if d.split_changes.is_empty() {
        say!("  split changes: none")?;
    }
    for c in &d.split_changes {
        say!("  split of {}: {} -> {}", c.trial, c.from, c.to)?;
    }
    if d.config_changes.is_empty() {
        say!("  config changes: none")?;
    }
    for c in &d.config_changes {
        say!(
            "  config {}: {} -> {}",
            c.key,
            c.from.as_deref().unwrap_or("(unset)"),
            c.to.as_deref().unwrap_or("(unset)")
        )?;
    }
    say!(
        "  {:<15} {:<10} {:>9} {:>9} {:>9}",
        "table",
        "split",
        "from",
        "to",
        "delta"
    )?;
    for r in &d.rows {
        say!(
            "  {:<15} {:<10} {:>9} {:>9} {:>+9}",
            r.table,
            r.split.as_str(),
            r.from,
            r.to,
            r.to as i64 - r.from as i64
        )?;
    }
    Ok(Outcome::Done)
}

fn verify(args: &ShowArgs) -> Result<Outcome> {
    let v = Store::new(&args.store.store).verify(&args.dataset)?;
    if args.store.json {
        json(&v)?;
    } else if v.problems.is_empty() {
        say!("{}: all {} files match the manifest", v.version, v.checked)?;
    } else {
        say!(
            "{}: {} of {} files fail verification",
            v.version,
            v.problems.len(),
            v.checked
        )?;
        for p in &v.problems {
            say!("  {p}")?;
        }
    }
    Ok(if v.problems.is_empty() {
        Outcome::Done
    } else {
        Outcome::Failed
    })
}

//! Dataset build throughput on a simulated campaign of more than 50 trial-hours
//! (`benches/campaign-50h.toml`), side by side, in the same run, with its floor (merely reading
//! and decompressing every message of the same recordings with the `mcap` crate, on as many
//! threads as the build) and with the pandas + scipy implementation of the same steps
//! (`benches/reference_pipeline.py`): samples/s, MB/s of recordings, peak memory, and both
//! ratios (budgets: the build within 2x its floor, at least 50x the reference). Beside them the
//! output's own floor: the version's Parquet files, read back into memory untimed, written
//! again with the build's writer (`parquet_writer`) on as many threads; reading the input and
//! writing the output are what no build can skip.
//!
//! Run: `cargo bench --bench dataset_build`. The first run simulates the campaign (a few
//! minutes; kept in target/bench-campaign-50h/). Set `SCENSORY_BENCH_NO_REFERENCE=1` to skip
//! the Python side (it needs numpy, pandas, scipy, pyarrow, mcap, mcap-ros2-support).
//! Peak memory is the process's high-water mark (`VmHWM`, Linux).

use rayon::prelude::*;
use scensory_dataset::recording::Recording;
use scensory_dataset::store::Store;
use scensory_dataset::store::table::{close_parquet, parquet_writer};
use scensory_dataset::{
    BuildConfig, BuildEvent, BuildRequest as Request, Parent, Split, Table, build,
};
use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Simulates (or finishes simulating) the campaign into `dir`.
fn campaign(root: &Path, dir: &Path) -> Result<(), Box<dyn Error>> {
    let journal = dir.join("journal.jsonl");
    let done = std::fs::read_to_string(&journal).is_ok_and(|j| j.contains("\"closed\""));
    if done {
        return Ok(());
    }
    eprintln!("simulating {} (once; a few minutes)...", dir.display());
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_scensory"));
    cmd.arg("collect")
        .arg(root.join("benches/campaign-50h.toml"))
        .args(["--sim", "--unattended", "--out"])
        .arg(dir);
    if journal.exists() {
        cmd.arg("--resume");
    }
    let status = cmd.status()?;
    if !status.success() {
        return Err(format!("simulating the campaign failed: {status}").into());
    }
    Ok(())
}

/// Reads and decompresses every message of `files` with the `mcap` crate (what any build must
/// at least do), one file per task as the build does; the messages read.
fn floor(files: &[PathBuf]) -> Result<u64, String> {
    files
        .par_iter()
        .map(|f| {
            let bytes = std::fs::read(f).map_err(|e| format!("{}: {e}", f.display()))?;
            let mut n = 0u64;
            for m in
                mcap::MessageStream::new(&bytes).map_err(|e| format!("{}: {e}", f.display()))?
            {
                let m = m.map_err(|e| format!("{}: {e}", f.display()))?;
                std::hint::black_box(&m.data);
                n += 1;
            }
            Ok(n)
        })
        .sum()
}

/// Every Parquet file under `dir`.
fn parquet_files(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for e in std::fs::read_dir(dir)? {
        let p = e?.path();
        if p.is_dir() {
            parquet_files(&p, out)?;
        } else if p.extension().is_some_and(|x| x == "parquet") {
            out.push(p);
        }
    }
    Ok(())
}

/// The output's floor: the Parquet files of `version` read into memory (untimed), then written
/// again under `scratch` with the build's writer settings, one file per task; seconds.
fn write_floor(version: &Path, scratch: &Path) -> Result<f64, Box<dyn Error>> {
    let mut files = Vec::new();
    parquet_files(version, &mut files)?;
    files.sort();
    let tables = files
        .iter()
        .map(|f| {
            let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(
                std::fs::File::open(f)?,
            )?
            .build()?;
            let batches = reader.collect::<Result<Vec<_>, _>>()?;
            Ok(batches)
        })
        .collect::<Result<Vec<_>, Box<dyn Error>>>()?;
    let _ = std::fs::remove_dir_all(scratch);
    std::fs::create_dir_all(scratch)?;
    let t = Instant::now();
    tables
        .par_iter()
        .enumerate()
        .try_for_each(|(i, batches)| -> Result<(), String> {
            let Some(first) = batches.first() else {
                return Ok(());
            };
            let path = scratch.join(format!("{i:05}.parquet"));
            let mut w = parquet_writer(&path, first.schema()).map_err(|e| e.to_string())?;
            for b in batches {
                w.write(b).map_err(|e| e.to_string())?;
            }
            close_parquet(&path, w).map_err(|e| e.to_string())
        })?;
    let secs = t.elapsed().as_secs_f64();
    std::fs::remove_dir_all(scratch)?;
    Ok(secs)
}

fn main() -> Result<(), Box<dyn Error>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = root.join("target/bench-campaign-50h");
    campaign(root, &dir)?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("recordings"))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    let bytes: u64 = files
        .iter()
        .map(|f| std::fs::metadata(f).map_or(0, |m| m.len()))
        .sum();
    // Untimed: the page cache holds every file for both timed passes.
    floor(&files)?;
    let t = Instant::now();
    let messages = floor(&files)?;
    let floor_secs = t.elapsed().as_secs_f64();
    let store = root.join("target/bench-store");
    let _ = std::fs::remove_dir_all(&store);
    let config = BuildConfig::default();
    let req = Request {
        recordings: &files,
        name: "bench",
        config: &config,
        parent: Parent::None,
        splits: None,
        policy: Default::default(),
        strict: false,
        created: "bench",
        reader: &Recording::read,
    };
    let t = Instant::now();
    let (version, m) = build(&req, &Store::new(&store), &|_: BuildEvent| {})?;
    let secs = t.elapsed().as_secs_f64();
    let peak = peak_rss_mb().unwrap_or(f64::NAN);
    let write_secs = write_floor(&version, &root.join("target/bench-write-floor"))?;
    let total = |table: Table| Split::ALL.iter().map(|s| m.rows_of(table, *s)).sum::<u64>();
    let samples = total(Table::Samples);
    let arrays = m.sources.first().map_or(6, |s| s.filters.len().max(1)) as f64;
    println!(
        "input: {} trials, {:.1} trial-hours, {:.0} MB of MCAP",
        m.sources.len(),
        samples as f64 / arrays / 10.0 / 3600.0,
        bytes as f64 / 1e6
    );
    println!(
        "{:<14} {:>9} {:>12} {:>9} {:>9} {:>9} {:>9}",
        "builder", "seconds", "samples/s", "MB/s", "peak MB", "single", "multi"
    );
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "{:<14} {floor_secs:>9.2} {:>12.0} {:>9.1} {:>9} {:>9} {:>9}",
        format!("mcap read ({threads}t)"),
        samples as f64 / floor_secs,
        bytes as f64 / 1e6 / floor_secs,
        "-",
        format!("{messages}"),
        "messages",
    );
    println!(
        "{:<14} {secs:>9.2} {:>12.0} {:>9.1} {:>9.0} {:>9} {:>9}",
        format!("scensory ({threads}t)"),
        samples as f64 / secs,
        bytes as f64 / 1e6 / secs,
        peak,
        total(Table::WindowsSingle),
        total(Table::WindowsMulti),
    );
    println!(
        "{:<14} {write_secs:>9.2} {:>12.0} {:>9} {:>9} {:>9} {:>9}",
        format!("parquet ({threads}t)"),
        samples as f64 / write_secs,
        "-",
        "-",
        "the same",
        "output",
    );
    println!(
        "ratio: the build takes {:.1}x its floor (budget: at most 2x); {:.1}x reading the input \
         and writing the output together",
        secs / floor_secs,
        secs / (floor_secs + write_secs)
    );
    if std::env::var_os("SCENSORY_BENCH_NO_REFERENCE").is_some() {
        return Ok(());
    }
    let out = root.join("target/bench-reference");
    let py = Command::new("python3")
        .arg(root.join("benches/reference_pipeline.py"))
        .arg("--recordings")
        .arg(dir.join("recordings"))
        .arg("--splits")
        .arg(version.join("splits.json"))
        .arg("--out")
        .arg(&out)
        .output()?;
    if !py.status.success() {
        return Err(format!(
            "the reference failed ({}): {}",
            py.status,
            String::from_utf8_lossy(&py.stderr)
        )
        .into());
    }
    let stdout = String::from_utf8_lossy(&py.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    let r: serde_json::Value = serde_json::from_str(line)?;
    let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    let sum = |k: &str| {
        r[k].as_object().map_or(0, |o| {
            o.values()
                .filter_map(serde_json::Value::as_u64)
                .sum::<u64>()
        })
    };
    println!(
        "{:<14} {:>9.2} {:>12.0} {:>9.1} {:>9.0} {:>9} {:>9}",
        "pandas+scipy",
        f("seconds"),
        f("samples_per_s"),
        f("mb_per_s"),
        f("peak_rss_mb"),
        sum("windows_single"),
        sum("windows_multi"),
    );
    println!(
        "ratio: scensory is {:.1}x the reference (budget: at least 50x); samples {} vs {}",
        f("seconds") / secs,
        samples,
        r["samples"]
    );
    Ok(())
}

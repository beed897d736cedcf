//! Live inference latency: the time `perceive` takes per update (one array's sample through its
//! stream and every model of the run set) on one thread, against the 10 ms that 10 Hz leaves.
//! The paper's three models (species, direction, the species' distance regressor) together,
//! each alone, and the light static-feature set, for 60 s of the twin after the start-up.
//!
//! Latency depends on the models' shapes, not on what they learnt, so the runs are trained for
//! one epoch on the small synthetic version (30-step windows of 9 channels, as the default
//! build cuts them) with each model's default configuration: the timings are those of the
//! models a full protocol trains.
//!
//! Run: `cargo bench --bench perceive`. The runs are kept in target/bench-perceive/.

use scensory_train::synthetic::Synthetic;
use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// 10 Hz leaves this much per update.
const BUDGET_MS: f64 = 10.0;
/// Simulated seconds of perception after the start-up.
const DURATION_S: &str = "60";

fn scensory(args: &[&str]) -> Result<Output, Box<dyn Error>> {
    let out = Command::new(env!("CARGO_BIN_EXE_scensory"))
        .args(args)
        .output()?;
    if !out.status.success() {
        return Err(format!(
            "scensory {}: {}\n{}",
            args.join(" "),
            out.status,
            String::from_utf8_lossy(&out.stderr)
        )
        .into());
    }
    Ok(out)
}

/// Trains `task` with `model` for one epoch into `dir/task-model` unless it is there.
fn run(dir: &Path, dataset: &str, task: &str, model: &str) -> Result<PathBuf, Box<dyn Error>> {
    let out = dir.join(format!("{task}-{model}"));
    if !out.join("run.json").exists() {
        let _ = std::fs::remove_dir_all(&out);
        let path = out.display().to_string();
        scensory(&[
            "train",
            "--dataset",
            dataset,
            "--task",
            task,
            "--model",
            model,
            "--seeds",
            "860",
            "--epochs",
            "1",
            "--out",
            &path,
        ])?;
    }
    Ok(out)
}

/// Median, 99th percentile and largest latency of one perceive run (its `--json` summary).
fn latency(set: &[(&str, &Path)]) -> Result<(u64, [f64; 3]), Box<dyn Error>> {
    let mut args: Vec<String> = Vec::new();
    for (flag, run) in set {
        args.push(format!("--{flag}"));
        args.push(run.display().to_string());
    }
    args.extend(
        [
            "--sim",
            "--culture",
            "p513",
            "--at",
            "0.6,0.5,0.25",
            "--duration",
            DURATION_S,
            "--json",
        ]
        .map(String::from),
    );
    let mut all = vec!["perceive"];
    all.extend(args.iter().map(String::as_str));
    let out = scensory(&all)?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().last().unwrap_or_default();
    let summary: serde_json::Value = serde_json::from_str(last)?;
    let s = &summary["summary"];
    let ms = |k: &str| s["latency_ms"][k].as_f64().unwrap_or(f64::NAN);
    Ok((
        s["updates"].as_u64().unwrap_or(0),
        [ms("median"), ms("p99"), ms("max")],
    ))
}

fn main() -> Result<(), Box<dyn Error>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = root.join("target/bench-perceive");
    let store = dir.join("store");
    if !store.join("synth").exists() {
        Synthetic::default().write(&store)?;
    }
    let dataset = format!("{}/synth@v1", store.display());
    eprintln!(
        "training the run sets for one epoch (once; kept in {})...",
        dir.display()
    );
    let species = run(&dir, &dataset, "species", "scensory")?;
    let direction = run(&dir, &dataset, "direction", "scensory")?;
    let distance = run(&dir, &dataset, "distance", "scensory")?;
    let light = [
        ("species", run(&dir, &dataset, "species", "mlp")?),
        ("direction", run(&dir, &dataset, "direction", "rf")?),
        ("distance", run(&dir, &dataset, "distance", "mlp")?),
    ];
    let sets: [(&str, Vec<(&str, &Path)>); 4] = [
        (
            "Scensory species + direction + distance",
            vec![
                ("species", &species),
                ("direction", &direction),
                ("distance", &distance),
            ],
        ),
        ("Scensory species alone", vec![("species", &species)]),
        (
            "Scensory direction alone (LSTM)",
            vec![("direction", &direction)],
        ),
        (
            "MLP species + forest direction + MLP distance",
            light.iter().map(|(f, p)| (*f, p.as_path())).collect(),
        ),
    ];
    println!(
        "latency per update on one thread, {DURATION_S} s of the twin after the start-up (budget {BUDGET_MS} ms)"
    );
    println!(
        "{:<46} {:>8} {:>9} {:>9} {:>9}  p99 within budget",
        "run set", "updates", "median", "p99", "max"
    );
    for (name, set) in &sets {
        let (updates, [median, p99, max]) = latency(set)?;
        println!(
            "{name:<46} {updates:>8} {median:>6.2} ms {p99:>6.2} ms {max:>6.2} ms  {}",
            if p99 <= BUDGET_MS { "yes" } else { "NO" }
        );
    }
    Ok(())
}

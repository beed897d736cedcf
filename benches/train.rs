//! `cargo bench --bench train`: training throughput of the paper's single-array species model
//! (two dilated TCN blocks + attention, batch 32) and direction model (3-layer BiLSTM(64) +
//! attention, batch 64) on the CPU `flex` backend, then the same models in PyTorch
//! (`benches/train_reference.py`) on the same machine, with the ratio. The budget is "no slower
//! than PyTorch": a ratio of 1.00x or more.
//!
//! Both sides train on the same number of random windows of the real shape (30 x 9), with AdamW,
//! clipping at norm 1.0 and the paper's batch sizes, one untimed warm-up epoch, and the same
//! thread count (`SCENSORY_BENCH_THREADS`, default: every core). Rates are training samples over
//! training seconds; validation is not timed on either side.
//!
//! Environment: `SCENSORY_BENCH_WINDOWS` (4096), `SCENSORY_BENCH_EPOCHS` (3),
//! `SCENSORY_BENCH_THREADS`, `SCENSORY_BENCH_MODELS` (`species,direction`; one of them to
//! profile it alone), `SCENSORY_BENCH_NO_REFERENCE=1` to skip PyTorch,
//! `SCENSORY_BENCH_DEVICE` (`cpu`, or `cuda` / `cuda:N` in a `--features cuda` build; the
//! PyTorch side stays on the CPU, so only the burn rate means anything there), and
//! `SCENSORY_TORCH_PYTHON`: the interpreter with torch (default `/usr/bin/python3`, where
//! Debian's `python3-torch` lives).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scensory_train::device::Compute;
use scensory_train::fit::{Epoch, FitConfig, Samples, fit};
use scensory_train::models::direction::DirectionConfig;
use scensory_train::models::species::SpeciesConfig;
use std::process::Command;

/// The allocator the `scensory` binary trains with (see src/main.rs).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const DIM: usize = 30 * 9;

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

struct Row {
    model: String,
    framework: String,
    samples_per_s: f64,
}

fn data(windows: usize, classes: u8, seed: u64) -> (Vec<f32>, Vec<u8>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = (0..windows * DIM)
        .map(|_| rng.random::<f32>() * 2.0 - 1.0)
        .collect();
    let y = (0..windows).map(|_| rng.random_range(0..classes)).collect();
    (x, y)
}

fn burn_rate(model: &str, windows: usize, epochs: usize, compute: Compute) -> Row {
    let device = compute.device().unwrap();
    let classes: u8 = if model == "species" { 5 } else { 4 };
    let (x, y) = data(windows, classes, 860);
    let (vx, vy) = data(64, classes, 861);
    let train = Samples {
        x: &x,
        dim: DIM,
        labels: &y,
    };
    let validation = Samples {
        x: &vx,
        dim: DIM,
        labels: &vy,
    };
    let config = FitConfig {
        epochs: epochs + 1,
        batch: if model == "species" { 32 } else { 64 },
        patience: epochs + 2,
        plateau: false,
        class_weights: false,
        shards: env_usize("SCENSORY_BENCH_SHARDS", 2),
        ..FitConfig::default()
    };
    let mut timed = Vec::new();
    let on_epoch = |e: &Epoch| {
        if e.epoch > 0 {
            timed.push(e.samples_per_s);
        }
    };
    let k = usize::from(classes);
    if model == "species" {
        let c = SpeciesConfig::new(k);
        fit(
            |d| c.init(d),
            &config,
            &train,
            &validation,
            k,
            860,
            &device,
            on_epoch,
        )
        .unwrap();
    } else {
        let c = DirectionConfig::new();
        fit(
            |d| c.init(d),
            &config,
            &train,
            &validation,
            k,
            860,
            &device,
            on_epoch,
        )
        .unwrap();
    }
    // Samples over seconds (not a mean of rates): the quantity the PyTorch side reports.
    let seconds: f64 = timed.iter().map(|r| windows as f64 / r).sum();
    Row {
        model: model.into(),
        framework: match compute {
            Compute::Cpu => "burn 0.22.1 flex".into(),
            gpu => format!("burn 0.22.1 {gpu}"),
        },
        samples_per_s: windows as f64 * timed.len() as f64 / seconds,
    }
}

fn torch_rates(
    windows: usize,
    epochs: usize,
    threads: usize,
    models: &[String],
) -> Result<Vec<Row>, String> {
    let python =
        std::env::var("SCENSORY_TORCH_PYTHON").unwrap_or_else(|_| "/usr/bin/python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/train_reference.py");
    let out = Command::new(&python)
        .arg(script)
        .args(["--windows", &windows.to_string()])
        .args(["--epochs", &epochs.to_string()])
        .args(["--threads", &threads.to_string()])
        .args(["--models", &models.join(",")])
        // Debian's torch runs on OpenBLAS (libopenblas0-pthread); one BLAS thread inside each of
        // torch's own, so the two pools do not oversubscribe the cores.
        .env(
            "LD_LIBRARY_PATH",
            "/usr/lib/x86_64-linux-gnu/openblas-pthread",
        )
        .env("OPENBLAS_NUM_THREADS", "1")
        .output()
        .map_err(|e| format!("{python}: {e}"))?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
    }
    let mut rows = Vec::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let v: serde_json::Value =
            serde_json::from_str(line).map_err(|e| format!("{line}: {e}"))?;
        rows.push(Row {
            model: v["model"].as_str().unwrap_or("?").into(),
            framework: v["framework"].as_str().unwrap_or("pytorch").into(),
            samples_per_s: v["samples_per_s"].as_f64().unwrap_or(f64::NAN),
        });
    }
    Ok(rows)
}

fn main() {
    let windows = env_usize("SCENSORY_BENCH_WINDOWS", 4096);
    let epochs = env_usize("SCENSORY_BENCH_EPOCHS", 3).max(1);
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    let threads = env_usize("SCENSORY_BENCH_THREADS", cores).max(1);
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .unwrap();
    println!(
        "training throughput: {windows} windows of 30 x 9, {epochs} timed epoch(s) after one warm-up, {threads} thread(s)"
    );
    let compute: Compute = std::env::var("SCENSORY_BENCH_DEVICE")
        .map_or(Ok(Compute::Cpu), |v| v.parse())
        .unwrap();
    let models: Vec<String> = std::env::var("SCENSORY_BENCH_MODELS")
        .unwrap_or_else(|_| "species,direction".into())
        .split(',')
        .map(|m| m.trim().to_string())
        .collect();
    if let Some(m) = models
        .iter()
        .find(|m| !["species", "direction"].contains(&m.as_str()))
    {
        panic!("SCENSORY_BENCH_MODELS: `{m}`: expected species and/or direction");
    }
    let ours: Vec<Row> = models
        .iter()
        .map(|m| burn_rate(m, windows, epochs, compute))
        .collect();
    for r in &ours {
        println!(
            "{:<10} {:<22} {:>9.0} samples/s",
            r.model, r.framework, r.samples_per_s
        );
    }
    if std::env::var_os("SCENSORY_BENCH_NO_REFERENCE").is_some() {
        return;
    }
    match torch_rates(windows, epochs, threads, &models) {
        Ok(theirs) => {
            for t in &theirs {
                println!(
                    "{:<10} {:<22} {:>9.0} samples/s",
                    t.model, t.framework, t.samples_per_s
                );
            }
            for o in &ours {
                if let Some(t) = theirs.iter().find(|t| t.model == o.model) {
                    let ratio = o.samples_per_s / t.samples_per_s;
                    let verdict = if ratio >= 1.0 {
                        "within budget"
                    } else {
                        "SLOWER than PyTorch"
                    };
                    println!("{:<10} burn / pytorch = {ratio:.2}x ({verdict})", o.model);
                }
            }
        }
        Err(e) => println!("PyTorch reference not run: {e}"),
    }
}

//! `cargo bench --bench train`: training throughput of every burn model the suite trains, at the
//! paper's recipe (`RunConfig::paper`: batch, learning rate, weight decay, clipping, shards), on
//! the CPU `flex` backend, then the same models in PyTorch (`benches/train_reference.py`) on the
//! same machine, with the ratio per model. The budget is "no slower than PyTorch": a ratio of
//! 1.00x or more for every model, on both cores and on one thread.
//!
//! The models: the paper's single-array species (two dilated TCN blocks + attention, batch 32),
//! direction (3-layer BiLSTM(64) + attention, batch 64) and distance regressor (2-layer
//! BiLSTM(128), two attentions, attention pooling, batch 64, MSE); the paper's multi-array species
//! (encoder across the six arrays + attention, batch 32) and direction (six branches, batch 64)
//! models; the static-feature MLP (27 features) and the Drosophila-inspired baseline, both on
//! species (batch 32). Both sides train on the same number of random windows of each model's
//! input shape (30 x 9, 30 x 6 x 9, or 27 static features), one untimed warm-up epoch, and the
//! same thread count (`SCENSORY_BENCH_THREADS`, default: every core). Both use the plain
//! (cross-entropy or MSE) loss: the direction recipe's sampler and bin-specific loss are left out,
//! as the reference side has none. Rates are training samples over training seconds; validation
//! is not timed on either side.
//!
//! Environment: `SCENSORY_BENCH_WINDOWS` (4096), `SCENSORY_BENCH_EPOCHS` (3),
//! `SCENSORY_BENCH_THREADS`, `SCENSORY_BENCH_MODELS` (all seven, comma-separated; a subset to
//! profile one), `SCENSORY_BENCH_SHARDS` (the recipe's: 2 for the single-array models, 1 for the
//! multi-array ones, whose BatchNorm needs the whole batch), `SCENSORY_BENCH_NO_REFERENCE=1` to
//! skip PyTorch, `SCENSORY_BENCH_DEVICE` (`cpu`, or `cuda` / `cuda:N` in a `--features cuda`
//! build; the PyTorch side stays on the CPU, so only the burn rate means anything there), and
//! `SCENSORY_TORCH_PYTHON`: the interpreter with torch (default `/usr/bin/python3`, where
//! Debian's `python3-torch` lives; it needs `libopenblas0-pthread` too, or the reference is not
//! run).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scensory_train::data::Shape;
use scensory_train::device::Compute;
use scensory_train::fit::{FitConfig, Samples, Targets, fit, fit_regressor};
use scensory_train::models::Classifier;
use scensory_train::recipe::Recipe;
use scensory_train::run::models::{WithClassifier, distance_config, with_classifier};
use scensory_train::{ModelKind, RunConfig, Task};
use std::path::Path;
use std::process::Command;

/// Where Debian's `libopenblas0-pthread` puts the BLAS that torch should run on.
const OPENBLAS: &str = "/usr/lib/x86_64-linux-gnu/openblas-pthread";

/// The allocator the `scensory` binary trains with (see src/main.rs).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Every model the suite trains: the name both sides use, its task, model kind and arrays.
const MODELS: [(&str, Task, ModelKind, usize); 7] = [
    ("species", Task::Species, ModelKind::Scensory, 1),
    ("direction", Task::Direction, ModelKind::Scensory, 1),
    ("distance", Task::Distance, ModelKind::Scensory, 1),
    ("multi_species", Task::MultiSpecies, ModelKind::Scensory, 6),
    (
        "multi_direction",
        Task::MultiDirection,
        ModelKind::Scensory,
        6,
    ),
    ("mlp", Task::Species, ModelKind::Mlp, 1),
    ("drosophila", Task::Species, ModelKind::Drosophila, 1),
];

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

/// `windows` random rows of `dim` values in [-1, 1] and random labels below `classes`.
fn data(windows: usize, dim: usize, classes: u8, seed: u64) -> (Vec<f32>, Vec<u8>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = (0..windows * dim)
        .map(|_| rng.random::<f32>() * 2.0 - 1.0)
        .collect();
    let y = (0..windows).map(|_| rng.random_range(0..classes)).collect();
    (x, y)
}

/// Trains a classifier on random data and gives its timed epochs' rates.
struct Timed<'a> {
    windows: usize,
    classes: usize,
    config: &'a FitConfig,
    device: &'a burn::prelude::Device,
}

impl WithClassifier for Timed<'_> {
    type Out = Vec<f64>;

    fn with<M: Classifier + 'static>(
        self,
        init: impl FnOnce(&burn::prelude::Device) -> M,
        dim: usize,
    ) -> Vec<f64> {
        let k = self.classes as u8;
        let (x, y) = data(self.windows, dim, k, 860);
        let (vx, vy) = data(64, dim, k, 861);
        let train = Samples {
            x: &x,
            dim,
            labels: &y,
        };
        let validation = Samples {
            x: &vx,
            dim,
            labels: &vy,
        };
        let mut rates = Vec::new();
        fit(
            init,
            self.config,
            &train,
            &validation,
            self.classes,
            860,
            self.device,
            |e| rates.push(e.samples_per_s),
        )
        .unwrap();
        rates
    }
}

/// The paper's distance regressor on random windows and distances in [0.1, 0.65] m.
fn distance_rates(
    windows: usize,
    config: &RunConfig,
    fc: &FitConfig,
    device: &burn::prelude::Device,
) -> Vec<f64> {
    let c = distance_config(&config.sizes, 30, 9);
    let (x, _) = data(windows, 30 * 9, 1, 860);
    let (vx, _) = data(64, 30 * 9, 1, 861);
    let target = |n: usize, seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| rng.random_range(0.1f32..0.65))
            .collect::<Vec<f32>>()
    };
    let (y, vy) = (target(windows, 862), target(64, 863));
    let mut rates = Vec::new();
    fit_regressor(
        |d| c.init(d),
        fc,
        &Targets {
            x: &x,
            dim: 30 * 9,
            y: &y,
        },
        &Targets {
            x: &vx,
            dim: 30 * 9,
            y: &vy,
        },
        860,
        device,
        |e| rates.push(e.samples_per_s),
    )
    .unwrap();
    rates
}

fn burn_rate(name: &str, windows: usize, epochs: usize, compute: Compute) -> Row {
    let device = compute.device().unwrap();
    let &(_, task, kind, arrays) = MODELS.iter().find(|m| m.0 == name).unwrap();
    let config = RunConfig::paper(task, kind);
    let fc = FitConfig {
        epochs: epochs + 1,
        patience: epochs + 2,
        plateau: false,
        class_weights: false,
        recipe: Recipe::Standard,
        shards: env_usize("SCENSORY_BENCH_SHARDS", config.fit.shards),
        ..config.fit.clone()
    };
    let classes = match task {
        Task::Species | Task::MultiSpecies => 5,
        Task::Direction | Task::MultiDirection => 4,
        Task::Distance => 1,
    };
    let shape = Shape {
        steps: 30,
        arrays,
        channels: 9,
    };
    let all = if task == Task::Distance {
        distance_rates(windows, &config, &fc, &device)
    } else {
        let timed = Timed {
            windows,
            classes,
            config: &fc,
            device: &device,
        };
        with_classifier(&config, shape, classes, timed)
            .unwrap()
            .expect("a burn model")
    };
    // The warm-up epoch is not timed; samples over seconds (not a mean of rates), the
    // quantity the PyTorch side reports.
    let timed = &all[1.min(all.len())..];
    let seconds: f64 = timed.iter().map(|r| windows as f64 / r).sum();
    Row {
        model: name.into(),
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
    if !Path::new(OPENBLAS).exists() {
        // Without it torch falls back to the reference BLAS and runs several times slower: a
        // ratio against that would flatter burn.
        return Err(format!(
            "{OPENBLAS} is missing: install Debian's libopenblas0-pthread, which python3-torch needs to run at speed"
        ));
    }
    let out = Command::new(&python)
        .arg(script)
        .args(["--windows", &windows.to_string()])
        .args(["--epochs", &epochs.to_string()])
        .args(["--threads", &threads.to_string()])
        .args(["--models", &models.join(",")])
        // Debian's torch runs on OpenBLAS (libopenblas0-pthread); one BLAS thread inside each of
        // torch's own, so the two pools do not oversubscribe the cores.
        .env("LD_LIBRARY_PATH", OPENBLAS)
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
    let names: Vec<&str> = MODELS.iter().map(|m| m.0).collect();
    let models: Vec<String> = std::env::var("SCENSORY_BENCH_MODELS")
        .unwrap_or_else(|_| names.join(","))
        .split(',')
        .map(|m| m.trim().to_string())
        .collect();
    if let Some(m) = models.iter().find(|m| !names.contains(&m.as_str())) {
        panic!(
            "SCENSORY_BENCH_MODELS: `{m}`: expected some of {}",
            names.join(", ")
        );
    }
    let ours: Vec<Row> = models
        .iter()
        .map(|m| burn_rate(m, windows, epochs, compute))
        .collect();
    for r in &ours {
        println!(
            "{:<16} {:<22} {:>9.0} samples/s",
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
                    "{:<16} {:<22} {:>9.0} samples/s",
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
                    println!("{:<16} burn / pytorch = {ratio:.2}x ({verdict})", o.model);
                }
            }
        }
        Err(e) => println!("PyTorch reference not run: {e}"),
    }
}

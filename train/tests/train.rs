//! End to end through a store: a small synthetic dataset version (`synthetic`: three species
//! whose channel levels differ, direction bins that shift one channel, noise on top) written as
//! the build writes it (manifest + hive-partitioned Parquet), then whole runs of the random forest, the
//! static MLP, the species model, the direction recipe and the per-species distance regressors; bad
//! input gives errors that name what is wrong.

// Test helpers may panic: a failed fixture is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_dataset::Split;
use scensory_dataset::store::DatasetRef;
use scensory_train::baselines::rf::{RandomForest, RfConfig};
use scensory_train::data::{Dataset, Scaling, Table};
use scensory_train::features;
use scensory_train::recipe::Recipe;
use scensory_train::run::{self, ModelKind, RunConfig, Silent, Sizes, Task};
use scensory_train::synthetic::Synthetic;
use std::path::Path;

const CHANNELS: usize = 9;

/// Writes `synth@v1` (3 species; 40/12/16 windows per species) into `root`; returns its folder.
fn synthetic_store(root: &Path) -> std::path::PathBuf {
    Synthetic::default().write(root).unwrap()
}

fn quick(task: Task, model: ModelKind, epochs: usize) -> RunConfig {
    let mut c = RunConfig::paper(task, model);
    c.seeds = vec![860];
    c.fit.epochs = epochs;
    c.fit.lr = 3e-3;
    c.rf.trees = 20;
    c.sizes = Sizes {
        hidden: 16,
        heads: 2,
        lstm_layers: 1,
    };
    c
}

fn synth() -> DatasetRef {
    "synth@v1".parse().unwrap()
}

#[test]
fn the_dataset_reads_splits_labels_and_scales_with_the_manifest() {
    let tmp = tempfile::tempdir().unwrap();
    synthetic_store(tmp.path());
    let d = Dataset::open(
        tmp.path(),
        &synth(),
        Table::WindowsSingle,
        Scaling::Standard,
    )
    .unwrap();
    assert_eq!(d.classes, vec!["alpha", "beta", "gamma"]);
    assert_eq!(d.train().len(), 120);
    assert_eq!(d.validation().len(), 36);
    assert_eq!(
        (
            d.train().shape.steps,
            d.train().shape.arrays,
            d.train().shape.channels
        ),
        (30, 1, 9)
    );
    assert_eq!(&d.train().species[..2], &[0, 0]);
    assert_eq!(d.train().species[40], 1);
    // Standard-scaled with the training rows' own statistics: every channel has mean ~0, std ~1.
    let f = &d.train().features;
    for c in 0..CHANNELS {
        let v: Vec<f64> = f
            .iter()
            .skip(c)
            .step_by(CHANNELS)
            .map(|&x| f64::from(x))
            .collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
        assert!(
            mean.abs() < 1e-4 && (var.sqrt() - 1.0).abs() < 1e-3,
            "channel {c}: {mean} {var}"
        );
    }
    assert_eq!(d.test().unwrap().len(), 48);
}

#[test]
fn a_missing_version_or_table_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = synthetic_store(tmp.path());
    let e = Dataset::open(
        tmp.path(),
        &"synth@v9".parse().unwrap(),
        Table::WindowsSingle,
        Scaling::Standard,
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("no version synth@v9") && e.to_string().contains("v1"),
        "{e}"
    );
    std::fs::remove_dir_all(dir.join("windows_single/split=validation")).unwrap();
    let e = Dataset::open(
        tmp.path(),
        &synth(),
        Table::WindowsSingle,
        Scaling::Standard,
    )
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "dataset synth@v1 has no windows_single rows in split validation"
    );
    let bad = dir.join("windows_single/split=train/part-train.parquet");
    std::fs::write(&bad, b"not parquet").unwrap();
    let e = Dataset::open(
        tmp.path(),
        &synth(),
        Table::WindowsSingle,
        Scaling::Standard,
    )
    .unwrap_err();
    assert!(e.to_string().contains("part-train.parquet"), "{e}");
}

#[test]
fn the_textured_forest_tells_apart_windows_the_static_features_cannot() {
    // Class 0: a window's 30 values in rising order (smooth); class 1: the same values
    // shuffled (rough). A pair shares its values, so its mean, std and max are the same and
    // only the texture tells the two apart: on static features a forest calls both windows
    // of a test pair alike, one of them wrongly.
    let steps = 30;
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut windows, mut labels) = (Vec::new(), Vec::new());
    for _ in 0..200 {
        let mut smooth: Vec<f32> = (0..steps).map(|_| next() as f32).collect();
        smooth.sort_by(f32::total_cmp);
        let mut rough = smooth.clone();
        for i in (1..steps).rev() {
            let j = ((next() * (i + 1) as f64) as usize).min(i);
            rough.swap(i, j);
        }
        windows.extend(smooth);
        windows.extend(rough);
        labels.extend([0u8, 1]);
    }
    let trained = 300;
    let accuracy = |of: fn(&[f32], usize) -> Vec<f32>| {
        let x = features::each_window(&windows, steps, 1, of);
        let dim = x.len() / labels.len();
        let (train, test) = x.split_at(dim * trained);
        let forest =
            RandomForest::fit(train, dim, &labels[..trained], &RfConfig::default(), 1).unwrap();
        let called = forest.predict(test).unwrap();
        let right = called
            .iter()
            .zip(&labels[trained..])
            .filter(|(c, y)| **c == usize::from(**y))
            .count();
        right as f64 / called.len() as f64
    };
    assert_eq!(accuracy(features::static_features), 0.5);
    let textured = accuracy(features::textured_features);
    assert!(textured > 0.95, "textured forest: {textured}");
}

#[test]
fn the_baselines_beat_chance_and_write_their_reports() {
    let tmp = tempfile::tempdir().unwrap();
    synthetic_store(tmp.path());
    for (model, epochs) in [
        (ModelKind::Rf, 0),
        (ModelKind::RfTextured, 0),
        (ModelKind::Mlp, 8),
        (ModelKind::Drosophila, 8),
    ] {
        let out = tmp.path().join(format!("run-{model:?}"));
        let (record, metrics) = run::train_classifier(
            tmp.path(),
            &synth(),
            &quick(Task::Species, model, epochs),
            &out,
            &mut Silent,
        )
        .unwrap();
        let acc = metrics.summary.accuracy.mean;
        // Chance is 1/3.
        assert!(acc > 0.6, "{model:?}: test accuracy {acc}");
        assert_eq!(record.manifest_id, "synth@v1");
        assert_eq!(
            record.test_trials,
            vec!["test-alpha", "test-beta", "test-gamma"]
        );
        assert_eq!(record.windows, [120, 36, 48]);
        for f in ["run.json", "metrics.json", "report.md"] {
            assert!(out.join(f).exists(), "{f}");
        }
        let report = std::fs::read_to_string(out.join("report.md")).unwrap();
        for section in [
            "## Test results",
            "| Method | Task | Acc (%)",
            "## Per seed",
            "## Per class",
            "## Confusion matrix",
            "| alpha |",
            // 16 test windows per class: the floors are a third each way.
            "largest class (`alpha`) scores 33.33 %; guessing uniformly, 33.33 %.",
        ] {
            assert!(report.contains(section), "{section} missing from\n{report}");
        }
        // A forest has no epochs: its seed rows say so instead of "best epoch 1 of 0".
        let epochless = report.contains("| – | – | – |");
        assert_eq!(
            epochless,
            matches!(model, ModelKind::Rf | ModelKind::RfTextured),
            "{report}"
        );
        if model == ModelKind::Mlp {
            let history = std::fs::read_to_string(out.join("seed-860/history.csv")).unwrap();
            assert!(history.starts_with("epoch,train_loss,val_loss,val_accuracy,lr"));
            assert!(history.lines().count() > 1);
            assert!(run::files::weights_file(&out, 860).exists());
        }
        // A run folder is never overwritten.
        let again = run::train_classifier(
            tmp.path(),
            &synth(),
            &quick(Task::Species, model, epochs),
            &out,
            &mut Silent,
        );
        assert!(
            again
                .unwrap_err()
                .to_string()
                .contains("already holds a run")
        );
    }
}

#[test]
fn the_species_model_trains_deterministically_and_its_weights_load_back() {
    let tmp = tempfile::tempdir().unwrap();
    synthetic_store(tmp.path());
    let config = quick(Task::Species, ModelKind::Scensory, 2);
    assert_eq!(
        config.fit.shards, 2,
        "the paper's species recipe trains two shards a batch"
    );
    // Once on one thread and once on two: the shards' masks and the order their gradients
    // are summed in do not depend on the threads.
    let on_threads = |threads: usize, dir: &str| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                run::train_classifier(
                    tmp.path(),
                    &synth(),
                    &config,
                    &tmp.path().join(dir),
                    &mut Silent,
                )
            })
            .unwrap()
            .1
    };
    let (a, b) = (on_threads(2, "a"), on_threads(1, "b"));
    assert_eq!(a.seeds[0].test, b.seeds[0].test);
    let ha = std::fs::read_to_string(tmp.path().join("a/seed-860/history.csv")).unwrap();
    let hb = std::fs::read_to_string(tmp.path().join("b/seed-860/history.csv")).unwrap();
    let strip = |h: &str| {
        h.lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect::<Vec<_>>()
    };
    // Everything but the samples/s column is identical, and so is the weights file.
    assert_eq!(strip(&ha), strip(&hb));
    let weights =
        |dir: &str| std::fs::read(run::files::weights_file(&tmp.path().join(dir), 860)).unwrap();
    assert_eq!(weights("a"), weights("b"));
    // The plots: PNGs of the documented size with something drawn on them.
    for (file, size) in [
        ("a/confusion.png", run::plots::CONFUSION_SIZE),
        ("a/seed-860/curves.png", run::plots::CURVES_SIZE),
    ] {
        let img = image::open(tmp.path().join(file)).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), size, "{file}");
        let inked = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(inked > 2000, "{file}: {inked} non-white pixels");
    }
    let report = std::fs::read_to_string(tmp.path().join("a/report.md")).unwrap();
    assert!(report.contains("![confusion](confusion.png)"), "{report}");
    assert!(report.contains("seed-860/curves.png"), "{report}");

    let device = burn::prelude::Device::flex();
    let model = || {
        scensory_train::fit::blank(
            |d| run::models::species_config(&config.sizes, 3, 30, 9).init(d),
            &device,
        )
    };
    let weights = run::files::weights_file(&tmp.path().join("a"), 860);
    run::files::load_weights(model(), &weights).unwrap();
    std::fs::write(&weights, b"garbage").unwrap();
    let e = run::files::load_weights(model(), &weights).unwrap_err();
    assert!(e.to_string().contains("model.bpk"), "{e}");
}

#[test]
fn the_direction_recipe_is_recorded_and_trains_deterministically() {
    let tmp = tempfile::tempdir().unwrap();
    synthetic_store(tmp.path());
    let mut config = quick(Task::Direction, ModelKind::Scensory, 2);
    config.fit.batch = 32;
    assert_eq!(config.fit.recipe, Recipe::Direction);
    let train = |dir: &str| {
        run::train_classifier(
            tmp.path(),
            &synth(),
            &config,
            &tmp.path().join(dir),
            &mut Silent,
        )
        .unwrap()
        .1
    };
    let (a, b) = (train("a"), train("b"));
    assert_eq!(a.seeds[0].test, b.seeds[0].test);
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("a/run.json")).unwrap())
            .unwrap();
    assert_eq!(record["config"]["fit"]["recipe"], "direction");
    let history = std::fs::read_to_string(tmp.path().join("a/seed-860/history.csv")).unwrap();
    assert_eq!(history.lines().count(), 3);
    // The other models keep the standard recipe.
    assert_eq!(
        RunConfig::paper(Task::Direction, ModelKind::Mlp).fit.recipe,
        Recipe::Standard
    );
}

fn quick_distance(model: ModelKind, epochs: usize) -> RunConfig {
    let mut c = quick(Task::Distance, model, epochs);
    // The paper's distance rate: quick's 3e-3 makes the small regressor's steps erratic.
    c.fit.lr = 1e-3;
    c.fit.batch = 8;
    c.sizes.heads = 2;
    c
}

#[test]
fn a_distance_run_writes_table_2_learns_and_is_deterministic() {
    let tmp = tempfile::tempdir().unwrap();
    synthetic_store(tmp.path());
    let config = quick_distance(ModelKind::Scensory, 6);
    let train = |dir: &str| {
        run::train_distance(
            tmp.path(),
            &synth(),
            &config,
            &tmp.path().join(dir),
            &mut Silent,
        )
        .unwrap()
    };
    let (record, a) = train("a");
    assert_eq!(record.config.task, Task::Distance);
    assert_eq!(a.species.len(), 3);
    assert_eq!(a.seeds.len(), 3);
    for (s, r) in a.species.iter().zip(&a.seeds) {
        assert_eq!(r.windows, [40, 12, 16]);
        // Bins 0..=3 balanced: the train mean 0.175 m misses by 0.05 m on average.
        assert!((s.mean_baseline_mae - 0.05).abs() < 1e-6, "{s:?}");
        assert!((s.rmse.mean - s.mse.mean.sqrt()).abs() < 1e-9);
        assert!(s.mae.mean.is_finite() && s.mae.mean > 0.0, "{s:?}");
    }
    // The regressor learns: the restored epoch's validation MAE is below the first epoch's (the
    // reference's He-normal initialisation starts far off; beating the mean predictor takes more
    // epochs than a test affords, see the baselines' test for that).
    for species in ["alpha", "beta", "gamma"] {
        let h =
            std::fs::read_to_string(tmp.path().join(format!("a/seed-860/{species}/history.csv")))
                .unwrap();
        let mae: Vec<f64> = h
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
            .collect();
        let best = mae.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(best < mae[0], "{species}: val MAE {mae:?}");
    }
    let out = tmp.path().join("a");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for section in [
        "## Table 2",
        "| Species | MAE (m) | MSE (m²) | RMSE (m) | Resolution ratio",
        "## Per seed",
        "| alpha |",
        "| gamma | 860 |",
    ] {
        assert!(report.contains(section), "{section} missing from\n{report}");
    }
    let history = std::fs::read_to_string(out.join("seed-860/beta/history.csv")).unwrap();
    assert!(history.starts_with("epoch,train_loss,val_loss,val_mae,lr"));
    let weights = run::files::species_weights_file(&out, 860, "beta");
    let device = burn::prelude::Device::flex();
    let model = scensory_train::fit::blank(
        |d| run::models::distance_config(&config.sizes, 30, 9).init(d),
        &device,
    );
    run::files::load_weights(model, &weights).unwrap();
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["species"][1]["species"], "beta");
    assert!(metrics["species"][1]["mae"]["mean"].as_f64().unwrap() > 0.0);

    // The same seed gives the same metrics (all but the speed).
    let (_, b) = train("b");
    assert_eq!(a.species, b.species);
    let tests = |m: &run::DistanceMetrics| m.seeds.iter().map(|r| r.test).collect::<Vec<_>>();
    assert_eq!(tests(&a), tests(&b));
}

#[test]
fn the_distance_forest_beats_the_mean_predictor_and_the_mlp_runs() {
    let tmp = tempfile::tempdir().unwrap();
    synthetic_store(tmp.path());
    // RF by a margin; the MLP in 10 epochs only gets near the mean predictor (0.046 to 0.050 m
    // on this store), so it is only held to half again its MAE.
    for (model, epochs, margin) in [(ModelKind::Rf, 0, 0.8), (ModelKind::Mlp, 10, 1.5)] {
        let mut config = quick_distance(model, epochs);
        config.fit.lr = 1e-2;
        let (_, m) = run::train_distance(
            tmp.path(),
            &synth(),
            &config,
            &tmp.path().join(format!("{model:?}")),
            &mut Silent,
        )
        .unwrap();
        for s in &m.species {
            assert!(
                s.mae.mean < margin * s.mean_baseline_mae,
                "{model:?} {}: MAE {}",
                s.species,
                s.mae.mean
            );
        }
        let report =
            std::fs::read_to_string(tmp.path().join(format!("{model:?}/report.md"))).unwrap();
        // The forest's seed rows have no epochs to show.
        assert_eq!(
            report.contains("| – | – |"),
            model == ModelKind::Rf,
            "{report}"
        );
    }
}

#[test]
fn a_species_without_windows_in_a_split_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    Synthetic {
        absent: vec![("beta".into(), Split::Validation)],
        ..Synthetic::default()
    }
    .write(tmp.path())
    .unwrap();
    let e = run::train_distance(
        tmp.path(),
        &synth(),
        &quick_distance(ModelKind::Rf, 0),
        &tmp.path().join("run"),
        &mut Silent,
    )
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "dataset synth@v1 has no windows_single rows in split validation for species `beta` \
         (none of its trials is in validation: rebuild the version with `dataset build \
         --no-parent`, whose draw takes one of every species' two or more non-test trials, or \
         with `--validate-by windows`)"
    );
    // The classification path refuses the regression task.
    let e = run::train_classifier(
        tmp.path(),
        &synth(),
        &quick_distance(ModelKind::Rf, 0),
        &tmp.path().join("run"),
        &mut Silent,
    )
    .unwrap_err();
    assert!(e.to_string().contains("run::train"), "{e}");
    // The Drosophila baseline is a classifier only.
    let e = run::train_distance(
        tmp.path(),
        &synth(),
        &quick_distance(ModelKind::Drosophila, 1),
        &tmp.path().join("run-d"),
        &mut Silent,
    )
    .unwrap_err();
    assert!(
        e.to_string()
            .contains("Drosophila baseline is a classifier"),
        "{e}"
    );
}

#[test]
fn the_multi_array_tasks_read_windows_multi_and_learn() {
    let tmp = tempfile::tempdir().unwrap();
    synthetic_store(tmp.path());
    let d = Dataset::open(tmp.path(), &synth(), Table::WindowsMulti, Scaling::Standard).unwrap();
    let s = d.train().shape;
    assert_eq!((s.steps, s.arrays, s.channels), (30, 6, 9));
    assert_eq!(d.train().features.len(), 120 * 30 * 6 * 9);
    // The paper's task-1 recipes: Adam without decay, no schedule, no clipping.
    let paper = RunConfig::paper(Task::MultiDirection, ModelKind::Scensory).fit;
    assert_eq!(
        (paper.lr, paper.batch, paper.weight_decay, paper.plateau),
        (1e-5, 64, 0.0, false)
    );
    assert_eq!(paper.grad_clip, None);
    assert_eq!(
        RunConfig::paper(Task::MultiSpecies, ModelKind::Scensory)
            .sizes
            .heads,
        8
    );
    for (task, model, epochs) in [
        (Task::MultiSpecies, ModelKind::Scensory, 6),
        (Task::MultiDirection, ModelKind::Scensory, 6),
        (Task::MultiDirection, ModelKind::Rf, 0),
    ] {
        let out = tmp.path().join(format!("{task:?}-{model:?}"));
        let (record, metrics) = run::train_classifier(
            tmp.path(),
            &synth(),
            &quick(task, model, epochs),
            &out,
            &mut Silent,
        )
        .unwrap();
        let acc = metrics.summary.accuracy.mean;
        // Chance is 1/3 for species, 1/4 for the bins.
        assert!(acc > 0.6, "{task:?} {model:?}: test accuracy {acc}");
        // Train and validation pooled (156) and redrawn per seed as the paper's task 1:
        // floor(0.2 x 156) = 31 held for species, floor(0.3 x 156) = 46 for direction.
        let held = if task == Task::MultiSpecies { 31 } else { 46 };
        assert_eq!(record.windows, [156 - held, held, 48]);
        let inputs: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("inputs.json")).unwrap())
                .unwrap();
        assert_eq!(inputs["table"], "windows_multi");
        assert_eq!(inputs["arrays"], 6);
        let report = std::fs::read_to_string(out.join("report.md")).unwrap();
        assert!(report.contains("Multi-array"), "{report}");
    }
}

#[test]
fn the_multi_array_species_model_trains_deterministically() {
    let tmp = tempfile::tempdir().unwrap();
    synthetic_store(tmp.path());
    let config = quick(Task::MultiSpecies, ModelKind::Scensory, 2);
    let train = |dir: &str| {
        run::train_classifier(
            tmp.path(),
            &synth(),
            &config,
            &tmp.path().join(dir),
            &mut Silent,
        )
        .unwrap()
        .1
    };
    let (a, b) = (train("a"), train("b"));
    assert_eq!(a.seeds[0].test, b.seeds[0].test);
    // The weights file byte for byte: burn draws parameter ids at random, which the run
    // numbers, the batch norms' running statistics included.
    let weights =
        |dir: &str| std::fs::read(run::files::weights_file(&tmp.path().join(dir), 860)).unwrap();
    assert_eq!(weights("a"), weights("b"));
}

#[test]
fn a_dataset_without_multi_array_windows_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    Synthetic {
        multi: false,
        ..Synthetic::default()
    }
    .write(tmp.path())
    .unwrap();
    let e = run::train_classifier(
        tmp.path(),
        &synth(),
        &quick(Task::MultiSpecies, ModelKind::Rf, 0),
        &tmp.path().join("run"),
        &mut Silent,
    )
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "dataset synth@v1 has no windows_multi rows in split train"
    );
    assert!(!tmp.path().join("run/run.json").exists());
}

#[test]
fn the_ablation_finds_the_channel_the_direction_lives_in() {
    let tmp = tempfile::tempdir().unwrap();
    synthetic_store(tmp.path());
    let out = tmp.path().join("ablate");
    let config = quick(Task::Direction, ModelKind::Rf, 0);
    let a =
        scensory_train::ablate::ablate(tmp.path(), &synth(), &config, &out, &mut Silent).unwrap();
    // The synthetic bins show in channel 7 (humidity) only: without it direction is guesswork.
    assert_eq!(a.channels.len(), 9);
    let top = &a.channels[0];
    assert_eq!((top.channel.as_str(), top.index), ("humidity", 7));
    assert!(a.accuracy.mean > 0.6, "{:?}", a.accuracy);
    assert!(top.accuracy_drop > 0.3, "{top:?}");
    for c in &a.channels[1..] {
        assert!(c.accuracy_drop < 0.15, "{c:?}");
    }
    // Each run is an ordinary run folder, narrower by the channel it lacks.
    let record: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("without-humidity/run.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(record["config"]["drop_channel"], 7);
    let inputs: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("without-humidity/inputs.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        (
            inputs["channels"].clone(),
            inputs["dropped_channel"].clone()
        ),
        (9.into(), 7.into())
    );
    assert!(out.join("all/report.md").exists());
    let md = std::fs::read_to_string(out.join("ablation.md")).unwrap();
    assert!(md.contains("| humidity |"), "{md}");
    // Never over an earlier ablation; not for the regression task.
    let e = scensory_train::ablate::ablate(tmp.path(), &synth(), &config, &out, &mut Silent)
        .unwrap_err();
    assert!(e.to_string().contains("already holds an ablation"), "{e}");
    let e = scensory_train::ablate::ablate(
        tmp.path(),
        &synth(),
        &quick_distance(ModelKind::Rf, 0),
        &tmp.path().join("d"),
        &mut Silent,
    )
    .unwrap_err();
    assert!(e.to_string().contains("classification"), "{e}");
}

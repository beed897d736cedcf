//! `scensory localize` end to end on a tiny world (a 3 x 2.5 m room with a box in it) with tiny
//! models trained here on a short simulated campaign: the episodes' results, pictures and
//! logs, an outcome above chance on the fixed seed, and what it refuses.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{campaign_variant, collect_sim, scensory, text, train};
use scensory_dataset::recording::{Recording, topic};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The room: walls 0.1 m thick, a 0.4 x 0.3 m box near the middle, a culture of p513.
fn tiny_room(dir: &Path) -> PathBuf {
    let res = 0.05;
    let (w, h) = (60usize, 50usize);
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    for row in 0..h {
        for col in 0..w {
            let (x, y) = ((col as f64 + 0.5) * res, ((h - 1 - row) as f64 + 0.5) * res);
            let wall = !(0.1..=2.9).contains(&x) || !(0.1..=2.4).contains(&y);
            let obstacle = (1.3..=1.7).contains(&x) && (1.1..=1.4).contains(&y);
            pgm.push(if wall || obstacle { 0 } else { 254 });
        }
    }
    std::fs::write(dir.join("tiny.pgm"), pgm).unwrap();
    std::fs::write(
        dir.join("tiny.yaml"),
        "image: tiny.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n",
    )
    .unwrap();
    let file = dir.join("tiny.toml");
    std::fs::write(
        &file,
        "[room]\nmap = \"tiny.yaml\"\n[culture]\nspecies = \"p513\"\nat = [2.0, 1.8, 0.35]\n[robot]\nstart = [0.5, 0.5, 0.0]\n[patrol]\nroute = [[0.5, 0.5], [2.5, 0.5], [2.5, 2.0], [0.5, 2.0]]\n",
    )
    .unwrap();
    file
}

/// Species, direction and distance MLPs (one seed, 20 epochs) from the six-trial simulated
/// campaign, its validation drawn by windows so every species has some.
fn tiny_models(dir: &Path) -> Vec<String> {
    let campaign = campaign_variant("campaign-sim.toml", dir, "c", &[]);
    let recordings = dir.join("c");
    collect_sim(&campaign, &recordings, &[]);
    let store = dir.join("s");
    let o = scensory(&[
        "dataset",
        "build",
        "--recordings",
        recordings.to_str().unwrap(),
        "--store",
        store.to_str().unwrap(),
        "--name",
        "t",
        "--test-days",
        "2",
        "--validate-by",
        "windows",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let dataset = format!("{}/t@v1", store.display());
    let mut args = Vec::new();
    for task in ["species", "direction", "distance"] {
        let out = dir.join(task);
        train(&dataset, task, "mlp", "1", &out, &["--epochs", "20"]);
        args.push(format!("--{task}"));
        args.push(out.display().to_string());
    }
    args
}

/// The mean distance from the room's free floor (a 5 cm lattice clear of the walls by the
/// base's radius) to `source`: where a controller that learnt nothing would end on average.
fn chance_m(source: [f64; 2]) -> f64 {
    let mut total = 0.0;
    let mut n = 0.0;
    for i in 0..47 {
        for j in 0..37 {
            let (x, y) = (0.35 + i as f64 * 0.05, 0.35 + j as f64 * 0.05);
            if (1.05..=1.95).contains(&x) && (0.85..=1.65).contains(&y) {
                continue;
            }
            total += (x - source[0]).hypot(y - source[1]);
            n += 1.0;
        }
    }
    total / n
}

#[test]
fn localize_runs_episodes_writes_their_pictures_and_logs_and_beats_chance() {
    let dir = tempfile::tempdir().unwrap();
    let world = tiny_room(dir.path());
    let models = tiny_models(dir.path());
    let out = dir.path().join("loc");
    let mut args = vec![
        "localize".to_string(),
        "--world".into(),
        world.display().to_string(),
    ];
    args.extend(models.iter().cloned());
    args.extend(
        [
            "--episodes",
            "3",
            "--max-s",
            "150",
            "--only",
            "learned,hill",
            "--json",
            "--out",
        ]
        .map(String::from),
    );
    args.push(out.display().to_string());
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = scensory(&argv);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let file: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(v, file, "stdout and results.json agree");
    let episodes = v["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 6, "three episodes, two controllers");
    for e in episodes {
        let picture = PathBuf::from(e["picture"].as_str().unwrap());
        assert!(
            std::fs::read(&picture).unwrap().starts_with(b"\x89PNG"),
            "{picture:?}"
        );
        let rec = Recording::read(Path::new(e["log"].as_str().unwrap())).unwrap();
        assert_eq!(rec.counts.get(topic::MAP), Some(&1));
        assert!(rec.counts.get(topic::TF).copied().unwrap_or(0) > 10);
        assert!(rec.counts.get(topic::PREDICTIONS).copied().unwrap_or(0) > 100);
        let evidence = rec.counts.get(topic::EVIDENCE).copied().unwrap_or(0);
        assert_eq!(evidence > 0, e["controller"] == "learned", "{e}");
        let err = e["error_m"].as_f64().unwrap();
        assert!(err.is_finite() && err < 3.0, "{e}");
        assert!(["confirmed", "settled", "timed_out"].contains(&e["outcome"].as_str().unwrap()));
    }
    // Above chance on this seed: the learned controller ends nearer the culture, on average,
    // than a random spot on the floor would be.
    let learned: Vec<&Value> = episodes
        .iter()
        .filter(|e| e["controller"] == "learned")
        .collect();
    let mean = |f: &dyn Fn(&Value) -> f64| {
        learned.iter().map(|e| f(e)).sum::<f64>() / learned.len() as f64
    };
    let error = mean(&|e| e["error_m"].as_f64().unwrap());
    let chance = mean(&|e| {
        chance_m([
            e["source"][0].as_f64().unwrap(),
            e["source"][1].as_f64().unwrap(),
        ])
    });
    assert!(
        error < chance,
        "learned {error:.2} m against chance {chance:.2} m: {v:#}"
    );
    let summary = v["summary"].as_array().unwrap();
    assert_eq!(summary.len(), 2);
    assert!((summary[0]["error_mean_m"].as_f64().unwrap() - error).abs() < 1e-9);

    // A second run into the same folder is refused, naming the results already there.
    let o = scensory(&argv);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o.stderr).contains("results.json"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn localize_refuses_a_world_without_a_culture_or_a_missing_run_and_climbs_without_models() {
    let dir = tempfile::tempdir().unwrap();
    let world = tiny_room(dir.path());
    let text_of = std::fs::read_to_string(&world).unwrap();
    let bare = dir.path().join("bare.toml");
    std::fs::write(
        &bare,
        text_of.replace("[culture]\nspecies = \"p513\"\nat = [2.0, 1.8, 0.35]\n", ""),
    )
    .unwrap();
    let out = dir.path().join("o");
    let o = scensory(&[
        "localize",
        "--world",
        bare.to_str().unwrap(),
        "--only",
        "hill",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o.stderr).contains("no [culture]"),
        "{}",
        text(&o.stderr)
    );
    // The learned controller without a direction run.
    let o = scensory(&[
        "localize",
        "--world",
        world.to_str().unwrap(),
        "--species",
        dir.path().join("absent").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("absent"), "{}", text(&o.stderr));
    // Hill climbing alone needs no models.
    let hill = dir.path().join("hill");
    let o = scensory(&[
        "localize",
        "--world",
        world.to_str().unwrap(),
        "--only",
        "hill",
        "--episodes",
        "1",
        "--max-s",
        "40",
        "--out",
        hill.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["episodes"][0]["controller"], "hill");
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        text_of.replace("start = [0.5, 0.5, 0.0]", "start = [1.5, 1.25, 0.0]"),
    )
    .unwrap();
    let o = scensory(&[
        "localize",
        "--world",
        bad.to_str().unwrap(),
        "--only",
        "hill",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o.stderr).contains("robot.start"),
        "{}",
        text(&o.stderr)
    );
}

//! The preprocessing checked against an independent implementation: pandas' rolling mean and
//! scipy's `savgol_filter` (tests/interop/preprocess_ref.py; `.ci/run` installs them) on noisy
//! series with a step, to 1e-9 of the signal's range (the issue asks for 1e-5).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scensory_dataset::pipeline::preprocess::{savgol, subtract_baseline, trailing_mean};
use std::fmt::Write;
use std::process::Command;

#[test]
fn rust_preprocessing_matches_pandas_and_scipy() {
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let (n, before) = (437usize, 120usize);
    let channels: Vec<Vec<f64>> = (0..7)
        .map(|c| {
            (0..n)
                .map(|i| {
                    let step = if i >= before {
                        0.8 * (c + 1) as f64
                    } else {
                        0.0
                    };
                    1.5 + 0.2 * c as f64 + step + rng.random_range(-0.05..0.05)
                })
                .collect()
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("in.csv");
    let mut text = (0..7)
        .map(|c| format!("c{c}"))
        .collect::<Vec<_>>()
        .join(",");
    text.push('\n');
    for i in 0..n {
        let row: Vec<String> = channels
            .iter()
            .map(|ch| format!("{:.17e}", ch[i]))
            .collect();
        writeln!(text, "{}", row.join(",")).unwrap();
    }
    std::fs::write(&csv, text).unwrap();
    let out = Command::new("python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/interop/preprocess_ref.py"
        ))
        .arg(&csv)
        .arg(before.to_string())
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "the reference failed (install it with `python3 -m pip install numpy pandas scipy`):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reference: Vec<Vec<f64>> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(reference.len(), n);
    let mut worst = 0.0f64;
    for (c, x) in channels.iter().enumerate() {
        let mut y = savgol(&trailing_mean(x, 10), 41).unwrap();
        subtract_baseline(&mut y, before, 5).unwrap();
        for i in 0..n {
            worst = worst.max((y[i] - reference[i][c]).abs());
        }
    }
    println!("worst difference from scipy: {worst:e}");
    assert!(worst < 1e-9, "worst difference {worst}");
}

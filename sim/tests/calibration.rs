//! The default config against the real data: channel ranges (`reference-code-facts.md`) over a
//! scripted trial, and the species not identifiable from total signal magnitude alone.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use scensory_arm::Rig;
use scensory_sim::{ProbeRow, ProbeScript, SPECIES};

fn rig() -> Rig {
    Rig::from_toml(include_str!("../../examples/rig.toml")).unwrap()
}

/// Per array: mean of each gas channel over the last 5 s of the baseline phase.
fn baselines(rows: &[ProbeRow]) -> Vec<[f64; 7]> {
    (0..6u8)
        .map(|id| {
            let base: Vec<&ProbeRow> = rows
                .iter()
                .filter(|r| r.array_id == id && r.phase == "baseline")
                .collect();
            let tail = &base[base.len().saturating_sub(50)..];
            std::array::from_fn(|c| {
                tail.iter().map(|r| r.values[c]).sum::<f64>() / tail.len() as f64
            })
        })
        .collect()
}

#[test]
fn default_config_stays_inside_the_real_channel_ranges() {
    let text = include_str!("../../examples/probe.toml");
    let (mut mox_max, mut hcho_max) = (0.0f64, 0.0f64);
    let (mut rh, mut t) = ([f64::MAX, f64::MIN], [f64::MAX, f64::MIN]);
    for (species, seed) in SPECIES
        .iter()
        .flat_map(|s| (1..=3).map(move |seed| (s.id, seed)))
    {
        let script = text
            .replace("species = \"p513\"", &format!("species = \"{species}\""))
            .replace("seed = 7", &format!("seed = {seed}"));
        let rows = ProbeScript::from_toml(&script)
            .unwrap()
            .collect(&rig())
            .unwrap();
        let base = baselines(&rows);
        for r in &rows {
            let b = &base[usize::from(r.array_id)];
            if r.phase == "present" {
                for c in 0..6 {
                    mox_max = mox_max.max(r.values[c] - b[c]);
                }
                hcho_max = hcho_max.max(r.values[6] - b[6]);
            }
            rh = [rh[0].min(r.values[7]), rh[1].max(r.values[7])];
            t = [t[0].min(r.values[8]), t[1].max(r.values[8])];
        }
    }
    eprintln!("MOx peak {mox_max:.2}, HCHO peak {hcho_max:.1} ppb, RH {rh:?} %, T {t:?} degC");
    // Real data: baseline-corrected MOx up to about 6, HCHO up to about 31 ppb (maxima over
    // some 340 trial-arrays; these are 90).
    assert!((3.0..=6.5).contains(&mox_max), "MOx peak {mox_max}");
    assert!((15.0..=34.0).contains(&hcho_max), "HCHO peak {hcho_max}");
    assert!(rh[0] >= 10.0 && rh[1] <= 21.0, "humidity {rh:?}");
    assert!(t[0] >= 27.7 && t[1] <= 34.0, "temperature {t:?}");
}

#[test]
fn total_signal_magnitude_alone_does_not_identify_the_species() {
    // One scalar per trial: the summed baseline-corrected response of every gas channel of every
    // array over the presentation. Nearest centroid, trained on two thirds, scored on the rest.
    let text = include_str!("../../examples/probe.toml").replace("purge_s = 300", "purge_s = 0");
    let trials = 15;
    let mut data: Vec<(usize, usize, f64)> = Vec::new();
    for (label, species) in SPECIES.iter().enumerate() {
        for trial in 0..trials {
            let script = text
                .replace(
                    "species = \"p513\"",
                    &format!("species = \"{}\"", species.id),
                )
                .replace("seed = 7", &format!("seed = {}", 1000 + trial))
                .replace(
                    "plate-513-a",
                    &format!("plate-{}-{}", species.id, trial % 5),
                );
            let rows = ProbeScript::from_toml(&script)
                .unwrap()
                .collect(&rig())
                .unwrap();
            let base = baselines(&rows);
            let magnitude: f64 = rows
                .iter()
                .filter(|r| r.phase == "present")
                .map(|r| {
                    let b = &base[usize::from(r.array_id)];
                    // HCHO in ppb is ~10x the MOx units: scale it alike.
                    (0..6).map(|c| r.values[c] - b[c]).sum::<f64>() + 0.1 * (r.values[6] - b[6])
                })
                .sum();
            data.push((label, trial, magnitude.ln_1p()));
        }
    }
    let mut centroids = [0.0; 5];
    let mut counts = [0usize; 5];
    for &(label, trial, m) in &data {
        if trial % 3 != 0 {
            centroids[label] += m;
            counts[label] += 1;
        }
    }
    for (c, n) in centroids.iter_mut().zip(counts) {
        *c /= n as f64;
    }
    let test: Vec<_> = data.iter().filter(|(_, trial, _)| trial % 3 == 0).collect();
    let correct = test
        .iter()
        .filter(|(label, _, m)| {
            let best = (0..5)
                .min_by(|&a, &b| {
                    (centroids[a] - m)
                        .abs()
                        .total_cmp(&(centroids[b] - m).abs())
                })
                .unwrap();
            best == *label
        })
        .count();
    let accuracy = correct as f64 / test.len() as f64;
    eprintln!(
        "nearest centroid on log magnitude: {accuracy:.2} on {} held-out trials",
        test.len()
    );
    assert!(
        accuracy < 0.40,
        "magnitude alone scores {accuracy:.2} (chance 0.20)"
    );
    // The magnitudes are real signals, not noise: every trial responds.
    assert!(data.iter().all(|d| d.2 > 0.5), "a trial without response");
}

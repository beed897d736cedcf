//! Physics sanity of the simulated testbed, each as a measurement on the twin of the example
//! rig: fan decay, return to baseline, distance, board shadowing, mixture overlap, species
//! patterns on the MOx channels, and the shortcut field evaluation against the exact one.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use scensory_arm::Rig;
use scensory_labeling::Timestamp;
use scensory_sim::species::{K, SPECIES, l1};
use scensory_sim::{ProbePoint, ProbeScript, SimConfig, World};

fn rig() -> Rig {
    Rig::from_toml(include_str!("../../examples/rig.toml")).unwrap()
}

fn world(seed: u64, config: SimConfig) -> World {
    World::new(&rig(), config, seed, Timestamp::from_ns(0)).unwrap()
}

/// Total concentration (ppm, all classes) at array `i`'s first MOx.
fn exposure(w: &World, i: usize) -> f64 {
    w.exposure_ppm(i).unwrap()[0].iter().sum()
}

#[test]
fn background_decays_with_the_fans_time_constant() {
    let config = SimConfig::default();
    let mut w = world(1, config.clone());
    w.air_mut().add_background(&[1e-7; K]);
    let c0: f64 = w.air().background().iter().sum();
    w.set_fan(true);
    let tau_expected = w.air().volume_m3() / (config.transport.fan_m3_h / 3600.0);
    w.advance_s(2.0 * tau_expected);
    let c1: f64 = w.air().background().iter().sum();
    let tau = 2.0 * tau_expected / (c0 / c1).ln();
    assert!(
        (tau / tau_expected - 1.0).abs() < 0.10,
        "measured {tau:.1} s, configured V/Q = {tau_expected:.1} s"
    );
    // With the fan off only the slow wall loss remains.
    w.set_fan(false);
    w.advance_s(tau_expected);
    let c2: f64 = w.air().background().iter().sum();
    assert!(c2 / c1 > 0.99, "sealed box keeps {:.4} of its air", c2 / c1);
}

#[test]
fn with_no_source_the_sensors_settle_back_to_baseline_after_a_purge() {
    let mut w = world(3, SimConfig::default());
    w.advance_s(30.0);
    let mean5 = |w: &mut World| {
        let mut acc = vec![[0.0; 7]; 6];
        for _ in 0..50 {
            w.advance_s(0.1);
            for (i, a) in acc.iter_mut().enumerate() {
                let s = w.drain(i);
                let v = s.last().unwrap().values;
                for c in 0..7 {
                    a[c] += v[c] / 50.0;
                }
            }
        }
        acc
    };
    for i in 0..6 {
        w.drain(i);
    }
    let before = mean5(&mut w);
    w.place("t508", "plate-1", [0.95, 0.5, 0.25]).unwrap();
    w.advance_s(90.0);
    let exposed = mean5(&mut w);
    w.unload().unwrap();
    w.set_fan(true);
    w.advance_s(8.0 * 60.0);
    w.set_fan(false);
    // The MOx slow tail (time constants up to 300 s) needs its own time: this is why the run
    // engine's baseline gate, not a fixed purge, decides when the next trial starts.
    w.advance_s(15.0 * 60.0);
    let after = mean5(&mut w);
    let mut moved = 0.0f64;
    for i in 0..6 {
        for c in 0..6 {
            moved = moved.max(exposed[i][c] - before[i][c]);
            let gap = (after[i][c] - before[i][c]).abs();
            // 0.06 reported (gain 3.6): about 17 mV at the divider.
            assert!(gap < 0.06, "array {i} channel {c}: {gap:.3} off baseline");
        }
        let gap = (after[i][6] - before[i][6]).abs();
        assert!(gap < 4.0, "array {i} hcho {gap:.1} ppb off baseline");
    }
    assert!(
        moved > 0.5,
        "the exposure must move the sensors first ({moved:.2})"
    );
}

/// Mean and roughness (mean |step| / mean) of array `i`'s exposure while a culture sits at `at`.
fn exposure_stats(seed: u64, at: [f64; 3], i: usize, seconds: f64) -> (f64, f64) {
    let mut w = world(seed, SimConfig::default());
    w.place("p513", "plate-7", at).unwrap();
    w.advance_s(5.0);
    let n = (seconds * 10.0) as usize;
    let mut xs = Vec::with_capacity(n);
    for _ in 0..n {
        w.advance_s(0.1);
        xs.push(exposure(&w, i));
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let rough = xs.windows(2).map(|p| (p[1] - p[0]).abs()).sum::<f64>() / (n - 1) as f64;
    (mean, rough / mean)
}

#[test]
fn concentration_falls_with_distance() {
    // Array 0 sits at (1.15, 0.5, 0.2) facing +x; move the source away along its normal.
    for seed in 1..=4 {
        let means: Vec<f64> = [0.12, 0.25, 0.32]
            .iter()
            .map(|d| exposure_stats(seed, [1.15 + d, 0.5, 0.2], 0, 20.0).0)
            .collect();
        assert!(
            means[0] > means[1] && means[1] > means[2],
            "seed {seed}: {means:?}"
        );
    }
}

#[test]
fn a_source_behind_a_board_reads_weaker_and_smoother() {
    // Array 0 faces +x: the same source 0.2 m in front of it and 0.2 m behind it. The bulk flow
    // can carry one trial's puffs round the board, so the claim is about trials on average.
    let (mut front, mut back, mut front_rough, mut back_rough, mut weaker) =
        (0.0, 0.0, 0.0, 0.0, 0);
    let seeds = 1..=8;
    let n = seeds.clone().count();
    for seed in seeds {
        let (f, fr) = exposure_stats(seed, [1.35, 0.5, 0.2], 0, 20.0);
        let (b, br) = exposure_stats(seed, [0.95, 0.5, 0.2], 0, 20.0);
        front += f;
        back += b;
        front_rough += fr;
        back_rough += br;
        weaker += usize::from(b < f);
    }
    assert!(back < 0.8 * front, "behind {back:.3e} vs front {front:.3e}");
    assert!(
        back_rough < front_rough,
        "roughness behind {back_rough:.3} vs front {front_rough:.3}"
    );
    assert!(
        weaker * 4 >= n * 3,
        "weaker behind in only {weaker} of {n} trials"
    );
}

#[test]
fn the_two_penicillia_emit_closer_mixtures_than_either_and_b_adusta() {
    let mean_weights = |species: &str| {
        let mut acc = [0.0; K];
        for plate in 0..40 {
            let mut w = world(11, SimConfig::default());
            w.place(species, &format!("plate-{plate}"), [0.9, 0.5, 0.3])
                .unwrap();
            for (a, x) in acc.iter_mut().zip(w.culture().unwrap().weights) {
                *a += x / 40.0;
            }
        }
        acc
    };
    let pt = mean_weights("p_toxicarium");
    let p5 = mean_weights("p513");
    let b = mean_weights("b_adusta");
    let pen = l1(&pt, &p5);
    assert!(
        pen < l1(&pt, &b) && pen < l1(&p5, &b),
        "{pen} vs {} / {}",
        l1(&pt, &b),
        l1(&p5, &b)
    );
}

fn script(seed: u64, species: &str, config: SimConfig) -> ProbeScript {
    ProbeScript {
        seed,
        species: Some(species.into()),
        sample_id: format!("{species}-{seed}"),
        purge_s: 0.0,
        baseline_s: 10.0,
        speed_m_s: 0.15,
        points: [
            [0.95, 0.50, 0.25],
            [0.75, 0.72, 0.20],
            [0.55, 0.50, 0.30],
            [0.75, 0.30, 0.25],
        ]
        .map(|at| ProbePoint { at, dwell_s: 15.0 })
        .to_vec(),
        sim: config,
    }
}

/// Largest and mean |difference| of the MOx outputs of two runs of one script, as fractions of
/// the largest excursion any MOx made in the reference run.
fn mox_difference(a: &SimConfig, reference: &SimConfig) -> (f64, f64) {
    let run = |c: &SimConfig| script(5, "t508", c.clone()).collect(&rig()).unwrap();
    let (x, y) = (run(a), run(reference));
    assert_eq!(x.len(), y.len());
    let first = y[..6].to_vec();
    let (mut worst, mut sum, mut n, mut excursion) = (0.0f64, 0.0, 0usize, 0.0f64);
    for (p, q) in x.iter().zip(&y) {
        for c in 0..6 {
            let d = (p.values[c] - q.values[c]).abs();
            worst = worst.max(d);
            sum += d;
            n += 1;
            excursion = excursion.max(q.values[c] - first[usize::from(q.array_id)].values[c]);
        }
    }
    assert!(
        excursion > 1.0,
        "the reference run must respond ({excursion})"
    );
    (worst / excursion, sum / n as f64 / excursion)
}

#[test]
fn shortcut_field_evaluation_matches_the_exact_one() {
    let exact = SimConfig {
        exact_field: true,
        merge_puffs: false,
        ..SimConfig::default()
    };
    let fast = SimConfig {
        merge_puffs: false,
        ..SimConfig::default()
    };
    let (worst, mean) = mox_difference(&fast, &exact);
    eprintln!(
        "fast vs exact field: MOx differences up to {worst:.4}, mean {mean:.5} of the largest excursion"
    );
    assert!(worst <= 0.02, "largest MOx difference {worst}");
    assert!(mean <= 0.002, "mean MOx difference {mean}");
}

#[test]
fn merging_old_puffs_barely_moves_the_output() {
    let unmerged = SimConfig {
        merge_puffs: false,
        ..SimConfig::default()
    };
    let (worst, mean) = mox_difference(&SimConfig::default(), &unmerged);
    eprintln!(
        "merged vs unmerged puffs: MOx differences up to {worst:.4}, mean {mean:.5} of the largest excursion"
    );
    assert!(worst <= 0.05, "largest MOx difference {worst}");
    assert!(mean <= 0.005, "mean MOx difference {mean}");
}

/// Each array's MOx response pattern to one probe run: per channel, the mean rise over the
/// baseline while the culture is in the box, as fractions of their sum (the magnitude divided out).
fn patterns(script: &ProbeScript) -> Vec<[f64; 6]> {
    let rows = script.collect(&rig()).unwrap();
    let mean = |phase: &str, a: u8, c: usize| {
        let v: Vec<f64> = rows
            .iter()
            .filter(|r| r.phase == phase && r.array_id == a)
            .map(|r| r.values[c])
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    (0..6u8)
        .map(|a| {
            let rise: [f64; 6] =
                std::array::from_fn(|c| mean("present", a, c) - mean("baseline", a, c));
            let total: f64 = rise.iter().sum();
            rise.map(|x| x / total)
        })
        .collect()
}

/// Leave-one-plate-out nearest-centroid species accuracy from single arrays' MOx patterns
/// (five plates per species, each array scored against centroids of the same array).
fn pattern_accuracy(config: &SimConfig) -> f64 {
    let plates = 5;
    let runs: Vec<Vec<Vec<[f64; 6]>>> = SPECIES
        .iter()
        .map(|s| {
            (0..plates)
                .map(|p| {
                    // One rig (seed) throughout, as in a campaign; the plates differ.
                    let mut probe = script(7, s.id, config.clone());
                    probe.sample_id = format!("{}-plate-{p}", s.id);
                    patterns(&probe)
                })
                .collect()
        })
        .collect();
    let (mut right, mut total) = (0, 0);
    for (truth, plates_of) in runs.iter().enumerate() {
        for (held, arrays) in plates_of.iter().enumerate() {
            for (a, x) in arrays.iter().enumerate() {
                let distance = |s: usize| {
                    let others: Vec<&[f64; 6]> = (0..plates as usize)
                        .filter(|&p| !(s == truth && p == held))
                        .map(|p| &runs[s][p][a])
                        .collect();
                    (0..6)
                        .map(|c| {
                            let centroid =
                                others.iter().map(|o| o[c]).sum::<f64>() / others.len() as f64;
                            (x[c] - centroid).powi(2)
                        })
                        .sum::<f64>()
                };
                let guess = (0..SPECIES.len())
                    .min_by(|&i, &j| distance(i).total_cmp(&distance(j)))
                    .unwrap();
                right += usize::from(guess == truth);
                total += 1;
            }
        }
    }
    right as f64 / total as f64
}

#[test]
fn each_species_leaves_its_own_pattern_on_the_mox_channels() {
    // The calibrated contrast: a held-out plate's species is read off one array's pattern well
    // above chance (20 %); with the species table's own contrast the sensors barely tell them
    // apart. Plates are held near their species' mean (kappa_plate 1000) so that the spread
    // between plates, which the oracle prices, does not hide the contrast's own effect.
    let mut calibrated_config = SimConfig::default();
    calibrated_config.emission.kappa_plate = 1000.0;
    let calibrated = pattern_accuracy(&calibrated_config);
    let mut table = calibrated_config.clone();
    table.emission.contrast = 1.0;
    let flat = pattern_accuracy(&table);
    eprintln!(
        "nearest-centroid species accuracy: {calibrated:.3} calibrated, {flat:.3} at contrast 1"
    );
    assert!(calibrated >= 0.5, "{calibrated}");
    assert!(calibrated > flat + 0.1, "{calibrated} vs {flat}");
}

//! `scensory sim calibrate --against` and `scensory sim fit --against` on a "lab" that is a twin
//! with known, changed knobs: calibrate sets the lab's marginals beside the twin's on the lab's
//! rig, and the fit, started from the built-in twin on the same campaign and seed, recovers the
//! knobs. Ten trials over two days (two days' climate draws pin both ends of a range), three
//! waypoints a trial, so the whole file runs in about a minute.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{example, scensory, text};
use serde_json::Value;
use std::path::Path;

/// The knobs the lab's twin runs with, against the built-in 15 ug/min, gain 3.6, about 2.45
/// mV, room 26-28 degC, RH 12.5-17 % and D 0.004-0.008 m^2/s.
const LAB_SIM: &str = "
[sim.emission]
scale_ug_min = 20.0
[sim.sensors]
mox_output_gain = 4.3
mox_white_mv = 4.0
[sim.env]
room_c = [24.5, 27.0]
rh_pct = [15.0, 19.0]
[sim.transport]
d_eff_m2_s = [0.006, 0.012]
";

/// The example campaign at five trials a day and three waypoints a trial, with `extra` after
/// it, and the example rig beside it.
fn campaign(dir: &Path, name: &str, extra: &str) -> String {
    let text = std::fs::read_to_string(example("campaign.toml"))
        .unwrap()
        .replace("trials_per_day = 10", "trials_per_day = 5")
        .replace("\nwaypoints = 6", "\nwaypoints = 3");
    std::fs::copy(example("rig.toml"), dir.join("rig.toml")).unwrap();
    let file = dir.join(name);
    std::fs::write(&file, format!("{text}\n{extra}")).unwrap();
    file.to_str().unwrap().to_string()
}

fn close(got: f64, want: f64, tolerance: f64, what: &str) {
    assert!(
        (got - want).abs() <= tolerance,
        "{what}: fitted {got}, true {want} (tolerance {tolerance})"
    );
}

#[test]
fn the_fit_recovers_a_twin_with_known_knobs() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let lab_file = campaign(dir, "lab.toml", LAB_SIM);
    let base_file = campaign(dir, "base.toml", "");
    let lab_out = dir.join("lab");
    let small = ["--trials", "10", "--seed", "1"];

    // The lab: the calibration campaign collected on its twin and built (its figures on ten
    // trials are not the point: exit 0 or 5).
    let mut args = vec!["sim", "calibrate", "--campaign", &lab_file, "--folds", "2"];
    args.extend(small);
    args.extend(["--out", lab_out.to_str().unwrap(), "--json"]);
    let o = scensory(&args);
    assert!(
        matches!(o.status.code(), Some(0 | 5)),
        "{}",
        text(&o.stderr)
    );
    let lab_report: Value = serde_json::from_slice(&o.stdout).unwrap();
    let lab_marginals = &lab_report["report"]["marginals"];
    assert!(lab_marginals["mox_noise"].as_f64().is_some_and(|v| v > 0.0));
    let version = format!("{}/datasets/calibration@v1", lab_out.display());

    // Calibrate against it: the lab's marginals beside the twin's, on the lab's rig.
    let beside = dir.join("beside");
    let mut args = vec!["sim", "calibrate", "--campaign", &base_file, "--folds", "2"];
    args.extend(small);
    args.extend([
        "--against",
        &version,
        "--out",
        beside.to_str().unwrap(),
        "--json",
    ]);
    let o = scensory(&args);
    assert!(
        matches!(o.status.code(), Some(0 | 5)),
        "{}",
        text(&o.stderr)
    );
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["against"]["dataset"], "calibration@v1");
    assert_eq!(&v["against"]["marginals"], lab_marginals);
    let twin_p99 = v["report"]["marginals"]["mox_p99"].as_f64().unwrap();
    let lab_p99 = lab_marginals["mox_p99"].as_f64().unwrap();
    assert!(twin_p99 < 0.9 * lab_p99, "twin {twin_p99}, lab {lab_p99}");
    let rig = std::fs::read_to_string(beside.join("rig.toml")).unwrap();
    assert_eq!(rig, std::fs::read_to_string(example("rig.toml")).unwrap());

    // The fit, from the built-in twin.
    let fit_out = dir.join("fit");
    let mut args = vec![
        "sim",
        "fit",
        "--against",
        &version,
        "--campaign",
        &base_file,
    ];
    args.extend(small);
    args.extend(["--out", fit_out.to_str().unwrap(), "--json"]);
    let o = scensory(&args);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["passed"], true);
    let before = &v["before"]["knobs"];
    assert_eq!(before["scale_ug_min"], 15.0);
    let k = &v["after"]["knobs"];
    let at = |key: &str| k[key].as_f64().unwrap();
    let pair = |key: &str, i: usize| k[key][i].as_f64().unwrap();
    // Tolerances: the amplitudes within 3 %, the white noise 5 %, the climate ends 0.2 degC
    // or %RH; the diffusivity is only weakly set by the rise time (the sensors' own time
    // constants take most of it): 25 %.
    close(at("scale_ug_min"), 20.0, 0.6, "emission scale");
    close(at("mox_output_gain"), 4.3, 0.129, "MOx output gain");
    close(at("mox_white_mv"), 4.0, 0.2, "MOx white noise");
    close(pair("room_c", 0), 24.5, 0.2, "room low");
    close(pair("room_c", 1), 27.0, 0.2, "room high");
    close(pair("rh_pct", 0), 15.0, 0.2, "RH low");
    close(pair("rh_pct", 1), 19.0, 0.2, "RH high");
    close(pair("d_eff_m2_s", 0), 0.006, 0.0015, "diffusivity low");
    close(pair("d_eff_m2_s", 1), 0.012, 0.003, "diffusivity high");
    // The table written is the one printed, and a campaign takes it as it is.
    let table = std::fs::read_to_string(fit_out.join("sim.toml")).unwrap();
    assert_eq!(v["sim_toml"], table.as_str());
    let pasted = campaign(dir, "pasted.toml", &table);
    let o = scensory(&["plan", &pasted, "--json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
}

#[test]
fn against_a_missing_version_names_it() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    let version = format!("{}/nothing@v1", store.display());
    for command in ["calibrate", "fit"] {
        let o = scensory(&["sim", command, "--against", &version, "--trials", "5"]);
        assert_eq!(o.status.code(), Some(1), "{command}");
        let err = text(&o.stderr);
        assert!(err.contains("nothing"), "{command}: {err}");
    }
    let o = scensory(&["sim", "fit", "--against", "nothing-at-all"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("STORE/NAME@vN"));
}

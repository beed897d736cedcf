//! End-to-end tests of the `scensory` binary: exit codes, the stdout/stderr split and the JSON
//! shapes scripts rely on.

// Test helpers may panic: a failed fixture is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

const EXAMPLE_RIG: &str = include_str!("../examples/rig.toml");

fn scensory(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_scensory"))
        .args(args)
        .output()
        .expect("run scensory")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", stdout(o)))
}

fn code(o: &Output) -> i32 {
    o.status.code().expect("exit code")
}

/// Writes the example rig with one edit applied, returns its path.
fn rig_with(dir: &Path, from: &str, to: &str) -> String {
    assert!(
        EXAMPLE_RIG.contains(from),
        "fixture edit `{from}` not found"
    );
    let path = dir.join("rig.toml");
    std::fs::write(&path, EXAMPLE_RIG.replacen(from, to, 1)).unwrap();
    path.display().to_string()
}

#[test]
fn fk_home_json() {
    let o = scensory(&["arm", "fk", "0", "0", "0", "0", "0", "--json"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let v = json(&o);
    let p = &v["ee_gripper_in_base"]["position_m"];
    assert!((p[0].as_f64().unwrap() - 0.408575).abs() < 1e-9);
    assert!((p[2].as_f64().unwrap() - 0.31065).abs() < 1e-9);
    assert_eq!(v["joint_names"][0], "waist");
    // Example rig: base at (0.75, 0.5, 0), tool offset 0.06 m ahead.
    let d = &v["dish_in_bed"]["position_m"];
    assert!((d[0].as_f64().unwrap() - (0.75 + 0.468575)).abs() < 1e-9);
    assert!(v["collision"].is_null());
}

#[test]
fn fk_sleep_in_degrees_as_text() {
    let deg = |r: f64| format!("{}", r.to_degrees());
    let o = scensory(&[
        "arm",
        "fk",
        "0",
        &deg(-1.88),
        &deg(1.5),
        &deg(0.8),
        "0",
        "--deg",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(
        stdout(&o).contains("(0.125, 0.000, 0.107)"),
        "{}",
        stdout(&o)
    );
    assert!(stderr(&o).is_empty());
}

#[test]
fn fk_outside_joint_limits_names_the_joint() {
    let o = scensory(&["arm", "fk", "0", "0", "2.5", "0", "0"]);
    assert_eq!(code(&o), 1);
    assert!(stderr(&o).contains("elbow"), "{}", stderr(&o));
    assert!(stdout(&o).is_empty());
}

#[test]
fn ik_reachable_json() {
    let o = scensory(&["arm", "ik", "0.95", "0.55", "0.25", "--json"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let v = json(&o);
    assert_eq!(v["reachable"], true);
    assert_eq!(v["frame"], "bed");
    assert_eq!(v["joints_rad"].as_array().unwrap().len(), 5);
    assert!(v["position_error_m"].as_f64().unwrap() < 1e-3);
}

#[test]
fn ik_base_frame_matches_fk() {
    let o = scensory(&[
        "arm", "ik", "0.408575", "0", "0.31065", "--frame", "base", "--json",
    ]);
    // Home with no tool offset is not the dish position; ask for the dish's home instead.
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let o = scensory(&[
        "arm", "ik", "0.468575", "0", "0.31065", "--frame", "base", "--json",
    ]);
    let v = json(&o);
    for q in v["joints_rad"].as_array().unwrap() {
        assert!(q.as_f64().unwrap().abs() < 1e-6, "{v}");
    }
}

#[test]
fn ik_out_of_reach_exits_3_with_reason() {
    let o = scensory(&["arm", "ik", "1.45", "0.9", "0.3"]);
    assert_eq!(code(&o), 3);
    assert!(stderr(&o).contains("out of reach"), "{}", stderr(&o));
    assert!(stdout(&o).is_empty());
    let o = scensory(&["arm", "ik", "1.45", "0.9", "0.3", "--json"]);
    assert_eq!(code(&o), 3);
    let v = json(&o);
    assert_eq!(v["reachable"], false);
    assert_eq!(v["unreachable"]["reason"], "out_of_reach");
}

#[test]
fn ik_into_an_array_is_a_collision() {
    let o = scensory(&["arm", "ik", "1.15", "0.5", "0.2", "--json"]);
    assert_eq!(code(&o), 3);
    let v = json(&o);
    assert_eq!(v["unreachable"]["reason"], "collision");
    assert!(stderr(&o).contains("array 0"), "{}", stderr(&o));
}

#[test]
fn ik_rejects_nan_and_non_numbers_naming_the_argument() {
    let o = scensory(&["arm", "ik", "NaN", "0.5", "0.2"]);
    assert_eq!(code(&o), 2);
    assert!(
        stderr(&o).contains("<X>") && stderr(&o).contains("finite"),
        "{}",
        stderr(&o)
    );
    let o = scensory(&["arm", "ik", "0.9", "abc", "0.2"]);
    assert_eq!(code(&o), 2);
    assert!(
        stderr(&o).contains("<Y>") && stderr(&o).contains("not a number"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn waypoints_stratified_json_covers_every_bin() {
    let o = scensory(&[
        "waypoints",
        "--generator",
        "stratified",
        "--count",
        "40",
        "--seed",
        "1",
        "--json",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let v = json(&o);
    assert_eq!(v["count"], 40);
    let wps = v["waypoints"].as_array().unwrap();
    assert_eq!(wps.len(), 40);
    let first = &wps[0];
    assert_eq!(first["arrays"].as_array().unwrap().len(), 6);
    for key in ["local_m", "bearing_rad", "bin", "distance_m", "usable"] {
        assert!(first["arrays"][0].get(key).is_some(), "missing {key}");
    }
    assert!(first["move_in_s"].as_f64().unwrap() > 0.0);
    for c in v["coverage"].as_array().unwrap() {
        assert!(c["unreachable_bins"].as_array().unwrap().is_empty());
        for n in c["bins"].as_array().unwrap() {
            assert!(n.as_u64().unwrap() >= 4, "{c}");
        }
    }
    // The testbed's quadrants are cells too: 40 over four, within the boundary margin.
    let bed: Vec<u64> = v["testbed_bins"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_u64().unwrap())
        .collect();
    assert!(bed.iter().all(|&n| (8..=12).contains(&n)), "{bed:?}");
    // Deterministic: the same seed prints the same plan.
    let again = scensory(&["waypoints", "--count", "40", "--seed", "1", "--json"]);
    assert_eq!(o.stdout, again.stdout);
}

#[test]
fn waypoints_text_has_a_coverage_table() {
    let o = scensory(&["waypoints", "--count", "8", "--seed", "2"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("coverage") && out.contains("bin0"), "{out}");
    assert!(out.contains("array5"));
}

#[test]
fn waypoints_list_reports_every_bad_point() {
    let o = scensory(&[
        "waypoints",
        "--generator",
        "list",
        "--point",
        "0.95,0.55,0.25",
        "--point",
        "1.45,0.9,0.2",
        "--point",
        "1.15,0.5,0.2",
    ]);
    assert_eq!(code(&o), 3);
    let err = stderr(&o);
    assert!(err.contains("point 1") && err.contains("point 2"), "{err}");
    assert!(err.contains("2 of 3"), "{err}");
    let o = scensory(&["waypoints", "--generator", "list", "--point", "0.9,x,0.2"]);
    assert_eq!(code(&o), 2);
    assert!(stderr(&o).contains("--point"), "{}", stderr(&o));
}

#[test]
fn waypoints_grid_skips_and_counts() {
    let o = scensory(&[
        "waypoints",
        "--generator",
        "grid",
        "--spacing",
        "0.2",
        "--heights",
        "0.3",
        "--json",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let v = json(&o);
    assert!(v["count"].as_u64().unwrap() > 0);
    assert!(v["skipped"].as_object().is_some());
}

#[test]
fn bad_rig_files_name_the_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("[testbed]", "[testbed]\ncolor = \"clear\"", "color"),
        (
            "size_m = [1.5, 1.0, 0.6]",
            "size_m = [1.5, -1.0, 0.6]",
            "testbed.size_m[1]",
        ),
        (
            "position_m = [1.150, 0.500, 0.20]",
            "position_m = [1.60, 0.500, 0.20]",
            "arrays[0].position_m",
        ),
        (
            "position_m = [0.950, 0.770, 0.20]",
            "position_m = [1.150, 0.520, 0.20]",
            "overlaps array 0",
        ),
    ];
    for (from, to, needle) in cases {
        let rig = rig_with(dir.path(), from, to);
        let o = scensory(&["arm", "fk", "0", "0", "0", "0", "0", "--rig", &rig]);
        assert_eq!(code(&o), 1, "{needle}");
        let err = stderr(&o);
        assert!(
            err.contains(needle) && err.contains("rig.toml"),
            "{needle}: {err}"
        );
        assert!(stdout(&o).is_empty());
    }
    let o = scensory(&["waypoints", "--rig", "/nonexistent/rig.toml"]);
    assert_eq!(code(&o), 1);
    assert!(stderr(&o).contains("/nonexistent/rig.toml"));
}

#[test]
fn help_teaches() {
    let o = scensory(&["waypoints", "--help"]);
    assert_eq!(code(&o), 0);
    let out = stdout(&o);
    assert!(
        out.contains("Examples:") && out.contains("--generator"),
        "{out}"
    );
    let o = scensory(&["arm", "ik", "--help"]);
    assert!(stdout(&o).contains("exit code 3"));
}

/// A short seeded probe as CSV (run twice to compare bytes).
const PROBE_CSV: [&str; 11] = [
    "sim",
    "probe",
    "--species",
    "p513",
    "--at",
    "0.95,0.55,0.25",
    "--seconds",
    "3",
    "--seed",
    "4",
    "--csv",
];

#[test]
fn sim_probe_csv_has_a_header_and_every_array_at_10_hz() {
    let o = scensory(&PROBE_CSV);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let text = stdout(&o);
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t_s,phase,array,mq3,mq7,mq135,mq136,mq138,tgs2602,hcho,humidity,temperature,\
         source_x_m,source_y_m,source_z_m"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 30 * 6, "3 s x 10 Hz x 6 arrays");
    assert!(rows.iter().all(|r| r.len() == 15 && r[1] == "present"));
    assert!(rows.iter().all(|r| {
        r[3..12]
            .iter()
            .all(|v| v.parse::<f64>().unwrap().is_finite())
    }));
    assert_eq!(rows[0][12..], ["0.9500", "0.5500", "0.2500"]);
    // Same seed, same bytes.
    let again = scensory(&PROBE_CSV);
    assert_eq!(o.stdout, again.stdout);
}

#[test]
fn sim_probe_summary_json_and_clean_air() {
    let o = scensory(&[
        "sim",
        "probe",
        "--species",
        "none",
        "--seconds",
        "5",
        "--json",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let v = json(&o);
    let arrays = v["arrays"].as_array().unwrap();
    assert_eq!(arrays.len(), 6);
    for a in arrays {
        assert_eq!(a["samples"], 50);
        let h = a["humidity_pct"].as_array().unwrap();
        assert!(h[0].as_f64().unwrap() >= 10.0 && h[1].as_f64().unwrap() <= 21.0);
    }
}

#[test]
fn sim_probe_script_runs_the_example() {
    let o = scensory(&["sim", "probe", "--script", "examples/probe.toml"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let text = stdout(&o);
    assert!(
        text.contains("p513, seed 7") && text.contains("tgs2602"),
        "{text}"
    );
}

#[test]
fn sim_probe_bad_input_exits_non_zero_with_a_clear_message() {
    let o = scensory(&[
        "sim",
        "probe",
        "--species",
        "p_notatum",
        "--at",
        "0.9,0.5,0.3",
    ]);
    assert_eq!(code(&o), 1);
    assert!(stderr(&o).contains("unknown species `p_notatum`") && stderr(&o).contains("b_adusta"));
    let o = scensory(&["sim", "probe", "--species", "p513", "--at", "1.7,0.5,0.3"]);
    assert_eq!(code(&o), 1);
    assert!(stderr(&o).contains("outside the testbed"), "{}", stderr(&o));
    assert!(stderr(&o).contains("at[0]"), "{}", stderr(&o));
    let o = scensory(&["sim", "probe", "--species", "p513", "--at", "0.9,north,0.3"]);
    assert_eq!(code(&o), 2);
    assert!(
        stderr(&o).contains("`north` is not a number"),
        "{}",
        stderr(&o)
    );
    let o = scensory(&["sim", "probe", "--species", "p513"]);
    assert_eq!(code(&o), 1);
    assert!(stderr(&o).contains("--at"), "{}", stderr(&o));
    let o = scensory(&["sim", "probe", "--seconds", "nan"]);
    assert_eq!(code(&o), 2);
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "species = \"t508\"\n[[point]]\nat = [0.9, 0.5]\ndwell_s = 5\n",
    )
    .unwrap();
    let o = scensory(&["sim", "probe", "--script", bad.to_str().unwrap()]);
    assert_eq!(code(&o), 1);
    assert!(stderr(&o).contains("bad.toml"), "{}", stderr(&o));
    std::fs::write(&bad, "[sim]\ndifficulty = 3\n").unwrap();
    let o = scensory(&["sim", "probe", "--script", bad.to_str().unwrap()]);
    assert_eq!(code(&o), 1);
    assert!(stderr(&o).contains("sim.difficulty"), "{}", stderr(&o));
}

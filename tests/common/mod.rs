//! Helpers the binary's end-to-end tests share: run `scensory`, read its output, find the
//! examples, bring up the device emulators.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

/// The binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_scensory");

/// Runs `scensory ARGS` to the end.
pub fn scensory(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("run scensory")
}

/// Output bytes as text.
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// `examples/NAME`.
pub fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(name)
}

/// Runs `scensory ARGS` under a file-size limit of `kib` KiB with SIGXFSZ ignored, so a write
/// past it fails with EFBIG as one on a full disk fails with ENOSPC (no tmpfs or root needed).
pub fn scensory_with_file_limit(kib: u32, args: &[&str]) -> Output {
    let quoted: Vec<String> = args
        .iter()
        .map(|a| format!("'{}'", a.replace('\'', r"'\''")))
        .collect();
    Command::new("bash")
        .arg("-c")
        .arg(format!(
            "trap '' XFSZ; ulimit -f {kib}; exec '{BIN}' {}",
            quoted.join(" ")
        ))
        .output()
        .expect("run scensory under ulimit")
}

/// Trains `model` on `task` with `seeds` (`1,2`) on `dataset` (`STORE/NAME@vN`) into `out`,
/// with `extra` flags, which must succeed.
pub fn train(dataset: &str, task: &str, model: &str, seeds: &str, out: &Path, extra: &[&str]) {
    let mut args = vec![
        "train",
        "--dataset",
        dataset,
        "--task",
        task,
        "--model",
        model,
        "--seeds",
        seeds,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(extra);
    let o = scensory(&args);
    assert_eq!(o.status.code(), Some(0), "{task}: {}", text(&o.stderr));
}

/// Trains a species random forest with `seeds` (`1,2`) on `dataset` (`STORE/NAME@vN`) into
/// `out`, which must succeed.
pub fn train_rf(dataset: &str, seeds: &str, out: &Path) {
    train(dataset, "species", "rf", seeds, out, &[]);
}

/// `examples/NAME` written into `dir` as `AS.toml`, its rig path made absolute and each
/// `(from, to)` of `edits` replaced once (each must be there).
pub fn campaign_variant(name: &str, dir: &Path, as_name: &str, edits: &[(&str, &str)]) -> PathBuf {
    let mut toml = std::fs::read_to_string(example(name)).unwrap();
    let rig = format!("rig = \"{}\"", example("rig.toml").display());
    for (from, to) in [("rig = \"rig.toml\"", rig.as_str())].iter().chain(edits) {
        assert!(toml.contains(from), "{from} is not in examples/{name}");
        toml = toml.replacen(from, to, 1);
    }
    let file = dir.join(format!("{as_name}.toml"));
    std::fs::write(&file, toml).unwrap();
    file
}

/// `collect CAMPAIGN --out OUT --sim --unattended` with `extra` flags, which must succeed.
pub fn collect_sim(campaign: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "collect",
        campaign.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--sim",
        "--unattended",
    ];
    args.extend(extra);
    let o = scensory(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    o
}

/// An emulator process, killed when dropped.
pub struct Emulator(Child);

impl Drop for Emulator {
    fn drop(&mut self) {
        self.0.kill().ok();
        self.0.wait().ok();
    }
}

/// Starts `scensory emulate ARGS` and waits for its first line on stdout (the device paths).
pub fn emulate(args: &[&str]) -> (Emulator, String) {
    let mut child = Command::new(BIN)
        .arg("emulate")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("start the emulator");
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    stdout.read_line(&mut line).unwrap();
    assert!(!line.is_empty(), "the emulator printed nothing");
    // Keep reading, so the emulator never writes into a closed pipe.
    std::thread::spawn(move || std::io::copy(&mut stdout, &mut std::io::sink()));
    (Emulator(child), line)
}

/// The example rig with its `[hardware]` pointed at `links` instead of /tmp/scensory-rig.
pub fn rig_file(dir: &Path, links: &Path) -> PathBuf {
    let text = std::fs::read_to_string(example("rig-emulated.toml"))
        .unwrap()
        .replace("/tmp/scensory-rig", links.to_str().unwrap())
        // The test machine is busy: give the emulated servos time to answer.
        .replace("reply_timeout_ms = 200", "reply_timeout_ms = 1000");
    let path = dir.join("rig.toml");
    std::fs::write(&path, text).unwrap();
    path
}

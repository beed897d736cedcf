//! Helpers the binary's end-to-end tests share: run `scensory`, read its output, find the
//! examples.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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

/// Trains a species random forest with `seeds` (`1,2`) on `dataset` (`STORE/NAME@vN`) into
/// `out`, which must succeed.
pub fn train_rf(dataset: &str, seeds: &str, out: &Path) {
    let o = scensory(&[
        "train",
        "--dataset",
        dataset,
        "--task",
        "species",
        "--model",
        "rf",
        "--seeds",
        seeds,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
}

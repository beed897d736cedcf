//! A seeded fuzz of the rig file's parsers (issue 22, item 8): the example rig files with hostile
//! values swapped in, lines dropped or doubled and bytes damaged, read as the arm's rig
//! ([`Rig::load_with_text`]) and, when that holds, as the `[hardware]` section. No case may
//! panic, and every error must name the file.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../../tests/fuzz/mutate.rs"]
mod mutate;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scensory_arm::Rig;
use scensory_rig::Hardware;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

const CASES: u64 = 1500;

#[test]
fn the_rig_file_parsers_never_panic_and_name_the_file() {
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let goods = ["rig.toml", "rig-emulated.toml"]
        .map(|f| std::fs::read_to_string(examples.join(f)).unwrap());
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("fuzz-rig.toml");
    let (mut loaded, mut hardware, mut refused) = (0, 0, 0);
    for case in 0..CASES {
        let mut rng = ChaCha8Rng::seed_from_u64(case);
        let mut text = goods[usize::from(case % 2 == 1)].clone();
        for _ in 0..rng.random_range(1..=3) {
            text = mutate::toml(&text, &mut rng);
        }
        std::fs::write(&file, &text).unwrap();
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            let (rig, text) = Rig::load_with_text(&file).map_err(|e| e.to_string())?;
            loaded += 1;
            if text.contains("[hardware") {
                Hardware::from_rig_toml(&text, &file, &rig).map_err(|e| e.to_string())?;
                hardware += 1;
            }
            Ok::<(), String>(())
        }));
        match outcome {
            Err(_) => panic!("case {case} panicked on:\n{text}"),
            Ok(Err(message)) => {
                refused += 1;
                assert!(
                    message.contains("fuzz-rig.toml"),
                    "case {case}: {message}\n{text}"
                );
            }
            Ok(Ok(())) => {}
        }
    }
    eprintln!(
        "rig fuzz: {CASES} cases, {refused} refused naming the file, {loaded} loaded as a rig, {hardware} with a [hardware] section, 0 panics"
    );
    assert!(
        refused > CASES / 2 && loaded > 0,
        "{refused} refused, {loaded} loaded"
    );
}

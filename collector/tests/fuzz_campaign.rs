//! A seeded fuzz of the campaign parser (issue 22, item 8): the simulated example campaign with
//! hostile values swapped in, lines dropped or doubled and bytes flipped, inserted or cut, then
//! loaded and (when it loads) planned. No case may panic, and every error must name the file.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../../tests/fuzz/mutate.rs"]
mod mutate;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scensory_collector::campaign::{Campaign, plan};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

const CASES: u64 = 1500;
/// Planning solves IK for every waypoint: only every few loaded cases are planned.
const PLAN_EVERY: usize = 10;

#[test]
fn the_campaign_parser_never_panics_and_names_the_file() {
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let good = std::fs::read_to_string(examples.join("campaign-sim.toml")).unwrap();
    // Beside the real rig file, so the campaign's `rig = "rig.toml"` resolves.
    let file = examples.join("fuzz-campaign.toml");
    let (mut loaded, mut planned, mut refused) = (0, 0, 0);
    for case in 0..CASES {
        let mut rng = ChaCha8Rng::seed_from_u64(case);
        let mut text = good.clone();
        for _ in 0..rng.random_range(1..=3) {
            text = mutate::toml(&text, &mut rng);
        }
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            Campaign::from_toml(&text, &file).map(|c| {
                loaded += 1;
                if loaded % PLAN_EVERY == 0 {
                    planned += 1;
                    if let Err(e) = plan(&c) {
                        // A plan's refusal names the trial or waypoint it cannot make.
                        assert!(!e.to_string().is_empty());
                    }
                }
            })
        }));
        match outcome {
            Err(_) => panic!("case {case} panicked on:\n{text}"),
            Ok(Err(e)) => {
                refused += 1;
                let message = e.to_string();
                assert!(
                    message.contains("fuzz-campaign.toml"),
                    "case {case}: {message}\n{text}"
                );
            }
            Ok(Ok(())) => {}
        }
    }
    eprintln!(
        "campaign fuzz: {CASES} cases, {refused} refused naming the file, {loaded} loaded, {planned} planned, 0 panics"
    );
    assert!(
        refused > CASES / 2 && loaded > 0,
        "{refused} refused, {loaded} loaded"
    );
}

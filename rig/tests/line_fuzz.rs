//! Fuzzing the array line parser: random bytes, random near-sentences and mutated good sentences
//! never panic, every good sentence round-trips, and a mutation is never silently accepted as a
//! different reading (the checksum catches single-byte changes in the body).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scensory_rig::line::{Framing, LineError, encode_scn, parse_line};

const SCN: Framing = Framing::Scn { array_id: 3 };
const CSV: Framing = Framing::Csv { array_id: 3 };

fn values() -> impl Strategy<Value = [f64; 9]> {
    prop::array::uniform9(-1.0e6..1.0e6f64)
}

/// One mutation of `line`: flip, replace, insert or delete a byte, or cut it short.
fn mutate(line: &mut Vec<u8>, op: u8, at: usize, byte: u8) {
    if line.is_empty() {
        line.push(byte);
        return;
    }
    let at = at % line.len();
    match op % 5 {
        0 => line[at] ^= 1 << (byte % 8),
        1 => line[at] = byte,
        2 => line.insert(at, byte),
        3 => {
            line.remove(at);
        }
        _ => line.truncate(at),
    }
}

/// Checks the parser's answer for a line derived from the good sentence `good` (or anything).
fn check(framing: Framing, bytes: &[u8]) {
    if let Ok(p) = parse_line(framing, bytes) {
        assert_eq!(p.array_id, 3);
        assert!(p.values.iter().all(|v| v.is_finite()));
        assert_eq!(p.seq.is_some(), matches!(framing, Framing::Scn { .. }));
    }
}

proptest! {
    // No regression files: a failure prints its minimal case, and the seeded test below
    // reproduces by itself.
    #![proptest_config(ProptestConfig {
        cases: 2_000,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        check(SCN, &bytes);
        check(CSV, &bytes);
    }

    #[test]
    fn near_sentences_never_panic(text in "\\$SCN,[0-9]{1,3},[0-9-]{1,10}(,[-0-9.eEinfNa]{0,8}){0,12}\\*[0-9A-Fa-f]{0,3}\r?\n?") {
        check(SCN, text.as_bytes());
    }

    #[test]
    fn good_sentences_round_trip(seq in any::<u32>(), v in values()) {
        let line = encode_scn(3, seq, &v);
        let p = parse_line(SCN, line.as_bytes()).unwrap();
        prop_assert_eq!(p.seq, Some(seq));
        prop_assert_eq!(p.values, v);
    }

    #[test]
    fn mutated_sentences_never_panic_nor_lie(
        seq in any::<u32>(),
        v in values(),
        ops in prop::collection::vec((any::<u8>(), any::<usize>(), any::<u8>()), 1..4),
    ) {
        let good = encode_scn(3, seq, &v);
        let mut line = good.clone().into_bytes();
        for (op, at, byte) in &ops {
            mutate(&mut line, *op, *at, *byte);
        }
        check(SCN, &line);
        check(CSV, &line);
        if ops.len() == 1 && ops[0].0 % 5 < 2 {
            // One changed byte inside `$...*` cannot pass the XOR checksum. (A change in the
            // checksum digits, the `$`, or the line ending is caught or harmless.)
            if let Ok(p) = parse_line(SCN, &line) {
                prop_assert_eq!((p.seq, p.values), (Some(seq), v), "accepted {:?}", String::from_utf8_lossy(&line));
            }
        }
    }
}

/// A fixed-seed run of many inputs (good, mutated and random), so the count is known and a
/// failure reproduces exactly.
#[test]
fn seeded_inputs_never_panic() {
    const N: usize = 200_000;
    let mut rng = ChaCha8Rng::seed_from_u64(0x5CE5_0A11);
    let (mut accepted, mut rejected) = (0usize, 0usize);
    let mut kinds = [0usize; 8];
    for i in 0..N {
        let line: Vec<u8> = match i % 3 {
            0 => (0..rng.random_range(0..120))
                .map(|_| rng.random())
                .collect(),
            _ => {
                let v: [f64; 9] = std::array::from_fn(|_| rng.random_range(-1.0e3..1.0e3));
                let mut line = encode_scn(3, rng.random(), &v).into_bytes();
                if i % 3 == 2 {
                    for _ in 0..rng.random_range(1..4) {
                        let (op, at, byte) =
                            (rng.random(), rng.random::<u32>() as usize, rng.random());
                        mutate(&mut line, op, at, byte);
                    }
                }
                line
            }
        };
        check(CSV, &line);
        match parse_line(SCN, &line) {
            Ok(_) => accepted += 1,
            Err(e) => {
                rejected += 1;
                kinds[match e {
                    LineError::Empty => 0,
                    LineError::Garbage { .. } => 1,
                    LineError::BadChecksum { .. } => 2,
                    LineError::FieldCount { .. } => 3,
                    LineError::BadNumber { .. } => 4,
                    LineError::NonFinite { .. } => 5,
                    LineError::WrongArrayId { .. } => 6,
                }] += 1;
            }
        }
    }
    println!(
        "line fuzz: {} seeded inputs ran ({accepted} accepted, {rejected} rejected: empty {}, \
         garbage {}, checksum {}, field count {}, bad number {}, non-finite {}, wrong id {})",
        accepted + rejected,
        kinds[0],
        kinds[1],
        kinds[2],
        kinds[3],
        kinds[4],
        kinds[5],
        kinds[6]
    );
    assert_eq!(accepted + rejected, N);
    // Every intact sentence (a third of the inputs) is accepted.
    assert!(accepted >= N / 3, "{accepted}");
}

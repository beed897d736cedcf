//! Seeded mutations for the fuzz tests of the parsers (issue 22, item 8), shared by the crates'
//! fuzz tests through `#[path]`: hostile values in TOML, and byte-level damage.
#![allow(dead_code)]

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Values a tired or hostile user might type where a number, string, list or table belongs.
pub const HOSTILE: [&str; 22] = [
    "18446744073709551615",
    "4294967296",
    "-1",
    "0",
    "-0.0",
    "1e300",
    "-1e300",
    "nan",
    "inf",
    "\"\"",
    "\"../../outside\"",
    "\"a/b\"",
    "\".hidden\"",
    "\"9999-99-99\"",
    "\"25:61\"",
    "[]",
    "[1e300, -1e300, nan]",
    "{}",
    "true",
    "\"x\"",
    "[\"09:00\", \"09:00\", \"09:00\", \"09:00\"]",
    "1000000",
];

/// One mutation of a TOML text: a value swapped for a hostile one, a line dropped or doubled,
/// or a byte flipped, inserted, removed or the text cut there.
pub fn toml(text: &str, rng: &mut ChaCha8Rng) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    if lines.is_empty() {
        return HOSTILE[rng.random_range(0..HOSTILE.len())].to_string();
    }
    let i = rng.random_range(0..lines.len());
    let valued: Vec<usize> = (0..lines.len())
        .filter(|&j| lines[j].contains('='))
        .collect();
    match rng.random_range(0..6) {
        // A value swapped for a hostile one.
        0 | 1 if !valued.is_empty() => {
            let j = valued[rng.random_range(0..valued.len())];
            let key = lines[j].split('=').next().unwrap_or_default().to_string();
            lines[j] = format!("{key}= {}", HOSTILE[rng.random_range(0..HOSTILE.len())]);
        }
        2 => {
            lines.remove(i);
        }
        3 => {
            let copy = lines[i].clone();
            lines.insert(i, copy);
        }
        _ => {
            let mut bytes = lines.join("\n").into_bytes();
            self::bytes(&mut bytes, rng);
            return String::from_utf8_lossy(&bytes).into_owned();
        }
    }
    lines.join("\n")
}

/// One byte-level mutation of `data`: a bit flipped, a byte inserted, removed or overwritten,
/// a run of bytes overwritten with noise, or the data cut short.
pub fn bytes(data: &mut Vec<u8>, rng: &mut ChaCha8Rng) {
    if data.is_empty() {
        data.push(rng.random());
        return;
    }
    let at = rng.random_range(0..data.len());
    match rng.random_range(0..6) {
        0 => data[at] ^= 1 << rng.random_range(0..8),
        1 => data.insert(at, rng.random()),
        2 => {
            data.remove(at);
        }
        3 => data[at] = rng.random(),
        4 => {
            let end = (at + rng.random_range(1..64)).min(data.len());
            rng.fill(&mut data[at..end]);
        }
        _ => data.truncate(at),
    }
}

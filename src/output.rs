//! Terminal rendering helpers: JSON to stdout, fixed-width numbers.

use anyhow::Result;
use serde::Serialize;

/// Prints `value` as pretty JSON on stdout.
pub fn json<T: Serialize>(value: &T) -> Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}

/// `(x, y, z)` with three decimals.
pub fn xyz(p: [f64; 3]) -> String {
    format!("({:.3}, {:.3}, {:.3})", p[0], p[1], p[2])
}

/// `(x, y, z)` with signs, for local coordinates.
pub fn xyz_signed(p: [f64; 3]) -> String {
    format!("({:+.3}, {:+.3}, {:+.3})", p[0], p[1], p[2])
}

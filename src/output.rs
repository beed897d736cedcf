//! Terminal rendering helpers: lines and JSON to stdout, fixed-width numbers.
//!
//! Every line of a command's report goes through [`say!`], which returns the write's error instead
//! of panicking the way `println!` does: a reader that went away (`scensory plan … | head -1`) ends
//! the command through `main`, which treats a closed pipe as a quiet exit.

use anyhow::Result;
use serde::Serialize;
use std::io::Write;

/// `println!` that returns `std::io::Result<()>` instead of panicking when stdout fails.
macro_rules! say {
    () => {
        $crate::output::line(format_args!(""))
    };
    ($($arg:tt)*) => {
        $crate::output::line(format_args!($($arg)*))
    };
}

/// `eprintln!` that ignores a failed write: a message for the operator must never panic the
/// command (stderr piped into `head`, a closed terminal) in the middle of a run that writes data.
macro_rules! tell {
    ($($arg:tt)*) => {
        $crate::output::note(format_args!($($arg)*))
    };
}

/// Writes one line to stderr; a failure is ignored (see [`tell!`]).
pub fn note(text: std::fmt::Arguments) {
    let _ = writeln!(std::io::stderr().lock(), "{text}");
}

/// Writes one line to stdout.
pub fn line(text: std::fmt::Arguments) -> std::io::Result<()> {
    writeln!(std::io::stdout().lock(), "{text}")
}

/// Prints `value` as pretty JSON on stdout.
pub fn json<T: Serialize>(value: &T) -> Result<()> {
    say!("{}", serde_json::to_string_pretty(value)?)?;
    Ok(())
}

/// Prints `value` as one compact JSON line (a stream of objects a script reads line by line).
pub fn json_line<T: Serialize>(value: &T) -> Result<()> {
    say!("{}", serde_json::to_string(value)?)?;
    Ok(())
}

/// Whether `error` comes from a stdout whose reader has gone (a closed pipe).
pub fn is_closed_pipe(error: &anyhow::Error) -> bool {
    error.chain().any(|cause| {
        cause
            .downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// `(x, y, z)` with three decimals.
pub fn xyz(p: [f64; 3]) -> String {
    format!("({:.3}, {:.3}, {:.3})", p[0], p[1], p[2])
}

/// `(x, y, z)` with signs, for local coordinates.
pub fn xyz_signed(p: [f64; 3]) -> String {
    format!("({:+.3}, {:+.3}, {:+.3})", p[0], p[1], p[2])
}

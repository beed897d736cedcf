//! `scensory`: the lab suite's command line. It parses arguments, calls the libraries and renders
//! what they return; every decision about exit codes is made here (see the README for the table).

// First, so that its `say!` macro is in scope in the commands.
#[macro_use]
mod output;
mod cli;
mod commands;

use clap::Parser;
use std::process::ExitCode;

/// burn's CPU backend allocates a fresh buffer for every tensor op, and glibc's malloc hands the
/// larger ones back to the kernel each time (mmap / munmap, then page faults on the next touch);
/// mimalloc keeps them, which made training 6-10 % faster (`cargo bench --bench train`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// How a command ended, beyond plain success.
pub enum Outcome {
    /// Everything asked for was done.
    Done,
    /// The request was valid but cannot be met (an unreachable target, an infeasible plan).
    Refused,
    /// A collection stopped (Ctrl-C, a device fault) or aborted before the campaign was done.
    Incomplete,
    /// A check ran and found a problem (`dataset verify`).
    Failed,
}

/// Exit codes (documented in the README).
mod exit {
    pub const OK: u8 = 0;
    pub const ERROR: u8 = 1;
    // 2 is clap's code for a command-line usage error.
    pub const REFUSED: u8 = 3;
    pub const INCOMPLETE: u8 = 4;
    pub const FAILED: u8 = 5;
}

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    match commands::run(cli) {
        Ok(Outcome::Done) => ExitCode::from(exit::OK),
        Ok(Outcome::Refused) => ExitCode::from(exit::REFUSED),
        Ok(Outcome::Incomplete) => ExitCode::from(exit::INCOMPLETE),
        Ok(Outcome::Failed) => ExitCode::from(exit::FAILED),
        // The reader of stdout went away (`| head`): nothing is left to tell it.
        Err(e) if output::is_closed_pipe(&e) => ExitCode::from(exit::OK),
        Err(e) => {
            tell!("error: {e:#}");
            ExitCode::from(exit::ERROR)
        }
    }
}

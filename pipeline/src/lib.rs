//! The `ropeline` command line: every stage of the rope-learning data pipeline behind one binary,
//! with its configuration (`ropeline.toml`, `ROPELINE_*` variables, flags), logging and progress.
//!
//! This crate wires stages together; it holds no stage logic of its own. A stage's work lives in
//! its crate under `stages/`, reachable from here only through that crate's public API.

pub mod bus_args;
pub mod cmd;
pub mod config;
pub mod jobs;
pub mod link_args;
pub mod progress;
pub mod simnode;
pub mod synth;

/// How a command ended, mapped to the process exit status (documented in the README).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Exit 0.
    Success,
    /// Exit 3: the command ran, and what it checked is damaged (e.g. `store check`).
    ProblemsFound,
}

impl Outcome {
    /// `Success` when nothing was found wrong, else `ProblemsFound`.
    pub fn clean_if(clean: bool) -> Self {
        if clean {
            Outcome::Success
        } else {
            Outcome::ProblemsFound
        }
    }

    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Success => 0,
            Outcome::ProblemsFound => 3,
        }
    }
}

/// An error in what the user typed that clap cannot see (a malformed SQL query, an unknown
/// table): reported on one line, exit 2 like clap's own usage errors.
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// Exit status of a command that failed with an error (bad input, unusable store, ...).
pub const EXIT_ERROR: u8 = 1;
/// Exit status of a usage error (clap's own, and [`UsageError`]).
pub const EXIT_USAGE: u8 = 2;
/// Exit status of a scheduled job (`ingest`, `index build`, `shard`, `train`, `active-round`) that
/// did not start because another run of the same job holds its lock on the same store (see `jobs`).
pub const EXIT_LOCKED: u8 = 4;

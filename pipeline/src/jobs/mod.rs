//! The jobs layer: every user verb as a library function that takes a typed configuration and
//! returns a typed result (what it produced, counts, wall time). The command line
//! (`crate::cmd`) only parses arguments into these configurations, calls one job and prints its
//! result; a job that needs another calls that job's function, never a command.
//!
//! [`run`] wraps a job in its lock, its log and the one-line summary, the same for every job;
//! `nightly` and `active-round` are compositions of the other jobs' functions.

pub mod active;
pub mod collect;
pub mod demo;
pub mod eval;
pub mod family;
pub mod imitate;
pub mod index;
pub mod ingest;
pub mod nightly;
pub mod policies;
pub mod reproduce;
pub mod shard;
pub mod train;
pub mod train_spatial;

mod runner;

pub use runner::{HOLD_LOCK_FAILPOINT, JobContext, JobReport, JobRun, Locked, RunOptions, run, run_within};

use anyhow::{Context, Result};
use ropeline_store::Store;

/// Opens the store at `root`, saying which store failed.
pub fn open_store(root: &str) -> Result<Store> {
    Store::open(root).with_context(|| format!("opening the store at {root}"))
}

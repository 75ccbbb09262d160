//! `ropeline ingest <files|folders>...`: flags into an [`IngestJob`] (`crate::jobs::ingest`).
//!
//! Exit status:
//! - 0: every file was ingested cleanly or skipped (already in the store).
//! - 3: some files were damaged (truncated, corrupt chunks, bad messages, ...) or unreadable;
//!   everything recoverable was ingested and committed, and the report lists each problem with
//!   its file and byte offset.
//! - 1: an error stopped the run (bad arguments, unusable store, failed commit); nothing of the
//!   group being ingested was committed, and a rerun resumes.
//! - 2: usage error.

use std::path::PathBuf;

use crate::jobs::ingest::IngestJob;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// MCAP log files, folders searched recursively for `*.mcap`, or object-store URLs of a log
    /// or of a prefix holding logs (`file:///…`, `memory://…`; cloud schemes in a cloud build).
    #[arg(required = true)]
    pub inputs: Vec<String>,
    /// Re-ingest sources already in the store, replacing their rows.
    #[arg(long)]
    pub force: bool,
    /// Write the machine-readable JSON report of the run here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    pub no_progress: bool,
    /// Ingest only part I of N of the logs (0-based, by content hash), so that N processes, on
    /// one machine or many, ingest into one store side by side: `--partition 0/4` … `3/4`.
    #[arg(long, value_name = "I/N")]
    pub partition: Option<ropeline_ingest::Partition>,
}

impl Args {
    pub fn job(&self) -> IngestJob {
        IngestJob {
            inputs: self.inputs.clone(),
            force: self.force,
            report: self.report.clone(),
            progress: !self.no_progress,
            partition: self.partition,
        }
    }
}

//! `ropeline store check`: every file of a snapshot against its manifest, the moves still
//! pending and the sources ingest quarantined (the work is `Store::check`).

use anyhow::{Context, Result};
use ropeline_store::{SnapshotId, Store};

use super::units::human_bytes;
use crate::Outcome;

pub(super) fn check(store: &Store, id: SnapshotId, json: bool, finish_moves: bool) -> Result<Outcome> {
    if finish_moves {
        let moved = store.finish_moves()?;
        // On stderr, so that stdout is the report alone (for --json).
        eprintln!("moved {moved} committed file(s) from staging into their table folders");
    }
    let report = store
        .check(id)
        .with_context(|| format!("checking snapshot {id} of {}", store.root()))?;
    // Sources ingest gave up on are no damage to the store's files, but they need a person.
    let quarantined = ropeline_ingest::quarantine_lines(&store.snapshot(id)?);
    if json {
        let mut value = serde_json::to_value(&report)?;
        value["quarantined_sources"] = serde_json::json!(quarantined);
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else if report.is_ok() {
        println!(
            "snapshot {id}: {} files, {} verified: hashes, sizes, schemas and row counts match the manifest",
            report.files_checked,
            human_bytes(report.bytes_checked)
        );
    } else {
        println!(
            "snapshot {id}: {} problem(s) in {} files:",
            report.problems.len(),
            report.files_checked
        );
        for p in &report.problems {
            println!("  {p}");
        }
        println!("restore the listed files from a backup, or re-run the job that wrote them with --force");
    }
    if !json && !report.pending_moves.is_empty() {
        println!(
            "{} committed file(s) not yet moved from staging into their table folders (a writer stopped \
             between its commit and its moves); `store files` and ropeline read the staged copies, and the \
             next writer moves them, or run `ropeline --store {} store check --finish-moves`:",
            report.pending_moves.len(),
            store.root()
        );
        for mv in &report.pending_moves {
            println!("  {} (staged at {})", mv.path, mv.staged_path);
        }
    }
    quarantined.iter().filter(|_| !json).for_each(|line| println!("{line}"));
    Ok(Outcome::clean_if(report.is_ok() && quarantined.is_empty()))
}

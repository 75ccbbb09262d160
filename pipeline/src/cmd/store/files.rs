//! `ropeline store files` and `store vacuum`: the live files of a snapshot for other engines, and
//! forgetting old snapshots (the work is `Snapshot::file_locations` and `Store::vacuum`).

use anyhow::Result;
use ropeline_schemas::Table;
use ropeline_store::{SnapshotId, Store};

use crate::Outcome;

pub(super) fn files(store: &Store, table: Option<&str>, snapshot: Option<u64>, json: bool) -> Result<Outcome> {
    let table =
        match table {
            None => None,
            Some(name) => Some(Table::from_name(name).ok_or_else(|| {
                anyhow::anyhow!("no table `{name}` in the store: use episodes, transitions or frames")
            })?),
        };
    let snap = store.snapshot(match snapshot {
        Some(s) => SnapshotId(s),
        None => store.latest()?,
    })?;
    let located = snap.file_locations(table)?;
    if json {
        let rows: Vec<_> = located
            .iter()
            .map(|(f, at)| serde_json::json!({"table": f.table.name(), "location": at, "rows": f.rows, "bytes": f.bytes}))
            .collect();
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        for (_, at) in &located {
            println!("{at}");
        }
    }
    Ok(Outcome::Success)
}

pub(super) fn vacuum(store: &Store, keep: usize, dry_run: bool, json: bool) -> Result<Outcome> {
    let report = store.vacuum(keep, dry_run)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(Outcome::Success);
    }
    let verb = if dry_run { "would delete" } else { "deleted" };
    let ids = |v: &[SnapshotId]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ");
    println!(
        "kept snapshots {}; {} forgotten",
        ids(&report.kept_snapshots),
        report.forgotten_snapshots.len()
    );
    println!(
        "{verb} {} file(s), {:.1} MB{}",
        report.deleted_files.len(),
        report.deleted_bytes as f64 / 1e6,
        if report.restored_files.is_empty() {
            String::new()
        } else {
            format!(
                "; {} file(s) a concurrent commit named were kept",
                report.restored_files.len()
            )
        }
    );
    Ok(Outcome::Success)
}

//! The data-quality summary of a snapshot: how many transitions carry each flag.

use arrow::array::{Array, BooleanArray};
use ropeline_schemas::Table;
use ropeline_schemas::tables::TRANSITION_QUALITY_FLAGS;
use ropeline_store::{ScanOptions, Snapshot};
use serde::Serialize;

/// The flag columns of `transitions` (`slipped` reads as unset in files written before it).
pub const FLAG_COLUMNS: [&str; TRANSITION_QUALITY_FLAGS.len()] = TRANSITION_QUALITY_FLAGS;

/// Counts of flagged transitions.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct QualitySummary {
    pub transitions: u64,
    /// Transitions with at least one flag.
    pub flagged: u64,
    /// Per flag column, in [`FLAG_COLUMNS`] order.
    pub by_flag: Vec<(String, u64)>,
}

/// Reads only the flag columns of `transitions`, file by file.
pub fn quality_summary(snapshot: &Snapshot<'_>) -> ropeline_store::Result<QualitySummary> {
    let opts = ScanOptions {
        columns: Some(FLAG_COLUMNS.iter().map(|c| c.to_string()).collect()),
        batch_size: 0,
    };
    let mut counts = [0u64; FLAG_COLUMNS.len()];
    let mut s = QualitySummary::default();
    for batches in snapshot.scan(Table::Transitions, &opts) {
        for b in batches? {
            let cols: Vec<Option<&BooleanArray>> = FLAG_COLUMNS
                .iter()
                .map(|c| b.column_by_name(c).and_then(|a| a.as_any().downcast_ref()))
                .collect();
            for i in 0..b.num_rows() {
                let mut any = false;
                for (k, col) in cols.iter().enumerate() {
                    let set = col.is_some_and(|c| c.is_valid(i) && c.value(i));
                    counts[k] += u64::from(set);
                    any |= set;
                }
                s.flagged += u64::from(any);
            }
            s.transitions += b.num_rows() as u64;
        }
    }
    s.by_flag = FLAG_COLUMNS
        .iter()
        .zip(counts)
        .map(|(c, n)| (c.to_string(), n))
        .collect();
    Ok(s)
}

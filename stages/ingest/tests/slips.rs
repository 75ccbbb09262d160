//! Slipped grasps reach the store: the `slipped` column and quality flag of `transitions`, the
//! episodes' flagged counts, ingest's report and the quality summary. Logs written before the
//! field existed ingest as not slipped.

use std::path::PathBuf;

use ropeline_ingest::synth::{Fault, SynthSpec, write_synthetic_log};
use ropeline_ingest::{FileStatus, IngestConfig, IngestOptions, Progress, RunReport, ingest, quality_summary};
use ropeline_schemas::Table;
use ropeline_schemas::rows::{EpisodeRow, TransitionRow};
use ropeline_store::{ScanOptions, Store};

fn ingest_log(dir: &std::path::Path, faults: Vec<Fault>) -> (Store, RunReport) {
    let spec = SynthSpec {
        actions: 12,
        reset_every: 6,
        faults,
        ..Default::default()
    };
    let path: PathBuf = dir.join("slips.mcap");
    write_synthetic_log(&path, &spec).unwrap();
    let store = Store::open_or_init(dir.join("store").to_str().unwrap()).unwrap();
    let options = IngestOptions {
        config: IngestConfig {
            threads: 2,
            ..Default::default()
        },
        force: false,
        commit_retries: 0,
    };
    let report = ingest(&store, &[path], &options, &Progress::default()).unwrap();
    (store, report)
}

fn table<T>(store: &Store, t: Table, from: fn(&arrow::array::RecordBatch) -> Vec<T>) -> Vec<T> {
    let snap = store.latest_snapshot().unwrap();
    snap.read_table(t, &ScanOptions::default())
        .unwrap()
        .iter()
        .flat_map(from)
        .collect()
}

fn transitions(store: &Store) -> Vec<TransitionRow> {
    let mut ts = table(store, Table::Transitions, |b| TransitionRow::from_batch(b).unwrap());
    ts.sort_by_key(|t| t.action_id);
    ts
}

fn any_flag(t: &TransitionRow) -> bool {
    t.pick_missed_rope || t.barely_moved || t.rope_left_workspace || t.frozen_frame || t.slipped
}

#[test]
fn slipped_actions_are_flagged_in_the_store_and_counted_in_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let (store, report) = ingest_log(dir.path(), vec![Fault::Slipped(3), Fault::Slipped(8)]);
    let file = &report.files[0];
    assert_eq!(
        file.status,
        FileStatus::Ingested,
        "slips are not damage: {}",
        report.to_json()
    );

    let ts = transitions(&store);
    assert_eq!(ts.len(), 12);
    let slipped: Vec<u64> = ts.iter().filter(|t| t.slipped).map(|t| t.action_id).collect();
    assert_eq!(slipped, vec![3, 8]);

    // The report counts them, per file, in the totals and in the one-line summary.
    assert_eq!(file.counts.slipped_transitions, 2);
    assert_eq!(report.totals.slipped_transitions, 2);
    assert!(
        report.human_summary().contains("12 transitions (2 slipped)"),
        "{}",
        report.human_summary()
    );
    let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
    assert_eq!(json["files"][0]["counts"]["slipped_transitions"], 2);

    // `slipped` is a quality flag: flagged counts include it, and the quality summary names it.
    let flagged = ts.iter().filter(|t| any_flag(t)).count() as u64;
    assert_eq!(file.counts.flagged_transitions, flagged);
    let episodes = table(&store, Table::Episodes, |b| EpisodeRow::from_batch(b).unwrap());
    assert_eq!(
        episodes.iter().map(|e| u64::from(e.flagged_transitions)).sum::<u64>(),
        flagged
    );
    let quality = quality_summary(&store.latest_snapshot().unwrap()).unwrap();
    assert_eq!(quality.flagged, flagged);
    assert!(
        quality.by_flag.contains(&("slipped".to_string(), 2)),
        "{:?}",
        quality.by_flag
    );
}

#[test]
fn a_log_from_before_slipped_existed_ingests_as_not_slipped() {
    let dir = tempfile::tempdir().unwrap();
    let old = (0..12).map(Fault::ResultWithoutSlipped).collect();
    let (store, report) = ingest_log(dir.path(), old);
    assert_eq!(report.files[0].status, FileStatus::Ingested, "{}", report.to_json());
    let ts = transitions(&store);
    assert_eq!(ts.len(), 12, "every old-format result is read");
    assert!(ts.iter().all(|t| !t.slipped));
    assert_eq!(report.totals.slipped_transitions, 0);
}

#[test]
fn an_old_format_result_does_not_hide_a_slip_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    let (store, report) = ingest_log(
        dir.path(),
        vec![Fault::ResultWithoutSlipped(2), Fault::Slipped(2), Fault::Slipped(5)],
    );
    // Action 2 asks to slip but is logged without the field: it reads as not slipped.
    let slipped: Vec<u64> = transitions(&store)
        .iter()
        .filter(|t| t.slipped)
        .map(|t| t.action_id)
        .collect();
    assert_eq!(slipped, vec![5]);
    assert_eq!(report.files[0].counts.slipped_transitions, 1);
}

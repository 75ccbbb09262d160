//! `Store::vacuum`: old snapshots forgotten, only unnamed table files deleted, and a writer
//! committing at the same time never loses a file.

use std::collections::BTreeMap;

use arrow::array::RecordBatch;
use ropeline_schemas::Table;
use ropeline_schemas::rows::EpisodeRow;
use ropeline_store::{SnapshotId, Store, StoreError};

fn episode(i: u32) -> EpisodeRow {
    EpisodeRow {
        episode_id: format!("vac-e{i:05}"),
        round: 0,
        source: "random".into(),
        split: "train".into(),
        source_file_hash: "cd".repeat(32),
        source_file_name: "log.mcap".into(),
        episode_index: i,
        started_at_ns: i64::from(i),
        ended_at_ns: i64::from(i) + 10,
        transition_count: 50,
        frames_not_copied: 0,
        ended_by: "reset".into(),
        robot: "test".into(),
        rope_preset: None,
        table_preset: None,
        seed: Some(1),
        calibration_json: "{}".into(),
        flagged_transitions: 0,
    }
}

fn batch(range: std::ops::Range<u32>) -> RecordBatch {
    EpisodeRow::to_batch(&range.map(episode).collect::<Vec<_>>()).unwrap()
}

fn new_store() -> (tempfile::TempDir, String, Store) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("store").to_str().unwrap().to_string();
    let store = Store::init(&root).unwrap();
    (dir, root, store)
}

fn add(store: &Store, range: std::ops::Range<u32>) -> SnapshotId {
    let mut txn = store.begin("add").unwrap();
    txn.write(Table::Episodes, 0, &[batch(range)], BTreeMap::new()).unwrap();
    txn.commit_with_retries(100).unwrap()
}

/// Replaces every file of the latest snapshot by one file of `range`.
fn replace_all(store: &Store, range: std::ops::Range<u32>) -> SnapshotId {
    let mut txn = store.begin("replace").unwrap();
    let paths: Vec<String> = txn.base().files.iter().map(|f| f.path.clone()).collect();
    for p in &paths {
        txn.remove(p).unwrap();
    }
    txn.write(Table::Episodes, 0, &[batch(range)], BTreeMap::new()).unwrap();
    txn.commit().unwrap()
}

fn table_files(store: &Store) -> Vec<String> {
    let mut files = store.list_objects("episodes").unwrap();
    files.sort();
    files
}

#[test]
fn vacuum_forgets_old_snapshots_and_deletes_only_the_files_no_kept_snapshot_names() {
    let (_d, _root, store) = new_store();
    let s1 = add(&store, 0..3);
    let old_file = store.manifest(s1).unwrap().files[0].path.clone();
    let s2 = replace_all(&store, 0..2);
    let s3 = add(&store, 10..12);
    assert_eq!(table_files(&store).len(), 3);

    let dry = store.vacuum(2, true).unwrap();
    assert_eq!(dry.kept_snapshots, vec![s2, s3]);
    assert_eq!(dry.forgotten_snapshots, vec![SnapshotId(0), s1]);
    assert_eq!(dry.deleted_files, vec![old_file.clone()]);
    assert!(dry.deleted_bytes > 0);
    assert_eq!(table_files(&store).len(), 3, "a dry run deletes nothing");
    assert_eq!(store.snapshots().unwrap().len(), 4);

    let done = store.vacuum(2, false).unwrap();
    assert_eq!(done.deleted_files, vec![old_file.clone()]);
    assert_eq!(done.deleted_bytes, dry.deleted_bytes);
    assert!(done.restored_files.is_empty());
    assert_eq!(store.snapshots().unwrap(), vec![s2, s3]);
    assert!(!table_files(&store).contains(&old_file));
    for s in [s2, s3] {
        assert!(store.check(s).unwrap().is_ok(), "snapshot {s:?} after the vacuum");
    }
    assert!(
        store.list_objects("_vacuum").unwrap().is_empty(),
        "the aside folder is emptied"
    );
    // Nothing left to do; a new commit goes on from the kept snapshots.
    assert!(store.vacuum(2, false).unwrap().deleted_files.is_empty());
    assert_eq!(add(&store, 20..21), SnapshotId(s3.0 + 1));
}

#[test]
fn keeping_no_snapshot_is_refused() {
    let (_d, _root, store) = new_store();
    add(&store, 0..1);
    let err = store.vacuum(0, false).unwrap_err();
    assert!(matches!(err, StoreError::InvalidChange(_)), "{err}");
    assert!(err.to_string().contains("--keep 1"), "{err}");
}

#[test]
fn a_writer_committing_during_vacuums_never_loses_a_file() {
    // The writer keeps dropping and re-adding the same rows, so the same content-named file is
    // deleted by one snapshot and named again by the next: the case a vacuum must not break.
    let (_d, root, store) = new_store();
    add(&store, 0..2);
    let writer_root = root.clone();
    let writer = std::thread::spawn(move || {
        let store = Store::open(&writer_root).unwrap();
        for k in 0..120u32 {
            let range = if k % 2 == 0 { 100..103 } else { 0..2 };
            let mut txn = store.begin("churn").unwrap();
            let paths: Vec<String> = txn.base().files.iter().map(|f| f.path.clone()).collect();
            for p in &paths {
                txn.remove(p).unwrap();
            }
            txn.write(Table::Episodes, 0, &[batch(range)], BTreeMap::new()).unwrap();
            txn.commit_with_retries(100).unwrap();
        }
    });
    let mut deleted = 0;
    while !writer.is_finished() {
        deleted += store.vacuum(1, false).unwrap().deleted_files.len();
    }
    writer.join().unwrap();
    assert!(
        deleted > 0,
        "the vacuums never overlapped a replaced file; the test proves nothing"
    );
    for s in store.snapshots().unwrap() {
        let report = store.check(s).unwrap();
        assert!(report.is_ok(), "snapshot {s:?} lost a file: {report:?}");
    }
    let latest = store.latest().unwrap();
    assert_eq!(store.manifest(latest).unwrap().rows_of(Table::Episodes), 2);
}

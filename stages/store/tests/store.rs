//! The store's guarantees: snapshots, pinned readers, crash safety, concurrent writers, `check`,
//! engine-neutral files and clear errors on bad input.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use arrow::array::{Array, RecordBatch, StringArray};
use ropeline_schemas::Table;
use ropeline_schemas::rows::EpisodeRow;
use ropeline_store::{ProblemKind, ScanOptions, SnapshotId, Store, StoreError};

fn episode(i: u32, round: u32) -> EpisodeRow {
    EpisodeRow {
        episode_id: format!("feed-e{i:05}"),
        round,
        source: "random".into(),
        split: "train".into(),
        source_file_hash: "ab".repeat(32),
        source_file_name: "log.mcap".into(),
        episode_index: i,
        started_at_ns: i64::from(i),
        ended_at_ns: i64::from(i) + 10,
        transition_count: 50,
        frames_not_copied: 1400,
        ended_by: "reset".into(),
        robot: "test".into(),
        rope_preset: Some("red".into()),
        table_preset: Some("green".into()),
        seed: Some(1),
        calibration_json: "{}".into(),
        flagged_transitions: 0,
    }
}

fn batch(range: std::ops::Range<u32>, round: u32) -> RecordBatch {
    EpisodeRow::to_batch(&range.map(|i| episode(i, round)).collect::<Vec<_>>()).unwrap()
}

fn new_store() -> (tempfile::TempDir, PathBuf, Store) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("store");
    let store = Store::init(root.to_str().unwrap()).unwrap();
    (dir, root, store)
}

fn write(store: &Store, range: std::ops::Range<u32>, round: u32) -> SnapshotId {
    let mut txn = store.begin("test").unwrap();
    txn.write(Table::Episodes, round, &[batch(range, round)], BTreeMap::new())
        .unwrap();
    txn.commit().unwrap()
}

fn ids(store: &Store, snapshot: SnapshotId) -> Vec<String> {
    let snap = store.snapshot(snapshot).unwrap();
    let mut out = Vec::new();
    for b in snap.read_table(Table::Episodes, &ScanOptions::default()).unwrap() {
        let col = b
            .column_by_name("episode_id")
            .unwrap()
            .as_any()
            .downcast_ref::<StringArray>()
            .unwrap();
        out.extend(col.iter().map(|v| v.unwrap().to_string()));
    }
    out.sort();
    out
}

fn parquet_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(entries) = fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(parquet_files(&p));
            } else if p.extension().is_some_and(|x| x == "parquet") {
                out.push(p);
            }
        }
    }
    out
}

#[test]
fn commits_are_snapshots_and_readers_pin_them() {
    let (_d, _root, store) = new_store();
    assert_eq!(store.latest().unwrap(), SnapshotId(0));
    let s1 = write(&store, 0..3, 0);
    let pinned = store.snapshot(s1).unwrap();
    let s2 = write(&store, 3..5, 1);
    assert_eq!((s1, s2), (SnapshotId(1), SnapshotId(2)));
    assert_eq!(ids(&store, s1).len(), 3);
    assert_eq!(ids(&store, s2).len(), 5);
    // A reader pinned on snapshot 1 keeps seeing snapshot 1.
    assert_eq!(pinned.manifest().rows_of(Table::Episodes), 3);
    assert_eq!(
        pinned.read_table(Table::Episodes, &ScanOptions::default()).unwrap()[0].num_rows(),
        3
    );
    let m2 = store.manifest(s2).unwrap();
    assert_eq!(m2.parent, Some(s1));
    assert_eq!(m2.files.len(), 2);
    assert!(
        m2.files
            .iter()
            .all(|f| f.path.starts_with("episodes/round=") && f.path.contains("/part-"))
    );
    // Partition columns come back from the path.
    let b = store
        .snapshot(s2)
        .unwrap()
        .read_table(Table::Episodes, &ScanOptions::default())
        .unwrap();
    assert_eq!(b[0].schema(), Table::Episodes.schema());
    assert_eq!(EpisodeRow::from_batch(&b[1]).unwrap()[0].round, 1);
    assert_eq!(store.snapshots().unwrap(), vec![SnapshotId(0), s1, s2]);
}

#[test]
fn projection_reads_only_the_asked_columns() {
    let (_d, _root, store) = new_store();
    let s = write(&store, 0..4, 2);
    let opts = ScanOptions {
        columns: Some(vec!["episode_id".into(), "round".into()]),
        batch_size: 2,
    };
    let batches = store.snapshot(s).unwrap().read_table(Table::Episodes, &opts).unwrap();
    assert_eq!(batches.len(), 2);
    assert_eq!(batches[0].num_columns(), 2);
    assert_eq!(batches[0].schema().field(1).name(), "round");
}

#[test]
fn a_writer_dropped_before_commit_leaves_the_previous_snapshot_and_no_visible_orphan() {
    let (_d, root, store) = new_store();
    let s1 = write(&store, 0..3, 0);
    {
        let mut txn = store.begin("crashing").unwrap();
        txn.write(Table::Episodes, 0, &[batch(10..20, 0)], BTreeMap::new())
            .unwrap();
        // Dropped without commit: what a killed process leaves.
    }
    assert_eq!(store.latest().unwrap(), s1);
    assert_eq!(ids(&store, s1).len(), 3);
    assert_eq!(
        parquet_files(&root.join("episodes")).len(),
        1,
        "only the committed file is in the table folder"
    );
    assert_eq!(
        parquet_files(&root.join("_staging")).len(),
        1,
        "the orphan stays in staging"
    );
    assert!(store.check(s1).unwrap().is_ok());
    assert_eq!(store.gc_staging(std::time::Duration::ZERO).unwrap(), 1);
    assert!(parquet_files(&root.join("_staging")).is_empty());
    // The next write works as if nothing happened.
    assert_eq!(write(&store, 3..4, 0), SnapshotId(2));
}

#[test]
fn a_second_concurrent_writer_is_rejected_and_a_retry_keeps_both_updates() {
    let (_d, root, store) = new_store();
    let other = Store::open(root.to_str().unwrap()).unwrap();
    let mut a = store.begin("a").unwrap();
    let mut b = other.begin("b").unwrap();
    a.write(Table::Episodes, 0, &[batch(0..2, 0)], BTreeMap::new()).unwrap();
    b.write(Table::Episodes, 0, &[batch(2..5, 0)], BTreeMap::new()).unwrap();
    let mut c = other.begin("c").unwrap();
    c.write(Table::Episodes, 0, &[batch(5..6, 0)], BTreeMap::new()).unwrap();
    assert_eq!(a.commit().unwrap(), SnapshotId(1));
    match b.commit() {
        Err(e @ StoreError::CommitConflict { .. }) => {
            assert!(e.to_string().contains("another writer committed snapshot 1"), "{e}");
        }
        other => panic!("expected a conflict, got {other:?}"),
    }
    assert_eq!(store.latest().unwrap(), SnapshotId(1));
    assert_eq!(c.commit_with_retries(2).unwrap(), SnapshotId(2));
    let all = ids(&store, SnapshotId(2));
    assert_eq!(all, vec!["feed-e00000", "feed-e00001", "feed-e00005"], "no lost update");
}

#[test]
fn racing_writer_threads_never_lose_an_update() {
    let (_d, root, _store) = new_store();
    let root = root.to_str().unwrap().to_string();
    let handles: Vec<_> = (0..4u32)
        .map(|w| {
            let root = root.clone();
            std::thread::spawn(move || {
                let store = Store::open(&root).unwrap();
                for k in 0..3u32 {
                    let mut txn = store.begin("race").unwrap();
                    let start = w * 100 + k * 10;
                    txn.write(Table::Episodes, 0, &[batch(start..start + 2, 0)], BTreeMap::new())
                        .unwrap();
                    txn.commit_with_retries(50).unwrap();
                }
            })
        })
        .collect();
    for h in handles {
        h.join().unwrap();
    }
    let store = Store::open(&root).unwrap();
    assert_eq!(store.latest().unwrap(), SnapshotId(12));
    assert_eq!(ids(&store, SnapshotId(12)).len(), 24);
}

#[test]
fn writing_the_same_rows_twice_is_refused() {
    let (_d, _root, store) = new_store();
    write(&store, 0..3, 0);
    let mut txn = store.begin("again").unwrap();
    txn.write(Table::Episodes, 0, &[batch(0..3, 0)], BTreeMap::new())
        .unwrap();
    assert!(matches!(txn.commit(), Err(StoreError::InvalidChange(_))));
}

#[test]
fn removing_a_file_replaces_rows_without_touching_older_snapshots() {
    let (_d, _root, store) = new_store();
    let s1 = write(&store, 0..3, 0);
    let path = store.manifest(s1).unwrap().files[0].path.clone();
    let mut txn = store.begin("replace").unwrap();
    txn.remove(&path).unwrap();
    txn.write(Table::Episodes, 0, &[batch(0..2, 0)], BTreeMap::new())
        .unwrap();
    let s2 = txn.commit().unwrap();
    assert_eq!(ids(&store, s2).len(), 2);
    assert_eq!(ids(&store, s1).len(), 3);
    assert!(
        store
            .begin("x")
            .unwrap()
            .remove("episodes/round=0/nope.parquet")
            .is_err()
    );
}

#[test]
fn rows_of_another_round_or_another_schema_are_refused() {
    let (_d, _root, store) = new_store();
    let mut txn = store.begin("bad").unwrap();
    assert!(matches!(
        txn.write(Table::Episodes, 1, &[batch(0..2, 0)], BTreeMap::new()),
        Err(StoreError::SchemaMismatch { .. })
    ));
    assert!(matches!(
        txn.write(Table::Transitions, 0, &[batch(0..2, 0)], BTreeMap::new()),
        Err(StoreError::SchemaMismatch { .. })
    ));
}

#[test]
fn check_finds_a_flipped_byte_a_missing_file_and_a_schema_mismatch() {
    let (_d, root, store) = new_store();
    write(&store, 0..3, 0);
    write(&store, 3..6, 1);
    let s3 = write(&store, 6..9, 2);
    assert!(store.check(s3).unwrap().is_ok());
    let m = store.manifest(s3).unwrap();
    let path_of = |round: &str| root.join(&m.files.iter().find(|f| f.partition["round"] == round).unwrap().path);

    // A flipped byte in the middle of round 0's file.
    let p0 = path_of("0");
    let mut bytes = fs::read(&p0).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    fs::write(&p0, bytes).unwrap();
    // Round 1's file is gone.
    fs::remove_file(path_of("1")).unwrap();
    // Round 2's file is valid Parquet of another table.
    let other = ropeline_store::parquet_io::encode(
        Table::Transitions,
        &arrow::datatypes::Schema::new(vec![arrow::datatypes::Field::new(
            "x",
            arrow::datatypes::DataType::Int32,
            false,
        )])
        .into(),
        &[RecordBatch::try_new(
            std::sync::Arc::new(arrow::datatypes::Schema::new(vec![arrow::datatypes::Field::new(
                "x",
                arrow::datatypes::DataType::Int32,
                false,
            )])),
            vec![std::sync::Arc::new(arrow::array::Int32Array::from(vec![1, 2, 3]))],
        )
        .unwrap()],
        &Default::default(),
    )
    .unwrap();
    fs::write(path_of("2"), other).unwrap();

    let report = store.check(s3).unwrap();
    let kinds = |round: &str| -> Vec<ProblemKind> {
        let path = &m.files.iter().find(|f| f.partition["round"] == round).unwrap().path;
        report
            .problems
            .iter()
            .filter(|p| &p.path == path)
            .map(|p| p.kind.clone())
            .collect()
    };
    assert!(kinds("0").contains(&ProblemKind::HashMismatch), "{:?}", report.problems);
    assert_eq!(kinds("1"), vec![ProblemKind::Missing]);
    assert!(
        kinds("2").contains(&ProblemKind::SchemaMismatch),
        "{:?}",
        report.problems
    );
    assert!(!report.is_ok());
}

#[test]
fn files_are_plain_parquet_that_the_parquet_crate_reads_alone() {
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    use parquet::file::reader::{FileReader, SerializedFileReader};
    let (_d, root, store) = new_store();
    let s = write(&store, 0..7, 4);
    let file = &store.manifest(s).unwrap().files[0];
    let path = root.join(&file.path);
    assert!(path.to_str().unwrap().contains("episodes/round=4/part-"));
    let reader = ParquetRecordBatchReaderBuilder::try_new(fs::File::open(&path).unwrap())
        .unwrap()
        .build()
        .unwrap();
    let batches: Vec<RecordBatch> = reader.map(|b| b.unwrap()).collect();
    assert_eq!(batches.iter().map(|b| b.num_rows()).sum::<usize>(), 7);
    let ids = batches[0]
        .column_by_name("episode_id")
        .unwrap()
        .as_any()
        .downcast_ref::<StringArray>()
        .unwrap();
    assert_eq!(ids.value(6), "feed-e00006");
    // The partition column lives in the path, as Hive readers expect.
    assert!(batches[0].column_by_name("round").is_none());
    // Row-group statistics are there for engines to prune with.
    let meta = SerializedFileReader::new(fs::File::open(&path).unwrap()).unwrap();
    let rg = meta.metadata().row_group(0);
    let col = rg
        .columns()
        .iter()
        .find(|c| c.column_path().string() == "started_at_ns")
        .unwrap();
    assert!(col.statistics().is_some());
    assert!(col.column_index_offset().is_some(), "the page index is written");
}

#[test]
fn bad_roots_and_manifests_give_one_line_errors_that_say_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-file");
    fs::write(&file, b"x").unwrap();
    let e = Store::open(file.to_str().unwrap()).unwrap_err();
    assert!(matches!(e, StoreError::RootIsAFile { .. }));
    assert!(e.to_string().contains("is a file, not a directory"));
    let e = Store::open(dir.path().join("nowhere").to_str().unwrap()).unwrap_err();
    assert!(e.to_string().contains("store init"), "{e}");

    let root = dir.path().join("s");
    let store = Store::init(root.to_str().unwrap()).unwrap();
    assert!(matches!(
        Store::init(root.to_str().unwrap()),
        Err(StoreError::AlreadyAStore { .. })
    ));
    write(&store, 0..2, 0);
    let manifest = root.join(SnapshotId(1).manifest_path());
    let good = fs::read(&manifest).unwrap();
    fs::write(&manifest, &good[..good.len() / 2]).unwrap();
    let e = store.manifest(SnapshotId(1)).unwrap_err();
    assert!(matches!(e, StoreError::CorruptManifest { .. }));
    assert!(!e.to_string().contains('\n'));
    assert!(e.to_string().contains("restore the file"), "{e}");

    let text = String::from_utf8(good)
        .unwrap()
        .replacen("\"episodes\": 1", "\"episodes\": 42", 1);
    fs::write(&manifest, text).unwrap();
    let e = store.manifest(SnapshotId(1)).unwrap_err();
    assert!(matches!(e, StoreError::UnknownSchemaVersion { found: 42, .. }), "{e}");
    assert!(e.to_string().contains("upgrade ropeline"));
}

#[test]
fn memory_urls_work_like_directories() {
    let store = Store::init("memory://unit-test/store").unwrap();
    write(&store, 0..3, 0);
    let again = Store::open("memory://unit-test/store").unwrap();
    assert_eq!(ids(&again, SnapshotId(1)).len(), 3);
    assert!(again.check(SnapshotId(1)).unwrap().is_ok());
}

#[test]
fn side_records_are_kept_in_local_and_url_stores_alike_and_never_overwritten() {
    let (_dir, root, local) = new_store();
    let memory = Store::init("memory://side-records").unwrap();
    for store in [&local, &memory] {
        let key = store
            .put_side_object(ropeline_store::SideFolder::Evaluations, "eval-1.json", b"{}".to_vec())
            .unwrap();
        assert_eq!(key, "_evaluations/eval-1.json");
        assert_eq!(store.list_objects("_evaluations").unwrap(), vec![key.clone()]);
        let again = store.put_side_object(ropeline_store::SideFolder::Evaluations, "eval-1.json", b"[]".to_vec());
        assert!(again.is_err(), "a second record of the same name replaced the first");
    }
    assert_eq!(fs::read(root.join("_evaluations/eval-1.json")).unwrap(), b"{}");
}

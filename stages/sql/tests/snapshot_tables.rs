//! The SQL tables of a snapshot read what the store's own reader reads: the same rows, columns,
//! order and types, only the snapshot's live files, older files' new columns at their defaults
//! (in the answer and in filters), and the older snapshot when one is pinned.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use arrow::array::{Array, Int64Array, RecordBatch, StringArray};
use arrow::compute::concat_batches;
use ropeline_schemas::Table;
use ropeline_schemas::rows::TransitionRow;
use ropeline_sql::{Format, SqlError, SqlSession};
use ropeline_store::{ScanOptions, SnapshotId, Store};

fn transition(i: u32, round: u32, slipped: bool) -> TransitionRow {
    TransitionRow {
        transition_id: format!("feed-e00000-t{i:05}"),
        episode_id: "feed-e00000".into(),
        round,
        step: i,
        action_id: u64::from(i),
        source: "random".into(),
        split: if i.is_multiple_of(2) { "train" } else { "val" }.into(),
        before_frame_id: format!("feed-f{i}"),
        after_frame_id: format!("feed-f{}", i + 1),
        image_width: 64,
        image_height: 64,
        pick_px_x: 10.5 + i as f32,
        pick_px_y: 20.5,
        drop_px_x: 30.0,
        drop_px_y: 12.0,
        pick_m_x: 0.1,
        pick_m_y: -0.1,
        theta_rad: 1.0,
        length_m: 0.05,
        pick_class: 7,
        theta_bin: 3,
        length_bin: 2,
        started_at_ns: i64::from(i),
        settled_at_ns: i64::from(i) + 30,
        source_file_hash: "ab".repeat(32),
        request_log_offset: 1,
        result_log_offset: 2,
        rope_displacement_px: 3.0,
        pick_missed_rope: false,
        barely_moved: i == 1,
        rope_left_workspace: false,
        frozen_frame: false,
        slipped,
    }
}

fn write(store: &Store, round: u32, rows: &[TransitionRow]) -> SnapshotId {
    let mut txn = store.begin("test").unwrap();
    let batch = TransitionRow::to_batch(rows).unwrap();
    txn.write(Table::Transitions, round, &[batch], BTreeMap::new()).unwrap();
    txn.commit().unwrap()
}

/// Rewrites snapshot `id`'s only transitions file as ropeline wrote it at schema version 1,
/// before `slipped` existed (as `stages/store/tests/schema_versions.rs` does).
fn make_version_1(root: &Path, id: SnapshotId, rows: &[TransitionRow]) {
    let schema = Table::Transitions.file_schema_at(1);
    let full = TransitionRow::to_batch(rows).unwrap();
    let columns = schema
        .fields()
        .iter()
        .map(|f| full.column_by_name(f.name()).unwrap().clone())
        .collect();
    let batch = RecordBatch::try_new(schema.clone(), columns).unwrap();
    let data = ropeline_store::parquet_io::encode(Table::Transitions, &schema, &[batch], &Default::default()).unwrap();
    let manifest_path = root.join(id.manifest_path());
    let mut manifest: serde_json::Value = serde_json::from_slice(&fs::read(&manifest_path).unwrap()).unwrap();
    let entry = &mut manifest["files"][0];
    fs::write(root.join(entry["path"].as_str().unwrap()), &data).unwrap();
    entry["bytes"] = data.len().into();
    entry["blake3"] = blake3::hash(&data).to_hex().to_string().into();
    entry["schema_version"] = 1.into();
    manifest["schema_versions"]["transitions"] = 1.into();
    fs::write(&manifest_path, serde_json::to_vec_pretty(&manifest).unwrap()).unwrap();
}

fn one_batch(schema: &arrow::datatypes::SchemaRef, batches: &[RecordBatch]) -> RecordBatch {
    concat_batches(schema, batches).unwrap()
}

fn count(session: &SqlSession, sql: &str) -> i64 {
    let (_, batches) = session.query(sql).unwrap();
    let b = &batches[0];
    b.column(0).as_any().downcast_ref::<Int64Array>().unwrap().value(0)
}

/// A store of two snapshots: 3 transitions in round 0 at schema version 1, then 2 in round 1
/// (one slipped) at the current version; and an orphan copy of a file in round 0's folder.
fn two_version_store(root: &Path) -> (Store, SnapshotId, SnapshotId) {
    let store = Store::init(root.to_str().unwrap()).unwrap();
    let old: Vec<_> = (0..3).map(|i| transition(i, 0, false)).collect();
    let s1 = write(&store, 0, &old);
    make_version_1(root, s1, &old);
    let s2 = write(&store, 1, &[transition(3, 1, true), transition(4, 1, false)]);
    let named = root.join(&store.manifest(s2).unwrap().files[1].path);
    fs::copy(&named, root.join("transitions/round=0/part-0000orphan.parquet")).unwrap();
    (Store::open(root.to_str().unwrap()).unwrap(), s1, s2)
}

#[test]
fn tables_read_what_the_store_reads() {
    let dir = tempfile::tempdir().unwrap();
    let (store, s1, s2) = two_version_store(&dir.path().join("store"));
    let session = SqlSession::open(&store, None).unwrap();
    assert_eq!(session.snapshot(), s2);

    let (schema, batches) = session
        .query("SELECT * FROM transitions ORDER BY transition_id")
        .unwrap();
    let logical = Table::Transitions.schema();
    let shape = |s: &arrow::datatypes::Schema| {
        s.fields()
            .iter()
            .map(|f| (f.name().clone(), f.data_type().clone(), f.is_nullable()))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        shape(&schema),
        shape(&logical),
        "the store reader's columns, order, types"
    );
    let sql_rows = TransitionRow::from_batch(&one_batch(&schema, &batches)).unwrap();
    let snap = store.snapshot(s2).unwrap();
    let store_batches = snap.read_table(Table::Transitions, &ScanOptions::default()).unwrap();
    let mut store_rows = TransitionRow::from_batch(&one_batch(&logical, &store_batches)).unwrap();
    store_rows.sort_by(|a, b| a.transition_id.cmp(&b.transition_id));
    assert_eq!(
        sql_rows, store_rows,
        "row for row, the orphan unread, version-1 rows slipped = false"
    );

    // A filter on the column version-1 files lack sees their default, not NULL.
    assert_eq!(count(&session, "SELECT count(*) FROM transitions WHERE NOT slipped"), 4);
    assert_eq!(count(&session, "SELECT count(*) FROM transitions WHERE slipped"), 1);
    assert_eq!(count(&session, "SELECT count(*) FROM transitions WHERE round = 1"), 2);
    let (_, per_round) = session
        .query("SELECT split, count(*) AS n FROM transitions GROUP BY split ORDER BY split")
        .unwrap();
    let b = &per_round[0];
    let splits = b.column(0).as_any().downcast_ref::<StringArray>().unwrap();
    let n = b.column(1).as_any().downcast_ref::<Int64Array>().unwrap();
    assert_eq!((splits.value(0), n.value(0)), ("train", 3));
    assert_eq!((splits.value(1), n.value(1)), ("val", 2));

    let older = SqlSession::open(&store, Some(s1)).unwrap();
    assert_eq!(count(&older, "SELECT count(*) FROM transitions"), 3);
    let empty = SqlSession::open(&store, Some(SnapshotId(0))).unwrap();
    for table in ["episodes", "transitions", "frames"] {
        assert_eq!(count(&empty, &format!("SELECT count(*) FROM {table}")), 0, "{table}");
    }
}

#[test]
fn bad_queries_are_errors_of_the_query_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let (store, _, _) = two_version_store(&dir.path().join("store"));
    let session = SqlSession::open(&store, None).unwrap();
    let mut sink = Vec::new();
    let copy_to = dir.path().join("copied.csv");
    let cases = [
        "SELEC count(*) FROM transitions".to_string(),
        "SELECT no_such_column FROM transitions".to_string(),
        "SELECT count(*) FROM transitions; SELECT 1".to_string(),
        "CREATE TABLE t AS SELECT 1".to_string(),
        format!("COPY transitions TO '{}'", copy_to.display()),
        "INSERT INTO transitions SELECT * FROM transitions".to_string(),
    ];
    for sql in &cases {
        let err = session.run(sql, Format::Csv, &mut sink).unwrap_err();
        assert!(matches!(err, SqlError::BadQuery { .. }), "{sql}: {err}");
        assert!(err.is_bad_query());
        assert!(!err.to_string().contains('\n'), "one line: {err}");
    }
    assert!(!copy_to.exists(), "COPY wrote nothing");
    let err = session.run("SELECT * FROM nope", Format::Table, &mut sink).unwrap_err();
    assert!(
        matches!(&err, SqlError::UnknownTable { name } if name == "nope"),
        "{err}"
    );
    assert!(err.to_string().contains("episodes, transitions or frames"), "{err}");
    assert!(sink.is_empty(), "nothing written for a refused query");
    assert_eq!(
        count(&session, "SELECT count(*) FROM transitions"),
        5,
        "the store is unchanged"
    );
}

#[test]
fn formats_write_the_answer() {
    let dir = tempfile::tempdir().unwrap();
    let (store, _, _) = two_version_store(&dir.path().join("store"));
    let session = SqlSession::open(&store, None).unwrap();
    let sql = "SELECT round, count(*) AS n FROM transitions GROUP BY round ORDER BY round";
    let mut csv = Vec::new();
    assert_eq!(session.run(sql, Format::Csv, &mut csv).unwrap(), 2);
    assert_eq!(String::from_utf8(csv).unwrap(), "round,n\n0,3\n1,2\n");
    let mut json = Vec::new();
    session.run(sql, Format::Json, &mut json).unwrap();
    let json: serde_json::Value = serde_json::from_slice(&json).unwrap();
    assert_eq!(json, serde_json::json!([{"round": 0, "n": 3}, {"round": 1, "n": 2}]));
    let mut table = Vec::new();
    session.run(sql, Format::Table, &mut table).unwrap();
    let table = String::from_utf8(table).unwrap();
    assert!(
        table.contains("| round | n |") && table.ends_with("2 row(s)\n"),
        "{table}"
    );
    let mut empty = Vec::new();
    session
        .run(
            "SELECT transition_id FROM transitions WHERE step > 100",
            Format::Json,
            &mut empty,
        )
        .unwrap();
    assert_eq!(String::from_utf8(empty).unwrap().trim(), "[]");
}

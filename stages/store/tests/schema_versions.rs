//! Stores written before a column was added still read, check and take new writes: the
//! `transitions` files of schema version 1 (before `slipped`) read with `slipped = false`.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use arrow::array::{Array, BooleanArray, RecordBatch};
use ropeline_schemas::Table;
use ropeline_schemas::rows::TransitionRow;
use ropeline_store::{ProblemKind, ScanOptions, SnapshotId, Store, StoreError};

fn transition(i: u32, slipped: bool) -> TransitionRow {
    TransitionRow {
        transition_id: format!("feed-e00000-t{i:05}"),
        episode_id: "feed-e00000".into(),
        round: 0,
        step: i,
        action_id: u64::from(i),
        source: "random".into(),
        split: "train".into(),
        before_frame_id: format!("feed-f{i}"),
        after_frame_id: format!("feed-f{}", i + 1),
        image_width: 64,
        image_height: 64,
        pick_px_x: 10.5,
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

fn write(store: &Store, rows: &[TransitionRow]) -> SnapshotId {
    let mut txn = store.begin("test").unwrap();
    let batch = TransitionRow::to_batch(rows).unwrap();
    txn.write(Table::Transitions, 0, &[batch], BTreeMap::new()).unwrap();
    txn.commit().unwrap()
}

fn read(store: &Store, snapshot: SnapshotId) -> Vec<TransitionRow> {
    let snap = store.snapshot(snapshot).unwrap();
    let batches = snap.read_table(Table::Transitions, &ScanOptions::default()).unwrap();
    let mut rows: Vec<_> = batches
        .iter()
        .flat_map(|b| TransitionRow::from_batch(b).unwrap())
        .collect();
    rows.sort_by(|a, b| a.transition_id.cmp(&b.transition_id));
    rows
}

/// The bytes of a version-1 `transitions` file holding `rows`: no `round` (it is in the path), no
/// `slipped`, version 1 in the schema metadata, as ropeline wrote it before the column existed.
fn version_1_file(rows: &[TransitionRow]) -> Vec<u8> {
    let schema = Table::Transitions.file_schema_at(1);
    let full = TransitionRow::to_batch(rows).unwrap();
    let columns = schema
        .fields()
        .iter()
        .map(|f| full.column_by_name(f.name()).unwrap().clone())
        .collect();
    let batch = RecordBatch::try_new(schema.clone(), columns).unwrap();
    ropeline_store::parquet_io::encode(Table::Transitions, &schema, &[batch], &Default::default()).unwrap()
}

/// Turns snapshot `id`'s only transitions file into a version-1 file and its manifest into one
/// an older build wrote (file and table at `manifest_version`).
fn make_old(root: &Path, id: SnapshotId, rows: &[TransitionRow], manifest_version: u32) {
    let manifest_path = root.join(id.manifest_path());
    let mut manifest: serde_json::Value = serde_json::from_slice(&fs::read(&manifest_path).unwrap()).unwrap();
    let data = version_1_file(rows);
    let entry = &mut manifest["files"][0];
    assert_eq!(entry["table"], "transitions");
    fs::write(root.join(entry["path"].as_str().unwrap()), &data).unwrap();
    entry["bytes"] = data.len().into();
    entry["blake3"] = blake3::hash(&data).to_hex().to_string().into();
    entry["schema_version"] = manifest_version.into();
    manifest["schema_versions"]["transitions"] = manifest_version.into();
    fs::write(&manifest_path, serde_json::to_vec_pretty(&manifest).unwrap()).unwrap();
}

#[test]
fn a_store_written_before_slipped_existed_reads_checks_and_grows() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("store");
    let store = Store::init(root.to_str().unwrap()).unwrap();
    let old_rows: Vec<_> = (0..3).map(|i| transition(i, false)).collect();
    let s1 = write(&store, &old_rows);
    make_old(&root, s1, &old_rows, 1);

    let store = Store::open(root.to_str().unwrap()).unwrap();
    assert!(
        store.check(s1).unwrap().is_ok(),
        "{:?}",
        store.check(s1).unwrap().problems
    );
    assert_eq!(read(&store, s1), old_rows, "every old row reads whole, slipped = false");
    // Asking for the new column alone also works on the old file.
    let only = ScanOptions {
        columns: Some(vec!["slipped".into()]),
        batch_size: 0,
    };
    let batches = store
        .snapshot(s1)
        .unwrap()
        .read_table(Table::Transitions, &only)
        .unwrap();
    let slipped = batches[0].column(0).as_any().downcast_ref::<BooleanArray>().unwrap();
    assert_eq!((slipped.len(), slipped.true_count()), (3, 0));

    // New rows go on top at the current version; both read, both check.
    let new_rows = vec![transition(3, true), transition(4, false)];
    let s2 = write(&store, &new_rows);
    let m2 = store.manifest(s2).unwrap();
    let versions: Vec<u32> = m2.files.iter().map(|f| f.schema_version).collect();
    assert_eq!(versions, vec![1, Table::Transitions.version()]);
    assert!(
        store.check(s2).unwrap().is_ok(),
        "{:?}",
        store.check(s2).unwrap().problems
    );
    let all = read(&store, s2);
    assert_eq!(all.len(), 5);
    assert_eq!(all.iter().filter(|t| t.slipped).count(), 1);
    assert!(all[3].slipped && !all[0].slipped);
}

#[test]
fn a_current_file_without_slipped_is_a_schema_mismatch_not_a_silent_false() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("store");
    let store = Store::init(root.to_str().unwrap()).unwrap();
    let rows: Vec<_> = (0..2).map(|i| transition(i, true)).collect();
    let s1 = write(&store, &rows);
    make_old(&root, s1, &rows, Table::Transitions.version());

    let store = Store::open(root.to_str().unwrap()).unwrap();
    let report = store.check(s1).unwrap();
    assert!(
        report.problems.iter().any(|p| p.kind == ProblemKind::SchemaMismatch),
        "{:?}",
        report.problems
    );
    let err = store
        .snapshot(s1)
        .unwrap()
        .read_table(Table::Transitions, &ScanOptions::default())
        .unwrap_err();
    assert!(matches!(err, StoreError::SchemaMismatch { .. }), "{err}");
    assert!(err.to_string().contains("slipped"), "{err}");
}

#[test]
fn a_file_from_a_newer_schema_version_is_refused_with_the_readable_range() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("store");
    let store = Store::init(root.to_str().unwrap()).unwrap();
    let s1 = write(&store, &[transition(0, false)]);
    let manifest_path = root.join(s1.manifest_path());
    let mut manifest: serde_json::Value = serde_json::from_slice(&fs::read(&manifest_path).unwrap()).unwrap();
    manifest["files"][0]["schema_version"] = (Table::Transitions.version() + 1).into();
    fs::write(&manifest_path, serde_json::to_vec(&manifest).unwrap()).unwrap();
    let err = Store::open(root.to_str().unwrap())
        .and_then(|s| s.manifest(s1))
        .unwrap_err();
    assert!(matches!(err, StoreError::UnknownSchemaVersion { .. }), "{err}");
}

//! `export_lerobot` on small stores built row by row: PNG frames are copied byte for byte,
//! episodes without transitions are left out, and damaged stores (a missing frame, frames of two
//! sizes, a transition of no episode) are errors that name the record and leave no folder.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::Path;

use arrow::array::{Array, AsArray, RecordBatch};
use arrow::datatypes::Int64Type;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use ropeline_export::{ExportError, ExportOptions, export_lerobot};
use ropeline_schemas::rows::{EpisodeRow, FrameRow, TransitionRow};
use ropeline_schemas::{ImageSize, Table};
use ropeline_store::Store;

fn episode(id: &str, round: u32) -> EpisodeRow {
    EpisodeRow {
        episode_id: id.into(),
        round,
        source: if round == 0 { "random" } else { "active" }.into(),
        split: "train".into(),
        source_file_hash: "0".repeat(64),
        source_file_name: "log.mcap".into(),
        episode_index: 0,
        started_at_ns: 0,
        ended_at_ns: 1,
        transition_count: 0,
        frames_not_copied: 0,
        ended_by: "reset".into(),
        robot: "ropeline-sim".into(),
        rope_preset: None,
        table_preset: None,
        seed: None,
        calibration_json: "{}".into(),
        flagged_transitions: 0,
    }
}

fn transition(episode: &str, round: u32, step: u32, before: &str) -> TransitionRow {
    TransitionRow {
        transition_id: format!("{episode}-t{step:05}"),
        episode_id: episode.into(),
        round,
        step,
        action_id: u64::from(step),
        source: "random".into(),
        split: "train".into(),
        before_frame_id: before.into(),
        after_frame_id: before.into(),
        image_width: 4,
        image_height: 3,
        pick_px_x: 1.5 + step as f32,
        pick_px_y: 2.0,
        drop_px_x: 3.0,
        drop_px_y: 2.0,
        pick_m_x: 0.0,
        pick_m_y: 0.0,
        theta_rad: 0.25,
        length_m: 0.05,
        pick_class: 7 + step as u16,
        theta_bin: 1,
        length_bin: 2,
        started_at_ns: 0,
        settled_at_ns: 1,
        source_file_hash: "0".repeat(64),
        request_log_offset: 0,
        result_log_offset: 0,
        rope_displacement_px: 1.0,
        pick_missed_rope: step == 1,
        barely_moved: false,
        rope_left_workspace: false,
        frozen_frame: false,
        slipped: false,
    }
}

fn frame(id: &str, episode: &str, round: u32, size: ImageSize, encoding: &str, image: Vec<u8>) -> FrameRow {
    FrameRow {
        frame_id: id.into(),
        episode_id: episode.into(),
        round,
        captured_at_ns: 0,
        width: size.width,
        height: size.height,
        encoding: encoding.into(),
        image,
        depth_encoding: None,
        depth: None,
        rope_pixel_count: 0,
        mask: vec![0; (size.pixel_count() as usize).div_ceil(8)],
        points_px: vec![],
        thumbnail: vec![0; ropeline_schemas::tables::THUMBNAIL_BYTES],
        source_file_hash: "0".repeat(64),
        log_offset: 0,
    }
}

fn rgb(size: ImageSize, seed: u8) -> Vec<u8> {
    (0..size.pixel_count() as usize * 3)
        .map(|i| (i as u8).wrapping_mul(seed))
        .collect()
}

fn store_with(root: &Path, episodes: &[EpisodeRow], transitions: &[TransitionRow], frames: &[FrameRow]) -> Store {
    let store = Store::init(root.to_str().unwrap()).unwrap();
    let mut txn = store.begin("test").unwrap();
    txn.write(
        Table::Episodes,
        0,
        &[EpisodeRow::to_batch(episodes).unwrap()],
        BTreeMap::new(),
    )
    .unwrap();
    txn.write(
        Table::Transitions,
        0,
        &[TransitionRow::to_batch(transitions).unwrap()],
        BTreeMap::new(),
    )
    .unwrap();
    txn.write(
        Table::Frames,
        0,
        &[FrameRow::to_batch(frames).unwrap()],
        BTreeMap::new(),
    )
    .unwrap();
    txn.commit().unwrap();
    store
}

fn read_parquet(path: &Path) -> Vec<RecordBatch> {
    ParquetRecordBatchReaderBuilder::try_new(File::open(path).unwrap())
        .unwrap()
        .build()
        .unwrap()
        .map(|b| b.unwrap())
        .collect()
}

#[test]
fn png_frames_are_copied_and_episodes_without_transitions_are_left_out() {
    let tmp = tempfile::tempdir().unwrap();
    let size = ImageSize::new(4, 3);
    let png0 = ropeline_vision::encode_png(size, &rgb(size, 3)).unwrap();
    let raw1 = rgb(size, 5);
    let store = store_with(
        &tmp.path().join("store"),
        &[episode("a", 0), episode("empty", 0)],
        &[transition("a", 0, 1, "f1"), transition("a", 0, 0, "f0")],
        &[
            frame("f0", "a", 0, size, "png", png0.clone()),
            frame("f1", "a", 0, size, "rgb8", raw1.clone()),
            frame("unused", "a", 0, size, "rgb8", vec![1; 3]),
        ],
    );
    let out = tmp.path().join("out");
    let summary = export_lerobot(&store.latest_snapshot().unwrap(), &out, &ExportOptions::default()).unwrap();
    assert_eq!(
        (summary.episodes, summary.frames, summary.skipped_empty_episodes),
        (1, 2, 1)
    );
    assert_eq!(summary.data_files, ["data/chunk-000/file-000.parquet"]);
    let batches = read_parquet(&out.join("data/chunk-000/file-000.parquet"));
    assert_eq!(batches.iter().map(|b| b.num_rows()).sum::<usize>(), 2);
    let b = &batches[0];
    let image = b.column_by_name("observation.image").unwrap().as_struct();
    let bytes = image.column_by_name("bytes").unwrap().as_binary::<i32>();
    // Step 0 first: its PNG is the store's bytes; step 1's raw frame is encoded losslessly.
    assert_eq!(bytes.value(0), png0.as_slice());
    assert_eq!(ropeline_vision::decode_png(bytes.value(1)).unwrap(), (size, raw1));
    assert!(image.column_by_name("path").unwrap().is_null(0));
    let ids = b.column_by_name("transition_id").unwrap().as_string::<i32>();
    assert_eq!((ids.value(0), ids.value(1)), ("a-t00000", "a-t00001"));
    let index = b.column_by_name("index").unwrap().as_primitive::<Int64Type>();
    assert_eq!(index.values().to_vec(), [0, 1]);
    let pick = b
        .column_by_name("action.pick_class")
        .unwrap()
        .as_primitive::<Int64Type>();
    assert_eq!(pick.values().to_vec(), [7, 8]);
    let missed = b.column_by_name("quality.pick_missed_rope").unwrap().as_boolean();
    assert_eq!((missed.value(0), missed.value(1)), (false, true));
    let info: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(
        info["features"]["observation.image"]["shape"],
        serde_json::json!([3, 4, 3])
    );
    assert_eq!(info["splits"], serde_json::json!({"train": "0:1"}));
    let stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("meta/stats.json")).unwrap()).unwrap();
    assert_eq!(stats["action.pick_class"]["mean"], serde_json::json!([7.5]));
    assert_eq!(stats["quality.pick_missed_rope"]["mean"], serde_json::json!([0.5]));
    assert!(stats.get("transition_id").is_none());
}

fn export_error(episodes: &[EpisodeRow], transitions: &[TransitionRow], frames: &[FrameRow]) -> ExportError {
    let tmp = tempfile::tempdir().unwrap();
    let store = store_with(&tmp.path().join("store"), episodes, transitions, frames);
    let out = tmp.path().join("out");
    let e = export_lerobot(&store.latest_snapshot().unwrap(), &out, &ExportOptions::default()).unwrap_err();
    let left: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, ["store"], "the failed export left {left:?}");
    e
}

#[test]
fn damaged_stores_are_errors_naming_the_record() {
    let size = ImageSize::new(4, 3);
    let e = export_error(
        &[episode("a", 0)],
        &[transition("a", 0, 0, "f0"), transition("a", 0, 1, "gone")],
        &[frame("f0", "a", 0, size, "rgb8", rgb(size, 1))],
    );
    assert!(
        matches!(&e, ExportError::MissingFrame { frame, transition, .. } if frame == "gone" && transition == "a-t00001"),
        "{e}"
    );

    let other = ImageSize::new(5, 3);
    let e = export_error(
        &[episode("a", 0)],
        &[transition("a", 0, 0, "f0"), transition("a", 0, 1, "f1")],
        &[
            frame("f0", "a", 0, size, "rgb8", rgb(size, 1)),
            frame("f1", "a", 0, other, "rgb8", rgb(other, 1)),
        ],
    );
    assert!(e.to_string().contains("one shape"), "{e}");

    let e = export_error(
        &[episode("a", 0)],
        &[transition("a", 0, 0, "f0"), transition("b", 0, 0, "f0")],
        &[frame("f0", "a", 0, size, "rgb8", rgb(size, 1))],
    );
    assert!(
        matches!(&e, ExportError::OrphanTransition { episode, .. } if episode == "b"),
        "{e}"
    );

    let e = export_error(
        &[episode("a", 0)],
        &[transition("a", 0, 0, "f0")],
        &[frame("f0", "a", 0, size, "rgb8", vec![0; 5])],
    );
    assert!(matches!(&e, ExportError::Frame { frame, .. } if frame == "f0"), "{e}");
}

//! Ingest of rosbag2 recordings written the way rosbag2_storage_mcap writes them: the topic map,
//! every colour and depth layout, before/after frames by stamp, episodes split by resets, and
//! each kind of bad input reported with the rest ingested; and logs ingest cannot read reported
//! unrecognised, never marked ingested. A bag folder split over several files is one recording:
//! the same rows as the unsplit recording, each row keeping its own file's hash; a folder that
//! changed, lost a file or has a bad metadata.yaml is reported and the rest ingested.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ropeline_ingest::ros2::Ros2Config;
use ropeline_ingest::ros2::bag::{
    ACTION_TOPIC, BagFault, BagSpec, BagSummary, BagWriter, CAMERA_INFO_TOPIC, COLOUR_TOPIC, DEPTH_TOPIC,
    WrittenAction, write_synthetic_bag, write_synthetic_bag_folder,
};
use ropeline_ingest::ros2::image::{ColourEncoding, DepthEncoding};
use ropeline_ingest::ros2::msgs;
use ropeline_ingest::{DamageKind, FileReport, FileStatus, IngestConfig, IngestOptions, Progress, RunReport, ingest};
use ropeline_schemas::Table;
use ropeline_schemas::rows::{EpisodeRow, FrameRow, TransitionRow};
use ropeline_store::{ScanOptions, Store};

fn mapped(spec: &BagSpec) -> Ros2Config {
    Ros2Config {
        rgb_topic: COLOUR_TOPIC.into(),
        depth_topic: if spec.depth.is_some() {
            DEPTH_TOPIC.into()
        } else {
            String::new()
        },
        camera_info_topic: CAMERA_INFO_TOPIC.into(),
        action_topic: ACTION_TOPIC.into(),
        table_to_image: spec.table_to_image(),
        settle_s: spec.settle_s,
        ..Ros2Config::default()
    }
}

fn every_chunk(spec: &BagSpec) -> Ros2Config {
    Ros2Config {
        read_every_chunk: true,
        ..mapped(spec)
    }
}

fn opts(ros2: Ros2Config) -> IngestOptions {
    IngestOptions {
        config: IngestConfig {
            threads: 2,
            ros2,
            ..Default::default()
        },
        force: false,
        commit_retries: 0,
    }
}

fn run(store: &Store, inputs: &[PathBuf], o: &IngestOptions) -> RunReport {
    ingest(store, inputs, o, &Progress::default()).unwrap()
}

struct Stored {
    episodes: Vec<EpisodeRow>,
    transitions: Vec<TransitionRow>,
    frames: BTreeMap<String, FrameRow>,
}

fn stored(store: &Store) -> Stored {
    let snap = store.latest_snapshot().unwrap();
    let read = |t| snap.read_table(t, &ScanOptions::default()).unwrap();
    let mut transitions: Vec<TransitionRow> = read(Table::Transitions)
        .iter()
        .flat_map(|b| TransitionRow::from_batch(b).unwrap())
        .collect();
    transitions.sort_by_key(|t| t.action_id);
    Stored {
        episodes: read(Table::Episodes)
            .iter()
            .flat_map(|b| EpisodeRow::from_batch(b).unwrap())
            .collect(),
        transitions,
        frames: read(Table::Frames)
            .iter()
            .flat_map(|b| FrameRow::from_batch(b).unwrap())
            .map(|f| (f.frame_id.clone(), f))
            .collect(),
    }
}

fn bag(dir: &Path, name: &str, spec: &BagSpec) -> (PathBuf, BagSummary) {
    let p = dir.join(name);
    let summary = write_synthetic_bag(&p, spec).unwrap();
    (p, summary)
}

fn new_store(dir: &Path) -> Store {
    Store::open_or_init(dir.join("store").to_str().unwrap()).unwrap()
}

/// Every transition matches its written action: the pick, the place (through the calibration),
/// and its before and after frames by stamp and pixels.
fn assert_matches(s: &Stored, written: &[&WrittenAction], spec: &BagSpec) {
    assert_eq!(s.transitions.len(), written.len(), "transitions {:?}", s.transitions);
    for (t, w) in s.transitions.iter().zip(written) {
        assert_eq!(t.action_id, w.id);
        assert!((f64::from(t.pick_px_x) - w.pick.x).abs() < 1e-3, "{t:?} {w:?}");
        assert!((f64::from(t.pick_px_y) - w.pick.y).abs() < 1e-3);
        assert!((f64::from(t.drop_px_x) - w.place.x).abs() < 1e-3, "{t:?} {w:?}");
        assert!((f64::from(t.drop_px_y) - w.place.y).abs() < 1e-3);
        assert_eq!((t.started_at_ns, t.settled_at_ns), (w.start_ns, w.done_ns));
        assert_eq!((t.image_width, t.image_height), (spec.size.width, spec.size.height));
        let (before, after) = (&s.frames[&t.before_frame_id], &s.frames[&t.after_frame_id]);
        assert_eq!(before.captured_at_ns, w.before_stamp_ns, "action {}", w.id);
        assert_eq!(after.captured_at_ns, w.after_stamp_ns, "action {}", w.id);
        assert_eq!(
            *blake3::hash(&before.image).as_bytes(),
            w.before_rgb,
            "before frame of {}",
            w.id
        );
        assert_eq!(
            *blake3::hash(&after.image).as_bytes(),
            w.after_rgb,
            "after frame of {}",
            w.id
        );
        assert_eq!(before.encoding, "rgb8");
        assert_eq!(before.depth.is_some(), w.before_has_depth, "depth of action {}", w.id);
        assert!(!t.pick_missed_rope && !t.frozen_frame && !t.barely_moved, "{t:?}");
    }
}

fn damage_of(r: &FileReport, kind: DamageKind) -> Vec<&str> {
    r.damage
        .iter()
        .filter(|d| d.kind == kind)
        .map(|d| d.message.as_str())
        .collect()
}

#[test]
fn a_realsense_style_recording_ingests_with_its_frames_chosen_by_stamp() {
    let dir = tempfile::tempdir().unwrap();
    let spec = BagSpec::default();
    let (path, written) = bag(dir.path(), "rec_0.mcap", &spec);
    let store = new_store(dir.path());
    let report = run(&store, std::slice::from_ref(&path), &opts(mapped(&spec)));
    let file = &report.files[0];
    assert_eq!(file.status, FileStatus::Ingested, "{}", report.to_json());
    let s = stored(&store);
    let all: Vec<&WrittenAction> = written.actions.iter().collect();
    assert_matches(&s, &all, &spec);
    // 16UC1 millimetres become metres, 0 (no return) NaN.
    let f = s.frames.values().next().unwrap();
    let depth: Vec<f32> = f
        .depth
        .as_ref()
        .unwrap()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    assert!(depth[0].is_nan());
    assert_eq!(depth[1], 1.0);
    assert_eq!(f.depth_encoding.as_deref(), Some("32FC1"));
    // One episode, its intrinsics kept with the calibration; every frame copied or counted.
    assert_eq!(s.episodes.len(), 1);
    let cal: serde_json::Value = serde_json::from_str(&s.episodes[0].calibration_json).unwrap();
    assert_eq!(cal["camera_info"]["k"][2], f64::from(spec.size.width) / 2.0);
    assert_eq!(s.episodes[0].frames_not_copied + s.frames.len() as u64, written.frames);
    assert!(store.check(store.latest().unwrap()).unwrap().problems.is_empty());
    // A second run takes nothing more.
    let again = run(&store, &[path], &opts(mapped(&spec)));
    assert_eq!(again.files[0].status, FileStatus::Skipped);
}

#[test]
fn only_the_chunks_holding_kept_frames_are_decompressed_and_the_rows_are_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let spec = BagSpec {
        actions: 5,
        idle_s: 2.0,
        chunk_bytes: 64 << 10,
        reset_every: 2,
        ..BagSpec::default()
    };
    let (path, written) = bag(dir.path(), "rec.mcap", &spec);
    let ingest_into = |name: &str, ros2: Ros2Config| {
        let store = Store::open_or_init(dir.path().join(name).to_str().unwrap()).unwrap();
        let report = run(&store, std::slice::from_ref(&path), &opts(ros2));
        assert_eq!(report.files[0].status, FileStatus::Ingested, "{}", report.to_json());
        (report.files[0].counts.clone(), stored(&store))
    };
    let near = Ros2Config {
        frame_latency_s: 0.1,
        ..mapped(&spec)
    };
    let (some, selective) = ingest_into("selective", near);
    let (all, whole) = ingest_into("whole", every_chunk(&spec));
    assert_eq!(all.chunks_not_read, 0);
    assert!(some.chunks_not_read * 2 > some.chunks, "{some:?}");
    assert_eq!(some.chunks, all.chunks);
    assert_eq!(
        some.messages, all.messages,
        "messages of chunks passed over are counted"
    );
    let all_actions: Vec<&WrittenAction> = written.actions.iter().collect();
    assert_matches(&selective, &all_actions, &spec);
    assert_eq!(selective.transitions, whole.transitions);
    assert_eq!(selective.frames, whole.frames);
    let mut a = selective.episodes.clone();
    let mut b = whole.episodes.clone();
    a.sort_by_key(|e| e.episode_index);
    b.sort_by_key(|e| e.episode_index);
    assert_eq!(a, b, "frames_not_copied counts the frames of chunks passed over");
}

#[test]
fn every_colour_layout_and_32fc1_depth_read_back_as_rgb8_and_metres() {
    for (colour, padding, depth) in [
        (ColourEncoding::Bgr8, 5, Some(DepthEncoding::Metres32)),
        (ColourEncoding::Rgba8, 0, None),
        (ColourEncoding::Bgra8, 12, Some(DepthEncoding::Millimetres16)),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let spec = BagSpec {
            colour,
            row_padding: padding,
            depth,
            actions: 3,
            ..BagSpec::default()
        };
        let (path, written) = bag(dir.path(), "rec.mcap", &spec);
        let store = new_store(dir.path());
        let report = run(&store, &[path], &opts(mapped(&spec)));
        assert_eq!(
            report.files[0].status,
            FileStatus::Ingested,
            "{colour:?}: {}",
            report.to_json()
        );
        let s = stored(&store);
        let all: Vec<&WrittenAction> = written.actions.iter().collect();
        assert_matches(&s, &all, &spec);
        if depth == Some(DepthEncoding::Metres32) {
            let f = s.frames.values().next().unwrap();
            let d = f.depth.as_ref().unwrap();
            assert_eq!(f32::from_le_bytes(d[4..8].try_into().unwrap()), 1.0);
        }
    }
}

#[test]
fn png_compressed_colour_frames_read_back_as_the_recorded_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let spec = BagSpec {
        png: true,
        actions: 3,
        ..BagSpec::default()
    };
    let (path, written) = bag(dir.path(), "rec.mcap", &spec);
    let store = new_store(dir.path());
    let report = run(&store, &[path], &opts(mapped(&spec)));
    assert_eq!(report.files[0].status, FileStatus::Ingested, "{}", report.to_json());
    let all: Vec<&WrittenAction> = written.actions.iter().collect();
    assert_matches(&stored(&store), &all, &spec);
}

#[test]
fn pose_array_actions_in_table_metres_become_the_recorded_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let spec = BagSpec {
        pose_array: true,
        actions: 4,
        ..BagSpec::default()
    };
    let (path, written) = bag(dir.path(), "rec.mcap", &spec);
    let store = new_store(dir.path());
    let report = run(&store, &[path], &opts(mapped(&spec)));
    assert_eq!(report.files[0].status, FileStatus::Ingested, "{}", report.to_json());
    let all: Vec<&WrittenAction> = written.actions.iter().collect();
    assert_matches(&stored(&store), &all, &spec);
}

#[test]
fn reset_messages_split_the_recording_into_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let spec = BagSpec {
        actions: 7,
        reset_every: 3,
        ..BagSpec::default()
    };
    let (path, written) = bag(dir.path(), "rec.mcap", &spec);
    let store = new_store(dir.path());
    let report = run(&store, &[path], &opts(mapped(&spec)));
    assert_eq!(report.files[0].status, FileStatus::Ingested, "{}", report.to_json());
    let s = stored(&store);
    let mut eps = s.episodes.clone();
    eps.sort_by_key(|e| e.episode_index);
    assert_eq!(
        eps.iter().map(|e| e.transition_count).collect::<Vec<_>>(),
        vec![3, 3, 1]
    );
    assert_eq!(
        eps.iter().map(|e| e.ended_by.as_str()).collect::<Vec<_>>(),
        ["reset", "reset", "end_of_log"]
    );
    for t in &s.transitions {
        let w = &written.actions[t.action_id as usize];
        assert_eq!(t.episode_id, eps[w.episode as usize].episode_id, "{t:?}");
        assert_eq!(t.step, (t.action_id % 3) as u32);
    }
}

#[test]
fn an_unmapped_recording_is_unrecognised_until_the_configuration_maps_it() {
    let dir = tempfile::tempdir().unwrap();
    let spec = BagSpec::default();
    let (path, written) = bag(dir.path(), "rec.mcap", &spec);
    let store = new_store(dir.path());
    let first = run(&store, std::slice::from_ref(&path), &opts(Ros2Config::default()));
    let f = &first.files[0];
    assert_eq!(f.status, FileStatus::Unrecognised, "{}", first.to_json());
    let note = f.note.as_deref().unwrap();
    for want in [
        "rgb_topic",
        "action_topic",
        "table_to_image",
        COLOUR_TOPIC,
        "sensor_msgs/msg/Image",
    ] {
        assert!(note.contains(want), "{want} in {note}");
    }
    assert!(first.any_damage());
    assert_eq!(first.totals.unrecognised, 1);
    assert!(first.snapshots.is_empty(), "nothing committed: {:?}", first.snapshots);
    // Topics that are not in the recording: still unrecognised, and the note lists its topics.
    let wrong = Ros2Config {
        rgb_topic: "/camera/camera/color/image_raw".into(),
        ..mapped(&spec)
    };
    let second = run(&store, std::slice::from_ref(&path), &opts(wrong));
    assert_eq!(second.files[0].status, FileStatus::Unrecognised, "{}", second.to_json());
    assert!(
        second.files[0]
            .note
            .as_deref()
            .unwrap()
            .contains("/camera/camera/color/image_raw")
    );
    // Mapped, the same file is read (not skipped as already ingested).
    let third = run(&store, &[path], &opts(mapped(&spec)));
    assert_eq!(third.files[0].status, FileStatus::Ingested, "{}", third.to_json());
    assert_eq!(stored(&store).transitions.len(), written.actions.len());
}

#[test]
fn an_mcap_with_none_of_the_expected_topics_is_reported_and_read_again_later() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("foreign.mcap");
    let mut w = mcap::WriteOptions::new()
        .profile("")
        .create(std::io::BufWriter::new(std::fs::File::create(&path).unwrap()))
        .unwrap();
    let schema = w.add_schema("foxglove.Log", "jsonschema", b"{}").unwrap();
    let ch = w.add_channel(schema, "/rosout", "json", &BTreeMap::new()).unwrap();
    let header = mcap::records::MessageHeader {
        channel_id: ch,
        sequence: 0,
        log_time: 1,
        publish_time: 1,
    };
    w.write_to_known_channel(&header, b"{\"message\":\"hello\"}").unwrap();
    w.finish().unwrap();
    drop(w);
    let store = new_store(dir.path());
    for _ in 0..2 {
        let r = run(&store, std::slice::from_ref(&path), &opts(Ros2Config::default()));
        let f = &r.files[0];
        assert_eq!(f.status, FileStatus::Unrecognised, "{}", r.to_json());
        assert!(f.note.as_deref().unwrap().contains("/rosout"), "{:?}", f.note);
        assert!(r.human_summary().contains("1 unrecognised"), "{}", r.human_summary());
        assert_eq!(r.totals.ingested, 0);
    }
    assert!(ropeline_ingest::ingested_sources(&store).unwrap().is_empty());
}

/// Ingests a recording with `faults`, checks one problem of `kind` mentions each of `want`, and
/// that every action but `lost` was ingested as written.
fn faulty(faults: Vec<BagFault>, ros2: impl Fn(&BagSpec) -> Ros2Config, kind: DamageKind, want: &[&str], lost: &[u64]) {
    let dir = tempfile::tempdir().unwrap();
    let spec = BagSpec {
        faults,
        ..BagSpec::default()
    };
    let (path, written) = bag(dir.path(), "rec.mcap", &spec);
    let store = new_store(dir.path());
    let report = run(&store, &[path], &opts(ros2(&spec)));
    let f = &report.files[0];
    assert_eq!(f.status, FileStatus::Damaged, "{}", report.to_json());
    let messages = damage_of(f, kind);
    assert!(
        messages.iter().any(|m| want.iter().all(|w| m.contains(w))),
        "no {kind:?} problem mentioning {want:?}: {}",
        report.to_json()
    );
    let kept: Vec<&WrittenAction> = written.actions.iter().filter(|a| !lost.contains(&a.id)).collect();
    assert_matches(&stored(&store), &kept, &spec);
    assert!(store.check(store.latest().unwrap()).unwrap().problems.is_empty());
}

#[test]
fn an_unknown_colour_encoding_is_reported_per_frame_and_the_rest_ingested() {
    // The bad frame lies in no frame's window: reported when every chunk is read.
    faulty(
        vec![BagFault::UnknownEncoding(2)],
        every_chunk,
        DamageKind::BadMessage,
        &["yuv422", "rgb8", COLOUR_TOPIC],
        &[],
    );
}

#[test]
fn an_action_without_done_is_reported_and_the_others_ingested() {
    faulty(
        vec![BagFault::NoDone(3)],
        mapped,
        DamageKind::BadAction,
        &["action 3", "no done", "[ingest.ros2.json] done"],
        &[3],
    );
}

#[test]
fn the_last_action_without_done_is_reported_at_the_end_of_the_recording() {
    faulty(
        vec![BagFault::NoDone(5)],
        mapped,
        DamageKind::BadAction,
        &["action 5", "end of the recording"],
        &[5],
    );
}

#[test]
fn a_stamp_going_backwards_is_reported_and_the_frame_not_used() {
    faulty(
        vec![BagFault::StampBackwards(1)],
        every_chunk,
        DamageKind::OutOfOrder,
        &["goes backwards", COLOUR_TOPIC],
        &[],
    );
}

#[test]
fn a_depth_image_of_another_size_is_reported_and_its_frame_kept_without_depth() {
    faulty(
        vec![BagFault::DepthSize(2)],
        mapped,
        DamageKind::WrongImageSize,
        &["depth_topic", "48x36", "96x72"],
        &[],
    );
}

#[test]
fn a_configured_topic_the_recording_lacks_is_reported_and_the_rest_ingested() {
    let no_depth = |spec: &BagSpec| Ros2Config {
        depth_topic: "/camera/depth/image_rect_raw".into(),
        ..mapped(spec)
    };
    let dir = tempfile::tempdir().unwrap();
    let spec = BagSpec {
        depth: None,
        ..BagSpec::default()
    };
    let (path, written) = bag(dir.path(), "rec.mcap", &spec);
    let store = new_store(dir.path());
    let report = run(&store, &[path], &opts(no_depth(&spec)));
    let f = &report.files[0];
    assert_eq!(f.status, FileStatus::Damaged, "{}", report.to_json());
    let m = damage_of(f, DamageKind::MissingTopic);
    assert!(
        m.iter().any(|m| m.contains("depth_topic")
            && m.contains("/camera/depth/image_rect_raw")
            && m.contains(COLOUR_TOPIC)),
        "{m:?}"
    );
    let all: Vec<&WrittenAction> = written.actions.iter().collect();
    assert_matches(&stored(&store), &all, &spec);
}

#[test]
fn a_ros2idl_schema_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("idl.mcap");
    let mut w = BagWriter::create(&path, 1 << 20, None).unwrap();
    let ch = w
        .add_topic_with_schema(
            COLOUR_TOPIC,
            msgs::IMAGE,
            "ros2idl",
            "module sensor_msgs { module msg { struct Image {}; }; };",
        )
        .unwrap();
    let action = w.add_topic(ACTION_TOPIC, msgs::STRING).unwrap();
    w.write(ch, 10, &[0, 1, 0, 0]).unwrap();
    w.write(action, 11, &msgs::encode_string("{\"phase\":\"start\"}"))
        .unwrap();
    w.finish().unwrap();
    let store = new_store(dir.path());
    let spec = BagSpec::default();
    let report = run(&store, &[path], &opts(mapped(&spec)));
    let f = &report.files[0];
    assert_eq!(f.status, FileStatus::Unrecognised, "{}", report.to_json());
    let m = damage_of(f, DamageKind::UnknownSchema);
    assert!(
        m.iter().any(|m| m.contains("ros2idl") && m.contains(COLOUR_TOPIC)),
        "{m:?}"
    );
}

/// A recording that splits into many files, with actions running across the splits.
fn split_spec() -> BagSpec {
    BagSpec {
        actions: 8,
        chunk_bytes: 256 << 10,
        ..BagSpec::default()
    }
}

/// About 1.2 s of the camera: shorter than from a before frame to its after frame (1.5 s).
const SPLIT_BYTES: u64 = 1_300_000;

fn split_bag(dir: &Path, spec: &BagSpec) -> (PathBuf, BagSummary) {
    let folder = dir.join("rosbag2_2026_12_25-08_00_00");
    let written = write_synthetic_bag_folder(&folder, "rosbag2_2026_12_25-08_00_00", SPLIT_BYTES, spec).unwrap();
    (folder, written)
}

/// A transition's action id, start and end, pick and place pixels, before and after frames'
/// stamps and pixel hashes.
type Essence = (u64, i64, i64, f32, f32, f32, f32, i64, i64, [u8; 32], [u8; 32]);

/// What a transition is, whatever file its rows came from.
fn essence(s: &Stored) -> Vec<Essence> {
    s.transitions
        .iter()
        .map(|t| {
            let (b, a) = (&s.frames[&t.before_frame_id], &s.frames[&t.after_frame_id]);
            (
                t.action_id,
                t.started_at_ns,
                t.settled_at_ns,
                t.pick_px_x,
                t.pick_px_y,
                t.drop_px_x,
                t.drop_px_y,
                b.captured_at_ns,
                a.captured_at_ns,
                *blake3::hash(&b.image).as_bytes(),
                *blake3::hash(&a.image).as_bytes(),
            )
        })
        .collect()
}

#[test]
fn a_split_bag_folder_ingests_as_one_recording_with_the_unsplit_transitions() {
    let dir = tempfile::tempdir().unwrap();
    let spec = split_spec();
    let (file, written) = bag(dir.path(), "whole.mcap", &spec);
    let (folder, split_written) = split_bag(dir.path(), &spec);
    assert_eq!(written.actions, split_written.actions);
    let files: Vec<_> = std::fs::read_dir(&folder)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".mcap"))
        .collect();
    assert!(files.len() >= 4, "the recording splits into several files: {files:?}");

    let whole_store = Store::open_or_init(dir.path().join("whole").to_str().unwrap()).unwrap();
    let r = run(&whole_store, std::slice::from_ref(&file), &opts(mapped(&spec)));
    assert_eq!(r.files[0].status, FileStatus::Ingested, "{}", r.to_json());
    let whole = stored(&whole_store);

    for (name, ros2) in [("split", mapped(&spec)), ("split_every_chunk", every_chunk(&spec))] {
        let store = Store::open_or_init(dir.path().join(name).to_str().unwrap()).unwrap();
        let report = run(&store, std::slice::from_ref(&folder), &opts(ros2));
        assert_eq!(
            report.files.len(),
            1,
            "the folder is one recording: {}",
            report.to_json()
        );
        let f = &report.files[0];
        assert_eq!(f.status, FileStatus::Ingested, "{}", report.to_json());
        assert_eq!(f.path, folder.display().to_string());
        assert_eq!(f.files.len(), files.len());
        let s = stored(&store);
        let all: Vec<&WrittenAction> = written.actions.iter().collect();
        assert_matches(&s, &all, &spec);
        assert_eq!(essence(&s), essence(&whole), "{name}");
        // One episode across the split, named by the bag; every frame copied or counted.
        assert_eq!(s.episodes.len(), 1);
        let ep = &s.episodes[0];
        assert_eq!(ep.source_file_hash, f.hash);
        assert_eq!(ep.source_file_name, "rosbag2_2026_12_25-08_00_00");
        assert_eq!(ep.frames_not_copied + s.frames.len() as u64, written.frames);
        // Lineage: each row names the split file its message is in, and the offset is in that file.
        let hashes: BTreeMap<&str, &str> = f.files.iter().map(|p| (p.hash.as_str(), p.name.as_str())).collect();
        let frame_files: std::collections::BTreeSet<&str> = s
            .frames
            .values()
            .map(|fr| hashes[fr.source_file_hash.as_str()])
            .collect();
        assert!(
            frame_files.len() >= 3,
            "frames come from several files: {frame_files:?}"
        );
        for fr in s.frames.values() {
            let len = std::fs::metadata(folder.join(hashes[fr.source_file_hash.as_str()]))
                .unwrap()
                .len();
            assert!(fr.log_offset < len);
        }
        let across = s
            .transitions
            .iter()
            .filter(|t| {
                let (b, a) = (&s.frames[&t.before_frame_id], &s.frames[&t.after_frame_id]);
                b.source_file_hash != a.source_file_hash
            })
            .count();
        assert!(
            across > 0,
            "some action's before and after frames lie in neighbouring files"
        );
        assert!(
            !f.split_requests.is_empty(),
            "some action starts in one file and ends in the next"
        );
        for req in &f.split_requests {
            let t = s
                .transitions
                .iter()
                .find(|t| t.transition_id == req.transition_id)
                .unwrap();
            assert_ne!(t.source_file_hash, req.file_hash);
            assert_eq!(hashes[req.file_hash.as_str()], req.file);
            assert_eq!(t.request_log_offset, req.offset);
        }
        assert!(store.check(store.latest().unwrap()).unwrap().problems.is_empty());
        let again = run(&store, std::slice::from_ref(&folder), &opts(mapped(&spec)));
        assert_eq!(again.files[0].status, FileStatus::Skipped, "{}", again.to_json());
        // A split file given by itself is part of a bag already in the store.
        let part = folder.join(&f.files[1].name);
        let alone = run(&store, &[part], &opts(mapped(&spec)));
        assert_eq!(alone.files[0].status, FileStatus::Skipped, "{}", alone.to_json());
        assert!(alone.files[0].note.as_deref().unwrap().contains("split file"));
    }
}

#[test]
fn a_split_file_that_changed_since_its_folder_was_ingested_is_named_and_force_replaces_the_rows() {
    let dir = tempfile::tempdir().unwrap();
    let spec = split_spec();
    let (folder, _) = split_bag(dir.path(), &spec);
    let store = new_store(dir.path());
    let first = run(&store, std::slice::from_ref(&folder), &opts(mapped(&spec)));
    assert_eq!(first.files[0].status, FileStatus::Ingested, "{}", first.to_json());
    // The recording went on for one more action: its earlier files are the same, its last one
    // is not.
    let changed = first.files[0].files.last().unwrap().name.clone();
    let longer = BagSpec {
        actions: spec.actions + 1,
        ..spec.clone()
    };
    let (_, written) = split_bag(dir.path(), &longer);
    let again = run(&store, std::slice::from_ref(&folder), &opts(mapped(&spec)));
    let f = &again.files[0];
    assert_eq!(f.status, FileStatus::Conflicting, "{}", again.to_json());
    let note = f.note.as_deref().unwrap();
    assert!(
        note.contains(&format!("{changed} changed")) && note.contains("--force"),
        "{note}"
    );
    assert!(again.any_damage());
    assert!(again.snapshots.is_empty(), "nothing is taken");
    let forced = IngestOptions {
        force: true,
        ..opts(mapped(&spec))
    };
    let replaced = run(&store, std::slice::from_ref(&folder), &forced);
    assert_eq!(replaced.files[0].status, FileStatus::Ingested, "{}", replaced.to_json());
    let s = stored(&store);
    assert_eq!(
        s.transitions.len(),
        written.actions.len(),
        "the rows are replaced, not doubled"
    );
    assert_eq!(s.episodes.len(), 1);
    let later = run(&store, std::slice::from_ref(&folder), &opts(mapped(&spec)));
    assert_eq!(later.files[0].status, FileStatus::Skipped, "{}", later.to_json());
}

#[test]
fn a_missing_split_file_and_a_bad_metadata_yaml_are_reported_per_folder_and_the_rest_ingested() {
    let dir = tempfile::tempdir().unwrap();
    let spec = BagSpec {
        actions: 4,
        ..split_spec()
    };
    let missing = dir.path().join("missing");
    write_synthetic_bag_folder(&missing, "missing", SPLIT_BYTES, &spec).unwrap();
    let lost = "missing_1.mcap";
    std::fs::remove_file(missing.join(lost)).unwrap();
    let bad = dir.path().join("bad");
    write_synthetic_bag_folder(&bad, "bad", SPLIT_BYTES, &spec).unwrap();
    std::fs::write(
        bad.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  relative_file_paths: [bad_0.mcap\n",
    )
    .unwrap();
    let good = dir.path().join("good");
    let written = write_synthetic_bag_folder(&good, "good", SPLIT_BYTES, &spec).unwrap();
    let store = new_store(dir.path());
    let report = run(&store, &[dir.path().to_path_buf()], &opts(mapped(&spec)));
    let by_path = |p: &Path| report.files.iter().find(|f| f.path == p.display().to_string()).unwrap();
    assert_eq!(report.files.len(), 3, "one report per folder: {}", report.to_json());
    let m = by_path(&missing);
    assert_eq!(m.status, FileStatus::Failed);
    let note = m.note.as_deref().unwrap();
    assert!(note.contains(lost) && note.contains("ros2 bag reindex"), "{note}");
    let b = by_path(&bad);
    assert_eq!(b.status, FileStatus::Failed);
    let note = b.note.as_deref().unwrap();
    assert!(
        note.contains("metadata.yaml") && note.contains("does not parse"),
        "{note}"
    );
    assert_eq!(by_path(&good).status, FileStatus::Ingested, "{}", report.to_json());
    assert_eq!(stored(&store).transitions.len(), written.actions.len());
    // Neither is marked ingested: restored, the folder is read.
    let ingested = ropeline_ingest::ingested_sources(&store).unwrap();
    assert_eq!(ingested.len(), 1);
    write_synthetic_bag_folder(&missing, "missing", SPLIT_BYTES, &spec).unwrap();
    let restored = run(&store, &[missing.join("metadata.yaml")], &opts(mapped(&spec)));
    assert_eq!(restored.files[0].status, FileStatus::Ingested, "{}", restored.to_json());
}

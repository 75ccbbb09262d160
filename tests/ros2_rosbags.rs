//! rosbag2 ingest checked against an independent rosbag2 implementation: a bag folder written by
//! the Python `rosbags` package (`tests/rosbags/write_bag.py`, in a venv that
//! `tests/rosbags/setup.sh` makes) rather than by ropeline's own writer, a RealSense-style 30 Hz
//! recording (rgb8 colour, 16UC1 aligned depth, camera info, JSON actions with a reset, and a
//! `/rosout` nothing maps), ingested with the `ropeline` binary through `[ingest.ros2]` in a
//! `ropeline.toml`. The store's transitions must be the actions the script published, and their
//! before and after frames the ones it says a correct ingest chooses by `header.stamp`, pixel for
//! pixel (SHA-256 of the rgb8 and of the depth in millimetres); `store check` must pass. Once with
//! uncompressed chunks (what rosbag2_storage_mcap writes by default) and once with zstd chunks
//! (its `zstd_fast` and `zstd_small` presets). A bag whose messages rosbag2 compressed one by one
//! (`--compression-mode message`) is refused by name, with what to do, and nothing of it is taken.
//!
//! Set `SKIP_PYTHON_TESTS=1` (not a `ROPELINE_` name: the binary would read that as a
//! configuration key) to skip these tests on a machine with no package index.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use common::{json, ok, run};
use serde_json::Value;
use sha2::{Digest, Sha256};

fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

/// The venv's python (`tests/rosbags/setup.sh`), set up once for both tests; `None` when the
/// Python tests are skipped.
fn python() -> Option<&'static Path> {
    static PYTHON: OnceLock<Option<PathBuf>> = OnceLock::new();
    PYTHON
        .get_or_init(|| common::python_env("rosbags", "the rosbags tests are"))
        .as_deref()
}

/// Writes the bag folder `dir/<name>` with rosbags (`flags` for write_bag.py); returns it and what
/// the script expects.
fn write_bag(python: &Path, dir: &Path, name: &str, seed: u64, flags: &[&str]) -> (PathBuf, Value) {
    let bag = dir.join(name);
    let expected = dir.join(format!("{name}.expected.json"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/rosbags/write_bag.py");
    let mut c = Command::new(python);
    c.arg(&script)
        .arg(&bag)
        .arg(&expected)
        .args(["--seed", &seed.to_string()])
        .args(flags);
    let o = c.output().expect("run python");
    assert!(
        o.status.success(),
        "write_bag.py failed:\n{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(bag.join("metadata.yaml").is_file(), "rosbags wrote a bag folder");
    (bag, json(&expected))
}

/// `[ingest.ros2]` for the recording, from what the script says it recorded.
fn config_file(dir: &Path, e: &Value) -> PathBuf {
    let path = dir.join("ropeline.toml");
    let topic = |k: &str| e["topics"][k].as_str().unwrap().to_owned();
    let text = format!(
        "[ingest.ros2]\nrgb_topic = \"{}\"\ndepth_topic = \"{}\"\ncamera_info_topic = \"{}\"\naction_topic = \"{}\"\ntable_to_image = {}\nsettle_s = {}\nrobot = \"ur5-lab\"\n",
        topic("rgb"),
        topic("depth"),
        topic("camera_info"),
        topic("action"),
        e["table_to_image"],
        e["settle_s"],
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// The stored depth (`32FC1` metres, NaN for no return) back in the recording's `16UC1`
/// millimetres (0 for no return), as little-endian bytes.
fn depth_as_mm(metres: &[u8]) -> Vec<u8> {
    metres
        .chunks_exact(4)
        .flat_map(|b| {
            let m = f32::from_le_bytes(b.try_into().unwrap());
            let mm = if m.is_nan() { 0 } else { (m * 1000.0).round() as u16 };
            mm.to_le_bytes()
        })
        .collect()
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

/// The store holds exactly what the script published: one transition per action, its frames the
/// ones chosen by stamp, pixel for pixel, in the episodes the reset divides.
fn check_store(store: &Path, e: &Value, bag_name: &str) {
    let common::StoreRows {
        transitions: ts,
        frames,
        episodes,
    } = common::store_rows(store);

    let (w, h) = (
        e["width"].as_u64().unwrap() as u32,
        e["height"].as_u64().unwrap() as u32,
    );
    assert_eq!(episodes.len() as u64, e["episodes"].as_u64().unwrap(), "{episodes:?}");
    let ended: Vec<&str> = episodes.iter().map(|ep| ep.ended_by.as_str()).collect();
    assert_eq!(ended, ["reset", "end_of_log"]);
    let info = &e["camera_info"];
    for ep in &episodes {
        assert_eq!(ep.robot, "ur5-lab");
        assert_eq!(ep.source_file_name, bag_name);
        let cal: Value = serde_json::from_str(&ep.calibration_json).unwrap();
        let got = &cal["camera_info"];
        assert_eq!(
            (got["width"].as_u64(), got["height"].as_u64()),
            (Some(w.into()), Some(h.into())),
            "{cal}"
        );
        assert_eq!(got["distortion_model"], info["distortion_model"], "{cal}");
        for key in ["k", "p", "d"] {
            assert_eq!(f64s(&got[key]), f64s(&info[key]), "camera_info.{key}: {cal}");
        }
    }
    let episode_of: BTreeMap<&str, u32> = episodes
        .iter()
        .map(|ep| (ep.episode_id.as_str(), ep.episode_index))
        .collect();

    let actions = e["actions"].as_array().unwrap();
    let ids: Vec<u64> = ts.iter().map(|t| t.action_id).collect();
    let want: Vec<u64> = actions.iter().map(|a| a["id"].as_u64().unwrap()).collect();
    assert_eq!(ids, want, "one transition per action published");
    let first = episodes[0].episode_index;
    for (t, a) in ts.iter().zip(actions) {
        let id = t.action_id;
        let xy = |k: &str| f64s(&a[k]);
        let (pick, place) = (xy("pick"), xy("place"));
        assert!(
            (f64::from(t.pick_px_x) - pick[0]).abs() < 1e-3 && (f64::from(t.pick_px_y) - pick[1]).abs() < 1e-3,
            "action {id}: pick ({}, {}) is not {pick:?}",
            t.pick_px_x,
            t.pick_px_y
        );
        assert!(
            (f64::from(t.drop_px_x) - place[0]).abs() < 1e-3 && (f64::from(t.drop_px_y) - place[1]).abs() < 1e-3,
            "action {id}: drop ({}, {}) is not the place {place:?}",
            t.drop_px_x,
            t.drop_px_y
        );
        assert_eq!(t.source, a["source"].as_str().unwrap(), "action {id}");
        assert_eq!(
            (t.started_at_ns, t.settled_at_ns),
            (a["start_ns"].as_i64().unwrap(), a["done_ns"].as_i64().unwrap()),
            "action {id}: the start and done stamps"
        );
        assert_eq!((t.image_width, t.image_height), (w, h));
        assert_eq!(
            u64::from(episode_of[t.episode_id.as_str()] - first),
            a["episode"].as_u64().unwrap(),
            "action {id}: its episode"
        );
        for (which, frame_id) in [("before", &t.before_frame_id), ("after", &t.after_frame_id)] {
            let f = &frames[frame_id];
            let x = &a[which];
            assert_eq!(
                f.captured_at_ns,
                x["stamp_ns"].as_i64().unwrap(),
                "action {id}: the {which} frame is not the one stamped as the script chose"
            );
            assert_eq!((f.width, f.height, f.encoding.as_str()), (w, h, "rgb8"), "action {id}");
            assert_eq!(
                sha256(&f.image),
                x["rgb_sha256"].as_str().unwrap(),
                "action {id}: {which} pixels"
            );
            assert_eq!(f.depth_encoding.as_deref(), Some("32FC1"), "action {id}: {which} depth");
            let depth = f.depth.as_deref().expect("the frame has its depth");
            assert_eq!(depth.len(), (w * h * 4) as usize);
            assert_eq!(
                sha256(&depth_as_mm(depth)),
                x["depth_sha256"].as_str().unwrap(),
                "action {id}: {which} depth"
            );
        }
    }
}

/// Writes a bag with rosbags and ingests it: unmapped it is recognised as a rosbag2 recording and
/// reported, mapped it is ingested whole and a re-run skips it.
fn ingests_as_written(seed: u64, flags: &[&str]) {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let name = "rope_2025_12_25-10_00_00";
    let (bag, e) = write_bag(python, dir.path(), name, seed, flags);
    let store = dir.path().join("store");

    // Unmapped: the file is a rosbag2 recording whose topics and types are named.
    let out = run(&["--store", s(&store), "ingest", "--no-progress", s(&bag)]);
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{text}");
    assert!(text.contains("1 unrecognised"), "{text}");
    assert!(
        text.contains("/camera/color/image_raw [sensor_msgs/msg/Image]"),
        "{text}"
    );

    let config = config_file(dir.path(), &e);
    let report = dir.path().join("report.json");
    let with_config = |args: &[&str]| run(&[&["--config", s(&config), "--store", s(&store)][..], args].concat());
    ok(with_config(&[
        "ingest",
        "--no-progress",
        "--report",
        s(&report),
        s(&bag),
    ]));
    let r = json(&report);
    let actions = e["actions"].as_array().unwrap().len() as u64;
    assert_eq!(r["totals"]["ingested"], 1, "{r}");
    assert_eq!(r["totals"]["damage"], 0, "{r}");
    assert_eq!(r["totals"]["transitions"], actions, "{r}");
    assert_eq!(r["totals"]["episodes"], e["episodes"], "{r}");
    let file = &r["files"][0];
    assert_eq!(file["counts"]["messages"], e["messages"], "every message counted: {r}");
    assert_eq!(file["foreign_topics"], e["foreign_topics"], "{r}");
    assert_eq!(
        file["counts"]["frames_copied"].as_u64().unwrap() + file["counts"]["frames_not_copied"].as_u64().unwrap(),
        e["frames"].as_u64().unwrap(),
        "every colour frame counted: {r}"
    );
    // rosbags' chunk index plans the read: chunks holding no kept frame are passed over.
    assert!(file["counts"]["chunks_not_read"].as_u64().unwrap() > 0, "{r}");
    check_store(&store, &e, name);
    ok(with_config(&["store", "check"]));

    let again = ok(with_config(&["ingest", "--no-progress", s(&bag)]));
    assert!(again.contains("1 skipped"), "{again}");
}

#[test]
fn a_bag_folder_written_by_rosbags_with_zstd_chunks_ingests_as_recorded() {
    ingests_as_written(7, &["--zstd"]);
}

#[test]
fn a_bag_folder_written_by_rosbags_with_uncompressed_chunks_ingests_as_recorded() {
    ingests_as_written(11, &[]);
}

#[test]
fn a_bag_folder_whose_messages_rosbag2_compressed_is_refused_by_name() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (bag, e) = write_bag(python, dir.path(), "rope_compressed", 3, &["--message-compression"]);
    let store = dir.path().join("store");
    let config = config_file(dir.path(), &e);
    let report = dir.path().join("report.json");
    let out = common::ingest_with_config(&config, &store, &report, &bag);
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{text}");
    let r = json(&report);
    let file = &r["files"][0];
    assert_eq!(file["status"], "failed", "{r}");
    let note = file["note"].as_str().unwrap();
    assert!(
        note.contains("zstd message compression") && note.contains("ros2 bag convert"),
        "{note}"
    );
    assert_eq!(r["totals"]["transitions"], 0, "{r}");
    assert_eq!(r["totals"]["damage"], 0, "no message is reported as damaged: {r}");
}

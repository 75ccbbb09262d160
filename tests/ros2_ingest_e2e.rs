//! End to end: a rosbag2 recording of a RealSense-style camera (rgb8 colour, 16UC1 aligned depth,
//! camera info, 30 Hz) with pick-and-place actions, ingested with the `ropeline` binary the way a
//! user does: unmapped it is reported unrecognised and not marked ingested; mapped through
//! `[ingest.ros2]` (or the `--ros2-*` flags) its transitions and before/after frames are what was
//! recorded, `store check` passes, and `export lerobot` takes the store like simulator data. A bag
//! folder split over several files, as `ros2 bag record --max-bag-size` writes it, ingests as one
//! recording, and `shard`, `train` and `export lerobot` take its store as they take simulator data.

use std::path::Path;

use ropeline_ingest::ros2::bag::{
    ACTION_TOPIC, BagSpec, BagSummary, CAMERA_INFO_TOPIC, COLOUR_TOPIC, DEPTH_TOPIC, write_synthetic_bag,
    write_synthetic_bag_folder,
};
use ropeline_schemas::ImageSize;
use ropeline_store::Store;

mod common;
use common::{json, ok, run};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn spec() -> BagSpec {
    BagSpec {
        size: ImageSize::new(160, 120),
        actions: 8,
        ..BagSpec::default()
    }
}

fn homography(spec: &BagSpec) -> String {
    let h = spec.table_to_image();
    format!(
        "[{}]",
        h.iter()
            .map(|r| format!("[{}, {}, {}]", r[0], r[1], r[2]))
            .collect::<Vec<_>>()
            .join(", ")
    )
}

fn config_file(dir: &Path, spec: &BagSpec) -> std::path::PathBuf {
    let path = dir.join("ropeline.toml");
    let text = format!(
        "[ingest.ros2]\nrgb_topic = \"{COLOUR_TOPIC}\"\ndepth_topic = \"{DEPTH_TOPIC}\"\ncamera_info_topic = \"{CAMERA_INFO_TOPIC}\"\naction_topic = \"{ACTION_TOPIC}\"\ntable_to_image = {}\nsettle_s = {}\nrobot = \"ur5-lab\"\n",
        homography(spec),
        spec.settle_s
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn check_store(store: &Path, written: &BagSummary, spec: &BagSpec) {
    let common::StoreRows {
        transitions: ts,
        frames,
        ..
    } = common::store_rows(store);
    assert_eq!(ts.len(), written.actions.len());
    for (t, w) in ts.iter().zip(&written.actions) {
        assert_eq!(t.action_id, w.id);
        assert!((f64::from(t.pick_px_x) - w.pick.x).abs() < 1e-3 && (f64::from(t.pick_px_y) - w.pick.y).abs() < 1e-3);
        assert!((f64::from(t.drop_px_x) - w.place.x).abs() < 1e-3 && (f64::from(t.drop_px_y) - w.place.y).abs() < 1e-3);
        let (b, a) = (&frames[&t.before_frame_id], &frames[&t.after_frame_id]);
        assert_eq!(
            (b.captured_at_ns, a.captured_at_ns),
            (w.before_stamp_ns, w.after_stamp_ns)
        );
        assert_eq!(*blake3::hash(&b.image).as_bytes(), w.before_rgb);
        assert_eq!(*blake3::hash(&a.image).as_bytes(), w.after_rgb);
        assert_eq!((b.width, b.height), (spec.size.width, spec.size.height));
        assert_eq!(
            b.depth.as_ref().map(Vec::len),
            Some(spec.size.pixel_count() as usize * 4)
        );
        assert_eq!(t.source, "random");
    }
}

#[test]
fn a_rosbag2_recording_ingests_through_the_binary_and_exports_like_simulator_data() {
    let dir = tempfile::tempdir().unwrap();
    let spec = spec();
    let bag = dir.path().join("rope_2026_12_25-10_00_00_0.mcap");
    let written = write_synthetic_bag(&bag, &spec).unwrap();
    let store = dir.path().join("store");

    // Unmapped: reported, exit 3, and not marked ingested.
    let out = run(&["--store", s(&store), "ingest", "--no-progress", s(&bag)]);
    let stdout = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stdout}");
    assert!(stdout.contains("1 unrecognised"), "{stdout}");
    assert!(stdout.contains("rgb_topic"), "{stdout}");

    // Mapped by the configuration file: every action, its frames chosen by stamp.
    let config = config_file(dir.path(), &spec);
    let report = dir.path().join("report.json");
    let out = common::ingest_with_config(&config, &store, &report, &bag);
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let r = json(&report);
    assert_eq!(r["totals"]["ingested"], 1, "{r}");
    assert_eq!(r["totals"]["transitions"], spec.actions, "{r}");
    check_store(&store, &written, &spec);
    let check = run(&["--store", s(&store), "store", "check"]);
    assert!(check.status.success(), "{}", String::from_utf8_lossy(&check.stdout));

    // The store exports as LeRobot data, one frame per transition.
    let lerobot = dir.path().join("lerobot");
    let out = run(&["--store", s(&store), "export", "lerobot", "--out", s(&lerobot)]);
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let info = json(&lerobot.join("meta/info.json"));
    assert_eq!(info["total_frames"], spec.actions, "{info}");
}

#[test]
fn the_ros2_flags_map_a_recording_without_a_configuration_file() {
    let dir = tempfile::tempdir().unwrap();
    let spec = spec();
    let bag = dir.path().join("rec_0.mcap");
    let written = write_synthetic_bag(&bag, &spec).unwrap();
    let store = dir.path().join("store");
    let h: Vec<String> = spec.table_to_image().iter().flatten().map(f64::to_string).collect();
    let h = h.join(",");
    let settle = spec.settle_s.to_string();
    let out = run(&[
        "--store",
        s(&store),
        "ingest",
        "--no-progress",
        "--ros2-rgb-topic",
        COLOUR_TOPIC,
        "--ros2-depth-topic",
        DEPTH_TOPIC,
        "--ros2-action-topic",
        ACTION_TOPIC,
        "--ros2-table-to-image",
        &h,
        "--ros2-settle-s",
        &settle,
        s(&bag),
    ]);
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    check_store(&store, &written, &spec);
    let bad = run(&[
        "--store",
        s(&store),
        "ingest",
        "--ros2-table-to-image",
        "1,2,3",
        s(&bag),
    ]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("9 numbers"));
}

#[test]
fn a_split_bag_folder_shards_trains_and_exports_like_simulator_data() {
    let dir = tempfile::tempdir().unwrap();
    // Episodes between resets, so that the split by episode puts some in validation.
    let spec = BagSpec {
        actions: 24,
        reset_every: 2,
        ..spec()
    };
    let folder = dir.path().join("rope_2026_12_25-10_00_00");
    let written = write_synthetic_bag_folder(&folder, "rope_2026_12_25-10_00_00", 24 << 20, &spec).unwrap();
    assert!(
        folder.join("rope_2026_12_25-10_00_00_2.mcap").exists(),
        "split into several files"
    );
    let store = dir.path().join("store");
    let config = config_file(dir.path(), &spec);
    let with_config = |args: &[&str]| run(&[&["--config", s(&config), "--store", s(&store)][..], args].concat());

    let report = dir.path().join("report.json");
    ok(with_config(&[
        "ingest",
        "--no-progress",
        "--report",
        s(&report),
        s(&folder),
    ]));
    let r = json(&report);
    assert_eq!(r["files"].as_array().unwrap().len(), 1, "one recording: {r}");
    assert_eq!(r["totals"]["transitions"], spec.actions, "{r}");
    check_store(&store, &written, &spec);
    ok(with_config(&["store", "check"]));
    let episodes = spec.actions / spec.reset_every;
    assert_eq!(r["totals"]["episodes"], episodes, "{r}");

    let shards = ok(with_config(&["shard", "--input-size", "32", "--seed", "1"]));
    assert!(shards.contains("skipped 0 transitions"), "{shards}");
    let model = dir.path().join("model");
    let trained = ok(with_config(&[
        "train",
        "--model-dir",
        s(&model),
        "--input-size",
        "32",
        "--max-epochs",
        "1",
        "--batch-size",
        "8",
        "--no-baseline",
    ]));
    assert!(!trained.contains("already trained"), "{trained}");
    let card = json(&model.join("card.json"));
    let samples = card["shards"]["train_samples"].as_u64().unwrap() + card["shards"]["val_samples"].as_u64().unwrap();
    assert_eq!(samples, spec.actions, "every transition of the bag is a sample: {card}");
    let latest = Store::open(s(&store)).unwrap().latest().unwrap().0;
    assert_eq!(card["shards"]["snapshot"], latest, "{card}");
    assert_eq!(card["epochs"].as_array().unwrap().len(), 1, "{card}");

    let lerobot = dir.path().join("lerobot");
    ok(with_config(&["export", "lerobot", "--out", s(&lerobot)]));
    let info = json(&lerobot.join("meta/info.json"));
    assert_eq!(info["total_frames"], spec.actions, "{info}");
    assert_eq!(info["total_episodes"], episodes, "{info}");
}

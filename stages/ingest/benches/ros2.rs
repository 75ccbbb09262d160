//! rosbag2 ingest of a synthetic 30 Hz RealSense-style recording (424×240 rgb8 + 16UC1 aligned
//! depth + camera info, zstd chunks of rosbag2's default 768 KiB), reading only the chunks that
//! hold a frame a transition keeps, beside the same ingest decompressing every chunk, in the same
//! run: chunks decompressed, MB/s of MCAP, and the ratio. Both must give the same rows. Figures
//! go to `bench/results/ingest_ros2.json`.

use std::path::Path;
use std::time::Instant;

use ropeline_benchkit::Results;
use ropeline_ingest::ros2::Ros2Config;
use ropeline_ingest::ros2::bag::{
    ACTION_TOPIC, BagSpec, CAMERA_INFO_TOPIC, COLOUR_TOPIC, DEPTH_TOPIC, write_synthetic_bag,
};
use ropeline_ingest::{FileCounts, IngestConfig, IngestOptions, Progress, ingest};
use ropeline_schemas::ImageSize;
use ropeline_store::Store;
use serde_json::json;

const ACTIONS: u64 = 40;

fn main() {
    ropeline_benchkit::allocate_like_the_binary();
    let dir = tempfile::tempdir().expect("temp dir");
    let spec = BagSpec {
        size: ImageSize::new(424, 240),
        actions: ACTIONS,
        action_s: 2.0,
        settle_s: 0.5,
        idle_s: 1.0,
        ..BagSpec::default()
    };
    let bag = dir.path().join("bench_0.mcap");
    let written = write_synthetic_bag(&bag, &spec).expect("writing the recording");
    let mb = std::fs::metadata(&bag).map(|m| m.len()).unwrap_or(0) as f64 / 1e6;
    println!(
        "rosbag2 ingest benchmark: {ACTIONS} actions, {} frames at 30 Hz ({:.0} s), {mb:.1} MB of MCAP",
        written.frames,
        written.frames as f64 / 30.0
    );
    let ros2 = Ros2Config {
        rgb_topic: COLOUR_TOPIC.into(),
        depth_topic: DEPTH_TOPIC.into(),
        camera_info_topic: CAMERA_INFO_TOPIC.into(),
        action_topic: ACTION_TOPIC.into(),
        table_to_image: spec.table_to_image(),
        settle_s: spec.settle_s,
        ..Ros2Config::default()
    };
    let (every_s, every) = timed(
        dir.path(),
        "every",
        &bag,
        Ros2Config {
            read_every_chunk: true,
            ..ros2.clone()
        },
    );
    let (kept_s, kept) = timed(dir.path(), "kept", &bag, ros2);
    assert_eq!(
        kept.transitions, every.transitions,
        "both reads cut the same transitions"
    );
    let decompressed = |c: &FileCounts| c.chunks - c.chunks_not_read;
    println!(
        "every chunk:        {:>6} of {} chunks decompressed  {:>8.1} MB/s of MCAP  {every_s:.2} s",
        decompressed(&every),
        every.chunks,
        mb / every_s
    );
    println!(
        "kept frames only:   {:>6} of {} chunks decompressed  {:>8.1} MB/s of MCAP  {kept_s:.2} s (the action chunks are read twice: once to find the actions)",
        decompressed(&kept),
        kept.chunks,
        mb / kept_s
    );
    println!("kept / every chunk: {:>6.2}x the throughput", every_s / kept_s);
    let mut results = Results::new("ingest_ros2");
    results
        .setting("actions", json!(ACTIONS))
        .setting("frames", json!(written.frames))
        .setting("mcap_mb", json!(mb));
    results.row(json!({
        "kept_chunks_decompressed": decompressed(&kept),
        "every_chunks_decompressed": decompressed(&every),
        "chunks": kept.chunks,
        "kept_mcap_mb_s": mb / kept_s,
        "every_mcap_mb_s": mb / every_s,
        "transitions": kept.transitions,
        "ratio": every_s / kept_s,
    }));
    results.write();
}

fn timed(dir: &Path, name: &str, bag: &Path, ros2: Ros2Config) -> (f64, FileCounts) {
    let store = Store::init(dir.join(name).to_str().expect("utf-8 path")).expect("store");
    let opts = IngestOptions {
        config: IngestConfig {
            ros2,
            ..IngestConfig::default()
        },
        force: false,
        commit_retries: 0,
    };
    let t = Instant::now();
    let report = ingest(&store, &[bag.to_path_buf()], &opts, &Progress::default()).expect("ingest");
    let s = t.elapsed().as_secs_f64();
    assert_eq!(report.totals.ingested, 1, "{}", report.to_json());
    (s, report.files[0].counts.clone())
}

//! End to end: collect with the simulator, ingest, build the kNN index, and query it with images
//! a user would have — PNG files of a stored transition's before and after frames.

use std::path::Path;

use ropeline_schemas::Table;
use ropeline_schemas::rows::{FrameRow, TransitionRow};
use ropeline_store::{ScanOptions, Store};

mod common;
use common::{ok, run};

fn collect_and_ingest(store: &Path, raw: &Path, seed: &str) {
    let raw_s = raw.to_str().unwrap();
    ok(run(&[
        "collect",
        "--spawn-sim",
        "--actions",
        "12",
        "--seed",
        seed,
        "--width",
        "64",
        "--height",
        "64",
        "--out",
        raw_s,
        "--no-progress",
    ]));
    ok(run(&[
        "--store",
        store.to_str().unwrap(),
        "ingest",
        raw_s,
        "--no-progress",
    ]));
}

fn write_png(path: &Path, frame: &FrameRow) {
    assert_eq!(frame.encoding, "rgb8");
    let file = std::fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), frame.width, frame.height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header().unwrap().write_image_data(&frame.image).unwrap();
}

#[test]
fn a_stored_pair_is_its_own_nearest_neighbour_and_a_stale_index_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    let store_s = store.to_str().unwrap();
    collect_and_ingest(&store, &dir.path().join("raw1"), "1");
    let built = ok(run(&["--store", store_s, "index", "build"]));
    assert!(built.contains("indexed 12 transitions"), "{built}");

    let s = Store::open(store_s).unwrap();
    let snap = s.latest_snapshot().unwrap();
    let opts = ScanOptions::default();
    let transitions: Vec<TransitionRow> = snap
        .read_table(Table::Transitions, &opts)
        .unwrap()
        .iter()
        .flat_map(|b| TransitionRow::from_batch(b).unwrap())
        .collect();
    let frames: Vec<FrameRow> = snap
        .read_table(Table::Frames, &opts)
        .unwrap()
        .iter()
        .flat_map(|b| FrameRow::from_batch(b).unwrap())
        .collect();
    let t = &transitions[3];
    let frame = |id: &str| frames.iter().find(|f| f.frame_id == id).unwrap();
    let (current, goal) = (dir.path().join("current.png"), dir.path().join("goal.png"));
    write_png(&current, frame(&t.before_frame_id));
    write_png(&goal, frame(&t.after_frame_id));

    let q = [
        "--store",
        store_s,
        "index",
        "query",
        "--current",
        current.to_str().unwrap(),
        "--goal",
    ];
    let answer = ok(run(&[&q[..], &[goal.to_str().unwrap(), "--k", "3"]].concat()));
    let first = answer.lines().next().unwrap();
    let fields: Vec<&str> = first.split('\t').collect();
    assert_eq!(fields[0], "0.0", "{answer}");
    assert_eq!(fields[1], t.transition_id, "{answer}");
    assert_eq!(answer.lines().count(), 3);

    // New data makes the index stale: queries are refused until it is rebuilt.
    collect_and_ingest(&store, &dir.path().join("raw2"), "2");
    let stale = run(&[&q[..], &[goal.to_str().unwrap()]].concat());
    assert_eq!(stale.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&stale.stderr).contains("index build"),
        "{}",
        String::from_utf8_lossy(&stale.stderr)
    );
    let rebuilt = ok(run(&["--store", store_s, "index", "build", "--incremental"]));
    assert!(
        rebuilt.contains("indexed 24 transitions") && rebuilt.contains("(12 reused)"),
        "{rebuilt}"
    );
    let answer = ok(run(&[&q[..], &[goal.to_str().unwrap()]].concat()));
    assert!(answer.starts_with("0.0\t"), "{answer}");
}

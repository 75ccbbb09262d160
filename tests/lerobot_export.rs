//! `ropeline export lerobot`: a two-round synthetic store exported as a LeRobot v3.0 dataset,
//! read back by pyarrow, pandas and (where it installs) Hugging Face `datasets` in a Python
//! environment the test sets up itself (`tests/lerobot/setup.sh`), and checked against the
//! store's rows (`tests/lerobot/check_export.py`); plus the bad inputs, which write nothing.
//!
//! Set `SKIP_PYTHON_TESTS=1` (not a `ROPELINE_` name: the binary would read that as a
//! configuration key) to skip the Python part on a machine with no package index.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::{ok, run};
use ropeline_schemas::ImageSize;
use ropeline_schemas::Table;
use ropeline_schemas::rows::{EpisodeRow, FrameRow, TransitionRow};
use ropeline_store::{ScanOptions, SnapshotId, Store};
use serde_json::{Value, json};

fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

/// A store of two rounds: 5 episodes of 12 steps (round 0, snapshot 1), then 3 of 12 (round 1).
fn two_round_store(root: &Path) {
    let r = s(root);
    ok(run(&["--store", r, "store", "init"]));
    for (round, seed, episodes) in [("0", "3", "5"), ("1", "4", "3")] {
        ok(run(&[
            "--store",
            r,
            "store",
            "synth",
            "--episodes",
            episodes,
            "--steps",
            "12",
            "--width",
            "96",
            "--height",
            "80",
            "--seed",
            seed,
            "--round",
            round,
        ]));
    }
}

fn export(store: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["--store", s(store), "export", "lerobot", "--out", s(out)];
    args.extend_from_slice(extra);
    run(&args)
}

fn read<T>(
    store: &Store,
    id: SnapshotId,
    table: Table,
    rows: fn(&arrow::array::RecordBatch) -> Result<Vec<T>, arrow::error::ArrowError>,
) -> Vec<T> {
    let snap = store.snapshot(id).unwrap();
    snap.read_table(table, &ScanOptions::default())
        .unwrap()
        .iter()
        .flat_map(|b| rows(b).unwrap())
        .collect()
}

/// What the export must hold, read from the store without the exporter: per episode its
/// transitions by step, and the raw RGB of each episode's first and last before image.
fn expected(store_root: &Path, rgb_dir: &Path, size_mb: f64, chunks: u32) -> Value {
    let store = Store::open(s(store_root)).unwrap();
    let id = store.latest().unwrap();
    let episodes = read(&store, id, Table::Episodes, EpisodeRow::from_batch);
    let transitions = read(&store, id, Table::Transitions, TransitionRow::from_batch);
    let frames: BTreeMap<String, FrameRow> = read(&store, id, Table::Frames, FrameRow::from_batch)
        .into_iter()
        .map(|f| (f.frame_id.clone(), f))
        .collect();
    std::fs::create_dir_all(rgb_dir).unwrap();
    let mut by_episode: BTreeMap<&str, Vec<&TransitionRow>> = BTreeMap::new();
    for t in &transitions {
        by_episode.entry(t.episode_id.as_str()).or_default().push(t);
    }
    let mut size = None;
    let mut out = Vec::new();
    for e in &episodes {
        let Some(ts) = by_episode.get_mut(e.episode_id.as_str()) else {
            continue;
        };
        ts.sort_by_key(|t| t.step);
        for t in [ts[0], ts[ts.len() - 1]] {
            let f = &frames[&t.before_frame_id];
            let fsize = ImageSize::new(f.width, f.height);
            size = Some(fsize);
            let rgb = ropeline_vision::decode_frame(&f.encoding, fsize, &f.image).unwrap();
            std::fs::write(rgb_dir.join(format!("{}.rgb", t.transition_id)), rgb).unwrap();
        }
        let task = if e.round == 0 {
            "random collection".to_owned()
        } else {
            format!("active round {}", e.round)
        };
        out.push(json!({
            "episode_id": e.episode_id,
            "round": e.round,
            "split": e.split,
            "task": task,
            "transitions": ts.iter().map(|t| json!({
                "transition_id": t.transition_id,
                "action": [t.pick_px_x, t.pick_px_y, t.theta_rad as f32, t.length_m as f32],
                "pick_class": t.pick_class,
                "theta_bin": t.theta_bin,
                "length_bin": t.length_bin,
                "pick_missed_rope": t.pick_missed_rope,
                "barely_moved": t.barely_moved,
                "rope_left_workspace": t.rope_left_workspace,
                "frozen_frame": t.frozen_frame,
                "slipped": t.slipped,
            })).collect::<Vec<_>>(),
        }));
    }
    let size = size.expect("the store has frames");
    let robots: std::collections::BTreeSet<&str> = episodes.iter().map(|e| e.robot.as_str()).collect();
    json!({
        "episodes": out,
        "tasks": ["random collection", "active round 1"],
        "robot_type": robots.into_iter().collect::<Vec<_>>().join(","),
        "width": size.width,
        "height": size.height,
        "data_file_size_mb": size_mb,
        "chunks_size": chunks,
        "expect_data_files_at_least": 3,
        "rgb_dir": rgb_dir,
    })
}

/// The venv's python (`tests/lerobot/setup.sh`), or `None` when the Python part is skipped.
fn python() -> Option<PathBuf> {
    common::python_env("lerobot", "the pyarrow/pandas checks are")
}

fn files_under(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut todo = vec![root.to_owned()];
    while let Some(dir) = todo.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
            } else {
                out.insert(p.strip_prefix(root).unwrap().to_owned(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn a_two_round_store_exports_as_a_lerobot_dataset_that_pyarrow_and_pandas_read_back() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    two_round_store(&store);
    let out = tmp.path().join("lerobot");
    let (size_mb, chunks) = (0.05, 2);
    let stdout = ok(export(
        &store,
        &out,
        &["--data-file-size-mb", "0.05", "--chunks-size", "2"],
    ));
    assert!(stdout.starts_with("exported snapshot 2 to "), "{stdout}");
    assert!(
        stdout.contains("8 episodes, 96 frames, 2 task(s) (random collection, active round 1)"),
        "{stdout}"
    );

    // Nothing is left beside it, and the same snapshot exports to the same bytes.
    let beside: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(beside.len(), 2, "{beside:?}");
    let again = tmp.path().join("again");
    ok(export(
        &store,
        &again,
        &["--data-file-size-mb", "0.05", "--chunks-size", "2"],
    ));
    let (a, b) = (files_under(&out), files_under(&again));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    assert!(a == b, "two exports of one snapshot differ");
    assert!(
        a.keys().filter(|p| p.starts_with("data")).count() >= 3,
        "{:?}",
        a.keys()
    );

    let expected_path = tmp.path().join("expected.json");
    let exp = expected(&store, &tmp.path().join("rgb"), size_mb, chunks);
    std::fs::write(&expected_path, serde_json::to_vec_pretty(&exp).unwrap()).unwrap();
    let Some(python) = python() else { return };
    let checker = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/lerobot/check_export.py");
    let o = Command::new(&python)
        .arg(&checker)
        .arg(&out)
        .arg(&expected_path)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    println!("{text}");
    assert!(
        o.status.success() && text.trim_end().ends_with("ok"),
        "check_export.py failed:\n{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn an_older_snapshot_exports_alone_and_bad_requests_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    two_round_store(&store);

    // --snapshot pins the first round.
    let first = tmp.path().join("first");
    let summary: Value = serde_json::from_str(&ok(export(&store, &first, &["--snapshot", "1", "--json"]))).unwrap();
    assert_eq!(summary["snapshot"], json!(1));
    assert_eq!(summary["episodes"], json!(5));
    assert_eq!(summary["frames"], json!(60));
    assert_eq!(summary["tasks"], json!(["random collection"]));
    assert_eq!(summary["data_files"], json!(["data/chunk-000/file-000.parquet"]));
    let info: Value = common::json(&first.join("meta/info.json"));
    assert_eq!(info["total_frames"], json!(60));

    let fails = |o: std::process::Output, says: &str| {
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "succeeded: {}", String::from_utf8_lossy(&o.stdout));
        assert!(err.contains(says), "stderr does not say {says:?}: {err}");
    };
    // An existing, non-empty --out is refused and left as it was.
    let taken = tmp.path().join("taken");
    std::fs::create_dir_all(&taken).unwrap();
    std::fs::write(taken.join("notes.txt"), "mine").unwrap();
    fails(export(&store, &taken, &[]), "is not empty");
    assert_eq!(std::fs::read_dir(&taken).unwrap().count(), 1);
    // Bad options, an unknown snapshot, an empty store: errors, and no folder.
    let none = tmp.path().join("none");
    fails(
        export(&store, &none, &["--data-file-size-mb", "0"]),
        "positive number of MB",
    );
    fails(export(&store, &none, &["--chunks-size", "0"]), "at least 1 file");
    fails(export(&store, &none, &["--snapshot", "9"]), "9");
    let empty = tmp.path().join("empty-store");
    ok(run(&["--store", s(&empty), "store", "init"]));
    fails(export(&empty, &none, &[]), "nothing to export");
    assert!(!none.exists());
    let left: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

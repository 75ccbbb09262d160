//! End to end: collect with the simulator, ingest the logs, and check what the store holds;
//! then damaged logs, and an ingest killed at its commit point.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use ropeline_collect::read_log;
use ropeline_ingest::synth::{Fault, SynthSpec, write_synthetic_log};
use ropeline_schemas::bus::{ActionRequest, JsonMessage, McapTopic};
use ropeline_schemas::rows::{EpisodeRow, FrameRow, TransitionRow};
use ropeline_schemas::{Action, ActionGrid, CameraCalibration, Split, Table};
use ropeline_store::{ScanOptions, Store};

mod common;

const BIN: &str = env!("CARGO_BIN_EXE_ropeline");

struct Collected {
    files: Vec<PathBuf>,
    actions: u64,
    failed: u64,
    resets: u64,
}

/// `ropeline collect --spawn-sim`, small images, resets every 25 actions.
fn collect(out: &Path, actions: u64, seed: u64) -> Collected {
    collect_at(out, actions, seed, 1.0)
}

/// [`collect`] with the camera at `frame_rate_hz` frames per robot second.
fn collect_at(out: &Path, actions: u64, seed: u64, frame_rate_hz: f64) -> Collected {
    let o = Command::new(BIN)
        .args([
            "collect",
            "--spawn-sim",
            "--no-progress",
            "--width",
            "96",
            "--height",
            "96",
            "--reset-every",
            "25",
        ])
        .args(["--actions", &actions.to_string(), "--seed", &seed.to_string()])
        .args(["--frame-rate-hz", &frame_rate_hz.to_string()])
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "collect failed: {stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // "collected 60 actions (0 failed, 0 dropped), 2 resets, ..."
    let line = stdout.lines().find(|l| l.starts_with("collected ")).unwrap();
    let nums: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit() && c != '.')
        .filter(|s| !s.is_empty() && !s.contains('.'))
        .map(|s| s.parse().unwrap())
        .collect();
    let mut files: Vec<PathBuf> = std::fs::read_dir(out).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    Collected {
        files,
        actions: nums[0],
        failed: nums[1],
        resets: nums[3],
    }
}

fn ingest(store: &Path, args: &[&str], env: Option<(&str, &str)>) -> Output {
    let mut cmd = Command::new(BIN);
    // Job logs and locks away from the checkout (the default is relative to the working folder).
    cmd.env("ROPELINE_JOBS_DIR", concat!(env!("CARGO_TARGET_TMPDIR"), "/jobs"));
    cmd.arg("--store")
        .arg(store)
        .arg("ingest")
        .arg("--no-progress")
        .args(args);
    if let Some((k, v)) = env {
        cmd.env(k, v);
    }
    cmd.output().unwrap()
}

fn report_of(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn rows(store: &Path) -> (Vec<EpisodeRow>, Vec<TransitionRow>, Vec<FrameRow>) {
    let store = Store::open(store.to_str().unwrap()).unwrap();
    let snap = store.latest_snapshot().unwrap();
    let read = |t| snap.read_table(t, &ScanOptions::default()).unwrap();
    (
        read(Table::Episodes)
            .iter()
            .flat_map(|b| EpisodeRow::from_batch(b).unwrap())
            .collect(),
        read(Table::Transitions)
            .iter()
            .flat_map(|b| TransitionRow::from_batch(b).unwrap())
            .collect(),
        read(Table::Frames)
            .iter()
            .flat_map(|b| FrameRow::from_batch(b).unwrap())
            .collect(),
    )
}

/// Live files (path, rows, content hash) and annotations of a snapshot.
type Content = (BTreeSet<(String, u64, String)>, BTreeMap<String, String>);

/// What a snapshot holds, independent of when it was committed: files (content-hashed) and annotations.
fn content(store: &Path) -> Content {
    let store = Store::open(store.to_str().unwrap()).unwrap();
    let m = store.latest_snapshot().unwrap().manifest().clone();
    (
        m.files
            .iter()
            .map(|f| (f.path.clone(), f.rows, f.blake3.clone()))
            .collect(),
        m.annotations,
    )
}

fn requests(files: &[PathBuf]) -> BTreeMap<u64, ActionRequest> {
    let mut out = BTreeMap::new();
    for f in files {
        let log = read_log(&std::fs::read(f).unwrap()).unwrap();
        for m in log
            .messages
            .iter()
            .filter(|m| m.topic == Some(McapTopic::ActionRequest))
        {
            let r = ActionRequest::from_json(&m.data).unwrap();
            out.insert(r.action_id, r);
        }
    }
    out
}

#[test]
fn collected_logs_ingest_into_consistent_rows_once() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    let c = collect(&raw, 60, 1);
    let store = dir.path().join("store");
    let report = dir.path().join("report.json");
    let o = ingest(
        &store,
        &[raw.to_str().unwrap(), "--report", report.to_str().unwrap()],
        None,
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("transitions"), "{stdout}");
    let r = report_of(&report);
    assert_eq!(r["totals"]["ingested"], c.files.len() as u64);

    let (eps, ts, fs) = rows(&store);
    assert_eq!(ts.len() as u64, c.actions - c.failed, "transitions = executed actions");
    assert_eq!(
        eps.len() as u64,
        c.resets + c.failed + c.files.len() as u64,
        "episodes = resets + 1"
    );
    let reqs = requests(&c.files);
    let by_episode: BTreeMap<&str, &EpisodeRow> = eps.iter().map(|e| (e.episode_id.as_str(), e)).collect();
    let frames: BTreeSet<&str> = fs.iter().map(|f| f.frame_id.as_str()).collect();
    for t in &ts {
        let req = &reqs[&t.action_id];
        assert_eq!(
            (f64::from(t.pick_px_x), f64::from(t.pick_px_y)),
            (req.pick.x as f32 as f64, req.pick.y as f32 as f64)
        );
        assert_eq!((t.theta_rad, t.length_m), (req.theta_rad, req.length_m));
        let size = ropeline_schemas::ImageSize::new(t.image_width, t.image_height);
        let labels = ActionGrid::new(size)
            .encode(&Action::new(size, req.pick, req.theta_rad, req.length_m).unwrap())
            .unwrap();
        assert_eq!(
            (t.pick_class, t.theta_bin, t.length_bin),
            (
                labels.pick.index() as u16,
                labels.theta.index() as u8,
                labels.length.index() as u8
            )
        );
        let ep = by_episode[t.episode_id.as_str()];
        let cal: CameraCalibration = serde_json::from_str(&ep.calibration_json).unwrap();
        let drop = cal.to_pixel(cal.to_table(req.pick).displaced(req.theta_rad, req.length_m));
        assert!((f64::from(t.drop_px_x) - drop.x).abs() < 1e-3 && (f64::from(t.drop_px_y) - drop.y).abs() < 1e-3);
        assert_eq!(t.split, ep.split);
        assert_eq!(
            Split::parse(&t.split),
            Some(Split::for_episode(
                &t.episode_id,
                ropeline_schemas::tables::DEFAULT_VAL_PER_MILLE
            )),
            "split is the episode hash's"
        );
        assert!(frames.contains(t.before_frame_id.as_str()) && frames.contains(t.after_frame_id.as_str()));
        assert_eq!(t.source, "random");
    }
    assert!(
        fs.iter()
            .all(|f| f.encoding == "rgb8" && f.image.len() == 96 * 96 * 3 && f.thumbnail.len() == 3072)
    );
    assert!(fs.iter().all(|f| f.depth.is_some()), "the simulator logs depth");
    assert!(eps.iter().all(|e| e.frames_not_copied > 0));

    // A second ingest changes nothing: same snapshot.
    let before = Store::open(store.to_str().unwrap()).unwrap().latest().unwrap();
    let o = ingest(&store, &[raw.to_str().unwrap()], None);
    assert_eq!(o.status.code(), Some(0));
    assert_eq!(Store::open(store.to_str().unwrap()).unwrap().latest().unwrap(), before);

    // `store info` summarises the quality flags.
    let info = Command::new(BIN)
        .arg("--store")
        .arg(&store)
        .args(["store", "info"])
        .output()
        .unwrap();
    let info = String::from_utf8_lossy(&info.stdout);
    assert!(info.contains("quality") && info.contains("barely_moved"), "{info}");

    // --force replaces the rows: same content, never duplicated.
    let o = ingest(&store, &[raw.to_str().unwrap(), "--force"], None);
    assert_eq!(o.status.code(), Some(0));
    let (eps2, ts2, fs2) = rows(&store);
    assert_eq!((eps2.len(), ts2.len(), fs2.len()), (eps.len(), ts.len(), fs.len()));
}

#[test]
fn logs_of_only_the_frames_around_each_action_ingest_to_the_same_transitions() {
    // `--frame-rate-hz 0` records the frame before and the frame after each action and nothing
    // between: the robot does the same, the log is a fraction of the size, and ingest cuts the
    // same transitions from it. At either rate an action's before frame is the previous action's
    // after frame when nothing happened in between (the robot does not send the picture twice).
    let dir = tempfile::tempdir().unwrap();
    let mut cut_rows = Vec::new();
    for (hz, name) in [(1.0, "every-second"), (0.0, "around-actions")] {
        let raw = dir.path().join(name);
        let c = collect_at(&raw, 30, 2, hz);
        let store = dir.path().join(format!("store-{name}"));
        let o = ingest(&store, &[raw.to_str().unwrap()], None);
        assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
        let (_, ts, fs) = rows(&store);
        assert_eq!(ts.len() as u64, c.actions - c.failed);
        let frames: BTreeSet<&str> = fs.iter().map(|f| f.frame_id.as_str()).collect();
        assert!(
            ts.iter()
                .all(|t| frames.contains(t.before_frame_id.as_str()) && frames.contains(t.after_frame_id.as_str()))
        );
        let actions: Vec<(String, f32, f32, f64, f64, bool)> = ts
            .iter()
            .map(|t| {
                // The id's first part is the log file's hash, which the frames change.
                let (_, in_log) = t.transition_id.split_once('-').unwrap();
                (
                    in_log.to_owned(),
                    t.pick_px_x,
                    t.pick_px_y,
                    t.theta_rad,
                    t.length_m,
                    t.slipped,
                )
            })
            .collect();
        let mut in_order: Vec<&TransitionRow> = ts.iter().collect();
        in_order.sort_by(|a, b| a.transition_id.cmp(&b.transition_id));
        let chained = in_order
            .windows(2)
            .filter(|w| w[0].episode_id == w[1].episode_id && w[1].action_id == w[0].action_id + 1)
            .inspect(|w| {
                assert_eq!(
                    w[0].after_frame_id, w[1].before_frame_id,
                    "back-to-back actions {} and {} at {hz} Hz",
                    w[0].action_id, w[1].action_id
                )
            })
            .count();
        assert!(
            chained * 2 > ts.len(),
            "{chained} of {} transitions follow one another",
            ts.len()
        );
        let named: BTreeSet<&str> = ts
            .iter()
            .flat_map(|t| [t.before_frame_id.as_str(), t.after_frame_id.as_str()])
            .collect();
        assert_eq!(
            frames.len(),
            named.len(),
            "every copied frame is one a transition names"
        );
        cut_rows.push((actions, total_size(&raw), fs.len(), chained));
    }
    let [(every, every_bytes, ..), (around, around_bytes, around_frames, chained)] = &cut_rows[..] else {
        unreachable!()
    };
    assert_eq!(every, around, "the camera rate changed what the robot did");
    assert_eq!(
        *around_frames,
        2 * around.len() - chained,
        "one frame before and one after each action, the shared ones once"
    );
    assert!(
        around_bytes * 3 < *every_bytes,
        "{around_bytes} B against {every_bytes} B"
    );
}

fn total_size(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum()
}

fn cut(src: &Path, dst: &Path, len: usize) {
    let bytes = std::fs::read(src).unwrap();
    std::fs::write(dst, &bytes[..len.min(bytes.len())]).unwrap();
}

#[test]
fn damaged_logs_are_reported_and_everything_recoverable_is_ingested() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    let c = collect(&raw, 40, 2);
    let src = &c.files[0];
    let len = std::fs::metadata(src).unwrap().len() as usize;
    let bad = dir.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    // Cuts inside the header, inside chunks, and inside the summary.
    let cuts = [4, 30, len / 3, len / 2, 3 * len / 4, len - 200, len - 20];
    for (i, &n) in cuts.iter().enumerate() {
        cut(src, &bad.join(format!("cut{i}.mcap")), n);
    }
    let mut bytes = std::fs::read(src).unwrap();
    bytes[len / 2] ^= 0xff;
    std::fs::write(bad.join("flipped.mcap"), &bytes).unwrap();
    let spec = SynthSpec {
        faults: vec![Fault::ForeignTopic, Fault::NanAction(3)],
        ..Default::default()
    };
    write_synthetic_log(&bad.join("foreign.mcap"), &spec).unwrap();

    let store = dir.path().join("store");
    let report = dir.path().join("report.json");
    let o = ingest(
        &store,
        &[bad.to_str().unwrap(), "--report", report.to_str().unwrap()],
        None,
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "damage exits 3: {stderr}");
    assert!(stderr.contains("offset"), "problems name the offset: {stderr}");
    let r = report_of(&report);
    let files = r["files"].as_array().unwrap();
    assert_eq!(files.len(), cuts.len() + 2);
    let by_name = |n: &str| files.iter().find(|f| f["path"].as_str().unwrap().ends_with(n)).unwrap();
    for i in 0..cuts.len() {
        let f = by_name(&format!("cut{i}.mcap"));
        assert_eq!(f["status"], "damaged");
        assert!(f["damage_counts"]["truncated"].as_u64().unwrap() >= 1, "{f}");
    }
    let t = |n: &str| by_name(n)["counts"]["transitions"].as_u64().unwrap();
    assert_eq!(t("cut0.mcap"), 0);
    assert!(t("cut2.mcap") > 0 && t("cut2.mcap") <= t("cut3.mcap") && t("cut3.mcap") <= t("cut4.mcap"));
    assert_eq!(
        t("cut6.mcap"),
        c.actions - c.failed,
        "cut in the summary: all data ingested"
    );
    let flipped = by_name("flipped.mcap");
    assert_eq!(flipped["status"], "damaged");
    assert!(
        flipped["damage"]
            .as_array()
            .unwrap()
            .iter()
            .any(|d| d["kind"] == "corrupt_chunk"),
        "{flipped}"
    );
    assert!(t("flipped.mcap") > 0);
    let foreign = by_name("foreign.mcap");
    assert_eq!(foreign["foreign_topics"]["/foreign/lidar"], 20);
    assert_eq!(t("foreign.mcap"), 19, "all but the NaN action");
    // Every transition reported is in the store.
    let reported: u64 = files.iter().map(|f| f["counts"]["transitions"].as_u64().unwrap()).sum();
    assert_eq!(rows(&store).1.len() as u64, reported);
}

#[test]
fn an_ingest_killed_at_its_commit_leaves_the_last_snapshot_and_reruns_to_the_same_content() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    let spec = SynthSpec {
        actions: 30,
        ..Default::default()
    };
    std::fs::create_dir_all(&raw).unwrap();
    for i in 0..3 {
        write_synthetic_log(
            &raw.join(format!("log{i}.mcap")),
            &SynthSpec {
                seed: i,
                ..spec.clone()
            },
        )
        .unwrap();
    }
    let (killed, clean) = (dir.path().join("killed"), dir.path().join("clean"));
    for s in [&killed, &clean] {
        let o = Command::new(BIN)
            .arg("--store")
            .arg(s)
            .args(["store", "init"])
            .output()
            .unwrap();
        assert!(o.status.success());
    }
    let initial = content(&killed);
    let o = ingest(
        &killed,
        &[raw.to_str().unwrap()],
        Some(("ROPELINE_FAILPOINT", "store.commit.before_manifest")),
    );
    assert!(!o.status.success(), "the failpoint aborts the process");
    assert_eq!(
        content(&killed),
        initial,
        "a kill before the commit changes nothing visible"
    );
    assert_eq!(ingest(&killed, &[raw.to_str().unwrap()], None).status.code(), Some(0));
    assert_eq!(ingest(&clean, &[raw.to_str().unwrap()], None).status.code(), Some(0));
    assert_eq!(
        content(&killed),
        content(&clean),
        "the rerun ends with the content of an uninterrupted run"
    );
}

/// `count` synthetic logs `raw/log<i>.mcap`, log `i` seeded `first_seed + i`, otherwise `spec`.
fn synthetic_logs(raw: &Path, count: u64, first_seed: u64, spec: SynthSpec) {
    std::fs::create_dir_all(raw).unwrap();
    for i in 0..count {
        let spec = SynthSpec {
            seed: first_seed + i,
            ..spec.clone()
        };
        write_synthetic_log(&raw.join(format!("log{i}.mcap")), &spec).unwrap();
    }
}

#[test]
fn logs_given_as_a_url_ingest_like_the_same_files_given_as_paths() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    synthetic_logs(
        &raw,
        2,
        10,
        SynthSpec {
            actions: 12,
            ..Default::default()
        },
    );
    let (by_path, by_url) = (dir.path().join("by-path"), dir.path().join("by-url"));
    assert_eq!(ingest(&by_path, &[raw.to_str().unwrap()], None).status.code(), Some(0));
    let url = format!("file://{}", raw.display());
    let o = ingest(&by_url, &[&url], None);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(content(&by_url), content(&by_path));
    assert_eq!(rows(&by_url).1.len(), 24);
    // S3 is built in (tests/s3_store.rs); the other clouds are not.
    let bad = ingest(&by_url, &["gs://bucket/logs"], None);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--features cloud"));
}

#[test]
fn an_io_error_part_way_through_a_file_fails_it_and_the_rerun_completes_it() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    synthetic_logs(
        &raw,
        3,
        20,
        SynthSpec {
            actions: 30,
            chunk_bytes: 64 << 10,
            ..Default::default()
        },
    );
    let failing = raw.join("log1.mcap");
    let half = std::fs::metadata(&failing).unwrap().len() / 2;
    let fault = format!("ingest.read.io_error:log1.mcap:{half}");
    let (store, clean) = (dir.path().join("store"), dir.path().join("clean"));
    let report = dir.path().join("report.json");
    let o = ingest(
        &store,
        &[raw.to_str().unwrap(), "--report", report.to_str().unwrap()],
        Some(("ROPELINE_FAILPOINT", &fault)),
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "a failed file exits 3: {stderr}");
    assert!(stderr.contains("failed: I/O error at offset"), "{stderr}");
    assert!(stderr.contains("will be retried"), "{stderr}");
    let r = report_of(&report);
    let files = r["files"].as_array().unwrap();
    let by_name = |n: &str| files.iter().find(|f| f["path"].as_str().unwrap().ends_with(n)).unwrap();
    let failed = by_name("log1.mcap");
    assert_eq!(failed["status"], "failed", "{failed}");
    let offset = failed["io_error_offset"].as_u64().unwrap();
    assert!(offset > 0 && offset <= half, "{failed}");
    let partial = failed["counts"]["transitions"].as_u64().unwrap();
    assert!(partial < 30, "{failed}");
    for n in ["log0.mcap", "log2.mcap"] {
        assert_eq!(by_name(n)["status"], "ingested", "the other files are committed");
    }
    // The rows read before the error are committed and the source is marked partial.
    assert_eq!(rows(&store).1.len() as u64, 60 + partial);
    let hash = failed["hash"].as_str().unwrap();
    let (_, annotations) = content(&store);
    let a: serde_json::Value = serde_json::from_str(&annotations[&format!("ingested/{hash}")]).unwrap();
    assert_eq!(a["partial"], true, "{a}");
    assert_eq!(a["io_error_offset"], offset);

    // Without the fault, the rerun reads that file whole and skips the others.
    let report2 = dir.path().join("report2.json");
    let o = ingest(
        &store,
        &[raw.to_str().unwrap(), "--report", report2.to_str().unwrap()],
        None,
    );
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let r2 = report_of(&report2);
    let statuses: Vec<&str> = r2["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["status"].as_str().unwrap())
        .collect();
    assert_eq!(statuses, ["skipped", "ingested", "skipped"]);
    assert_eq!(rows(&store).1.len(), 90, "no duplicates");
    assert_eq!(ingest(&clean, &[raw.to_str().unwrap()], None).status.code(), Some(0));
    assert_eq!(
        content(&store),
        content(&clean),
        "the rerun ends where a clean run does"
    );
}

#[test]
fn four_partitions_ingesting_side_by_side_write_what_one_ingest_writes() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    synthetic_logs(
        &raw,
        8,
        40,
        SynthSpec {
            actions: 8,
            ..Default::default()
        },
    );
    let raw_arg = raw.to_str().unwrap();
    let single = dir.path().join("single");
    assert_eq!(ingest(&single, &[raw_arg], None).status.code(), Some(0));

    let parted = dir.path().join("parted");
    let init = Command::new(BIN)
        .arg("--store")
        .arg(&parted)
        .args(["store", "init"])
        .output()
        .unwrap();
    assert!(init.status.success());
    let parts: Vec<_> = (0..4)
        .map(|k| {
            Command::new(BIN)
                .env("ROPELINE_JOBS_DIR", concat!(env!("CARGO_TARGET_TMPDIR"), "/jobs"))
                .arg("--store")
                .arg(&parted)
                .args(["ingest", "--no-progress", "--partition", &format!("{k}/4"), raw_arg])
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let mut shares = 0;
    for p in parts {
        let out = p.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // "partition 2/4: 3 of the 8 log(s)"
        let line = stdout.lines().find(|l| l.starts_with("partition ")).unwrap();
        shares += line
            .split(": ")
            .nth(1)
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
            .parse::<usize>()
            .unwrap();
    }
    assert_eq!(shares, 8, "every log falls in exactly one part");

    let sorted = |store: &Path| {
        let (mut e, mut t, mut f) = rows(store);
        e.sort_by(|a, b| a.episode_id.cmp(&b.episode_id));
        t.sort_by(|a, b| a.transition_id.cmp(&b.transition_id));
        f.sort_by(|a, b| a.frame_id.cmp(&b.frame_id));
        (e, t, f)
    };
    let (one, four) = (sorted(&single), sorted(&parted));
    assert_eq!(one.1.len(), 64);
    assert!(
        one == four,
        "the four parts together differ from one ingest of all the logs"
    );
    assert_eq!(
        content(&parted).1,
        content(&single).1,
        "the same sources are recorded as ingested"
    );

    // A part run again finds its logs in the store; a part that does not exist is refused.
    let again = ingest(&parted, &["--partition", "1/4", raw_arg], None);
    assert_eq!(again.status.code(), Some(0));
    let snapshots = Store::open(parted.to_str().unwrap()).unwrap().snapshots().unwrap();
    for bad in ["5/4", "4/4", "1/0", "one/4"] {
        let out = ingest(&parted, &["--partition", bad, raw_arg], None);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(&format!("`{bad}")),
            "{bad}"
        );
    }
    assert_eq!(
        Store::open(parted.to_str().unwrap()).unwrap().snapshots().unwrap(),
        snapshots
    );
}

fn store_check(store: &Path) -> Output {
    Command::new(BIN)
        .env("ROPELINE_JOBS_DIR", concat!(env!("CARGO_TARGET_TMPDIR"), "/jobs"))
        .arg("--store")
        .arg(store)
        .args(["store", "check"])
        .output()
        .unwrap()
}

#[test]
fn a_full_disk_mid_ingest_fails_clearly_and_the_rerun_after_freeing_space_completes() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    synthetic_logs(
        &raw,
        4,
        40,
        SynthSpec {
            actions: 30,
            ..Default::default()
        },
    );
    let clean = dir.path().join("clean");
    assert_eq!(ingest(&clean, &[raw.to_str().unwrap()], None).status.code(), Some(0));
    let needed = common::folder_bytes(&clean);

    // Room for about half of what the ingest writes: it fills up part way.
    let disk = common::SmallDisk::mount(&dir.path().join("disk"), (needed / 2).max(64 << 10));
    let store = disk.at.join("store");
    let o = ingest(&store, &[raw.to_str().unwrap()], None);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_ne!(
        o.status.code(),
        Some(0),
        "an ingest onto a full disk cannot succeed: {stderr}"
    );
    assert!(
        stderr.contains("No space left on device"),
        "the error says the disk is full: {stderr}"
    );
    assert!(
        stderr.contains("could not write "),
        "the error names what could not be written: {stderr}"
    );
    let check = store_check(&store);
    assert_eq!(
        check.status.code(),
        Some(0),
        "what was committed before the disk filled is intact: {}{}",
        String::from_utf8_lossy(&check.stdout),
        String::from_utf8_lossy(&check.stderr)
    );

    disk.resize(needed * 4);
    let o = ingest(&store, &[raw.to_str().unwrap()], None);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(store_check(&store).status.code(), Some(0));
    assert_eq!(
        content(&store),
        content(&clean),
        "the rerun ends where an ingest with room would"
    );
}

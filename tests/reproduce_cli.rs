//! `ropeline reproduce` end to end at a tiny scale, as a user runs it (both model families, the
//! default): every stage once, a rerun
//! that does nothing and leaves the report byte-identical, another plan refused on the same folder,
//! and a run SIGKILLed during its collection, its training and its evaluation (after a run is kept
//! in the evaluation's journal) that, run again each time, goes on where it stopped and reports
//! exactly what the uninterrupted run reports.

use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

mod common;
use common::{BIN, json, ok};

/// 60 random actions, subsets of 10, 30 and 60, 30 active actions, the L shape only.
const SCALE: &str = "2000";

fn reproduce(jobs: &Path, out: &Path) -> Command {
    let mut c = Command::new(BIN);
    c.args(["reproduce", "--scale", SCALE, "--robots", "1", "--no-progress", "--out"])
        .arg(out)
        .env_remove("ROPELINE_FAILPOINT")
        .env_remove("ROPELINE_CONFIG")
        .env("ROPELINE_JOBS_DIR", jobs)
        // A checkpoint after every step, so a kill during training resumes part way through an epoch.
        .env("ROPELINE_TRAIN_CHECKPOINT_EVERY_STEPS", "1");
    c
}

/// Starts a run and SIGKILLs it as soon as `when` holds; fails if the run ends first.
fn kill_when(jobs: &Path, out: &Path, what: &str, when: impl Fn() -> bool) {
    let mut child: Child = reproduce(jobs, out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while !when() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before {what}");
        }
        if started.elapsed() > Duration::from_secs(300) {
            child.kill().unwrap();
            panic!("no {what} within 5 minutes");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    wait_for_job_locks(&out.join("store"));
}

/// Waits until no process holds a job lock of the run's store (its locks live beside it, in
/// `_locks/`). A child forked by the killed run (a simulator node starting) shares its open files
/// until it execs, so on a loaded machine the lock can outlive the killed process by a moment.
fn wait_for_job_locks(store: &Path) {
    use std::os::fd::AsRawFd;
    let Ok(entries) = std::fs::read_dir(store.join("_locks")) else {
        return;
    };
    for entry in entries {
        let file = std::fs::File::open(entry.unwrap().path()).unwrap();
        let started = Instant::now();
        // SAFETY: flock on a descriptor this function owns; dropping the file unlocks it.
        while unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            assert!(
                started.elapsed() < Duration::from_secs(30),
                "a job lock is still held 30 s after the kill"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn results(out: &Path) -> serde_json::Value {
    json(&out.join("report.json"))["results"].clone()
}

#[test]
fn a_run_is_staged_reruns_as_a_no_op_and_resumes_after_kills_to_the_same_results() {
    let dir = tempfile::tempdir().unwrap();
    let jobs = dir.path().join("jobs");
    let whole = dir.path().join("whole");
    let text = ok(reproduce(&jobs, &whole).output().unwrap());
    for stage in [
        "collect-random",
        "ingest-random",
        "train-random-10",
        "train-random-30",
        "train-random-60",
        "train-spatial-10",
        "train-spatial-30",
        "train-spatial-60",
    ] {
        assert!(
            text.contains(&format!("{stage}: done in")),
            "{stage} did not run:\n{text}"
        );
    }
    assert!(
        text.contains("active-round: done in") && text.contains("eval: done in"),
        "{text}"
    );

    let report = json(&whole.join("report.json"));
    let curve = report["results"]["learning_curve"].as_array().unwrap();
    let names: Vec<&str> = curve.iter().map(|p| p["model"]["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["random_10", "random_30", "random_60", "random_30_active_30"]);
    // Nested subsets of one collection, one fixed validation set.
    let pairs: Vec<u64> = curve
        .iter()
        .map(|p| p["model"]["train_pairs"].as_u64().unwrap())
        .collect();
    assert!(pairs[0] < pairs[1] && pairs[1] < pairs[2], "{pairs:?}");
    let val: Vec<u64> = curve
        .iter()
        .map(|p| p["model"]["val_pairs"].as_u64().unwrap())
        .collect();
    assert!(
        val[0] > 0 && val.iter().all(|&v| v == val[0]),
        "validation sets differ: {val:?}"
    );
    assert!(
        curve
            .iter()
            .all(|p| p["scores"]["shapes"][0]["runs"].as_u64() == Some(1))
    );
    let methods: Vec<&str> = report["results"]["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["method"].as_str().unwrap())
        .collect();
    for m in [
        "inverse_model",
        "no_imitation",
        "spatial_model",
        "spatial_no_imitation",
        "nearest_neighbour",
        "tps_rpm",
        "replay",
    ] {
        assert!(methods.contains(&m), "{m} missing from {methods:?}");
    }
    assert_eq!(report["results"]["paper_fig6"].as_array().unwrap().len(), 4);
    // The spatial family on the same subsets and validation pairs; both families' decoded errors
    // in one table, in camera pixels.
    let spatial = report["results"]["spatial_curve"].as_array().unwrap();
    let spatial_names: Vec<&str> = spatial.iter().map(|m| m["name"].as_str().unwrap()).collect();
    assert_eq!(
        spatial_names,
        ["spatial_random_10", "spatial_random_30", "spatial_random_60"]
    );
    assert!(
        spatial
            .iter()
            .all(|m| m["val_pairs"].as_u64().unwrap() + m["val_unmoved"].as_u64().unwrap() == val[0]),
        "the spatial models must validate on the paper family's pairs: {spatial:?} against {val:?}"
    );
    let table = report["results"]["decoded_error"].as_array().unwrap();
    let families: Vec<&str> = table.iter().map(|r| r["family"].as_str().unwrap()).collect();
    assert_eq!(
        families,
        ["paper", "paper", "paper", "paper", "spatial", "spatial", "spatial"]
    );
    assert!(
        table.iter().all(|r| r["error"]["pick_mean_px"]
            .as_f64()
            .is_some_and(|px| px.is_finite() && px >= 0.0)),
        "{table:?}"
    );
    assert!(
        report["results"]["random_vs_active"]["sentence"]
            .as_str()
            .unwrap()
            .contains("random_60")
    );
    // Each of the full run's goals decided, or said to be undecidable, in a sentence.
    let goals = report["goals"].as_array().unwrap();
    assert_eq!(goals.len(), 3, "{goals:?}");
    assert!(goals[0]["met"].is_boolean() && goals.iter().all(|g| !g["sentence"].as_str().unwrap().is_empty()));
    assert!(text.contains("goals:"), "{text}");
    let stages = report["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 10);
    for s in stages {
        let since = s["since_first_start_s"].as_f64().unwrap();
        // Two clocks (the system's and the monotonic one): equal within their resolution.
        assert!(since >= s["wall_s"].as_f64().unwrap() - 0.05, "{s}");
    }
    assert!(whole.join("learning_curve.png").is_file() && whole.join("eval/report.html").is_file());

    // A rerun does nothing new: every stage is found done, the report's bytes are the same.
    let before: Vec<Vec<u8>> = ["report.json", "report.html", "learning_curve.png"]
        .iter()
        .map(|f| std::fs::read(whole.join(f)).unwrap())
        .collect();
    let again = ok(reproduce(&jobs, &whole).output().unwrap());
    assert_eq!(again.matches("done earlier").count(), 10, "{again}");
    for (f, bytes) in ["report.json", "report.html", "learning_curve.png"].iter().zip(&before) {
        assert_eq!(&std::fs::read(whole.join(f)).unwrap(), bytes, "{f} changed on a rerun");
    }
    // Another scale on the same folder is refused, naming both plans.
    let other = Command::new(BIN)
        .args(["reproduce", "--scale", "1000", "--no-progress", "--out"])
        .arg(&whole)
        .env("ROPELINE_JOBS_DIR", &jobs)
        .output()
        .unwrap();
    assert_eq!(other.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&other.stderr).contains("another plan (scale 2000"));
    // The paper's model is the reproduction: a run without it is refused before it starts.
    let no_paper = Command::new(BIN)
        .args([
            "reproduce",
            "--scale",
            SCALE,
            "--families",
            "spatial",
            "--no-progress",
            "--out",
        ])
        .arg(dir.path().join("no-paper"))
        .env("ROPELINE_JOBS_DIR", &jobs)
        .output()
        .unwrap();
    assert_eq!(no_paper.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&no_paper.stderr).contains("--families must include paper"));
    assert!(!dir.path().join("no-paper").exists());

    // Killed during its collection, its training and its evaluation, and run again each time.
    let killed = dir.path().join("killed");
    kill_when(&jobs, &killed, "a finished chunk", || {
        killed.join("raw/random/chunk-00000").is_dir()
    });
    kill_when(&jobs, &killed, "a training checkpoint", || {
        killed.join("models/random_30").is_dir() && !killed.join("stages/train-random-30.json").exists()
    });
    let journal = killed.join("eval/journal/red-green.jsonl");
    kill_when(&jobs, &killed, "a run kept in the evaluation's journal", || {
        // The header, then one line per finished run.
        std::fs::read(&journal).is_ok_and(|b| b.iter().filter(|&&c| c == b'\n').count() >= 2)
    });
    let text = ok(reproduce(&jobs, &killed).output().unwrap());
    assert!(text.contains("eval: done in"), "{text}");
    assert!(
        text.contains("red-green: resuming from") && !text.contains("(0 runs kept)"),
        "the evaluation must go on from its journal, not start again:\n{text}"
    );
    assert_eq!(
        results(&killed),
        results(&whole),
        "a resumed run must report what an uninterrupted one does"
    );
}

#[test]
fn a_second_sigterm_ends_a_run_after_its_collection() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut child = reproduce(&dir.path().join("jobs"), &out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    // The collection has installed its signal handlers and finished: training is under way.
    while !out.join("models/random_10").is_dir() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before training");
        if started.elapsed() > Duration::from_secs(300) {
            child.kill().unwrap();
            panic!("no training within 5 minutes");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let pid = child.id() as libc::pid_t;
    for _ in 0..2 {
        // SAFETY: signalling our own child, which has not been reaped.
        assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
        std::thread::sleep(Duration::from_millis(200));
    }
    let waited = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if waited.elapsed() > Duration::from_secs(20) {
            child.kill().unwrap();
            panic!("two SIGTERMs did not end the run");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(128 + libc::SIGTERM), "{status:?}");
}

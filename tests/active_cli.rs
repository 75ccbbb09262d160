//! End to end as a user runs it: a small random collection, ingest and a tiny model, then two
//! `ropeline active-round`s on the simulator. Checks the store's rows (source `active`, rounds 1
//! and 2), each round's model and its lineage (snapshot, shard set, parent model), that a rerun of
//! a finished round changes nothing, that a round SIGKILLed during its collection resumes to
//! the same logs and the same model as an uninterrupted one, and that a second SIGTERM during a
//! round's training ends it.

use std::collections::BTreeMap;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::Command;

use ropeline_schemas::Table;
use ropeline_schemas::rows::TransitionRow;
use ropeline_store::{ScanOptions, Store};

mod common;
use common::BIN;
use common::{json, ok};

/// Small and fast: 64×64 images, 8 goals, 30 actions, two epochs.
const ROUND: &[&str] = &[
    "active-round",
    "--actions",
    "30",
    "--width",
    "64",
    "--height",
    "64",
    "--goal-count",
    "8",
    "--reset-every",
    "10",
    "--max-epochs",
    "2",
    "--batch-size",
    "8",
    "--no-baseline",
    "--no-progress",
];

struct Env {
    dir: tempfile::TempDir,
}

impl Env {
    fn command(&self, store: &Path, args: &[&str]) -> Command {
        let mut c = Command::new(BIN);
        c.arg("--store")
            .arg(store)
            .args(args)
            .env_remove("ROPELINE_FAILPOINT")
            .env_remove("ROPELINE_CONFIG")
            .env("ROPELINE_JOBS_DIR", self.dir.path().join("jobs"))
            .env("ROPELINE_TRAIN_CHECKPOINT_EVERY_STEPS", "1")
            // A few episodes only: put enough of them in validation to validate on.
            .env("ROPELINE_INGEST_VAL_PER_MILLE", "300");
        c
    }

    fn ok(&self, store: &Path, args: &[&str]) -> String {
        ok(self.command(store, args).output().unwrap())
    }

    fn round(&self, store: &Path, extra: &[&str]) -> Command {
        let mut c = self.command(store, ROUND);
        c.arg("--model-dir").arg(self.base()).args(extra);
        c
    }

    fn base(&self) -> PathBuf {
        self.dir.path().join("base-model")
    }
}

/// Every file under `dir` with its bytes.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn copy_tree(from: &Path, to: &Path) {
    for (rel, bytes) in tree(from) {
        let dst = to.join(rel);
        std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
        std::fs::write(dst, bytes).unwrap();
    }
}

/// (source, round) → transitions in the store's latest snapshot.
fn transition_counts(store: &Path) -> BTreeMap<(String, u32), usize> {
    let store = Store::open(store.to_str().unwrap()).unwrap();
    let snap = store.latest_snapshot().unwrap();
    let mut counts = BTreeMap::new();
    for b in snap.read_table(Table::Transitions, &ScanOptions::default()).unwrap() {
        for t in TransitionRow::from_batch(&b).unwrap() {
            *counts.entry((t.source, t.round)).or_insert(0) += 1;
        }
    }
    counts
}

/// Round 0: 80 random actions, ingested, and a two-epoch model.
fn round_zero(env: &Env, store: &Path) {
    let raw = env.dir.path().join("raw0");
    let mut collect = Command::new(BIN);
    collect
        .args(["collect", "--spawn-sim", "--actions", "80", "--reset-every", "10"])
        .args([
            "--width",
            "64",
            "--height",
            "64",
            "--seed",
            "5",
            "--no-progress",
            "--out",
        ])
        .arg(&raw);
    let collected = ok(collect.output().unwrap());
    let ingested = env.ok(store, &["ingest", "--no-progress", raw.to_str().unwrap()]);
    // "collected 80 actions (F failed, ...": every completed action is one transition.
    let failed: u64 = collected
        .split_once("actions (")
        .and_then(|(_, rest)| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no failed count in {collected}"));
    assert!(
        ingested.contains(&format!(" {} transitions", 80 - failed)),
        "transitions = completed actions: {ingested}"
    );
    let base = env.base();
    env.ok(
        store,
        &[
            "train",
            "--model-dir",
            base.to_str().unwrap(),
            "--max-epochs",
            "2",
            "--batch-size",
            "8",
            "--no-baseline",
        ],
    );
}

fn check_lineage(store: &Path, k: u32, parent_id: &str) -> serde_json::Value {
    let dir = store.join("_rounds").join(k.to_string());
    let summary = json(&dir.join("summary.json"));
    assert_eq!(summary["round"], k);
    assert_eq!(summary["parent_model"]["id"], parent_id, "{summary}");
    assert_eq!(summary["shard_set"]["snapshot"], summary["snapshot_out"]);
    assert!(
        summary["snapshot_out"].as_u64() > summary["snapshot_in"].as_u64(),
        "{summary}"
    );
    assert_eq!(summary["actions"], 30);
    assert!(summary["validation"]["pairs"].as_u64().unwrap() > 0, "{summary}");
    assert!(summary["validation"]["parent"]["pick_exact"].is_number(), "{summary}");
    assert!(summary["validation"]["model"]["pick_exact"].is_number(), "{summary}");
    assert_eq!(summary["goals"].as_array().unwrap().len(), 8);
    let card = json(&dir.join("model/card.json"));
    assert_eq!(card["parent_model"], parent_id);
    assert_eq!(card["shards"]["set_id"], summary["shard_set"]["set_id"]);
    assert_eq!(card["shards"]["snapshot"], summary["snapshot_out"]);
    summary
}

fn weights_id(dir: &Path) -> String {
    let bytes = std::fs::read(dir.join("model.safetensors")).unwrap();
    blake3::hash(&bytes).to_hex()[..32].to_string()
}

#[test]
fn two_active_rounds_keep_lineage_rerun_as_no_ops_and_resume_after_sigkill() {
    let env = Env {
        dir: tempfile::tempdir().unwrap(),
    };
    let a = env.dir.path().join("a/store");
    round_zero(&env, &a);
    let b = env.dir.path().join("b/store");
    copy_tree(&a, &b);
    let c = env.dir.path().join("c/store");
    copy_tree(&a, &c);

    // Round 1, then its rerun: nothing changes.
    let text = ok(env.round(&a, &[]).output().unwrap());
    assert!(text.contains("round 1 finished"), "{text}");
    let before = tree(&a);
    let again = ok(env.round(&a, &["--round", "1"]).output().unwrap());
    assert!(again.contains("round 1 is already finished"), "{again}");
    assert!(
        tree(&a) == before,
        "rerunning a finished round changed the store or the round"
    );

    // Round 2 (the default next round) from round 1's model.
    let text = ok(env.round(&a, &[]).output().unwrap());
    assert!(text.contains("round 2 finished"), "{text}");
    let s1 = check_lineage(&a, 1, &weights_id(&env.base()));
    let s2 = check_lineage(&a, 2, s1["model"]["id"].as_str().unwrap());
    assert_eq!(s2["snapshot_in"], s1["snapshot_out"]);
    assert_eq!(
        s2["goal_buffer"], s1["goal_buffer"],
        "the goal buffer is generated once"
    );
    let goals = a.join("_goal_buffers").join(s1["goal_buffer"].as_str().unwrap());
    assert_eq!(std::fs::read_dir(&goals).unwrap().count(), 9, "8 PNGs and the manifest");

    let counts = transition_counts(&a);
    assert_eq!(counts.get(&("random".into(), 0)), Some(&80), "{counts:?}");
    for (k, s) in [(1, &s1), (2, &s2)] {
        let active = counts.get(&("active".into(), k)).copied().unwrap_or(0);
        let fallbacks = counts.get(&("random".into(), k)).copied().unwrap_or(0);
        assert!(active > 0 && active + fallbacks == 30, "round {k}: {counts:?}");
        assert_eq!(s["predicted_actions"], active as u64);
    }

    // Round 1 on a copy of round 0's store, SIGKILLed part way through its collection.
    let killed = env
        .round(&b, &[])
        .env("ROPELINE_FAILPOINT", "active.kill_after_actions:12")
        .output()
        .unwrap();
    assert_eq!(killed.status.signal(), Some(libc::SIGKILL), "{killed:?}");
    let round = b.join("_rounds/1");
    assert!(round.join("raw.partial").is_dir() && !round.join("summary.json").exists());
    assert!(
        !transition_counts(&b).keys().any(|(_, r)| *r == 1),
        "nothing of the round is ingested yet"
    );
    let resumed = ok(env.round(&b, &[]).output().unwrap());
    assert!(resumed.contains("discarding the unfinished collection"), "{resumed}");
    assert!(!round.join("raw.partial").exists());
    assert_eq!(
        tree(&round.join("raw")),
        tree(&a.join("_rounds/1/raw")),
        "the redone logs differ"
    );
    assert_eq!(
        weights_id(&round.join("model")),
        s1["model"]["id"].as_str().unwrap(),
        "the resumed round trained another model"
    );
    let counts_b = transition_counts(&b);
    let round1 =
        |c: &BTreeMap<(String, u32), usize>| c.iter().filter(|((_, r), _)| *r == 1).map(|(_, n)| n).sum::<usize>();
    assert_eq!(round1(&counts_b), 30, "{counts_b:?}");

    // A user's goal folder with a bad image is refused, naming the file.
    let folder = env.dir.path().join("my-goals");
    std::fs::create_dir_all(&folder).unwrap();
    std::fs::copy(goals.join("goal-000.png"), folder.join("a.png")).unwrap();
    std::fs::write(folder.join("b.png"), b"not a png").unwrap();
    let bad = env.round(&a, &["--goals", folder.to_str().unwrap()]).output().unwrap();
    assert_eq!(bad.status.code(), Some(1));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("b.png"), "{err}");
    assert!(!a.join("_rounds/3").exists(), "a refused round leaves nothing behind");

    // Ctrl-C twice while the round trains (after its collection) ends the process, as the
    // default handler would; the first one alone does not stop a training.
    let mut long = ROUND.to_vec();
    let epochs = long.iter().position(|a| *a == "--max-epochs").unwrap() + 1;
    long[epochs] = "1000";
    let mut child = env
        .command(&c, &long)
        .arg("--model-dir")
        .arg(env.base())
        // No early stop: only the signals may end this training.
        .env("ROPELINE_TRAIN_PATIENCE", "1000")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let checkpoint = c.join("_rounds/1/model/checkpoint");
    let started = std::time::Instant::now();
    while !checkpoint.is_dir() {
        assert!(child.try_wait().unwrap().is_none(), "the round ended before training");
        assert!(started.elapsed().as_secs() < 300, "no training within 5 minutes");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let pid = child.id() as libc::pid_t;
    // SAFETY: signals to the child this test spawned and has not yet waited for.
    unsafe { libc::kill(pid, libc::SIGTERM) };
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert!(
        child.try_wait().unwrap().is_none(),
        "one SIGTERM must not end the training at once"
    );
    unsafe { libc::kill(pid, libc::SIGTERM) };
    let ended = std::time::Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if ended.elapsed().as_secs() > 30 {
            child.kill().unwrap();
            panic!("a second SIGTERM during the round's training did not end it within 30 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(128 + libc::SIGTERM), "{status:?}");
}

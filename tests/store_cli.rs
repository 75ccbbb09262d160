//! End to end: the `ropeline store` commands as a user runs them, including writers killed at
//! every step of the commit and writers racing from separate processes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_ropeline");

fn ropeline(store: &Path, args: &[&str]) -> Output {
    ropeline_env(store, args, &[])
}

fn ropeline_env(store: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(BIN);
    cmd.arg("--store")
        .arg(store)
        .args(args)
        .env_remove("ROPELINE_FAILPOINT");
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run ropeline")
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn info(store: &Path) -> serde_json::Value {
    serde_json::from_str(&ok(&ropeline(store, &["store", "info", "--json"]))).unwrap()
}

fn rows(info: &serde_json::Value, table: &str) -> u64 {
    info["tables"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["table"] == table)
        .unwrap()["rows"]
        .as_u64()
        .unwrap()
}

fn table_files(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for table in ["episodes", "transitions", "frames"] {
        let dir = root.join(table);
        let Ok(parts) = std::fs::read_dir(&dir) else { continue };
        for part in parts.flatten() {
            for f in std::fs::read_dir(part.path()).unwrap().flatten() {
                out.push(f.path());
            }
        }
    }
    out
}

fn synth_args(seed: u32) -> Vec<String> {
    [
        "store",
        "synth",
        "--episodes",
        "2",
        "--steps",
        "5",
        "--width",
        "64",
        "--height",
        "64",
        "--seed",
    ]
    .iter()
    .map(|a| a.to_string())
    .chain([seed.to_string()])
    .collect()
}

fn synth(store: &Path, seed: u32) -> Output {
    let args = synth_args(seed);
    ropeline(store, &args.iter().map(String::as_str).collect::<Vec<_>>())
}

/// A synth write whose process aborts at `failpoint`, as a `kill -9` would stop it there.
fn synth_crashing_at(store: &Path, seed: u32, failpoint: &str) -> Output {
    let args = synth_args(seed);
    ropeline_env(
        store,
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
        &[("ROPELINE_FAILPOINT", failpoint)],
    )
}

#[test]
fn init_synth_info_check_snapshots() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    ok(&ropeline(&store, &["store", "init"]));
    ok(&synth(&store, 1));
    let i = info(&store);
    assert_eq!(i["snapshot"], 1);
    assert_eq!(rows(&i, "episodes"), 2);
    assert_eq!(rows(&i, "transitions"), 10);
    assert_eq!(rows(&i, "frames"), 12);
    assert!(ok(&ropeline(&store, &["store", "check"])).contains("match the manifest"));
    let snaps = ok(&ropeline(&store, &["store", "snapshots"]));
    assert_eq!(snaps.lines().count(), 2, "{snaps}");
    // Human-readable info names every table.
    let text = ok(&ropeline(&store, &["store", "info"]));
    for t in ["episodes", "transitions", "frames"] {
        assert!(text.contains(t));
    }
}

#[test]
fn a_writer_killed_before_its_commit_leaves_the_last_snapshot_and_no_visible_file() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    ok(&synth(&store, 1));
    let before = table_files(&store);
    let killed = synth_crashing_at(&store, 2, "store.commit.before_manifest");
    assert!(!killed.status.success());
    assert_eq!(info(&store)["snapshot"], 1);
    assert_eq!(
        table_files(&store),
        before,
        "no uncommitted file is visible in a table folder"
    );
    ok(&ropeline(&store, &["store", "check"]));
    // The rerun completes the work.
    ok(&synth(&store, 2));
    assert_eq!(rows(&info(&store), "episodes"), 4);
    let gc = ok(&ropeline(&store, &["store", "gc", "--min-age-secs", "0"]));
    assert!(gc.contains("removed 3 staged"), "{gc}");
}

#[test]
fn a_writer_killed_just_after_its_commit_is_readable_and_finished_by_the_next() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    ok(&synth(&store, 1));
    let killed = synth_crashing_at(&store, 2, "store.commit.after_manifest");
    assert!(!killed.status.success());
    // Committed: readers see it, from the staged copies, and every hash checks out.
    assert_eq!(info(&store)["snapshot"], 2);
    assert_eq!(rows(&info(&store), "frames"), 24);
    ok(&ropeline(&store, &["store", "check"]));
    assert_eq!(table_files(&store).len(), 3, "moves are still pending");
    // The next writer finishes the moves before writing.
    ok(&synth(&store, 3));
    assert_eq!(table_files(&store).len(), 9);
    ok(&ropeline(&store, &["store", "check"]));
}

#[test]
fn writers_racing_from_separate_processes_lose_no_update() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    ok(&ropeline(&store, &["store", "init"]));
    let writer = |seed: u32| {
        let mut cmd = Command::new(BIN);
        cmd.arg("--store")
            .arg(&store)
            .args([
                "store",
                "synth",
                "--episodes",
                "1",
                "--steps",
                "3",
                "--width",
                "32",
                "--height",
                "32",
                "--seed",
            ])
            .arg(seed.to_string())
            .env("ROPELINE_STORE_COMMIT_RETRIES", "20")
            .env_remove("ROPELINE_FAILPOINT");
        cmd
    };
    // Eight writer processes at once, all racing for the next snapshot id.
    let children: Vec<_> = (0..8).map(|seed| writer(10 + seed).spawn().unwrap()).collect();
    for child in children {
        ok(&child.wait_with_output().unwrap());
    }
    let i = info(&store);
    assert_eq!(i["snapshot"], 8);
    assert_eq!(rows(&i, "episodes"), 8);
}

#[test]
fn check_reports_damage_and_exits_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    ok(&synth(&store, 1));
    let victim = table_files(&store)
        .into_iter()
        .find(|p| p.to_str().unwrap().contains("frames"))
        .unwrap();
    let mut bytes = std::fs::read(&victim).unwrap();
    bytes[100] ^= 1;
    std::fs::write(&victim, bytes).unwrap();
    let out = ropeline(&store, &["store", "check"]);
    assert_eq!(out.status.code(), Some(3));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("HashMismatch") && text.contains("frames/round=0/part-"),
        "{text}"
    );
}

#[test]
fn bad_input_gives_a_one_line_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("file");
    std::fs::write(&file, "x").unwrap();
    let out = ropeline(&file, &["store", "info"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("is a file, not a directory"));

    let store = dir.path().join("store");
    ok(&synth(&store, 1));
    std::fs::write(store.join("_snapshots/00000000000000000001.json"), "{ not json").unwrap();
    let out = ropeline(&store, &["store", "info"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("is corrupt") && err.contains("00000000000000000001.json"),
        "{err}"
    );

    let out = ropeline_env(&store, &["store", "info"], &[("ROPELINE_STORE_ZSTD_LEVELX", "3")]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("invalid configuration"));
}

#[test]
fn check_lists_a_source_ingest_quarantined_and_exits_non_zero() {
    use ropeline_ingest::synth::{SynthSpec, write_synthetic_log};
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    let log = dir.path().join("bad.mcap");
    let spec = SynthSpec {
        actions: 4,
        ..Default::default()
    };
    write_synthetic_log(&log, &spec).unwrap();
    // The same panic on two runs quarantines the file.
    // Job logs and locks away from the checkout (the default is relative to the working folder).
    let jobs = dir.path().join("jobs");
    let env = [
        ("ROPELINE_FAILPOINT", "ingest.read.panic:bad.mcap"),
        ("ROPELINE_JOBS_DIR", jobs.to_str().unwrap()),
    ];
    for _ in 0..2 {
        let out = ropeline_env(&store, &["ingest", "--no-progress", log.to_str().unwrap()], &env);
        assert_eq!(out.status.code(), Some(3), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let out = ropeline(&store, &["store", "check"]);
    assert_eq!(out.status.code(), Some(3));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("quarantined source bad.mcap") && text.contains("panic: injected") && text.contains("--force"),
        "{text}"
    );
    let json = ropeline(&store, &["store", "check", "--json"]);
    let json: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(json["quarantined_sources"].as_array().unwrap().len(), 1, "{json}");
    assert!(
        json["problems"].as_array().unwrap().is_empty(),
        "the store's files are sound: {json}"
    );
}

#[test]
fn files_lists_the_live_files_and_vacuum_deletes_only_unnamed_ones() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    ok(&synth(&store, 1));
    ok(&synth(&store, 2));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(store.join("_snapshots/00000000000000000002.json")).unwrap()).unwrap();
    let mut named: Vec<PathBuf> = manifest["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| store.join(f["path"].as_str().unwrap()))
        .collect();
    named.sort();

    let mut listed: Vec<PathBuf> = ok(&ropeline(&store, &["store", "files"]))
        .lines()
        .map(PathBuf::from)
        .collect();
    listed.sort();
    assert_eq!(listed, named, "`store files` names exactly the manifest's files");
    assert!(listed.iter().all(|p| p.is_file()));
    let transitions = ok(&ropeline(
        &store,
        &["store", "files", "--table", "transitions", "--json"],
    ));
    let transitions: serde_json::Value = serde_json::from_str(&transitions).unwrap();
    let rows: u64 = transitions
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["rows"].as_u64().unwrap())
        .sum();
    assert_eq!(rows, 20, "two synth writes of 10 transitions");
    let first = ok(&ropeline(&store, &["store", "files", "--snapshot", "1"]));
    assert_eq!(first.lines().count() * 2, named.len(), "snapshot 1 has half the files");

    // A file no snapshot names (as a forgotten snapshot's would be).
    let orphan = named[0].with_file_name("part-0000orphan.parquet");
    std::fs::copy(&named[0], &orphan).unwrap();
    let dry = ok(&ropeline(
        &store,
        &["store", "vacuum", "--keep", "1", "--dry-run", "--json"],
    ));
    let dry: serde_json::Value = serde_json::from_str(&dry).unwrap();
    assert_eq!(dry["forgotten_snapshots"].as_array().unwrap().len(), 2);
    assert_eq!(dry["deleted_files"].as_array().unwrap().len(), 1);
    assert!(orphan.is_file(), "a dry run deletes nothing");
    let text = ok(&ropeline(&store, &["store", "vacuum", "--keep", "1"]));
    assert!(text.contains("deleted 1 file(s)"), "{text}");
    assert!(!orphan.exists());
    assert!(named.iter().all(|p| p.is_file()), "every named file stays");
    assert_eq!(ok(&ropeline(&store, &["store", "snapshots"])).lines().count(), 1);
    assert!(ok(&ropeline(&store, &["store", "check"])).contains("match the manifest"));

    for bad in [
        &["store", "vacuum", "--keep", "0"][..],
        &["store", "files", "--table", "nope"][..],
        &["store", "files", "--snapshot", "1"][..],
    ] {
        let out = ropeline(&store, bad);
        assert_eq!(out.status.code(), Some(1), "{bad:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{bad:?}: {err}");
    }
}

/// The latest manifest of the local store at `store`.
fn latest_manifest(store: &Path) -> serde_json::Value {
    let mut manifests: Vec<PathBuf> = std::fs::read_dir(store.join("_snapshots"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    manifests.sort();
    serde_json::from_slice(&std::fs::read(manifests.last().unwrap()).unwrap()).unwrap()
}

#[test]
fn a_rerun_with_nothing_to_write_finishes_the_moves_a_killed_ingest_left() {
    use ropeline_ingest::synth::{SynthSpec, write_synthetic_log};
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    let log = dir.path().join("run.mcap");
    let spec = SynthSpec {
        actions: 4,
        ..Default::default()
    };
    write_synthetic_log(&log, &spec).unwrap();
    let jobs = dir.path().join("jobs");
    let ingest = |failpoint: &[(&str, &str)]| {
        let mut env = vec![("ROPELINE_JOBS_DIR", jobs.to_str().unwrap())];
        env.extend_from_slice(failpoint);
        ropeline_env(&store, &["ingest", "--no-progress", log.to_str().unwrap()], &env)
    };
    // Killed between its commit and its moves.
    let killed = ingest(&[("ROPELINE_FAILPOINT", "store.commit.after_manifest")]);
    assert!(!killed.status.success(), "{killed:?}");
    let manifest = latest_manifest(&store);
    let named: Vec<String> = manifest["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["path"].as_str().unwrap().to_string())
        .collect();
    let missing: Vec<&String> = named.iter().filter(|p| !store.join(p).is_file()).collect();
    assert!(
        !named.is_empty() && missing.len() == named.len(),
        "no file was moved: {missing:?}"
    );

    // `store check` reports them, and only reads.
    let text = ok(&ropeline(&store, &["store", "check"]));
    assert!(
        text.contains(&format!("{} committed file(s) not yet moved", missing.len())) && text.contains("--finish-moves"),
        "{text}"
    );
    for path in &missing {
        assert!(text.contains(path.as_str()), "{path} is listed: {text}");
    }
    let json: serde_json::Value = serde_json::from_str(&ok(&ropeline(&store, &["store", "check", "--json"]))).unwrap();
    assert_eq!(json["pending_moves"].as_array().unwrap().len(), missing.len(), "{json}");
    assert!(
        missing.iter().all(|p| !store.join(p).exists()),
        "the check moved nothing"
    );

    // The rerun has nothing to write, and still finishes the moves.
    let rerun = ingest(&[]);
    assert!(
        ok(&rerun).contains("1 files (0 ingested, 1 skipped"),
        "{}",
        String::from_utf8_lossy(&rerun.stdout)
    );
    assert_eq!(latest_manifest(&store)["id"], manifest["id"], "nothing was committed");
    for path in &named {
        assert!(store.join(path).is_file(), "{path} is in its table folder");
    }
    let text = ok(&ropeline(&store, &["store", "check"]));
    assert!(
        text.contains("match the manifest") && !text.contains("not yet moved"),
        "{text}"
    );
}

#[test]
fn check_with_finish_moves_moves_the_pending_files_into_their_table_folders() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    ok(&synth(&store, 1));
    let killed = synth_crashing_at(&store, 2, "store.commit.after_manifest");
    assert!(!killed.status.success());
    assert_eq!(table_files(&store).len(), 3, "moves are pending");
    let out = ropeline(&store, &["store", "check", "--finish-moves"]);
    let text = ok(&out);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("moved 3 committed file(s)"),
        "{out:?}"
    );
    assert!(!text.contains("not yet moved"), "{text}");
    assert_eq!(table_files(&store).len(), 6);
}

//! A reader that panics fails its own file only; the same panic twice quarantines the file, which
//! is then not read again (and is listed), while an I/O error is retried on every run.
//!
//! The failures are injected through `ROPELINE_FAILPOINT`, a process-wide variable, so this file
//! holds one test: nothing else runs in its process while the variable changes.

use std::path::{Path, PathBuf};

use ropeline_ingest::reader::{IO_ERROR_FAILPOINT, PANIC_FAILPOINT};
use ropeline_ingest::run::CUT_PANIC_FAILPOINT;
use ropeline_ingest::synth::{SynthSpec, write_synthetic_log};
use ropeline_ingest::{FileStatus, IngestConfig, IngestOptions, Progress, RunReport, failed_sources, ingest};
use ropeline_store::Store;

fn run(store: &Store, inputs: &[PathBuf], force: bool) -> RunReport {
    let opts = IngestOptions {
        config: IngestConfig {
            threads: 2,
            ..Default::default()
        },
        force,
        commit_retries: 0,
    };
    ingest(store, inputs, &opts, &Progress::default()).unwrap()
}

fn set_failpoint(value: &str) {
    // SAFETY: this test is the only one in its process, and ingest reads the variable only
    // while `run` is called, never at the same time as this.
    unsafe { std::env::set_var("ROPELINE_FAILPOINT", value) };
}

fn status_of(report: &RunReport, path: &Path) -> FileStatus {
    let name = path.display().to_string();
    report.files.iter().find(|f| f.path == name).unwrap().status
}

#[test]
fn a_panic_fails_one_file_and_the_same_panic_twice_quarantines_it() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        actions: 6,
        ..Default::default()
    };
    let (bad, good, flaky) = (
        dir.path().join("bad.mcap"),
        dir.path().join("good.mcap"),
        dir.path().join("flaky.mcap"),
    );
    write_synthetic_log(&bad, &spec).unwrap();
    write_synthetic_log(
        &good,
        &SynthSpec {
            seed: 1,
            ..spec.clone()
        },
    )
    .unwrap();
    write_synthetic_log(&flaky, &SynthSpec { seed: 2, ..spec }).unwrap();
    let store = Store::open_or_init(dir.path().join("store").to_str().unwrap()).unwrap();

    set_failpoint(&format!("{PANIC_FAILPOINT}:bad.mcap"));
    let first = run(&store, &[bad.clone(), good.clone()], false);
    assert_eq!(status_of(&first, &good), FileStatus::Ingested, "{}", first.to_json());
    assert_eq!(status_of(&first, &bad), FileStatus::Failed, "{}", first.to_json());
    let failure = first.files.iter().find_map(|f| f.failure.clone()).unwrap();
    assert!(failure.starts_with("panic: injected by"), "{failure}");
    assert!(first.any_damage());

    let second = run(&store, std::slice::from_ref(&bad), false);
    assert_eq!(
        status_of(&second, &bad),
        FileStatus::Quarantined,
        "{}",
        second.to_json()
    );
    let quarantined = failed_sources(&store).unwrap();
    assert_eq!(quarantined.len(), 1);
    assert!(quarantined.values().all(|f| f.quarantined && f.failure == failure));

    // Not read again: even with the failpoint gone, the file stays quarantined until --force.
    set_failpoint("");
    let third = run(&store, std::slice::from_ref(&bad), false);
    assert_eq!(status_of(&third, &bad), FileStatus::Quarantined);
    assert!(
        third.files[0].note.as_deref().unwrap().contains("--force"),
        "{}",
        third.to_json()
    );
    assert_eq!(third.totals.quarantined, 1);
    assert!(third.snapshots.is_empty(), "a quarantined file changes nothing");
    let forced = run(&store, std::slice::from_ref(&bad), true);
    assert_eq!(status_of(&forced, &bad), FileStatus::Ingested, "{}", forced.to_json());
    assert!(failed_sources(&store).unwrap().is_empty());

    // An I/O error may pass: it is retried on every run, never quarantined.
    set_failpoint(&format!("{IO_ERROR_FAILPOINT}:flaky.mcap:5000"));
    for _ in 0..3 {
        let r = run(&store, std::slice::from_ref(&flaky), false);
        assert_eq!(status_of(&r, &flaky), FileStatus::Failed, "{}", r.to_json());
    }
    set_failpoint("");
    let healed = run(&store, std::slice::from_ref(&flaky), false);
    assert_eq!(status_of(&healed, &flaky), FileStatus::Ingested, "{}", healed.to_json());

    // A panic on the ingest worker itself (not the reader thread) is caught at the same boundary.
    set_failpoint(&format!("{CUT_PANIC_FAILPOINT}:flaky.mcap"));
    let other = dir.path().join("other.mcap");
    write_synthetic_log(
        &other,
        &SynthSpec {
            seed: 3,
            actions: 6,
            ..Default::default()
        },
    )
    .unwrap();
    let r = run(&store, &[flaky.clone(), other.clone()], true);
    assert_eq!(status_of(&r, &flaky), FileStatus::Failed, "{}", r.to_json());
    assert_eq!(status_of(&r, &other), FileStatus::Ingested, "{}", r.to_json());
    set_failpoint("");
    let snapshot = store.latest_snapshot().unwrap().id();
    assert!(store.check(snapshot).unwrap().is_ok());
}

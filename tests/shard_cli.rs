//! End to end: a synthetic store, `ropeline shard` twice (the second run is a no-op), and the set
//! read back with the shard reader; and sharding onto a disk that fills up part way.

use ropeline_schemas::Split;

mod common;
use common::{SmallDisk, folder_bytes, ok, run};

#[test]
fn shard_twice_and_the_second_run_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    let s = store.to_str().unwrap();
    ok(run(&["--store", s, "store", "init"]));
    ok(run(&[
        "--store",
        s,
        "store",
        "synth",
        "--episodes",
        "6",
        "--steps",
        "5",
        "--width",
        "48",
        "--height",
        "40",
        "--seed",
        "4",
    ]));
    let args = [
        "--store",
        s,
        "shard",
        "--input-size",
        "16",
        "--samples-per-shard",
        "4",
        "--seed",
        "3",
    ];
    let first = ok(run(&args));
    assert!(first.contains("shard set "), "{first}");
    assert!(first.contains("created in"), "{first}");
    assert!(!first.contains("unchanged"), "{first}");
    assert!(first.contains("skipped 0 transitions"), "{first}");
    let second = ok(run(&args));
    assert!(second.contains("unchanged"), "{second}");
    let id_line = |t: &str| t.lines().next().unwrap().to_string();
    assert_eq!(id_line(&first), id_line(&second));

    // The set is under <store>/_shards/<id>/ and holds every synthetic transition.
    let shards = store.join("_shards");
    let sets: Vec<_> = std::fs::read_dir(&shards).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(sets.len(), 1, "{sets:?}");
    let set = ropeline_shard::ShardSet::open(&sets[0]).unwrap();
    assert_eq!(set.samples(Split::Train) + set.samples(Split::Val), 30);
    assert!(first.contains(set.id()), "{first}");
    let n = set
        .reader(Split::Train, &ropeline_shard::ReadOptions::default())
        .unwrap()
        .map(|s| {
            let s = s.unwrap();
            assert_eq!(s.before.len(), 16 * 16 * 3);
            s
        })
        .count();
    assert_eq!(n as u64, set.samples(Split::Train));

    // A different config is a different set; a bad source is a clear error.
    let other = ok(run(&[
        "--store",
        s,
        "shard",
        "--input-size",
        "8",
        "--shard-dir",
        dir.path().join("x").to_str().unwrap(),
    ]));
    assert!(other.contains("created in"), "{other}");
    let bad = run(&["--store", s, "shard", "--sources", "random,robots"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("robots"));
}

/// `store init` and `store synth` of 40 episodes of 5 steps at 96×80 into `store`.
fn synth_store(store: &str) {
    ok(run(&["--store", store, "store", "init"]));
    let synth = [
        "--episodes",
        "40",
        "--steps",
        "5",
        "--width",
        "96",
        "--height",
        "80",
        "--seed",
        "5",
    ];
    ok(run(&[&["--store", store, "store", "synth"][..], &synth[..]].concat()));
}

#[test]
fn a_full_disk_mid_shard_fails_clearly_and_the_rerun_after_freeing_space_completes() {
    let dir = tempfile::tempdir().unwrap();
    let shard = |store: &str| {
        run(&[
            "--store",
            store,
            "shard",
            "--input-size",
            "32",
            "--samples-per-shard",
            "4",
        ])
    };
    let clean = dir.path().join("clean");
    let c = clean.to_str().unwrap();
    synth_store(c);
    let store_bytes = folder_bytes(&clean);
    let first = ok(shard(c));
    let shard_bytes = folder_bytes(&clean.join("_shards"));

    // Room for the store and about half of its shard set.
    let disk = SmallDisk::mount(&dir.path().join("disk"), store_bytes + shard_bytes / 2 + (64 << 10));
    let store = disk.at.join("store");
    let s = store.to_str().unwrap();
    synth_store(s);
    let full = shard(s);
    let stderr = String::from_utf8_lossy(&full.stderr);
    assert_ne!(
        full.status.code(),
        Some(0),
        "sharding onto a full disk cannot succeed: {stderr}"
    );
    assert!(
        stderr.contains("No space left on device"),
        "the error says the disk is full: {stderr}"
    );
    assert!(
        stderr.contains("_shards/"),
        "the error names the file it could not write: {stderr}"
    );
    // No set is left that a trainer would take for complete.
    for entry in std::fs::read_dir(store.join("_shards")).into_iter().flatten().flatten() {
        assert!(
            ropeline_shard::ShardSet::open(&entry.path()).is_err(),
            "a torn set opens: {}",
            entry.path().display()
        );
    }
    ok(run(&["--store", s, "store", "check"]));

    disk.resize((store_bytes + shard_bytes) * 3);
    let rerun = ok(shard(s));
    assert!(rerun.contains("created in"), "{rerun}");
    let set_id = |t: &str| t.split_whitespace().nth(2).unwrap_or_default().to_owned();
    assert_eq!(set_id(&rerun), set_id(&first), "the same set as sharding with room");
    assert_eq!(folder_bytes(&store.join("_shards")), shard_bytes);
}

//! End to end: a synthetic store, `ropeline shard` twice (the second run is a no-op), and the set
//! read back with the shard reader.

use ropeline_schemas::Split;

mod common;
use common::{ok, run};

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

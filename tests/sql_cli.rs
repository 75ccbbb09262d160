//! End to end: `ropeline sql` as a user runs it, checked against the store's own reader and
//! against DuckDB reading the files `ropeline store files` names (DuckDB from a venv this test
//! makes under `$HOME/.cache/ropeline/sql-venv`, pinned by `tests/sql/requirements.txt`).

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::ok;
use ropeline_schemas::Table;
use ropeline_schemas::rows::{EpisodeRow, TransitionRow};
use ropeline_store::{ScanOptions, SnapshotId, Store};

fn ropeline(store: &Path, args: &[&str]) -> Output {
    let mut all = vec!["--store", store.to_str().unwrap()];
    all.extend_from_slice(args);
    common::run(&all)
}

fn synth(store: &Path, seed: u32) {
    let seed = seed.to_string();
    ok(ropeline(
        store,
        &[
            "store",
            "synth",
            "--episodes",
            "3",
            "--steps",
            "4",
            "--width",
            "48",
            "--height",
            "40",
            "--seed",
            &seed,
        ],
    ));
}

/// `ropeline sql <query> --format json` parsed.
fn sql_json(store: &Path, query: &str, extra: &[&str]) -> Vec<serde_json::Value> {
    let mut args = vec!["sql", query, "--format", "json"];
    args.extend_from_slice(extra);
    let text = ok(ropeline(store, &args));
    serde_json::from_str::<serde_json::Value>(&text)
        .unwrap_or_else(|e| panic!("{e}: {text}"))
        .as_array()
        .unwrap()
        .clone()
}

fn sql_count(store: &Path, query: &str, extra: &[&str]) -> u64 {
    sql_json(store, query, extra)[0]["n"].as_u64().unwrap()
}

fn store_rows(store: &Path, snapshot: Option<u64>) -> (Vec<EpisodeRow>, Vec<TransitionRow>) {
    let store = Store::open(store.to_str().unwrap()).unwrap();
    let id = snapshot.map_or_else(|| store.latest().unwrap(), SnapshotId);
    let snap = store.snapshot(id).unwrap();
    let opts = ScanOptions::default();
    let episodes = snap.read_table(Table::Episodes, &opts).unwrap();
    let transitions = snap.read_table(Table::Transitions, &opts).unwrap();
    (
        episodes
            .iter()
            .flat_map(|b| EpisodeRow::from_batch(b).unwrap())
            .collect(),
        transitions
            .iter()
            .flat_map(|b| TransitionRow::from_batch(b).unwrap())
            .collect(),
    )
}

/// A store of two synth writes (snapshots 1 and 2) and an orphan copy of a live transitions file
/// in its table folder, as a forgotten snapshot's would sit there until `store vacuum`.
fn store_with_orphan(dir: &Path) -> PathBuf {
    let store = dir.join("store");
    synth(&store, 1);
    synth(&store, 2);
    let live = ok(ropeline(&store, &["store", "files", "--table", "transitions"]));
    let first = PathBuf::from(live.lines().next().unwrap());
    std::fs::copy(&first, first.with_file_name("part-0000orphan.parquet")).unwrap();
    store
}

#[test]
fn counts_aggregates_and_joins_match_the_store() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_with_orphan(dir.path());
    let (episodes, transitions) = store_rows(&store, None);
    assert!(!transitions.is_empty());

    let n = sql_count(&store, "SELECT count(*) AS n FROM transitions", &[]);
    assert_eq!(n, transitions.len() as u64, "the orphan file is not read");
    assert_eq!(
        sql_count(&store, "SELECT count(*) AS n FROM episodes", &[]),
        episodes.len() as u64
    );

    let mut per_split: BTreeMap<String, (u64, u64)> = BTreeMap::new();
    for t in &transitions {
        let e = per_split.entry(t.split.clone()).or_default();
        e.0 += 1;
        e.1 += u64::from(t.step);
    }
    let rows = sql_json(
        &store,
        "SELECT split, count(*) AS n, sum(step) AS steps FROM transitions GROUP BY split ORDER BY split",
        &[],
    );
    let got: BTreeMap<String, (u64, u64)> = rows
        .iter()
        .map(|r| {
            let s = r["split"].as_str().unwrap().to_string();
            (s, (r["n"].as_u64().unwrap(), r["steps"].as_u64().unwrap()))
        })
        .collect();
    assert_eq!(got, per_split);

    // A join: each episode's transitions, counted through the episodes table's own split.
    let split_of: BTreeMap<&str, &str> = episodes
        .iter()
        .map(|e| (e.episode_id.as_str(), e.split.as_str()))
        .collect();
    let mut expected: BTreeMap<String, u64> = BTreeMap::new();
    for t in &transitions {
        *expected.entry(split_of[t.episode_id.as_str()].to_string()).or_default() += 1;
    }
    let rows = sql_json(
        &store,
        "SELECT e.split, count(*) AS n FROM transitions t JOIN episodes e ON t.episode_id = e.episode_id \
         GROUP BY e.split ORDER BY e.split",
        &[],
    );
    let got: BTreeMap<String, u64> = rows
        .iter()
        .map(|r| (r["split"].as_str().unwrap().to_string(), r["n"].as_u64().unwrap()))
        .collect();
    assert_eq!(got, expected);
    assert_eq!(
        sql_count(
            &store,
            "SELECT count(*) AS n FROM transitions t JOIN frames f ON t.before_frame_id = f.frame_id",
            &[]
        ),
        transitions.len() as u64,
        "every transition's before frame is in the frames table"
    );

    // The partition column is there, as the store's reader returns it.
    let rounds = sql_json(&store, "SELECT DISTINCT round FROM transitions", &[]);
    assert_eq!(rounds, vec![serde_json::json!({"round": 0})]);

    // --snapshot pins the older snapshot.
    let (_, older) = store_rows(&store, Some(1));
    assert_eq!(
        sql_count(&store, "SELECT count(*) AS n FROM transitions", &["--snapshot", "1"]),
        older.len() as u64
    );
    assert!(older.len() < transitions.len());
}

#[test]
fn formats_parse_and_bad_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_with_orphan(dir.path());
    let (_, transitions) = store_rows(&store, None);

    let csv = ok(ropeline(
        &store,
        &[
            "sql",
            "SELECT transition_id, step FROM transitions ORDER BY transition_id",
            "--format",
            "csv",
        ],
    ));
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("transition_id,step"));
    let mut expected: Vec<String> = transitions
        .iter()
        .map(|t| format!("{},{}", t.transition_id, t.step))
        .collect();
    expected.sort();
    assert_eq!(lines.map(str::to_string).collect::<Vec<_>>(), expected);

    let table = ok(ropeline(&store, &["sql", "SELECT count(*) AS n FROM transitions"]));
    assert!(table.contains(&format!("| {} ", transitions.len())), "{table}");
    assert!(table.trim_end().ends_with("1 row(s)"), "{table}");

    for (query, says) in [
        ("SELEC count(*) FROM transitions", "bad query"),
        ("SELECT nope FROM transitions", "nope"),
        ("SELECT count(*) FROM no_such_table", "no table `no_such_table`"),
        ("DROP TABLE transitions", "only reads the store"),
    ] {
        let out = ropeline(&store, &["sql", query]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{query}: {err}");
        assert!(out.stdout.is_empty(), "{query}");
        assert_eq!(err.trim().lines().count(), 1, "{query}: {err}");
        assert!(err.starts_with("error: ") && err.contains(says), "{query}: {err}");
        assert!(!err.contains("panicked"), "{query}: {err}");
    }
    let out = ropeline(&store, &["sql", "SELECT 1", "--snapshot", "9"]);
    assert_eq!(out.status.code(), Some(1), "a missing snapshot is the store's error");
    let out = ropeline(&store, &["sql", "SELECT 1", "--format", "xml"]);
    assert_eq!(out.status.code(), Some(2), "clap's usage error");
    assert_eq!(store_rows(&store, None).1.len(), transitions.len(), "nothing written");
}

/// The venv's python with DuckDB, made (and re-made when the requirements change) on first use.
fn duckdb_python() -> PathBuf {
    let tests = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests");
    let venv = std::env::var_os("ROPELINE_SQL_VENV").map_or_else(
        || PathBuf::from(std::env::var("HOME").expect("HOME")).join(".cache/ropeline/sql-venv"),
        PathBuf::from,
    );
    let out = Command::new("bash")
        .arg(tests.join("python-venv.sh"))
        .arg(&venv)
        .arg(tests.join("sql/requirements.txt"))
        .output()
        .unwrap_or_else(|e| panic!("bash tests/python-venv.sh: {e}"));
    assert!(
        out.status.success(),
        "DuckDB could not be installed for the comparison (python3 with its venv module and a \
         reachable pip index are needed; apt-get install python3-venv):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    venv.join("bin/python")
}

/// DuckDB's answer to `query`, `$files` in it replaced by the list of `files`.
fn duckdb(python: &Path, query: &str, files: &[&str]) -> Vec<serde_json::Value> {
    let script = "import duckdb, json, sys\n\
                  files = json.loads(sys.argv[2])\n\
                  listed = '[' + ', '.join(\"'\" + f.replace(\"'\", \"''\") + \"'\" for f in files) + ']'\n\
                  rows = duckdb.connect().execute(sys.argv[1].replace('$files', listed)).fetchall()\n\
                  print(json.dumps([list(r) for r in rows]))\n";
    let out = Command::new(python)
        .args(["-c", script, query, &serde_json::to_string(files).unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "duckdb: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn count_equals_duckdb_over_store_files() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_with_orphan(dir.path());
    let python = duckdb_python();
    for snapshot in ["1", "2"] {
        let listed = ok(ropeline(
            &store,
            &["store", "files", "--table", "transitions", "--snapshot", snapshot],
        ));
        let files: Vec<&str> = listed.lines().collect();
        let ours = sql_count(
            &store,
            "SELECT count(*) AS n FROM transitions",
            &["--snapshot", snapshot],
        );
        let theirs = duckdb(&python, "SELECT count(*) FROM read_parquet($files)", &files);
        assert_eq!(theirs, vec![serde_json::json!([ours])], "snapshot {snapshot}");

        let ours = sql_json(
            &store,
            "SELECT round, count(*) AS n, sum(step) AS steps FROM transitions GROUP BY round ORDER BY round",
            &["--snapshot", snapshot],
        );
        let theirs = duckdb(
            &python,
            "SELECT round, count(*), sum(step) FROM read_parquet($files, hive_partitioning = true) GROUP BY round ORDER BY round",
            &files,
        );
        let ours: Vec<serde_json::Value> = ours
            .iter()
            .map(|r| serde_json::json!([r["round"], r["n"], r["steps"]]))
            .collect();
        assert_eq!(theirs, ours, "snapshot {snapshot}");
    }
    // What a plain listing of the folder reads instead: the orphan too.
    let glob = format!("{}/transitions/*/*.parquet", store.display());
    let globbed = duckdb(&python, "SELECT count(*) FROM read_parquet($files)", &[&glob]);
    let live = sql_count(&store, "SELECT count(*) AS n FROM transitions", &[]);
    assert!(globbed[0][0].as_u64().unwrap() > live, "{globbed:?} vs {live}");
}

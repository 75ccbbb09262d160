//! The README's commands as a newcomer runs them, through `make`, at a reduced size: `make demo`
//! with logs rotated small enough that every file but the first begins where another ended, and
//! `make reproduce` through its active round. Each runs the test build's binary (`BIN=`), so make
//! builds nothing, and writes only under a temporary folder.

use std::path::Path;
use std::process::{Command, Output};

mod common;
use common::{BIN, json};

const REPO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

/// `make <verb> <vars>` in the repository, on the test build's binary, its data and job logs
/// under `work`.
fn make(work: &Path, verb: &str, vars: &[String]) -> Output {
    Command::new("make")
        .args(["--no-print-directory", "-C", REPO, verb])
        .arg(format!("BIN={BIN}"))
        .arg(format!("GENERATED={}", work.display()))
        .args(vars)
        .env_remove("ROPELINE_FAILPOINT")
        .env_remove("ROPELINE_CONFIG")
        .env("ROPELINE_JOBS_DIR", work.join("jobs"))
        .output()
        .expect("run make")
}

fn succeeded(what: &str, out: &Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{what} exited with {}\nstdout:\n{stdout}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// The lines the README shows for `make demo`: the fenced block after "What `make demo` prints".
fn readme_demo_lines() -> Vec<String> {
    let readme = std::fs::read_to_string(format!("{REPO}/README.md")).unwrap();
    let start = readme
        .find("What `make demo` prints")
        .expect("the README shows what make demo prints");
    let block = &readme[start..];
    let open = block.find("```\n").expect("a fenced block") + 4;
    let close = open + block[open..].find("```").expect("the block closes");
    block[open..close].lines().map(str::to_owned).collect()
}

/// A line with every number (digits, with their points and commas) replaced by `#`.
fn shape(line: &str) -> String {
    let mut out = String::new();
    let mut in_number = false;
    for c in line.chars() {
        let digit = c.is_ascii_digit();
        let continues = in_number && (c == '.' || c == ',');
        match (digit || continues, in_number) {
            (true, false) => out.push('#'),
            (true, true) => {}
            (false, _) => out.push(c),
        }
        in_number = digit || (continues && in_number);
    }
    out
}

/// The first number after `after` in `line`.
fn number_after(line: &str, after: &str) -> u64 {
    let rest = &line[line.find(after).unwrap_or_else(|| panic!("{after:?} in {line:?}")) + after.len()..];
    let digits: String = rest
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == ',')
        .filter(char::is_ascii_digit)
        .collect();
    digits
        .parse()
        .unwrap_or_else(|_| panic!("a number after {after:?} in {line:?}"))
}

fn line_starting<'a>(stdout: &'a str, prefix: &str) -> &'a str {
    stdout
        .lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("no line starting {prefix:?} in:\n{stdout}"))
}

#[test]
fn shape_replaces_every_number() {
    assert_eq!(
        shape("ingest: 35 files, 720.9 MB, 3,000 transitions"),
        "ingest: # files, # MB, # transitions"
    );
    assert_eq!(shape("snapshot 1: 147 files"), "snapshot #: # files");
    assert_ne!(shape("0 damaged"), shape("0 failed"));
}

#[test]
fn make_demo_with_rotated_logs_exits_0_and_prints_what_the_readme_shows() {
    let work = tempfile::tempdir().unwrap();
    let vars = ["ACTIONS=200".to_owned(), "ROTATE_MB=128".to_owned()];
    // The README shows the default folders.
    let stdout = succeeded("make demo", &make(work.path(), "demo", &vars))
        .replace(&work.path().display().to_string(), "data/generated");
    for expected in readme_demo_lines() {
        assert!(
            stdout.lines().any(|l| shape(l) == shape(&expected)),
            "the README shows {expected:?}, but make demo printed no such line:\n{stdout}"
        );
    }
    let collected = line_starting(&stdout, "collected ");
    assert_eq!(number_after(collected, "collected"), 200);
    let failed = number_after(collected, "(");
    let ingest = line_starting(&stdout, "ingest: ");
    let files = number_after(ingest, "ingest:");
    assert!(files >= 10, "200 actions rotated at 128 MiB make many files: {ingest}");
    assert_eq!(number_after(ingest, "("), files, "every file ingested whole: {ingest}");
    for clean in ["0 damaged", "0 failed", " 0 problems"] {
        assert!(ingest.contains(clean), "{ingest}");
    }
    assert_eq!(
        number_after(ingest, "episodes,"),
        200 - failed,
        "a transition per action: {ingest}"
    );
    let indexed = line_starting(&stdout, "indexed ");
    assert_eq!(number_after(indexed, "indexed"), 200 - failed);
    let report = json(&work.path().join("ingest-report.json"));
    assert_eq!(report["totals"]["transitions"], 200 - failed);
    assert_eq!(report["totals"]["damage"], 0);
}

fn mcap_files_under(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    entries
        .map(|e| e.unwrap().path())
        .map(|p| match p.is_dir() {
            true => mcap_files_under(&p),
            false => usize::from(p.extension().is_some_and(|x| x == "mcap")),
        })
        .sum()
}

#[test]
fn make_reproduce_runs_every_stage_on_rotated_logs() {
    let work = tempfile::tempdir().unwrap();
    let out = work.path().join("reproduce");
    let output = Command::new("make")
        .args([
            "--no-print-directory",
            "-C",
            REPO,
            "reproduce",
            "SCALE=2000",
            "ROBOTS=1",
        ])
        .arg(format!("BIN={BIN}"))
        .arg(format!("OUT={}", out.display()))
        .env_remove("ROPELINE_FAILPOINT")
        .env_remove("ROPELINE_CONFIG")
        .env("ROPELINE_JOBS_DIR", work.path().join("jobs"))
        // An action's messages outgrow 1 MiB, so every file holds about one action and every
        // action starts from a frame that the file before it ended with.
        .env("ROPELINE_COLLECT_ROTATE_MB", "1")
        .output()
        .expect("run make");
    let stdout = succeeded("make reproduce", &output);
    assert!(out.join("report.json").is_file(), "{stdout}");

    let collected = json(&out.join("stages/collect-random.json"));
    let chunks = collected["result"]["chunks"].as_array().cloned().unwrap_or_default();
    let actions = collected["result"]["actions"].as_u64().unwrap();
    let failed: u64 = chunks.iter().map(|c| c["failed_actions"].as_u64().unwrap()).sum();
    assert!(
        mcap_files_under(&out.join("raw/random")) as u64 >= actions / 2,
        "1 MiB rotation gives a file per action or so"
    );
    let ingested = json(&out.join("stages/ingest-random.json"));
    assert_eq!(ingested["result"]["damaged_files"], 0, "{ingested}");
    assert_eq!(
        ingested["result"]["transitions"].as_u64().unwrap(),
        actions - failed,
        "{ingested}"
    );

    let round = json(&out.join("store/_rounds/1/state.json"));
    let round_files = round["collected"]["files"].as_array().map_or(0, Vec::len);
    let round_actions = round["collected"]["actions"].as_u64().unwrap();
    let round_failed = round["collected"]["failed_actions"].as_u64().unwrap();
    assert!(
        round_files as u64 >= round_actions / 2,
        "the round's logs rotate too: {round}"
    );
    let sql = Command::new(BIN)
        .arg("--store")
        .arg(out.join("store"))
        .args([
            "sql",
            "SELECT count(*) AS n FROM transitions WHERE round = 1",
            "--format",
            "json",
        ])
        .env("ROPELINE_JOBS_DIR", work.path().join("jobs"))
        .output()
        .unwrap();
    let answer: serde_json::Value = serde_json::from_str(&succeeded("ropeline sql", &sql)).unwrap();
    assert_eq!(
        answer[0]["n"].as_u64(),
        Some(round_actions - round_failed),
        "a transition per action of the round"
    );
}

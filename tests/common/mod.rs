//! What the end-to-end tests share: running the `ropeline` binary the way a user does, with the
//! test's own jobs folder and no failpoint left over from the environment.

#![allow(dead_code)] // each test binary uses its own part

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};

pub const BIN: &str = env!("CARGO_BIN_EXE_ropeline");

/// `ropeline <args>`, its job locks and logs under the test target's temporary folder.
pub fn ropeline(args: &[&str]) -> Command {
    let mut c = Command::new(BIN);
    c.args(args)
        .env_remove("ROPELINE_FAILPOINT")
        .env("ROPELINE_JOBS_DIR", concat!(env!("CARGO_TARGET_TMPDIR"), "/jobs"));
    c
}

/// Runs `ropeline <args>` to the end.
pub fn run(args: &[&str]) -> Output {
    ropeline(args).output().expect("run ropeline")
}

/// The stdout of a run that must have succeeded; otherwise fails with its status and both streams.
pub fn ok(out: Output) -> String {
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "status {:?}\nstdout:\n{text}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// A JSON file's contents.
pub fn json(path: &Path) -> serde_json::Value {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A new store at `store` with 40 synthetic episodes of 2 steps at 48×40: for seed 2 the split
/// hash puts some of them in validation, so a model can be trained and validated on it in seconds.
pub fn synthetic_store(store: &Path) {
    let s = store.to_str().expect("a UTF-8 path");
    ok(ropeline(&["--store", s, "store", "init"]).output().unwrap());
    ok(ropeline(&synth_args(s, "40", "2")).output().unwrap());
}

/// `ropeline --store <store> store synth` of `episodes` two-step episodes of small 48×40 frames.
pub fn synth_args<'a>(store: &'a str, episodes: &'a str, seed: &'a str) -> [&'a str; 14] {
    [
        "--store",
        store,
        "store",
        "synth",
        "--episodes",
        episodes,
        "--steps",
        "2",
        "--width",
        "48",
        "--height",
        "40",
        "--seed",
        seed,
    ]
}

/// A tmpfs mounted over a folder for as long as it lives: the full disk of the tests below. Mounting
/// needs root (CAP_SYS_ADMIN), which CI's machine gives; elsewhere the test fails saying so.
pub struct SmallDisk {
    pub at: PathBuf,
}

impl SmallDisk {
    pub fn mount(at: &Path, bytes: u64) -> Self {
        std::fs::create_dir_all(at).unwrap();
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
            .arg(at)
            .output()
            .expect("run mount");
        assert!(
            o.status.success(),
            "this test mounts a small tmpfs to fill it and needs root: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        Self { at: at.to_owned() }
    }

    pub fn resize(&self, bytes: u64) {
        let o = Command::new("mount")
            .args(["-o", &format!("remount,size={bytes}")])
            .arg(&self.at)
            .output()
            .expect("run mount");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.at).status();
    }
}

/// The bytes of every file under `dir`.
pub fn folder_bytes(dir: &Path) -> u64 {
    let mut total = 0;
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let meta = entry.metadata().unwrap();
        total += if meta.is_dir() {
            folder_bytes(&entry.path())
        } else {
            meta.len()
        };
    }
    total
}

/// A free TCP port on the loopback interface (for a robot's or a bus's listen endpoint).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A child process killed on drop, so a failing test leaves nothing running.
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The output of `tests/<folder>/setup.sh`, which makes the Python environment a test checks
/// ropeline against (`tests/python-venv.sh`) and prints where it is; `None` when
/// `SKIP_PYTHON_TESTS=1` (not a `ROPELINE_` name: the binary would read that as a configuration
/// key) says to skip `what`. A setup that fails fails the test, saying what it needs.
pub fn python_env(folder: &str, what: &str) -> Option<PathBuf> {
    if std::env::var_os("SKIP_PYTHON_TESTS").is_some_and(|v| v == "1") {
        eprintln!("SKIP_PYTHON_TESTS=1: {what} skipped");
        return None;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests")
        .join(folder)
        .join("setup.sh");
    let o = Command::new("bash").arg(&script).output().expect("run bash");
    assert!(
        o.status.success(),
        "the Python environment of {what} could not be set up ({}): {}\n\
         it needs python3 with the venv module and a package index for pip; \
         set SKIP_PYTHON_TESTS=1 to skip it",
        script.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    eprint!("{}", String::from_utf8_lossy(&o.stderr));
    Some(PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()))
}

/// The rows of a store's latest snapshot, in a stable order.
pub struct StoreRows {
    /// By action id.
    pub transitions: Vec<ropeline_schemas::rows::TransitionRow>,
    /// By frame id.
    pub frames: std::collections::BTreeMap<String, ropeline_schemas::rows::FrameRow>,
    /// By episode index.
    pub episodes: Vec<ropeline_schemas::rows::EpisodeRow>,
}

/// Reads the latest snapshot of the store at `root`.
pub fn store_rows(root: &Path) -> StoreRows {
    use ropeline_schemas::Table;
    use ropeline_schemas::rows::{EpisodeRow, FrameRow, TransitionRow};
    let store = ropeline_store::Store::open(root.to_str().expect("a UTF-8 path")).unwrap();
    let snap = store.latest_snapshot().unwrap();
    let read = |t| snap.read_table(t, &ropeline_store::ScanOptions::default()).unwrap();
    let mut transitions: Vec<TransitionRow> = read(Table::Transitions)
        .iter()
        .flat_map(|b| TransitionRow::from_batch(b).unwrap())
        .collect();
    transitions.sort_by_key(|t| t.action_id);
    let frames = read(Table::Frames)
        .iter()
        .flat_map(|b| FrameRow::from_batch(b).unwrap())
        .map(|f| (f.frame_id.clone(), f))
        .collect();
    let mut episodes: Vec<EpisodeRow> = read(Table::Episodes)
        .iter()
        .flat_map(|b| EpisodeRow::from_batch(b).unwrap())
        .collect();
    episodes.sort_by_key(|e| e.episode_index);
    StoreRows {
        transitions,
        frames,
        episodes,
    }
}

/// `ropeline --config <config> --store <store> ingest --no-progress --report <report> <input>`,
/// run to the end.
pub fn ingest_with_config(config: &Path, store: &Path, report: &Path, input: &Path) -> Output {
    let path = |p: &Path| p.to_str().expect("a UTF-8 path").to_owned();
    run(&[
        "--config",
        &path(config),
        "--store",
        &path(store),
        "ingest",
        "--no-progress",
        "--report",
        &path(report),
        &path(input),
    ])
}

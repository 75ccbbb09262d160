//! End to end: the scheduled-job runner around `ropeline shard` / `index build` — two runs at once
//! on one store (the second exits 4 naming the lock and its holder), a run after the first ended,
//! a SIGKILLed holder that leaves no stale lock, and the per-run log with its summary line.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_ropeline");
const EXIT_LOCKED: i32 = 4;

struct Env {
    _dir: tempfile::TempDir,
    store: PathBuf,
    jobs: PathBuf,
}

impl Env {
    /// A synthetic store and a jobs folder of its own.
    fn new() -> Env {
        let dir = tempfile::tempdir().unwrap();
        let store = dir.path().join("store");
        let jobs = dir.path().join("jobs");
        let env = Env { _dir: dir, store, jobs };
        ok(&env.run(&["store", "init"]));
        ok(&env.run(&[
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
            "1",
        ]));
        env
    }

    fn command(&self, args: &[&str], failpoint: Option<&str>) -> Command {
        let mut cmd = Command::new(BIN);
        cmd.arg("--store")
            .arg(&self.store)
            .args(args)
            .env("ROPELINE_JOBS_DIR", &self.jobs)
            .env_remove("ROPELINE_FAILPOINT")
            .env_remove("ROPELINE_CONFIG");
        if let Some(f) = failpoint {
            cmd.env("ROPELINE_FAILPOINT", f);
        }
        cmd
    }

    fn run(&self, args: &[&str]) -> Output {
        self.command(args, None).output().expect("run ropeline")
    }

    /// Starts `args` holding its job lock for `ms` before working; returns once the lock is held.
    /// The caller waits for the child (clippy does not see through the return).
    #[allow(clippy::zombie_processes)]
    fn start_holding(&self, args: &[&str], ms: u64) -> Child {
        let mut child = self
            .command(args, Some(&format!("jobs.hold_lock_ms:{ms}")))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn ropeline");
        let want = format!("pid {}", child.id());
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if self
                .lock_files()
                .iter()
                .any(|p| std::fs::read_to_string(p).is_ok_and(|t| t.contains(&want)))
            {
                return child;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                panic!("the first run never took its lock");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn lock_files(&self) -> Vec<PathBuf> {
        files_in(&self.jobs.join("locks"))
    }

    fn logs(&self) -> Vec<PathBuf> {
        files_in(&self.jobs.join("logs"))
    }
}

fn files_in(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = rd.map(|e| e.unwrap().path()).collect();
    v.sort();
    v
}

fn text(out: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn ok(out: &Output) -> String {
    let (stdout, stderr) = text(out);
    assert!(out.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
    stdout
}

fn last_line(s: &str) -> &str {
    s.lines().last().unwrap_or("")
}

const SHARD: &[&str] = &["shard", "--input-size", "16", "--samples-per-shard", "4"];

#[test]
fn a_second_run_of_a_job_on_the_same_store_exits_4_and_a_run_after_the_first_succeeds() {
    let env = Env::new();
    let first = env.start_holding(SHARD, 3000);
    let first_pid = first.id();

    // Same job, same store: refused at once, with the lock file and the holder named.
    let started = Instant::now();
    let second = env.run(SHARD);
    let (stdout, stderr) = text(&second);
    assert_eq!(
        second.status.code(),
        Some(EXIT_LOCKED),
        "stdout:\n{stdout}\nstderr:\n{stderr}"
    );
    assert!(started.elapsed() < Duration::from_secs(2), "the locked run waited");
    let lock = &env.lock_files()[0];
    assert!(stderr.contains(&lock.display().to_string()), "{stderr}");
    assert!(stderr.contains(&format!("pid {first_pid}")), "{stderr}");
    assert!(stderr.contains("started 20"), "{stderr}");
    assert!(stderr.contains("already running"), "{stderr}");
    assert!(
        last_line(&stdout).starts_with("job shard: not started, already running (exit 4)"),
        "{stdout}"
    );

    // Another job on the same store is not blocked by the shard lock.
    let index = ok(&env.run(&["index", "build", "--incremental"]));
    assert!(last_line(&index).starts_with("job index-build: ok in "), "{index}");

    // --no-lock opts out.
    let unlocked = ok(&env.run(&[&["--no-lock"], SHARD].concat()));
    assert!(last_line(&unlocked).starts_with("job shard: ok in "), "{unlocked}");

    // The first run finishes normally; then a new run takes the lock and succeeds.
    let first = first.wait_with_output().unwrap();
    let first_out = ok(&first);
    assert!(last_line(&first_out).starts_with("job shard: ok in "), "{first_out}");
    let third = ok(&env.run(SHARD));
    assert!(third.contains("unchanged"), "{third}");
    let summary = last_line(&third);
    assert!(
        summary.starts_with("job shard: ok in ") && summary.contains("(exit 0), log "),
        "{summary}"
    );

    // Its log: named <job>-<UTC stamp>-<pid>.log, with what it printed and the summary line.
    let log_path = PathBuf::from(summary.split(", log ").nth(1).unwrap());
    assert!(env.logs().contains(&log_path), "{log_path:?} not in {:?}", env.logs());
    let name = log_path.file_name().unwrap().to_str().unwrap();
    assert!(name.starts_with("shard-20") && name.ends_with(".log"), "{name}");
    let log = std::fs::read_to_string(&log_path).unwrap();
    assert!(log.starts_with("job shard: started "), "{log}");
    assert!(log.contains("unchanged"), "{log}");
    assert!(log.contains(summary), "{log}");

    // One log per run that started (the first, the index, the --no-lock one, the third); none for
    // the refused run.
    assert_eq!(env.logs().len(), 4, "{:?}", env.logs());
}

#[test]
fn a_killed_holder_leaves_no_stale_lock() {
    let env = Env::new();
    let mut holder = env.start_holding(SHARD, 60_000);
    let refused = env.run(SHARD);
    assert_eq!(refused.status.code(), Some(EXIT_LOCKED), "{:?}", text(&refused));
    holder.kill().unwrap(); // SIGKILL
    holder.wait().unwrap();
    let after = ok(&env.run(SHARD));
    let summary = last_line(&after);
    assert!(
        summary.starts_with("job shard: ok in ") && summary.contains("(exit 0)"),
        "{after}"
    );
    assert!(after.contains("created in"), "{after}");
}

#[test]
fn a_failed_job_logs_its_error_and_exits_1() {
    let env = Env::new();
    let out = env.run(&["ingest", "/no/such/raw/folder"]);
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(1), "stdout:\n{stdout}\nstderr:\n{stderr}");
    let summary = last_line(&stdout);
    assert!(
        summary.starts_with("job ingest: failed in ") && summary.contains("(exit 1)"),
        "{stdout}"
    );
    let log = std::fs::read_to_string(summary.split(", log ").nth(1).unwrap()).unwrap();
    assert!(log.contains("\nerror: "), "{log}");
    assert!(log.contains(summary), "{log}");
}

//! End to end: the scheduled-job runner around `ropeline shard` / `index build` — two runs at once
//! on one store (the second exits 4 naming the lock and its holder), also when started from two
//! working directories with two jobs folders (a local store's lock lives in the store), a URL
//! store's lock kept per jobs folder, a run after the first ended, a SIGKILLed holder that leaves
//! no stale lock, and the per-run log with its summary line.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_ropeline");
const EXIT_LOCKED: i32 = 4;

struct Env {
    dir: tempfile::TempDir,
    store: PathBuf,
    jobs: PathBuf,
}

impl Env {
    /// A synthetic store and a jobs folder of its own.
    fn new() -> Env {
        let dir = tempfile::tempdir().unwrap();
        let store = dir.path().join("store");
        let jobs = dir.path().join("jobs");
        let env = Env { dir, store, jobs };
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
        command_at(self.dir.path(), &self.jobs, &self.store, args, failpoint)
    }

    fn run(&self, args: &[&str]) -> Output {
        self.command(args, None).output().expect("run ropeline")
    }

    /// Starts `args` holding its job lock for `ms` before working; returns once the lock is held.
    fn start_holding(&self, args: &[&str], ms: u64) -> Child {
        hold(self.command(args, Some(&hold_for(ms))), &self.store.join("_locks"))
    }

    /// The lock files beside the store.
    fn lock_files(&self) -> Vec<PathBuf> {
        files_in(&self.store.join("_locks"))
    }

    fn logs(&self) -> Vec<PathBuf> {
        files_in(&self.jobs.join("logs"))
    }
}

/// `ropeline --store <store> <args>` started in `cwd`, with `jobs` as its jobs folder.
fn command_at(cwd: &Path, jobs: &Path, store: impl AsRef<OsStr>, args: &[&str], failpoint: Option<&str>) -> Command {
    let mut cmd = Command::new(BIN);
    cmd.current_dir(cwd)
        .arg("--store")
        .arg(store)
        .args(args)
        .env("ROPELINE_JOBS_DIR", jobs)
        .env_remove("ROPELINE_FAILPOINT")
        .env_remove("ROPELINE_CONFIG");
    if let Some(f) = failpoint {
        cmd.env("ROPELINE_FAILPOINT", f);
    }
    cmd
}

fn hold_for(ms: u64) -> String {
    format!("jobs.hold_lock_ms:{ms}")
}

/// Starts `cmd` (a run with the hold-lock failpoint); returns once a lock file in `locks` names it
/// as its holder. The caller waits for the child (clippy does not see through the return).
#[allow(clippy::zombie_processes)]
fn hold(mut cmd: Command, locks: &Path) -> Child {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn ropeline");
    let want = format!("pid {}", child.id());
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if files_in(locks)
            .iter()
            .any(|p| std::fs::read_to_string(p).is_ok_and(|t| t.contains(&want)))
        {
            return child;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the first run never took its lock in {}", locks.display());
        }
        std::thread::sleep(Duration::from_millis(20));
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
    let lock = env.store.join("_locks").join("shard.lock");
    assert_eq!(env.lock_files(), std::slice::from_ref(&lock));
    assert!(stderr.contains(&lock.display().to_string()), "{stderr}");
    assert!(
        !env.jobs.join("locks").exists(),
        "a local store's lock went to the jobs folder"
    );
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

#[test]
fn runs_from_two_working_directories_share_the_lock_beside_a_local_store() {
    let env = Env::new();
    let (a, b) = (env.dir.path().join("site-a"), env.dir.path().join("site-b/deeper"));
    std::fs::create_dir_all(&a).unwrap();
    std::fs::create_dir_all(&b).unwrap();
    let (jobs_a, jobs_b) = (a.join("jobs"), b.join("jobs"));
    let lock = env.store.join("_locks").join("shard.lock");

    // Site A names the store by a relative path, site B by a file:// URL; each has its own jobs
    // folder, so only a lock kept with the store can stop the second run.
    let first = hold(
        command_at(&a, &jobs_a, "../store", SHARD, Some(&hold_for(3000))),
        &env.store.join("_locks"),
    );
    let first_pid = first.id();
    let url = format!("file://{}", env.store.display());
    let second = command_at(&b, &jobs_b, &url, SHARD, None).output().unwrap();
    let (stdout, stderr) = text(&second);
    assert_eq!(
        second.status.code(),
        Some(EXIT_LOCKED),
        "stdout:\n{stdout}\nstderr:\n{stderr}"
    );
    assert!(
        stderr.contains(&format!("lock file {} held by pid {first_pid}", lock.display())),
        "{stderr}"
    );
    assert!(
        last_line(&stdout).ends_with(&format!("already running (exit 4), lock {}", lock.display())),
        "{stdout}"
    );
    assert_eq!(env.lock_files(), std::slice::from_ref(&lock));
    for jobs in [&jobs_a, &jobs_b] {
        assert!(!jobs.join("locks").exists(), "a lock under {}", jobs.display());
    }

    // The first run goes on; its log is in its own jobs folder, and the refused run wrote none.
    let first_out = ok(&first.wait_with_output().unwrap());
    let summary = last_line(&first_out);
    assert!(summary.starts_with("job shard: ok in "), "{first_out}");
    let log = PathBuf::from(summary.split(", log ").nth(1).unwrap());
    assert_eq!(files_in(&jobs_a.join("logs")), [log], "{summary}");
    assert!(files_in(&jobs_b.join("logs")).is_empty());

    // The store's own bookkeeping ignores the lock folder: check passes, vacuum and gc leave it.
    ok(&env.run(&["store", "check"]));
    ok(&env.run(&["store", "vacuum", "--keep", "1"]));
    ok(&env.run(&["store", "gc", "--min-age-secs", "0"]));
    assert!(lock.is_file(), "the store's bookkeeping removed {}", lock.display());
    let again = ok(&command_at(&b, &jobs_b, &url, SHARD, None).output().unwrap());
    assert!(last_line(&again).starts_with("job shard: ok in "), "{again}");
}

#[test]
fn a_url_store_is_locked_per_jobs_folder() {
    let dir = tempfile::tempdir().unwrap();
    let (cwd, jobs) = (dir.path(), dir.path().join("jobs"));
    // A memory:// store lives in its process and these raw logs do not exist, so each run fails
    // once it has its lock (exit 1): what is tested is where the lock is and whom it stops.
    let store = "memory://jobs-cli-url-lock";
    let raw = dir.path().join("no-raw");
    let ingest = ["ingest", raw.to_str().unwrap()];
    let locks = jobs.join("locks");
    let first = hold(command_at(cwd, &jobs, store, &ingest, Some(&hold_for(3000))), &locks);
    let second = command_at(cwd, &jobs, store, &ingest, None).output().unwrap();
    let (_, stderr) = text(&second);
    assert_eq!(second.status.code(), Some(EXIT_LOCKED), "{stderr}");
    let lock = files_in(&locks);
    assert_eq!(lock.len(), 1, "{lock:?}");
    let name = lock[0].file_name().unwrap().to_str().unwrap();
    assert!(name.starts_with("ingest-") && name.ends_with(".lock"), "{name}");
    assert!(stderr.contains(&lock[0].display().to_string()), "{stderr}");
    // Another jobs folder (another machine's) does not see it: that run gets as far as its work.
    let other = command_at(cwd, &dir.path().join("other-jobs"), store, &ingest, None)
        .output()
        .unwrap();
    let (stdout, stderr) = text(&other);
    assert_eq!(other.status.code(), Some(1), "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(last_line(&stdout).starts_with("job ingest: failed in "), "{stdout}");
    let first = first.wait_with_output().unwrap();
    assert_eq!(first.status.code(), Some(1), "{:?}", text(&first));
}

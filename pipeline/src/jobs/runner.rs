//! The job runner: what makes every job safe to run from cron or a systemd timer, and alike.
//!
//! Around a job's work, [`run`]:
//! 1. takes an OS advisory lock (`flock`) per job and store, so two runs of one job on one store
//!    never overlap. For a local store (a path or a `file://` URL) the lock file is
//!    `<store>/_locks/<job>.lock`, in the store's own side folder, so runs started from any working
//!    directory or with any `[jobs] dir` see each other. A URL store has no local folder to lock
//!    in: its lock is `<[jobs] dir>/locks/<job>-<hash of the URL>.lock`, which guards one machine
//!    (across machines, the store's commit protocol is what keeps the data whole). A second run
//!    fails at once with [`Locked`] (exit [`EXIT_LOCKED`](crate::EXIT_LOCKED)), naming the lock
//!    file and the holder's pid and start time (written into the lock file by the holder). The
//!    kernel drops the lock when the holder's process ends, however it ends, so a `kill -9` never
//!    leaves a stale lock; the file itself stays and means nothing on its own.
//! 2. writes a log file per run, `<[jobs] dir>/logs/<job>-<UTC timestamp>-<pid>.log`, whatever the
//!    store: a start line, every line the job said through its [`JobContext`], the error chain if
//!    it failed, and the summary. A job run inside another (the nightly chain's steps) says its
//!    lines into both logs.
//! 3. ends with a one-line summary on stdout (and in the log):
//!    `job ingest: ok in 12.3 s (exit 0), log <path>`.
//!
//! A run that finds the lock taken writes no log file (it did nothing).
//!
//! Test hook: `ROPELINE_FAILPOINT=jobs.hold_lock_ms:<ms>` sleeps that long with the lock held, before
//! the work starts.

use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use ropeline_store::{SideFolder, StoreLayout};

use crate::config::Config;
use crate::{EXIT_ERROR, EXIT_LOCKED, Outcome};

/// The failpoint that holds the lock for a while before the work (tests of the lock).
pub const HOLD_LOCK_FAILPOINT: &str = "jobs.hold_lock_ms";

/// The error of a run that found its job already running on the same store (exit 4).
#[derive(Debug)]
pub struct Locked {
    pub job: String,
    pub lock_file: PathBuf,
    /// What the holder wrote into the lock file (pid, start time, store); empty if it had not yet.
    pub holder: String,
}

impl fmt::Display for Locked {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let holder = if self.holder.trim().is_empty() {
            "a process that is just starting".to_string()
        } else {
            self.holder.trim().replace('\n', ", ")
        };
        write!(
            f,
            "job {} is already running on this store (lock file {} held by {holder}); not starting a second run",
            self.job,
            self.lock_file.display()
        )
    }
}

impl std::error::Error for Locked {}

/// What every job's typed result tells the runner: how the job ended.
pub trait JobReport {
    fn outcome(&self) -> Outcome;
}

/// How a job is run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunOptions {
    /// Take the job's lock (`--no-lock` turns it off).
    pub lock: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self { lock: true }
    }
}

/// A finished job: its typed result, its wall time and its log.
#[derive(Debug)]
pub struct JobRun<R> {
    pub report: R,
    pub wall: Duration,
    pub log: PathBuf,
}

type SharedLog = Arc<Mutex<File>>;

/// What a running job talks through: its lines go to stdout and into its log (and the logs of
/// the jobs it runs inside).
#[derive(Clone, Default)]
pub struct JobContext {
    logs: Vec<SharedLog>,
}

impl JobContext {
    /// A context with no log: lines go to stdout only (a job run outside the runner).
    pub fn detached() -> Self {
        Self::default()
    }

    /// Says one line: on stdout and in every log of this run.
    pub fn say(&self, line: impl fmt::Display) {
        let line = line.to_string();
        println!("{line}");
        self.log_only(&line);
    }

    fn log_only(&self, line: &str) {
        for log in &self.logs {
            if let Ok(mut f) = log.lock() {
                let _ = writeln!(f, "{line}");
            }
        }
    }
}

/// Runs `work` as the job `job` on `config`'s store: under the job's lock (unless `options.lock`
/// is false), with a log file and a final one-line summary.
pub fn run<R: JobReport>(
    job: &str,
    config: &Config,
    options: RunOptions,
    work: impl FnOnce(&JobContext) -> Result<R>,
) -> Result<JobRun<R>> {
    run_within(&JobContext::detached(), job, config, options, work)
}

/// [`run`] as a step of the job whose context is `parent`: the step's lines and summary also go
/// into the parent's log.
pub fn run_within<R: JobReport>(
    parent: &JobContext,
    job: &str,
    config: &Config,
    options: RunOptions,
    work: impl FnOnce(&JobContext) -> Result<R>,
) -> Result<JobRun<R>> {
    let started = Instant::now();
    let (started_utc, started_stamp) = utc_stamps();
    let dir = PathBuf::from(&config.jobs.dir);
    let root = &config.store.root;
    let lock = if options.lock {
        match JobLock::acquire(&dir, job, root, &started_utc)? {
            Ok(lock) => Some(lock),
            Err(locked) => {
                parent.say(format!(
                    "job {job}: not started, already running (exit {EXIT_LOCKED}), lock {}",
                    locked.lock_file.display()
                ));
                return Err(locked.into());
            }
        }
    } else {
        None
    };
    hold_lock_failpoint();

    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating the job log folder {}", logs.display()))?;
    let log_path = logs.join(format!("{job}-{started_stamp}-{}.log", std::process::id()));
    let mut log = File::create(&log_path).with_context(|| format!("creating the job log {}", log_path.display()))?;
    let argv: Vec<String> = std::env::args().collect();
    let held = match &lock {
        Some(lock) => format!("held ({})", lock.path.display()),
        None => "none (--no-lock)".to_string(),
    };
    let _ = writeln!(
        log,
        "job {job}: started {started_utc}, pid {}, store {root}, lock {held}\ncommand: {}",
        std::process::id(),
        argv.join(" ")
    );
    let own: SharedLog = Arc::new(Mutex::new(log));
    let mut ctx = parent.clone();
    ctx.logs.push(Arc::clone(&own));

    let result = work(&ctx);

    let code = match &result {
        Ok(r) => r.outcome().exit_code(),
        // A step of this job found its own job running (the nightly chain's steps).
        Err(e) if e.downcast_ref::<Locked>().is_some() => EXIT_LOCKED,
        Err(_) => EXIT_ERROR,
    };
    let word = match &result {
        Ok(r) if r.outcome() == Outcome::Success => "ok",
        Ok(_) => "problems found",
        Err(e) if e.downcast_ref::<Locked>().is_some() => "stopped, a step's job is already running",
        Err(_) => "failed",
    };
    if let (Err(e), Ok(mut f)) = (&result, own.lock()) {
        let _ = writeln!(f, "error: {e:#}");
    }
    let wall = started.elapsed();
    let summary = format!(
        "job {job}: {word} in {:.1} s (exit {code}), log {}",
        wall.as_secs_f64(),
        log_path.display()
    );
    ctx.say(&summary);
    if let Ok(mut f) = own.lock() {
        let _ = writeln!(f, "job {job}: ended {}", utc_stamps().0);
    }
    let _ = std::io::stdout().flush();
    result.map(|report| JobRun {
        report,
        wall,
        log: log_path,
    })
}

/// A held job lock; released (by the kernel) when dropped or when the process dies.
struct JobLock {
    file: File,
    path: PathBuf,
}

impl JobLock {
    /// `Ok(Ok(lock))` when taken, `Ok(Err(Locked))` when another process holds it. `jobs_dir` is
    /// where a URL store's locks go.
    fn acquire(
        jobs_dir: &Path,
        job: &str,
        root: &str,
        started_utc: &str,
    ) -> Result<std::result::Result<JobLock, Locked>> {
        let place = LockPlace::of(jobs_dir, job, root);
        let folder = place.path.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(folder)
            .with_context(|| format!("creating the job lock folder {}: {}", folder.display(), place.fix))?;
        let path = place.path;
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("opening the job lock file {}: {}", path.display(), place.fix))?;
        // SAFETY: flock on a file descriptor this function owns.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc != 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                return Ok(Err(Locked {
                    job: job.to_string(),
                    lock_file: path,
                    holder,
                }));
            }
            return Err(err).with_context(|| format!("locking the job lock file {}: {}", path.display(), place.fix));
        }
        let info = format!(
            "pid {}\nstarted {started_utc}\njob {job}\nstore {}\n",
            std::process::id(),
            store_key(root)
        );
        file.set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| file.write_all(info.as_bytes()))
            .and_then(|()| file.flush())
            .with_context(|| format!("writing the holder into the job lock file {}", path.display()))?;
        Ok(Ok(JobLock { file, path }))
    }
}

/// Where a job's lock file lives, and what to do when it cannot be made there.
struct LockPlace {
    path: PathBuf,
    fix: &'static str,
}

impl LockPlace {
    /// Beside a local store, in its locks side folder; for a URL store, in `jobs_dir`, named by a
    /// hash of the URL (the lock guards this machine only).
    fn of(jobs_dir: &Path, job: &str, root: &str) -> LockPlace {
        let job = job.replace(' ', "-");
        match StoreLayout::of(root).local_folder(SideFolder::Locks) {
            Some(folder) => LockPlace {
                path: folder.join(format!("{job}.lock")),
                fix: "a local store's job locks live in the store, so its folder must be writable \
                      (or pass --no-lock to run without the lock)",
            },
            None => {
                let hash = blake3::hash(store_key(root).as_bytes()).to_hex();
                LockPlace {
                    path: jobs_dir.join("locks").join(format!("{job}-{}.lock", &hash[..16])),
                    fix: "set [jobs] dir (or ROPELINE_JOBS_DIR) to a writable folder \
                          (or pass --no-lock to run without the lock)",
                }
            }
        }
    }
}

impl Drop for JobLock {
    fn drop(&mut self) {
        // Forget the holder, then unlock (closing the file would unlock too).
        let _ = self.file.set_len(0);
        // SAFETY: unlocking our own descriptor.
        unsafe { libc::flock(self.file.as_raw_fd(), libc::LOCK_UN) };
    }
}

/// The store root as one key per store, for the holder's lines and a URL store's lock name: URLs as
/// given, local paths absolute with symlinks resolved as far as the path exists (the store may not
/// exist yet on the first ingest).
fn store_key(root: &str) -> String {
    if root.contains("://") {
        return root.to_string();
    }
    let Ok(abs) = std::path::absolute(root) else {
        return root.to_string();
    };
    let mut existing = abs.as_path();
    let mut rest = Vec::new();
    loop {
        if let Ok(canon) = existing.canonicalize() {
            let mut p = canon;
            p.extend(rest.iter().rev());
            return p.display().to_string();
        }
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_os_string());
                existing = parent;
            }
            _ => return abs.display().to_string(),
        }
    }
}

/// Now in UTC, for people and for file names: (`2025-01-31T12:00:00Z`, `20250131T120000Z`).
fn utc_stamps() -> (String, String) {
    let now = time::OffsetDateTime::now_utc();
    let (y, mo, d) = (now.year(), u8::from(now.month()), now.day());
    let (h, mi, s) = (now.hour(), now.minute(), now.second());
    (
        format!("{y:04}-{mo:02}-{d:02}T{h:02}:{mi:02}:{s:02}Z"),
        format!("{y:04}{mo:02}{d:02}T{h:02}{mi:02}{s:02}Z"),
    )
}

fn hold_lock_failpoint() {
    let Ok(value) = std::env::var("ROPELINE_FAILPOINT") else {
        return;
    };
    let Some(ms) = value
        .strip_prefix(HOLD_LOCK_FAILPOINT)
        .and_then(|r| r.strip_prefix(':'))
        .and_then(|ms| ms.parse::<u64>().ok())
    else {
        return;
    };
    eprintln!("ropeline: failpoint {HOLD_LOCK_FAILPOINT} reached, holding the lock {ms} ms");
    std::thread::sleep(Duration::from_millis(ms));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn store_keys_agree_for_relative_absolute_and_missing_paths() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("a/b/store");
        let key = store_key(missing.to_str().unwrap());
        assert!(key.ends_with("a/b/store"), "{key}");
        std::fs::create_dir_all(&missing).unwrap();
        assert_eq!(store_key(missing.to_str().unwrap()), key);
        assert_eq!(store_key("memory://x"), "memory://x");
    }

    #[test]
    fn a_local_store_is_locked_in_its_own_folder_and_a_url_store_in_the_jobs_folder() {
        let jobs = Path::new("/var/lib/ropeline/jobs");
        let locks = Path::new("/data/store").join(SideFolder::Locks.name());
        assert_eq!(
            LockPlace::of(jobs, "shard", "/data/store").path,
            locks.join("shard.lock")
        );
        assert_eq!(
            LockPlace::of(jobs, "index build", "file:///data/store").path,
            locks.join("index-build.lock")
        );
        let url = LockPlace::of(jobs, "ingest", "s3://lab/store").path;
        assert_eq!(url.parent().unwrap(), jobs.join("locks"));
        let name = url.file_name().unwrap().to_str().unwrap();
        assert!(name.starts_with("ingest-") && name.ends_with(".lock"), "{name}");
        assert_ne!(url, LockPlace::of(jobs, "ingest", "s3://lab/other").path);
    }

    #[test]
    fn a_second_lock_on_the_same_job_and_store_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (jobs, other_jobs) = (dir.path().join("jobs"), dir.path().join("other-jobs"));
        let s = dir.path().join("s").display().to_string();
        let t = dir.path().join("t").display().to_string();
        let first = JobLock::acquire(&jobs, "shard", &s, "t0").unwrap().ok().unwrap();
        // Another jobs folder does not hide a local store's lock: the lock is in the store.
        let second = JobLock::acquire(&other_jobs, "shard", &s, "t1").unwrap();
        let locked = second.err().unwrap();
        assert!(
            locked.holder.contains(&format!("pid {}", std::process::id())),
            "{}",
            locked.holder
        );
        assert!(locked.lock_file.starts_with(&s), "{}", locked.lock_file.display());
        assert!(locked.to_string().contains(&locked.lock_file.display().to_string()));
        // Another job, or another store, is not blocked.
        assert!(JobLock::acquire(&jobs, "train", &s, "t1").unwrap().is_ok());
        assert!(JobLock::acquire(&jobs, "shard", &t, "t1").unwrap().is_ok());
        drop(first);
        assert!(JobLock::acquire(&jobs, "shard", &s, "t2").unwrap().is_ok());
    }

    #[test]
    fn a_url_store_is_locked_per_jobs_folder() {
        let dir = tempfile::tempdir().unwrap();
        let (jobs, other_jobs) = (dir.path().join("jobs"), dir.path().join("other-jobs"));
        let root = "memory://runner-lock-test";
        let _first = JobLock::acquire(&jobs, "shard", root, "t0").unwrap().ok().unwrap();
        let locked = JobLock::acquire(&jobs, "shard", root, "t1").unwrap().err().unwrap();
        assert!(
            locked.lock_file.starts_with(jobs.join("locks")),
            "{}",
            locked.lock_file.display()
        );
        assert!(JobLock::acquire(&other_jobs, "shard", root, "t1").unwrap().is_ok());
    }
}

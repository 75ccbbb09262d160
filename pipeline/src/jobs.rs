//! The job runner: what makes `ingest`, `index build`, `shard`, `train` and `active-round` safe to
//! run from cron or a systemd timer.
//!
//! Around a command's work, [`run`]:
//! 1. takes an OS advisory lock (`flock`) on `<[jobs] dir>/locks/<job>-<hash of the store root>.lock`,
//!    so two runs of one job on one store never overlap. A second run exits at once with
//!    [`EXIT_LOCKED`](crate::EXIT_LOCKED) and a message naming the lock file and the holder's pid
//!    and start time (written into the lock file by the holder). The kernel drops the lock when
//!    the holder's process ends, however it ends, so a `kill -9` never leaves a stale lock; the file
//!    itself stays and means nothing on its own.
//! 2. writes a log file per run, `<[jobs] dir>/logs/<job>-<UTC timestamp>-<pid>.log`: a start line,
//!    everything the command printed on stdout, the error chain if it failed, and the summary.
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
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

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

/// Runs `work` as the scheduled job `job` on `config`'s store: under the job's lock (unless
/// `no_lock`), with a log file and a final one-line summary. Returns what `work` returned, or
/// [`Locked`] when another run holds the lock.
pub fn run(job: &str, config: &Config, no_lock: bool, work: impl FnOnce() -> Result<Outcome>) -> Result<Outcome> {
    let started = Instant::now();
    let (started_utc, started_stamp) = utc_stamps();
    let dir = PathBuf::from(&config.jobs.dir);
    let root = &config.store.root;
    let _lock = if no_lock {
        None
    } else {
        match JobLock::acquire(&dir, job, root, &started_utc)? {
            Ok(lock) => Some(lock),
            Err(locked) => {
                println!(
                    "job {job}: not started, already running (exit {EXIT_LOCKED}), lock {}",
                    locked.lock_file.display()
                );
                return Err(locked.into());
            }
        }
    };
    hold_lock_failpoint();

    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating the job log folder {}", logs.display()))?;
    let log_path = logs.join(format!("{job}-{started_stamp}-{}.log", std::process::id()));
    let mut log = File::create(&log_path).with_context(|| format!("creating the job log {}", log_path.display()))?;
    let argv: Vec<String> = std::env::args().collect();
    let _ = writeln!(
        log,
        "job {job}: started {started_utc}, pid {}, store {root}, lock {}\ncommand: {}",
        std::process::id(),
        if no_lock { "none (--no-lock)" } else { "held" },
        argv.join(" ")
    );

    let result = {
        let tee = log.try_clone().ok().and_then(StdoutTee::start);
        let r = work();
        drop(tee);
        r
    };

    let code = match &result {
        Ok(outcome) => outcome.exit_code(),
        Err(_) => EXIT_ERROR,
    };
    let word = match &result {
        Ok(Outcome::Success) => "ok",
        Ok(Outcome::ProblemsFound) => "problems found",
        Err(_) => "failed",
    };
    if let Err(e) = &result {
        let _ = writeln!(log, "error: {e:#}");
    }
    let summary = format!(
        "job {job}: {word} in {:.1} s (exit {code}), log {}",
        started.elapsed().as_secs_f64(),
        log_path.display()
    );
    let _ = writeln!(log, "{summary}");
    let _ = writeln!(log, "job {job}: ended {}", utc_stamps().0);
    println!("{summary}");
    let _ = std::io::stdout().flush();
    result
}

/// A held job lock; released (by the kernel) when dropped or when the process dies.
struct JobLock {
    file: File,
}

impl JobLock {
    /// `Ok(Ok(lock))` when taken, `Ok(Err(Locked))` when another process holds it.
    fn acquire(dir: &Path, job: &str, root: &str, started_utc: &str) -> Result<std::result::Result<JobLock, Locked>> {
        let locks = dir.join("locks");
        std::fs::create_dir_all(&locks).with_context(|| format!("creating the job lock folder {}", locks.display()))?;
        let key = store_key(root);
        let hash = blake3::hash(key.as_bytes()).to_hex();
        let path = locks.join(format!("{}-{}.lock", job.replace(' ', "-"), &hash[..16]));
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("opening the job lock file {}", path.display()))?;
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
            return Err(err).with_context(|| format!("locking the job lock file {}", path.display()));
        }
        let info = format!(
            "pid {}\nstarted {started_utc}\njob {job}\nstore {key}\n",
            std::process::id()
        );
        file.set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| file.write_all(info.as_bytes()))
            .and_then(|()| file.flush())
            .with_context(|| format!("writing the holder into the job lock file {}", path.display()))?;
        Ok(Ok(JobLock { file }))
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

/// The store root as one key per store: URLs as given, local paths absolute with symlinks resolved
/// as far as the path exists (the store may not exist yet on the first ingest).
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

/// Copies what the process writes on stdout into the log file too, while it lives: stdout is
/// pointed at a pipe whose reader thread writes to both the real stdout and the log.
struct StdoutTee {
    saved: OwnedFd,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl StdoutTee {
    fn start(mut log: File) -> Option<StdoutTee> {
        let _ = std::io::stdout().flush();
        let mut fds = [0; 2];
        // SAFETY: plain POSIX calls on descriptors we create; each is owned right away, so every
        // failure path closes them.
        unsafe {
            let saved = libc::fcntl(1, libc::F_DUPFD_CLOEXEC, 3);
            if saved < 0 {
                return None;
            }
            let saved = OwnedFd::from_raw_fd(saved);
            let mut out = File::from(saved.try_clone().ok()?);
            if libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) != 0 {
                return None;
            }
            let mut pipe = File::from_raw_fd(fds[0]);
            let write_end = OwnedFd::from_raw_fd(fds[1]);
            if libc::dup2(write_end.as_raw_fd(), 1) < 0 {
                return None;
            }
            drop(write_end);
            let reader = std::thread::spawn(move || {
                let mut buf = [0u8; 8192];
                loop {
                    match pipe.read(&mut buf) {
                        Ok(0) => break,
                        Ok(n) => {
                            let _ = out.write_all(&buf[..n]);
                            let _ = log.write_all(&buf[..n]);
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                        Err(_) => break,
                    }
                }
            });
            Some(StdoutTee {
                saved,
                reader: Some(reader),
            })
        }
    }
}

impl Drop for StdoutTee {
    fn drop(&mut self) {
        let _ = std::io::stdout().flush();
        // Put the real stdout back; that closes the pipe's last write end, so the reader ends.
        // SAFETY: dup2 onto fd 1 from a descriptor we own.
        unsafe { libc::dup2(self.saved.as_raw_fd(), 1) };
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }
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
    fn a_second_lock_on_the_same_job_and_store_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let first = JobLock::acquire(dir.path(), "shard", "/s", "t0").unwrap().ok().unwrap();
        let second = JobLock::acquire(dir.path(), "shard", "/s", "t1").unwrap();
        let locked = second.err().unwrap();
        assert!(
            locked.holder.contains(&format!("pid {}", std::process::id())),
            "{}",
            locked.holder
        );
        assert!(locked.to_string().contains(&locked.lock_file.display().to_string()));
        // Another job, or another store, is not blocked.
        assert!(JobLock::acquire(dir.path(), "train", "/s", "t1").unwrap().is_ok());
        assert!(JobLock::acquire(dir.path(), "shard", "/t", "t1").unwrap().is_ok());
        drop(first);
        assert!(JobLock::acquire(dir.path(), "shard", "/s", "t2").unwrap().is_ok());
    }
}

//! Replacing a local file whole or not at all: the one atomic write of the workspace, for the
//! small files beside the store that a killed process must never leave half-written (training
//! cards and checkpoint states, index files, round records).
//!
//! The bytes go to a temporary file in the destination's own folder (a rename is atomic only
//! within one file system), which is flushed to disk before it is renamed over the destination;
//! the folder is then flushed too, so that after a crash the name points at either the old file or
//! the new one, never at an empty or partial one. A reader sees the same: the old content until
//! the rename, the new content after it.
//!
//! The temporary name is unique per process and call (`.<name>.<pid>.<n>.tmp`), so two writers of
//! the same file do not write into each other's temporary file: the last rename wins, whole. A
//! process killed mid-write leaves its hidden temporary file behind, never a broken destination.
//!
//! ```
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("state.json");
//! ropeline_store::fsutil::write_atomic(&path, b"{\"step\": 1}")?;
//! ropeline_store::fsutil::write_atomic(&path, b"{\"step\": 2}")?;
//! assert_eq!(std::fs::read(&path)?, b"{\"step\": 2}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The step of an atomic write that failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteStep {
    /// Creating or writing the temporary file.
    Write,
    /// Flushing the temporary file to disk.
    Sync,
    /// Renaming the temporary file over the destination.
    Rename,
    /// Flushing the folder, which makes the rename itself durable.
    SyncFolder,
}

impl std::fmt::Display for WriteStep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Write => "write a temporary file for",
            Self::Sync => "flush to disk the temporary file of",
            Self::Rename => "rename a temporary file over",
            Self::SyncFolder => "flush to disk the folder of",
        })
    }
}

/// Why a file could not be replaced; the destination was left as it was (except after
/// [`WriteStep::SyncFolder`], when it holds the new content but a crash might still undo that).
#[derive(Debug, thiserror::Error)]
#[error(
    "cannot {step} {}: {source}; check that the folder exists and is writable and that the disk has free space",
    path.display()
)]
pub struct AtomicWriteError {
    /// The destination (not the temporary file).
    pub path: PathBuf,
    pub step: WriteStep,
    #[source]
    pub source: io::Error,
}

impl From<AtomicWriteError> for io::Error {
    /// Keeps the kind of the underlying error, for callers that speak `io::Result`.
    fn from(e: AtomicWriteError) -> Self {
        io::Error::new(e.source.kind(), e.to_string())
    }
}

/// Replaces `path` with `bytes`, atomically and durably (see the module documentation).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), AtomicWriteError> {
    write_atomic_with(path, |file| file.write_all(bytes))
}

/// Replaces `path` with what `write` writes into the (empty) temporary file, atomically and
/// durably: for content too large to gather in memory first. The temporary file is removed when
/// `write` or any later step fails.
pub fn write_atomic_with(path: &Path, write: impl FnOnce(&mut File) -> io::Result<()>) -> Result<(), AtomicWriteError> {
    let tmp = temp_path(path);
    let written = File::create(&tmp)
        .and_then(|mut file| write(&mut file).map(|()| file))
        .map_err(|source| failed(path, WriteStep::Write, source))
        .and_then(|file| file.sync_all().map_err(|source| failed(path, WriteStep::Sync, source)));
    if let Err(e) = written {
        // Best effort: the temporary file is hidden and uniquely named, a leftover harms nothing.
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    publish(&tmp, path)
}

/// Renames `tmp`, a complete file written by someone else (a library that only writes to a
/// path), over `path` durably: flushes it, renames it and flushes the folder. `tmp` must be in
/// `path`'s folder; [`temp_path`] gives such a name.
pub fn publish(tmp: &Path, path: &Path) -> Result<(), AtomicWriteError> {
    File::open(tmp)
        .and_then(|file| file.sync_all())
        .map_err(|source| failed(path, WriteStep::Sync, source))?;
    if let Err(source) = std::fs::rename(tmp, path) {
        let _ = std::fs::remove_file(tmp);
        return Err(failed(path, WriteStep::Rename, source));
    }
    sync_folder(path).map_err(|source| failed(path, WriteStep::SyncFolder, source))
}

/// A fresh temporary name beside `path`: hidden, unique to this process and call.
pub fn temp_path(path: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = path.file_name().map(|s| s.to_string_lossy()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.{n}.tmp", std::process::id()))
}

fn failed(path: &Path, step: WriteStep, source: io::Error) -> AtomicWriteError {
    AtomicWriteError {
        path: path.to_path_buf(),
        step,
        source,
    }
}

/// Flushes the folder holding `path`, so that a rename into it survives a crash. Only Unix can
/// open a folder for that; elsewhere the rename is as durable as the platform makes it.
fn sync_folder(path: &Path) -> io::Result<()> {
    #[cfg(unix)]
    {
        let folder = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        File::open(folder)?.sync_all()
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect()
    }

    #[test]
    fn replaces_the_file_and_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("card.json");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new content").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new content");
        assert!(leftovers(dir.path()).is_empty());
    }

    #[test]
    fn a_failed_write_keeps_the_old_content_and_cleans_up() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("index.bin");
        write_atomic(&path, b"old").unwrap();
        let err = write_atomic_with(&path, |file| {
            file.write_all(b"half")?;
            Err(io::Error::other("disk full"))
        })
        .unwrap_err();
        assert_eq!(err.step, WriteStep::Write);
        assert_eq!(err.path, path);
        assert!(err.to_string().contains("index.bin"), "{err}");
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert!(leftovers(dir.path()).is_empty());
    }

    #[test]
    fn a_missing_folder_is_an_error_naming_the_destination() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no/such/folder/state.json");
        let err = write_atomic(&path, b"x").unwrap_err();
        assert_eq!(err.step, WriteStep::Write);
        assert_eq!(io::Error::from(err).kind(), io::ErrorKind::NotFound);
        assert!(!path.exists());
    }

    #[test]
    fn publish_moves_a_finished_file_into_place() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.safetensors");
        let tmp = temp_path(&path);
        assert_eq!(tmp.parent(), path.parent());
        std::fs::write(&tmp, b"weights").unwrap();
        publish(&tmp, &path).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"weights");
        assert!(!tmp.exists());
    }

    #[test]
    fn temporary_names_differ_per_call() {
        let path = Path::new("/x/state.json");
        assert_ne!(temp_path(path), temp_path(path));
    }

    #[test]
    fn concurrent_writers_leave_one_whole_version() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state.json");
        let versions: Vec<Vec<u8>> = (0..8u8).map(|i| vec![i; 64 * 1024]).collect();
        std::thread::scope(|s| {
            for v in &versions {
                let path = &path;
                s.spawn(move || write_atomic(path, v).unwrap());
            }
        });
        let content = std::fs::read(&path).unwrap();
        assert!(versions.contains(&content), "the file mixes writers' bytes");
        assert!(leftovers(dir.path()).is_empty());
    }
}

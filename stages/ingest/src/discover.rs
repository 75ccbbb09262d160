//! Finding the input files and bag folders, and hashing files.

use std::io::Read;
use std::path::{Path, PathBuf};

use crate::error::IngestError;
use crate::ros2::bagdir::{self, BagFolder};

/// One thing to ingest: a log file, or a rosbag2 bag folder read as one recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Input {
    File(PathBuf),
    Bag(BagFolder),
    /// A folder with a `metadata.yaml` that cannot be read as a bag: reported, nothing of it read.
    BadBag {
        dir: PathBuf,
        problem: String,
    },
}

impl Input {
    /// The file, or the bag's folder.
    pub fn path(&self) -> &Path {
        match self {
            Input::File(p) => p,
            Input::Bag(b) => &b.dir,
            Input::BadBag { dir, .. } => dir,
        }
    }
}

/// What is under the inputs: every `*.mcap` file (files as given, folders searched recursively),
/// except that a folder holding a rosbag2 `metadata.yaml` is one bag of the split files it names
/// (a `metadata.yaml` given as a file stands for its folder). Sorted by path, without repeats. A
/// `.mcap` file in a bag folder that its metadata does not name is a log of its own.
pub fn discover(inputs: &[PathBuf]) -> Result<Vec<Input>, IngestError> {
    let mut out = Vec::new();
    for input in inputs {
        let meta = std::fs::metadata(input).map_err(|source| IngestError::Input {
            path: input.clone(),
            source,
        })?;
        if meta.is_dir() {
            walk(input, &mut out)?;
        } else if input.file_name().is_some_and(|n| n == bagdir::METADATA_FILE) {
            let dir = input.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf);
            walk(&dir, &mut out)?;
        } else {
            out.push(Input::File(input.clone()));
        }
    }
    out.sort_by(|a, b| a.path().cmp(b.path()));
    out.dedup();
    // A file given by itself that is also one of a bag's split files is read with the bag.
    let in_bags: std::collections::HashSet<PathBuf> = out
        .iter()
        .filter_map(|i| match i {
            Input::Bag(b) => Some(b.files.iter().map(|f| canonical(f))),
            _ => None,
        })
        .flatten()
        .collect();
    out.retain(|i| !matches!(i, Input::File(f) if in_bags.contains(&canonical(f))));
    if out.is_empty() {
        let names: Vec<String> = inputs.iter().map(|p| p.display().to_string()).collect();
        return Err(IngestError::NothingToIngest(names.join(", ")));
    }
    Ok(out)
}

fn canonical(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

fn walk(dir: &Path, out: &mut Vec<Input>) -> Result<(), IngestError> {
    let err = |source| IngestError::Input {
        path: dir.to_path_buf(),
        source,
    };
    let mut bag_files = std::collections::HashSet::new();
    if bagdir::is_bag_folder(dir) {
        match bagdir::read_bag_folder(dir) {
            Ok(bag) => {
                bag_files.extend(bag.files.iter().cloned());
                out.push(Input::Bag(bag));
            }
            Err(e) => {
                // Its files are not read one by one either: each would become a recording of its
                // own, and the bag read whole later would hold their transitions twice.
                out.push(Input::BadBag {
                    dir: dir.to_path_buf(),
                    problem: e.to_string(),
                });
                return Ok(());
            }
        }
    }
    for entry in std::fs::read_dir(dir).map_err(err)? {
        let path = entry.map_err(err)?.path();
        if path.is_dir() {
            walk(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "mcap") && !bag_files.contains(&path) {
            out.push(Input::File(path));
        }
    }
    Ok(())
}

/// BLAKE3 of a file, streamed in 1 MiB reads, as 64 lowercase hex digits.
pub fn hash_file(path: &Path) -> std::io::Result<String> {
    let mut file = std::fs::File::open(path)?;
    let mut hasher = blake3::Hasher::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        match file.read(&mut buf)? {
            0 => break,
            n => {
                hasher.update(&buf[..n]);
            }
        }
    }
    Ok(hasher.finalize().to_hex().to_string())
}

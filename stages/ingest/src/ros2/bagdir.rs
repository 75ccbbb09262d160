//! rosbag2 bag folders: `metadata.yaml` and the split files it lists (`ros2 bag record -s mcap
//! --max-bag-size` writes `<name>_0.mcap`, `<name>_1.mcap`, … and, when recording ends, the
//! metadata naming them in `rosbag2_bagfile_information.relative_file_paths`). The folder is one
//! recording: its files are read in that order, as one stream.

use std::collections::HashSet;
use std::io::Read;
use std::path::{Component, Path, PathBuf};

use serde::Deserialize;

/// The metadata file rosbag2 writes in a bag folder.
pub const METADATA_FILE: &str = "metadata.yaml";

/// Largest `metadata.yaml` read; rosbag2's is a few kB per topic and split file, so a larger one
/// is not a bag's metadata.
pub const MAX_METADATA_BYTES: u64 = 16 << 20;

/// What to do with a bag that rosbag2 compressed itself (`--compression-mode file|message`):
/// rosbag2's own reader decompresses it, so `ros2 bag convert` rewrites it without.
const CONVERT_HINT: &str = "rewrite it uncompressed with `ros2 bag convert -i <folder> -o out.yaml` (out.yaml: output_bags with a uri and storage_id mcap, no compression_mode) and ingest the result (MCAP's own chunk compression, `--storage-preset-profile zstd_fast` say, needs nothing)";

/// A bag folder whose metadata lists split files that are all there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagFolder {
    pub dir: PathBuf,
    /// The split files, in recording order.
    pub files: Vec<PathBuf>,
}

impl BagFolder {
    /// The folder's name (the bag's name).
    pub fn name(&self) -> String {
        folder_name(&self.dir)
    }
}

fn folder_name(dir: &Path) -> String {
    dir.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string())
}

/// Why a bag folder cannot be read as one recording. Each says what to do.
#[derive(Debug, thiserror::Error)]
pub enum BagFolderError {
    #[error("{path} cannot be read ({source}); check its permissions")]
    Read { path: PathBuf, source: std::io::Error },
    #[error(
        "{path} is {bytes} bytes, more than the {MAX_METADATA_BYTES} a rosbag2 metadata.yaml can be: it is not a bag's metadata; move it out of the folder, or rewrite it with `ros2 bag reindex <folder> -s mcap`"
    )]
    TooLarge { path: PathBuf, bytes: u64 },
    #[error(
        "{path} does not parse as rosbag2 metadata ({problem}); rewrite it from the split files with `ros2 bag reindex <folder> -s mcap`"
    )]
    Unparseable { path: PathBuf, problem: String },
    #[error(
        "{path}: the bag's storage is {storage:?}, but ingest reads MCAP bags; convert it with `ros2 bag convert` to storage_id mcap"
    )]
    NotMcap { path: PathBuf, storage: String },
    #[error("{path}: the bag's files are compressed whole ({format} file compression); {CONVERT_HINT}")]
    FileCompressed { path: PathBuf, format: String },
    #[error(
        "{path}: the bag's messages are compressed one by one ({format} message compression, as `ros2 bag record --compression-mode message` writes it), so no message reads as CDR; {CONVERT_HINT}"
    )]
    MessageCompressed { path: PathBuf, format: String },
    #[error(
        "{path} lists no files in rosbag2_bagfile_information.relative_file_paths; rewrite it from the split files with `ros2 bag reindex <folder> -s mcap`"
    )]
    NoFiles { path: PathBuf },
    #[error(
        "{path} names {file:?}, which is not a file name inside the bag folder (an absolute path, or one that leaves the folder); rewrite it with `ros2 bag reindex <folder> -s mcap`"
    )]
    OutsideFolder { path: PathBuf, file: String },
    #[error("{path} names {file:?} twice; rewrite it with `ros2 bag reindex <folder> -s mcap`")]
    Repeated { path: PathBuf, file: String },
    #[error(
        "{path} names {}, which {} not in the folder: nothing of the bag is ingested, since its episodes run across the split files; restore the missing file, or, if it is lost, rewrite metadata.yaml for the files that are there with `ros2 bag reindex <folder> -s mcap`",
        .missing.join(", "),
        if .missing.len() == 1 { "is" } else { "are" }
    )]
    Missing { path: PathBuf, missing: Vec<String> },
}

#[derive(Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: BagInfo,
}

#[derive(Deserialize)]
struct BagInfo {
    #[serde(default)]
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    compression_format: String,
    #[serde(default)]
    compression_mode: String,
}

/// Whether `dir` is a bag folder (it holds a `metadata.yaml`).
pub fn is_bag_folder(dir: &Path) -> bool {
    dir.join(METADATA_FILE).is_file()
}

/// Reads the bag folder `dir`: its metadata and the split files it names, which must all be there.
pub fn read_bag_folder(dir: &Path) -> Result<BagFolder, BagFolderError> {
    let path = dir.join(METADATA_FILE);
    let text = read_bounded(&path)?;
    let info = parse_metadata(&path, &text)?;
    let mut files = Vec::with_capacity(info.len());
    let mut missing = Vec::new();
    for name in info {
        match resolve(dir, &name) {
            Some(p) => files.push(p),
            None => missing.push(name),
        }
    }
    if !missing.is_empty() {
        return Err(BagFolderError::Missing { path, missing });
    }
    Ok(BagFolder {
        dir: dir.to_path_buf(),
        files,
    })
}

fn read_bounded(path: &Path) -> Result<String, BagFolderError> {
    let read_err = |source| BagFolderError::Read {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(read_err)?;
    let bytes = file.metadata().map_err(read_err)?.len();
    if bytes > MAX_METADATA_BYTES {
        return Err(BagFolderError::TooLarge {
            path: path.to_path_buf(),
            bytes,
        });
    }
    let mut text = String::new();
    file.take(MAX_METADATA_BYTES)
        .read_to_string(&mut text)
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::InvalidData => BagFolderError::Unparseable {
                path: path.to_path_buf(),
                problem: "it is not UTF-8 text".into(),
            },
            _ => read_err(e),
        })?;
    Ok(text)
}

/// The split file names `metadata.yaml` lists, in order, checked to be plain names in the folder.
fn parse_metadata(path: &Path, text: &str) -> Result<Vec<String>, BagFolderError> {
    let parsed: MetadataFile = serde_norway::from_str(text).map_err(|e| BagFolderError::Unparseable {
        path: path.to_path_buf(),
        problem: e.to_string(),
    })?;
    let info = parsed.rosbag2_bagfile_information;
    if !info.storage_identifier.is_empty() && info.storage_identifier != "mcap" {
        return Err(BagFolderError::NotMcap {
            path: path.to_path_buf(),
            storage: info.storage_identifier,
        });
    }
    if info.compression_mode.eq_ignore_ascii_case("file") {
        return Err(BagFolderError::FileCompressed {
            path: path.to_path_buf(),
            format: info.compression_format,
        });
    }
    // rosbag2 writes the mode as FILE or MESSAGE, rosbags as file or message.
    if info.compression_mode.eq_ignore_ascii_case("message") {
        return Err(BagFolderError::MessageCompressed {
            path: path.to_path_buf(),
            format: info.compression_format,
        });
    }
    if info.relative_file_paths.is_empty() {
        return Err(BagFolderError::NoFiles {
            path: path.to_path_buf(),
        });
    }
    let mut seen = HashSet::new();
    for name in &info.relative_file_paths {
        let p = Path::new(name);
        if name.is_empty() || p.components().any(|c| !matches!(c, Component::Normal(_))) {
            return Err(BagFolderError::OutsideFolder {
                path: path.to_path_buf(),
                file: name.clone(),
            });
        }
        if !seen.insert(name.as_str()) {
            return Err(BagFolderError::Repeated {
                path: path.to_path_buf(),
                file: name.clone(),
            });
        }
    }
    Ok(info.relative_file_paths)
}

/// The file `name` of the bag folder `dir`. rosbag2 before metadata version 4 wrote the paths
/// relative to the folder's parent (`<bag>/<bag>_0.db3`), so a name that starts with the folder's
/// own name is looked for without it too.
fn resolve(dir: &Path, name: &str) -> Option<PathBuf> {
    let direct = dir.join(name);
    if direct.is_file() {
        return Some(direct);
    }
    let stripped = Path::new(name).strip_prefix(folder_name(dir)).ok()?;
    let inner = dir.join(stripped);
    (stripped.components().next().is_some() && inner.is_file()).then_some(inner)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HUMBLE: &str = "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  duration:\n    nanoseconds: 2000000000\n  starting_time:\n    nanoseconds_since_epoch: 1700000000000000000\n  message_count: 3\n  topics_with_message_count:\n    - topic_metadata:\n        name: /chatter\n        type: std_msgs/msg/String\n        serialization_format: cdr\n        offered_qos_profiles: \"- history: 3\\n  depth: 0\"\n      message_count: 3\n  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n    - rec_0.mcap\n    - rec_1.mcap\n  files:\n    - path: rec_0.mcap\n      starting_time:\n        nanoseconds_since_epoch: 1700000000000000000\n      duration:\n        nanoseconds: 1000000000\n      message_count: 2\n  custom_data: ~\n  ros_distro: humble\n";

    #[test]
    fn reads_the_split_files_in_the_order_rosbag2_lists_them() {
        let p = Path::new("metadata.yaml");
        assert_eq!(parse_metadata(p, HUMBLE).unwrap(), ["rec_0.mcap", "rec_1.mcap"]);
    }

    #[test]
    fn refuses_what_it_cannot_read_and_says_what_to_do() {
        let p = Path::new("metadata.yaml");
        let cases = [
            (
                HUMBLE.replace("storage_identifier: mcap", "storage_identifier: sqlite3"),
                "ros2 bag convert",
            ),
            (
                HUMBLE.replace("compression_mode: \"\"", "compression_mode: FILE"),
                "file compression); rewrite it uncompressed with `ros2 bag convert -i <folder>",
            ),
            (
                HUMBLE
                    .replace("compression_mode: \"\"", "compression_mode: MESSAGE")
                    .replace("compression_format: \"\"", "compression_format: zstd"),
                "(zstd message compression, as `ros2 bag record --compression-mode message` writes it), so no message reads as CDR; rewrite it uncompressed with `ros2 bag convert",
            ),
            (
                HUMBLE.replace("compression_mode: \"\"", "compression_mode: message"),
                "message compression",
            ),
            (
                HUMBLE.replace("    - rec_1.mcap\n", "    - ../rec_1.mcap\n"),
                "leaves the folder",
            ),
            (HUMBLE.replace("    - rec_1.mcap\n", "    - rec_0.mcap\n"), "twice"),
            ("rosbag2_bagfile_information: [\n".into(), "ros2 bag reindex"),
            ("something: else\n".into(), "ros2 bag reindex"),
        ];
        for (text, hint) in cases {
            let e = parse_metadata(p, &text).unwrap_err().to_string();
            assert!(e.contains(hint) && e.contains("metadata.yaml"), "{e}");
        }
    }
}

//! Why the report could not be written.

use std::path::PathBuf;

/// Why the report could not be written; each names the file and what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot create the report folder {path}: {source}; check that the path is writable and not a file")]
    CreateDir { path: PathBuf, source: std::io::Error },
    #[error("cannot write {path}: {source}; check the disk's free space and the folder's permissions")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("cannot draw {path}: {message}; this is a bug in the report module, please report it with the input")]
    Draw { path: PathBuf, message: String },
    #[error("cannot encode {path} as PNG: {message}; the figure may be too large, try fewer panels")]
    Encode { path: PathBuf, message: String },
    #[error("cannot serialise the results into {path}: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
    #[error(
        "the embedded font (DejaVu Sans) was rejected by plotters while drawing {path}; rebuild with an intact `dejavu` crate"
    )]
    Font { path: PathBuf },
}
